//! Exact checkpoints: the simulation state plus how much of the trajectory
//! it corresponds to, written to a temporary file and renamed into place so
//! a kill at any moment leaves either the old or the new checkpoint.

use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5::File;
use vmsoft_dynamics::SimulationState;
use vmsoft_geometry::{TopologyCounters, TriangulationParts};

use crate::headroom::{ensure_room, Reservation};
use crate::trajectory::write_text_attr;
use crate::{format_err, h5err, IoError};

/// A checkpoint of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The resolved scene text of the run (resuming another scene is refused).
    pub scene: String,
    /// The exact simulation state.
    pub state: SimulationState,
    /// Frames in the trajectory at the time of the checkpoint.
    pub frames_written: usize,
    /// T1 events in the trajectory at the time of the checkpoint.
    pub events_written: usize,
    /// T1 events logged but not yet in the trajectory.
    pub pending_events: Vec<vmsoft_dynamics::T1Event>,
    /// The noise stream of the run ([`vmsoft_dynamics::rng::NOISE_STREAM`]
    /// when written by this version; checkpoints without the attribute read
    /// as [`vmsoft_dynamics::rng::LEGACY_NOISE_STREAM`]).
    pub noise_stream: String,
}

/// One 1-D dataset.
pub(crate) fn put<T: hdf5::H5Type>(
    file: &File,
    path: &Path,
    name: &str,
    data: &[T],
) -> Result<(), IoError> {
    file.new_dataset::<T>()
        .shape(data.len())
        .create(name)
        .and_then(|d| d.write_raw(data))
        .map_err(h5err(path, name))
}

/// One 1-D dataset back.
pub(crate) fn get<T: hdf5::H5Type>(
    file: &File,
    path: &Path,
    name: &str,
) -> Result<Vec<T>, IoError> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<T>())
        .map_err(h5err(path, name))
}

/// A 64-bit digest ([`crate::Digest`]) of everything a checkpoint holds, in
/// a fixed order, so that damaged bytes (a disk or copy error, a write that
/// never reached the disk) are refused on reading instead of resuming a
/// different run.
fn digest_of(checkpoint: &Checkpoint) -> u64 {
    let mut d = crate::Digest::new();
    let (s, c) = (&checkpoint.state, checkpoint);
    let t = &s.triangulation;
    d.text(&c.scene);
    d.text(&c.noise_stream);
    for w in [
        s.step,
        c.frames_written as u64,
        c.events_written as u64,
        t.counters.flips,
        t.counters.substeps,
        t.counters.rebuilds,
    ] {
        d.word(w);
    }
    let signed = |v: i32| u64::from(v as u32);
    d.words(s.order.iter().map(|&v| u64::from(v)));
    d.words(s.images.as_flattened().iter().map(|&v| signed(v)));
    d.words(s.angles.iter().map(|v| v.to_bits()));
    d.words(t.positions.as_flattened().iter().map(|v| v.to_bits()));
    d.words(t.triangles.as_flattened().iter().map(|&v| u64::from(v)));
    d.words(
        t.offsets
            .as_flattened()
            .as_flattened()
            .iter()
            .map(|&v| signed(v)),
    );
    d.words(t.adjacency.as_flattened().iter().map(|&v| u64::from(v)));
    d.words(t.vertex_corner.iter().map(|&v| u64::from(v)));
    d.words(c.pending_events.iter().map(|e| e.step));
    let pending_cells: Vec<u64> = c
        .pending_events
        .iter()
        .flat_map(|e| [e.lost[0], e.lost[1], e.gained[0], e.gained[1]])
        .map(u64::from)
        .collect();
    d.words(pending_cells.into_iter());
    d.value()
}

/// Write `checkpoint` atomically to `path`: to a temporary file, which is
/// synced to the disk and read back whole before it replaces the old
/// checkpoint, so that a write the disk did not take (a full disk can fail
/// without HDF5 reporting it) leaves the old checkpoint in place and an error.
pub fn write_checkpoint(path: &Path, checkpoint: &Checkpoint) -> Result<(), IoError> {
    let tmp = path.with_extension("ckpt-tmp");
    crate::clear_temporary(&tmp)?;
    let what = if path.exists() {
        "a new checkpoint (the previous one is kept)"
    } else {
        "the run's first checkpoint"
    };
    let written =
        write_uncommitted(&tmp, checkpoint, what).and_then(|()| crate::sync_to_disk(&tmp));
    if let Err(error) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(match error {
            // Named after the checkpoint: the temporary file is gone.
            IoError::NoRoom {
                what, bytes, why, ..
            } => IoError::NoRoom {
                path: path.display().to_string(),
                what,
                bytes,
                why,
            },
            other => other,
        });
    }
    match read_checkpoint(&tmp) {
        Ok(back) if back == *checkpoint => {}
        _ => {
            let _ = std::fs::remove_file(&tmp);
            // Named after the checkpoint: the temporary file is gone.
            return Err(format_err(
                path,
                "the new checkpoint did not read back as written (is the disk full?); \
                 the previous checkpoint is kept",
            ));
        }
    }
    std::fs::rename(&tmp, path).map_err(|cause| {
        let _ = std::fs::remove_file(&tmp);
        IoError::File {
            path: path.display().to_string(),
            cause,
        }
    })
}

/// The bytes of values a checkpoint of `checkpoint` holds, about.
fn checkpoint_bytes(checkpoint: &Checkpoint) -> u64 {
    let s = &checkpoint.state;
    let t = &s.triangulation;
    let per_cell = 4 + 8 + 8 + 16 + 4; // order, images, angles, positions, vertex corner
    let per_triangle = 12 + 24 + 12; // corners, offsets, adjacency
    (per_cell * t.positions.len() + per_triangle * t.triangles.len()) as u64
        + 24 * checkpoint.pending_events.len() as u64
        + checkpoint.scene.len() as u64
}

/// Write `checkpoint` to the new file `tmp` and flush it, disk space for it
/// (`what`, as an error names it) taken first ([`IoError::NoRoom`] if there
/// is none).
fn write_uncommitted(tmp: &Path, checkpoint: &Checkpoint, what: &str) -> Result<(), IoError> {
    let e = |what: &str| h5err(tmp, what);
    let bytes = 2 * checkpoint_bytes(checkpoint) + (1 << 20);
    // Before HDF5 writes the file's first bytes, which on a full disk it
    // reports only with its own message.
    ensure_room(tmp, bytes, what)?;
    let file = File::create(tmp).map_err(e("cannot create checkpoint"))?;
    crate::close_on_exec(&file);
    let reservation = Reservation::ahead_of(tmp, bytes, what)?;
    let s = &checkpoint.state;
    let t = &s.triangulation;
    write_text_attr(&file, tmp, "scene", &checkpoint.scene)?;
    write_text_attr(&file, tmp, "noise_stream", &checkpoint.noise_stream)?;
    let scalars: [(&str, u64); 6] = [
        ("step", s.step),
        ("frames_written", checkpoint.frames_written as u64),
        ("events_written", checkpoint.events_written as u64),
        ("flips", t.counters.flips),
        ("substeps", t.counters.substeps),
        ("rebuilds", t.counters.rebuilds),
    ];
    for (name, value) in scalars {
        file.new_attr::<u64>()
            .create(name)
            .and_then(|a| a.write_scalar(&value))
            .map_err(e(name))?;
    }
    put(&file, tmp, "order", &s.order)?;
    put(&file, tmp, "images", s.images.as_flattened())?;
    put(&file, tmp, "angles", &s.angles)?;
    put(&file, tmp, "positions", t.positions.as_flattened())?;
    put(&file, tmp, "triangles", t.triangles.as_flattened())?;
    let offsets: Vec<i32> = t.offsets.iter().flatten().flatten().copied().collect();
    put(&file, tmp, "offsets", &offsets)?;
    put(&file, tmp, "adjacency", t.adjacency.as_flattened())?;
    put(&file, tmp, "vertex_corner", &t.vertex_corner)?;
    let pending_steps: Vec<u64> = checkpoint.pending_events.iter().map(|e| e.step).collect();
    let pending_cells: Vec<u32> = checkpoint
        .pending_events
        .iter()
        .flat_map(|e| [e.lost[0], e.lost[1], e.gained[0], e.gained[1]])
        .collect();
    put(&file, tmp, "pending_t1_step", &pending_steps)?;
    put(&file, tmp, "pending_t1_cells", &pending_cells)?;
    file.new_attr::<u64>()
        .create("digest")
        .and_then(|a| a.write_scalar(&digest_of(checkpoint)))
        .map_err(e("digest"))?;
    file.flush().map_err(e("flush"))?;
    // HDF5 closes the file (writing into the space taken) before the space
    // past its end is given back.
    drop(file);
    drop(reservation);
    Ok(())
}

/// Read a checkpoint written by [`write_checkpoint`].
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, IoError> {
    if !path.exists() {
        return Err(format_err(path, "no checkpoint file"));
    }
    let file = File::open(path).map_err(h5err(path, "cannot open checkpoint (truncated?)"))?;
    crate::close_on_exec(&file);
    let scalar = |name: &str| -> Result<u64, IoError> {
        file.attr(name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(h5err(path, &format!("checkpoint attribute {name}")))
    };
    let scene = file
        .attr("scene")
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map_err(h5err(path, "checkpoint attribute scene"))?
        .to_string();
    let noise_stream = match file.attr("noise_stream") {
        Ok(a) => a
            .read_scalar::<VarLenUnicode>()
            .map_err(h5err(path, "checkpoint attribute noise_stream"))?
            .to_string(),
        Err(_) => vmsoft_dynamics::rng::LEGACY_NOISE_STREAM.to_string(),
    };
    let pairs_f = |v: Vec<f64>| v.chunks_exact(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>();
    let pairs_i = |v: Vec<i32>| v.chunks_exact(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>();
    let triples = |v: Vec<u32>| {
        v.chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect::<Vec<_>>()
    };
    let offsets: Vec<[[i32; 2]; 3]> = get::<i32>(&file, path, "offsets")?
        .chunks_exact(6)
        .map(|c| [[c[0], c[1]], [c[2], c[3]], [c[4], c[5]]])
        .collect();
    let triangulation = TriangulationParts {
        positions: pairs_f(get::<f64>(&file, path, "positions")?),
        triangles: triples(get::<u32>(&file, path, "triangles")?),
        offsets,
        adjacency: triples(get::<u32>(&file, path, "adjacency")?),
        vertex_corner: get::<u32>(&file, path, "vertex_corner")?,
        counters: TopologyCounters {
            flips: scalar("flips")?,
            substeps: scalar("substeps")?,
            rebuilds: scalar("rebuilds")?,
        },
    };
    let checkpoint = Checkpoint {
        scene,
        state: SimulationState {
            step: scalar("step")?,
            order: get::<u32>(&file, path, "order")?,
            images: pairs_i(get::<i32>(&file, path, "images")?),
            angles: get::<f64>(&file, path, "angles")?,
            triangulation,
        },
        frames_written: scalar("frames_written")? as usize,
        events_written: scalar("events_written")? as usize,
        pending_events: {
            let steps = get::<u64>(&file, path, "pending_t1_step")?;
            let cells = get::<u32>(&file, path, "pending_t1_cells")?;
            if cells.len() != 4 * steps.len() {
                return Err(format_err(path, "pending T1 events are inconsistent"));
            }
            steps
                .iter()
                .zip(cells.chunks_exact(4))
                .map(|(&step, c)| vmsoft_dynamics::T1Event {
                    step,
                    lost: [c[0], c[1]],
                    gained: [c[2], c[3]],
                })
                .collect()
        },
        noise_stream,
    };
    // Checkpoints of builds before 2026-12-25 have no digest.
    if let Ok(stored) = file.attr("digest").and_then(|a| a.read_scalar::<u64>()) {
        if stored != digest_of(&checkpoint) {
            return Err(format_err(
                path,
                "the checkpoint is damaged (its contents do not match their digest): \
                 start the run again with --force",
            ));
        }
    }
    Ok(checkpoint)
}
