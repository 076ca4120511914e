//! Ensemble files read back exactly, and a damaged one is refused rather
//! than reported.

use vmsoft_io::{read_isoconf, write_isoconf, Isoconf};

fn ensemble() -> Isoconf {
    let n = 4;
    Isoconf {
        source: "run.h5".into(),
        scene: "[system]\nn = 4\n".into(),
        n,
        box_size: [2.0, 2.0],
        dt: 0.01,
        effective_temperature: 0.004,
        window: 4.0,
        min_lifetime: 0.0,
        replicas: 20,
        seed: 3,
        frames_planned: vec![0, 5],
        frames: vec![0, 5],
        times: vec![0.0, 1.0],
        positions: (0..2)
            .map(|f| {
                (0..n)
                    .map(|i| [0.5 + i as f64 * 0.3, 0.25 * f as f64 + 0.1])
                    .collect()
            })
            .collect(),
        rearranged: vec![vec![0, 3, 20, 1], vec![2, 2, 0, 7]],
        events: vec![12, 9],
    }
}

#[test]
fn an_ensemble_reads_back_exactly_and_a_flipped_bit_is_refused() {
    // Damaged positions or counts went into the report without a word.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("iso.h5");
    write_isoconf(&path, &ensemble()).unwrap();
    assert_eq!(read_isoconf(&path).unwrap(), ensemble());
    let offset = {
        let file = hdf5::File::open(&path).unwrap();
        file.dataset("positions").unwrap().offset().unwrap()
    };
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[offset as usize + 8 * 3] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let err = read_isoconf(&path).unwrap_err().to_string();
    assert!(err.contains("damaged"), "{err}");
}
