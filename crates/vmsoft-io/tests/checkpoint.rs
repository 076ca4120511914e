//! Checkpoints read back exactly, and a damaged one is refused rather than
//! resumed into a different run.

use std::path::Path;

use vmsoft_dynamics::{Dynamics, Integrator, Motion, Simulation, T1Event, VoronoiModel};
use vmsoft_geometry::PeriodicBox;
use vmsoft_io::{read_checkpoint, write_checkpoint, Checkpoint};

/// A checkpoint of 16 cells on a jittered square lattice, a few steps in.
fn checkpoint() -> Checkpoint {
    let b = PeriodicBox::square(4.0).unwrap();
    let points: Vec<[f64; 2]> = (0..16)
        .map(|k| {
            let jitter = 0.01 * ((k * 7 % 5) as f64 - 2.0);
            [(k % 4) as f64 + 0.5 + jitter, (k / 4) as f64 + 0.5 - jitter]
        })
        .collect();
    let model = VoronoiModel::monodisperse(16, 3.8, 1.0, 1.0, 1.0).unwrap();
    let dynamics = Dynamics {
        motion: Motion::Thermal {
            temperature: 0.01,
            integrator: Integrator::EulerMaruyama,
        },
        mu: 1.0,
        dt: 0.01,
        seed: 2,
    };
    let mut sim = Simulation::new(&points, b, &model, dynamics).unwrap();
    sim.advance(5).unwrap();
    Checkpoint {
        scene: "[system]\nn = 16\n".into(),
        state: sim.checkpoint(),
        frames_written: 1,
        events_written: 0,
        pending_events: vec![T1Event {
            step: 3,
            lost: [0, 5],
            gained: [1, 4],
        }],
        noise_stream: vmsoft_dynamics::rng::NOISE_STREAM.into(),
    }
}

fn damaged(path: &Path) -> String {
    read_checkpoint(path).unwrap_err().to_string()
}

#[test]
fn a_checkpoint_reads_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.h5.ckpt");
    let written = checkpoint();
    write_checkpoint(&path, &written).unwrap();
    assert_eq!(read_checkpoint(&path).unwrap(), written);
    assert!(!dir.path().join("run.h5.ckpt-tmp").exists());
}

#[test]
fn a_flipped_bit_or_an_edited_attribute_is_refused() {
    // A bit flipped in the positions resumed a different run without a word.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.h5.ckpt");
    write_checkpoint(&path, &checkpoint()).unwrap();
    let offset = {
        let file = hdf5::File::open(&path).unwrap();
        file.dataset("positions").unwrap().offset().unwrap()
    };
    let intact = std::fs::read(&path).unwrap();
    let mut bytes = intact.clone();
    bytes[offset as usize + 8 * 5] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    assert!(damaged(&path).contains("damaged"), "{}", damaged(&path));

    std::fs::write(&path, &intact).unwrap();
    {
        let file = hdf5::File::open_rw(&path).unwrap();
        file.attr("step").unwrap().write_scalar(&205u64).unwrap();
    }
    assert!(damaged(&path).contains("damaged"), "{}", damaged(&path));
}

#[cfg(unix)]
#[test]
fn the_temporary_file_never_writes_through_a_link_left_at_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let precious = dir.path().join("precious.txt");
    std::fs::write(&precious, "keep me").unwrap();
    std::os::unix::fs::symlink(&precious, dir.path().join("run.h5.ckpt-tmp")).unwrap();
    let path = dir.path().join("run.h5.ckpt");
    write_checkpoint(&path, &checkpoint()).unwrap();
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "keep me");
    assert_eq!(read_checkpoint(&path).unwrap(), checkpoint());
}
