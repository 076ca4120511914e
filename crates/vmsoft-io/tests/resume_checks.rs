//! A trajectory damaged by a kill during an HDF5 flush is refused on resume,
//! with the first damaged frame named.

use std::path::Path;
mod common;

use common::four_cell_header;
use vmsoft_io::{Frame, Record, Trajectory, TrajectoryWriter};

fn record(t1: bool) -> Record {
    Record {
        positions: true,
        polarization: false,
        energy: true,
        shape_index: false,
        t1,
    }
}

const POSITIONS: [[f64; 2]; 4] = [[0.5, 0.5], [1.5, 0.5], [0.5, 1.5], [1.5, 1.5]];

fn frame(step: u64) -> Frame<'static> {
    Frame {
        step,
        time: step as f64 * 0.01,
        positions: &POSITIONS,
        images: &[[0, 0]; 4],
        polarization: None,
        energy: Some(1.0),
        shape_index: None,
    }
}

/// A trajectory of 4 cells with frames at steps 0, 10, 20.
fn three_frames(path: &Path) {
    let header = four_cell_header();
    let mut w = TrajectoryWriter::create(path, &header, record(false)).unwrap();
    for step in [0u64, 10, 20] {
        w.write_frame(&frame(step)).unwrap();
    }
}

fn reopen(path: &Path) -> TrajectoryWriter {
    TrajectoryWriter::reopen(path, 3, 0, Vec::new(), 25).unwrap()
}

#[test]
fn an_intact_file_passes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    reopen(&path).check_stored(Some(&[0, 10, 20])).unwrap();
}

#[test]
fn a_frame_whose_chunk_was_lost_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    {
        // Shrinking frees the chunks and growing back leaves them
        // unallocated: they read as the fill value 0, as a kill left one.
        let file = hdf5::File::open_rw(&path).unwrap();
        let ds = file.dataset("frames/step").unwrap();
        ds.resize(1).unwrap();
        ds.resize(3).unwrap();
        ds.write_slice(&[20i64], 2..3).unwrap();
    }
    let err = reopen(&path)
        .check_stored(Some(&[0, 10, 20]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frame 1 of frames/step is gone") && err.contains("--force"),
        "{err}"
    );
}

#[test]
fn a_frame_whose_bytes_were_damaged_is_named() {
    // Only missing chunks were caught: a resume finished a file whose
    // earlier frame no longer inflated.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    let chunk = {
        let file = hdf5::File::open(&path).unwrap();
        let ds = file.dataset("frames/positions").unwrap();
        ds.chunk_info(1).unwrap()
    };
    let mut bytes = std::fs::read(&path).unwrap();
    let middle = (chunk.addr + chunk.size / 2) as usize;
    bytes[middle..middle + 4].copy_from_slice(&[0xde, 0xad, 0xbe, 0xef]);
    std::fs::write(&path, bytes).unwrap();
    let err = reopen(&path)
        .check_stored(Some(&[0, 10, 20]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frame 1 of frames/positions cannot be read") && err.contains("--force"),
        "{err}"
    );
}

#[test]
fn a_frame_of_the_wrong_step_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    let err = reopen(&path)
        .check_stored(Some(&[0, 10, 30]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("frame 2 reads step 20 where the scene's schedule has 30"),
        "{err}"
    );
}

#[test]
fn a_resume_drops_the_frames_after_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    // A checkpoint taken after two frames: the third is dropped and written
    // again by the resumed run.
    let mut w = TrajectoryWriter::reopen(&path, 2, 0, Vec::new(), 15).unwrap();
    w.check_stored(Some(&[0, 10])).unwrap();
    assert_eq!(Trajectory::open(&path).unwrap().n_frames(), 2);
    w.write_frame(&frame(20)).unwrap();
    w.write_frame(&frame(30)).unwrap();
    drop(w);
    let t = Trajectory::open(&path).unwrap();
    assert_eq!(t.steps().unwrap(), [0, 10, 20, 30]);
    assert_eq!(t.positions(-1).unwrap(), POSITIONS);
}

#[test]
fn readers_count_the_shortest_frame_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    {
        // As a kill between growing `step` and growing `positions` leaves it.
        let file = hdf5::File::open_rw(&path).unwrap();
        file.dataset("frames/step").unwrap().resize(4).unwrap();
    }
    let t = Trajectory::open(&path).unwrap();
    assert_eq!(t.n_frames(), 3);
    assert_eq!(t.steps().unwrap(), [0, 10, 20]);
}

#[test]
fn readers_drop_a_last_frame_whose_chunks_were_never_stored() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    {
        // As a kill after growing every dataset but before the flush.
        let file = hdf5::File::open_rw(&path).unwrap();
        for name in ["step", "time", "energy"] {
            file.dataset(&format!("frames/{name}"))
                .unwrap()
                .resize(4)
                .unwrap();
        }
        for name in ["positions", "images"] {
            file.dataset(&format!("frames/{name}"))
                .unwrap()
                .resize((4, 4, 2))
                .unwrap();
        }
    }
    let t = Trajectory::open(&path).unwrap();
    assert_eq!(t.n_frames(), 3);
    assert_eq!(t.steps().unwrap(), [0, 10, 20]);
}

#[test]
#[ignore = "timing aid: cargo test --release -p vmsoft-io --test resume_checks -- --ignored --nocapture"]
fn resume_check_of_a_long_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    let frames = 20_000;
    {
        let mut w = TrajectoryWriter::reopen(&path, 3, 0, Vec::new(), 25).unwrap();
        for f in 3..frames {
            w.write_frame(&frame(10 * f as u64)).unwrap();
        }
    }
    let w = TrajectoryWriter::reopen(&path, frames, 0, Vec::new(), 25).unwrap();
    let expected: Vec<u64> = (0..frames as u64).map(|f| 10 * f).collect();
    let t0 = std::time::Instant::now();
    w.check_stored(Some(&expected)).unwrap();
    println!(
        "check of {frames} frames: {:.3} s",
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn a_resume_never_writes_over_what_a_killed_writer_left_past_the_end() {
    use std::io::{Read, Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    three_frames(&path);
    // As a writer killed before its superblock reached the disk leaves it:
    // bytes past the end of allocation that the file's index may use.
    let end = std::fs::metadata(&path).unwrap().len();
    let left = vec![0xAB_u8; 8192];
    std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .unwrap()
        .write_all(&left)
        .unwrap();
    {
        let mut w = reopen(&path);
        w.check_stored(Some(&[0, 10, 20])).unwrap();
        w.write_frame(&frame(30)).unwrap();
    }
    let mut file = std::fs::File::open(&path).unwrap();
    file.seek(SeekFrom::Start(end)).unwrap();
    let mut found = vec![0u8; left.len()];
    file.read_exact(&mut found).unwrap();
    assert!(
        found == left,
        "the resumed writer reused space past the old end"
    );
    assert_eq!(
        Trajectory::open(&path).unwrap().steps().unwrap(),
        [0, 10, 20, 30]
    );
}
