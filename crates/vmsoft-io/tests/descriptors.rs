//! Files that vmsoft-io holds open are not inherited by spawned processes.

mod common;

use common::four_cell_header;
use vmsoft_io::{Record, Trajectory, TrajectoryWriter};

/// The `flags:` field of `/proc/self/fdinfo` for every descriptor open on `path`.
#[cfg(target_os = "linux")]
fn open_flags(path: &std::path::Path) -> Vec<u32> {
    let target = std::fs::canonicalize(path).unwrap();
    let mut flags = Vec::new();
    for entry in std::fs::read_dir("/proc/self/fd").unwrap() {
        let entry = entry.unwrap();
        if std::fs::read_link(entry.path()).ok().as_deref() != Some(target.as_path()) {
            continue;
        }
        let info = std::fs::read_to_string(format!(
            "/proc/self/fdinfo/{}",
            entry.file_name().to_str().unwrap()
        ))
        .unwrap();
        let field = info.lines().find_map(|l| l.strip_prefix("flags:")).unwrap();
        flags.push(u32::from_str_radix(field.trim(), 8).unwrap());
    }
    flags
}

#[cfg(target_os = "linux")]
#[test]
fn hdf5_descriptors_are_close_on_exec() {
    const O_CLOEXEC: u32 = 0o2_000_000;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.h5");
    let header = four_cell_header();
    let record = Record {
        positions: true,
        polarization: false,
        energy: false,
        shape_index: false,
        t1: false,
    };
    let writer = TrajectoryWriter::create(&path, &header, record).unwrap();
    let flags = open_flags(&path);
    assert!(!flags.is_empty(), "the writer's descriptor was not found");
    assert!(
        flags.iter().all(|f| f & O_CLOEXEC != 0),
        "writer: {flags:?}"
    );
    drop(writer);
    let reader = Trajectory::open(&path).unwrap();
    let flags = open_flags(&path);
    assert!(!flags.is_empty(), "the reader's descriptor was not found");
    assert!(
        flags.iter().all(|f| f & O_CLOEXEC != 0),
        "reader: {flags:?}"
    );
    drop(reader);
}
