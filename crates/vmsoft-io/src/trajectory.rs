//! The HDF5 trajectory: root attributes, `/frames/*`, `/t1/*`.

use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Dataset, File};
use ndarray::{ArrayView1, ArrayView2, ArrayView3};
use vmsoft_dynamics::T1Event;

use crate::headroom::ensure_room;
use crate::{format_err, h5err, IoError, VMSOFT_VERSION};

/// Which per-frame quantities a run stores (positions and images always go together).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Record {
    /// Wrapped positions and image counters.
    pub positions: bool,
    /// Polarity angles (active runs only).
    pub polarization: bool,
    /// Total energy.
    pub energy: bool,
    /// Shape index per cell.
    pub shape_index: bool,
    /// The T1 log.
    pub t1: bool,
}

/// Root attributes of a trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    /// The full resolved scene, as TOML text.
    pub scene: String,
    /// Number of cells.
    pub n: usize,
    /// Box sides.
    pub box_size: [f64; 2],
    /// Time step (to convert T1 steps into times).
    pub dt: f64,
    /// Effective temperature `T` or `T + v0^2 / (2 mu Dr)`.
    pub effective_temperature: f64,
    /// Each cell's target area `A0_i` and target perimeter
    /// `P0_i = p0_i sqrt(A0_i)`, the values the energy uses, written as
    /// `/cells/target_area` and `/cells/target_perimeter` when given (`n`
    /// each), so that a bidisperse run's cell types can be read back.
    pub cell_targets: Option<CellTargets>,
}

/// Each cell's target area `A0_i` and target perimeter `P0_i` (`/cells`).
#[derive(Debug, Clone, PartialEq)]
pub struct CellTargets {
    /// `A0_i`, one per cell.
    pub area: Vec<f64>,
    /// `P0_i = p0_i sqrt(A0_i)`, one per cell.
    pub perimeter: Vec<f64>,
}

/// One frame handed to the writer.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// Step number (counted from the start of the run, equilibration included).
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// Wrapped positions, `(N, 2)`.
    pub positions: &'a [[f64; 2]],
    /// Image counters, `(N, 2)`.
    pub images: &'a [[i32; 2]],
    /// Polarity angles, if recorded.
    pub polarization: Option<&'a [f64]>,
    /// Energy, if recorded.
    pub energy: Option<f64>,
    /// Shape indices, if recorded.
    pub shape_index: Option<&'a [f64]>,
}

/// Appends frames and T1 events to an HDF5 trajectory.
pub struct TrajectoryWriter {
    path: PathBuf,
    file: File,
    n: usize,
    record: Record,
    frames: usize,
    events: usize,
    dt: f64,
    pending: Vec<T1Event>,
    t1_complete: Option<u64>,
    // Held, never read: see `guard_of`.
    _guard: Option<std::fs::File>,
}

/// The disk space a trajectory must have free before a write of `raw`
/// bytes of values (`crate::headroom`): twice them (a compressed chunk can
/// come out slightly larger than its values), and a mebibyte for HDF5's own
/// records (index nodes, the attributes it rewrites).
fn room_for(raw: u64) -> u64 {
    2 * raw + (1 << 20)
}

const CHUNK_FRAMES: usize = 1;

/// Root attribute: the log holds every flip of the steps before this one.
const T1_COMPLETE_ATTR: &str = "t1_complete_steps";
const CHUNK_EVENTS: usize = 4096;

fn flatten2<T: Copy>(v: &[[T; 2]]) -> &[T] {
    v.as_flattened()
}

pub(crate) fn write_text_attr(
    location: &hdf5::Location,
    path: &Path,
    name: &str,
    value: &str,
) -> Result<(), IoError> {
    let text = value
        .parse::<VarLenUnicode>()
        .map_err(|x| format_err(path, format!("attribute {name}: {x}")))?;
    location
        .new_attr::<VarLenUnicode>()
        .create(name)
        .and_then(|a| a.write_scalar(&text))
        .map_err(h5err(path, &format!("attribute {name}")))
}

/// Write the scalar root attribute `name`, creating it if absent.
fn set_scalar_attr<T: hdf5::H5Type>(
    file: &File,
    path: &Path,
    name: &str,
    value: T,
) -> Result<(), IoError> {
    let attr = match file.attr(name) {
        Ok(attr) => attr,
        Err(_) => file
            .new_attr::<T>()
            .create(name)
            .map_err(h5err(path, &format!("create attribute {name}")))?,
    };
    attr.write_scalar(&value)
        .map_err(h5err(path, &format!("write attribute {name}")))
}

/// Refuse to replace a file that another process holds open through HDF5
/// (another run still writing it, or a reader): HDF5 truncates the file
/// before it finds the other process's lock, which would leave that run
/// writing into a file nobody can read. HDF5 takes an `flock` on the files
/// it opens (unless `HDF5_USE_FILE_LOCKING=FALSE`), which this lock
/// attempt meets.
pub fn refuse_if_open_elsewhere(path: &Path) -> Result<(), IoError> {
    let Ok(existing) = std::fs::File::open(path) else {
        // Absent (or unreadable, which creating it will report).
        return Ok(());
    };
    match existing.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(IoError::Busy {
            path: path.display().to_string(),
        }),
        // A file system without locks: nothing to learn from it.
        Err(std::fs::TryLockError::Error(_)) => Ok(()),
    }
}

/// A shared lock on the trajectory a writer holds open, for as long as it
/// does, where HDF5 takes none of its own (`HDF5_USE_FILE_LOCKING=FALSE`,
/// as clusters often set): then [`refuse_if_open_elsewhere`] in another
/// process still finds the file in use. Where HDF5 locks the file, its
/// lock already does this, and this one is not taken (`None`).
fn guard_of(path: &Path) -> Option<std::fs::File> {
    let file = std::fs::File::open(path).ok()?;
    file.try_lock_shared().ok()?;
    Some(file)
}

/// Read the leading `len` entries of `ds` (along its first axis), or name
/// the first that fails and why: in blocks of about a megabyte, and a block
/// that fails again chunk by chunk, to find the damage.
fn read_leading<T: hdf5::H5Type>(ds: &Dataset, len: usize) -> Result<(), (usize, String)> {
    let shape = ds.shape();
    let per_entry: usize = shape.iter().skip(1).product::<usize>().max(1);
    let read = |range: std::ops::Range<usize>| -> Result<(), hdf5::Error> {
        match shape.len() {
            1 => ds.read_slice_1d::<T, _>(range).map(drop),
            2 => ds.read_slice::<T, _, ndarray::Ix2>((range, ..)).map(drop),
            _ => ds
                .read_slice::<T, _, ndarray::Ix3>((range, .., ..))
                .map(drop),
        }
    };
    let chunk = ds.chunk().map_or(1, |c| c[0].max(1));
    let block = (READ_CHECK_BYTES / (per_entry * std::mem::size_of::<T>())).max(1);
    let block = block.div_ceil(chunk) * chunk;
    for begin in (0..len).step_by(block) {
        let end = (begin + block).min(len);
        if read(begin..end).is_err() {
            for start in (begin..end).step_by(chunk) {
                read(start..(start + chunk).min(end)).map_err(|e| (start, e.to_string()))?;
            }
        }
    }
    Ok(())
}

/// About how many bytes [`read_leading`] reads at once.
const READ_CHECK_BYTES: usize = 1 << 20;

impl TrajectoryWriter {
    /// Create a new trajectory (the caller has checked it may overwrite `path`).
    pub fn create(path: &Path, header: &Header, record: Record) -> Result<Self, IoError> {
        let e = |what: &str| h5err(path, what);
        refuse_if_open_elsewhere(path)?;
        let file = File::create(path).map_err(|x| {
            let hint = if x.to_string().contains("unable to lock file") {
                " (is the file open in another program?)"
            } else {
                ""
            };
            h5err(path, &format!("cannot create the trajectory{hint}"))(x)
        })?;
        crate::close_on_exec(&file);
        let n = header.n;
        write_text_attr(&file, path, "vmsoft_version", VMSOFT_VERSION)?;
        write_text_attr(&file, path, "scene", &header.scene)?;
        file.new_attr::<u64>()
            .create("n")
            .map_err(e("attribute n"))?
            .write_scalar(&(n as u64))
            .map_err(e("attribute n"))?;
        file.new_attr::<f64>()
            .shape(2)
            .create("box")
            .map_err(e("attribute box"))?
            .write_raw(&header.box_size)
            .map_err(e("attribute box"))?;
        file.new_attr::<f64>()
            .create("dt")
            .map_err(e("attribute dt"))?
            .write_scalar(&header.dt)
            .map_err(e("attribute dt"))?;
        file.new_attr::<f64>()
            .create("effective_temperature")
            .map_err(e("attribute effective_temperature"))?
            .write_scalar(&header.effective_temperature)
            .map_err(e("attribute effective_temperature"))?;
        if let Some(CellTargets {
            area: a0,
            perimeter: p0,
        }) = &header.cell_targets
        {
            if a0.len() != n || p0.len() != n {
                return Err(format_err(
                    path,
                    format!("{} and {} cell targets for {n} cells", a0.len(), p0.len()),
                ));
            }
            let cells = file.create_group("cells").map_err(e("group cells"))?;
            for (name, values) in [("target_area", a0), ("target_perimeter", p0)] {
                cells
                    .new_dataset_builder()
                    .with_data(values.as_slice())
                    .create(name)
                    .map_err(e(&format!("dataset cells/{name}")))?;
            }
        }
        let frames = file.create_group("frames").map_err(e("group frames"))?;
        let mk = |name: &str, tail: &[usize], elem: &str| -> Result<(), IoError> {
            let mut chunk = vec![CHUNK_FRAMES];
            chunk.extend_from_slice(tail);
            let mut shape: Vec<hdf5::Extent> = vec![hdf5::Extent::resizable(0)];
            shape.extend(tail.iter().map(|&t| hdf5::Extent::fixed(t)));
            let builder = frames.new_dataset_builder().chunk(chunk).deflate(4);
            match elem {
                "f64" => builder.empty::<f64>().shape(shape).create(name).map(|_| ()),
                "i32" => builder.empty::<i32>().shape(shape).create(name).map(|_| ()),
                _ => builder.empty::<i64>().shape(shape).create(name).map(|_| ()),
            }
            .map_err(h5err(path, &format!("dataset frames/{name}")))
        };
        mk("step", &[], "i64")?;
        mk("time", &[], "f64")?;
        if record.positions {
            mk("positions", &[n, 2], "f64")?;
            mk("images", &[n, 2], "i32")?;
        }
        if record.polarization {
            mk("polarization", &[n], "f64")?;
        }
        if record.energy {
            mk("energy", &[], "f64")?;
        }
        if record.shape_index {
            mk("shape_index", &[n], "f64")?;
        }
        if record.t1 {
            let t1 = file.create_group("t1").map_err(e("group t1"))?;
            let ev = |name: &str, width: Option<usize>| -> Result<(), IoError> {
                let b = t1.new_dataset_builder().deflate(4);
                match width {
                    Some(w) => b
                        .chunk((CHUNK_EVENTS, w))
                        .empty::<i32>()
                        .shape((hdf5::Extent::resizable(0), hdf5::Extent::fixed(w)))
                        .create(name)
                        .map(|_| ()),
                    None if name == "time" => b
                        .chunk(CHUNK_EVENTS)
                        .empty::<f64>()
                        .shape(hdf5::Extent::resizable(0))
                        .create(name)
                        .map(|_| ()),
                    None => b
                        .chunk(CHUNK_EVENTS)
                        .empty::<i64>()
                        .shape(hdf5::Extent::resizable(0))
                        .create(name)
                        .map(|_| ()),
                }
                .map_err(h5err(path, &format!("dataset t1/{name}")))
            };
            ev("step", None)?;
            ev("time", None)?;
            ev("cells", Some(4))?;
        }
        file.flush().map_err(e("flush"))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            n,
            record,
            frames: 0,
            events: 0,
            dt: header.dt,
            pending: Vec::new(),
            t1_complete: None,
            _guard: guard_of(path),
        })
    }

    /// Reopen a trajectory to continue it after a checkpoint, dropping any
    /// frame and event written after the checkpoint was taken; `pending` are
    /// the checkpoint's events not yet in the file, `steps_done` the
    /// checkpoint's step.
    pub fn reopen(
        path: &Path,
        frames: usize,
        events: usize,
        pending: Vec<T1Event>,
        steps_done: u64,
    ) -> Result<Self, IoError> {
        let reader = Trajectory::open(path)?;
        if reader.n_frames() < frames || reader.t1_len() < events {
            return Err(format_err(
                path,
                format!(
                    "holds {} frames and {} T1 events, fewer than the checkpoint's {frames} and {events}",
                    reader.n_frames(),
                    reader.t1_len()
                ),
            ));
        }
        let (n, record, dt) = (reader.n, reader.record, reader.dt);
        drop(reader);
        let file = File::open_rw(path).map_err(h5err(path, "cannot reopen the trajectory"))?;
        crate::close_on_exec(&file);
        crate::allocate_past_the_end(&file, path)?;
        let mut writer = Self {
            path: path.to_path_buf(),
            file,
            n,
            record,
            frames,
            events,
            dt,
            pending,
            t1_complete: None,
            _guard: guard_of(path),
        };
        writer.truncate()?;
        if record.t1 {
            // Events after the checkpoint were dropped: so is their claim.
            let complete = writer.pending.first().map_or(steps_done, |e| e.step);
            writer.mark_t1_complete(complete)?;
        }
        Ok(writer)
    }

    fn frame_datasets(&self) -> Vec<&'static str> {
        let mut names = vec!["step", "time"];
        if self.record.positions {
            names.extend(["positions", "images"]);
        }
        if self.record.polarization {
            names.push("polarization");
        }
        if self.record.energy {
            names.push("energy");
        }
        if self.record.shape_index {
            names.push("shape_index");
        }
        names
    }

    fn dataset(&self, name: &str) -> Result<Dataset, IoError> {
        self.file
            .dataset(name)
            .map_err(h5err(&self.path, &format!("dataset {name}")))
    }

    fn truncate(&self) -> Result<(), IoError> {
        for name in self.frame_datasets() {
            let ds = self.dataset(&format!("frames/{name}"))?;
            let mut shape = ds.shape();
            shape[0] = self.frames;
            ds.resize(shape)
                .map_err(h5err(&self.path, "truncate frames"))?;
        }
        if self.record.t1 {
            for name in ["step", "time", "cells"] {
                let ds = self.dataset(&format!("t1/{name}"))?;
                let mut shape = ds.shape();
                shape[0] = self.events;
                ds.resize(shape).map_err(h5err(&self.path, "truncate t1"))?;
            }
        }
        self.file.flush().map_err(h5err(&self.path, "flush"))
    }

    /// After a resume: check that the file still holds every frame and T1
    /// chunk that the checkpoint counts, and, if `expected_steps` is given,
    /// that frame `f` is of step `expected_steps[f]`.
    ///
    /// HDF5 does not protect a file against a kill in the middle of a flush:
    /// the chunk index can lose an entry of an earlier frame, which then reads
    /// as zeros. Each frame is one chunk, so a lost frame shows as a missing
    /// chunk. Errors name the first damaged frame.
    pub fn check_stored(&self, expected_steps: Option<&[u64]>) -> Result<(), IoError> {
        let damaged = |what: String| {
            format_err(
                &self.path,
                format!(
                    "{what}: the file is damaged (by a kill in the middle of an HDF5 write, \
                     which HDF5 does not protect a file against, or by a disk or copy \
                     error); start again with --force"
                ),
            )
        };
        for name in self.frame_datasets() {
            let name = format!("frames/{name}");
            if let Some(missing) = self.first_missing_chunk(&name, self.frames, CHUNK_FRAMES)? {
                return Err(damaged(format!("frame {missing} of {name} is gone")));
            }
        }
        if self.record.t1 {
            for name in ["t1/step", "t1/time", "t1/cells"] {
                if let Some(missing) = self.first_missing_chunk(name, self.events, CHUNK_EVENTS)? {
                    return Err(damaged(format!("T1 event {missing} of {name} is gone")));
                }
            }
        }
        // Present chunks can still hold damaged bytes (a disk error, a copy
        // cut short): every value the checkpoint counts is decompressed once,
        // which deflate's checksum turns into an error.
        for name in self.frame_datasets() {
            let name = format!("frames/{name}");
            let ds = self.dataset(&name)?;
            let read = match name.as_str() {
                "frames/step" => read_leading::<i64>(&ds, self.frames),
                "frames/images" => read_leading::<i32>(&ds, self.frames),
                _ => read_leading::<f64>(&ds, self.frames),
            };
            if let Err((entry, e)) = read {
                return Err(damaged(format!(
                    "frame {entry} of {name} cannot be read ({e})"
                )));
            }
        }
        if self.record.t1 {
            for name in ["t1/step", "t1/time", "t1/cells"] {
                let ds = self.dataset(name)?;
                let read = match name {
                    "t1/time" => read_leading::<f64>(&ds, self.events),
                    "t1/cells" => read_leading::<i32>(&ds, self.events),
                    _ => read_leading::<i64>(&ds, self.events),
                };
                if let Err((entry, e)) = read {
                    return Err(damaged(format!(
                        "T1 event {entry} of {name} cannot be read ({e})"
                    )));
                }
            }
        }
        if let Some(expected) = expected_steps {
            let steps: Vec<i64> = self
                .dataset("frames/step")?
                .read_slice_1d(0..self.frames)
                .map_err(|e| damaged(format!("frames/step cannot be read ({e})")))?
                .to_vec();
            for (f, (&got, &want)) in steps.iter().zip(expected).enumerate() {
                if u64::try_from(got).ok() != Some(want) {
                    return Err(damaged(format!(
                        "frame {f} reads step {got} where the scene's schedule has {want}"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The first of the leading `len` entries of dataset `name` (chunks of
    /// `chunk` entries along the first axis) whose chunk is not in the file,
    /// if any; an index that cannot be counted names entry 0.
    fn first_missing_chunk(
        &self,
        name: &str,
        len: usize,
        chunk: usize,
    ) -> Result<Option<usize>, IoError> {
        let ds = self.dataset(name)?;
        // One count (a walk of the index) settles the common, intact case;
        // the lookups that name the hole run only for a damaged file.
        if ds.num_chunks() == Some(len.div_ceil(chunk)) {
            return Ok(None);
        }
        let mut offset = vec![0u64; ds.ndim()];
        for start in (0..len).step_by(chunk) {
            offset[0] = start as u64;
            if crate::chunk_is_stored(&ds, &offset) != Some(true) {
                return Ok(Some(start));
            }
        }
        // Every chunk is there, yet the count disagrees or failed: the index
        // itself is damaged.
        Ok(Some(0))
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> usize {
        self.frames
    }

    /// T1 events written so far.
    pub fn events_written(&self) -> usize {
        self.events
    }

    /// Append one frame and flush. A disk without room for it is found
    /// first ([`IoError::NoRoom`]), and the file is then left as it was.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<(), IoError> {
        let f = self.frames;
        let n = self.n;
        let r = self.record;
        let per_cell = u64::from(r.positions) * 24
            + u64::from(r.polarization) * 8
            + u64::from(r.shape_index) * 8;
        let raw = 24 + per_cell * n as u64;
        ensure_room(&self.path, room_for(raw), "the next frame")?;
        let err = |what: &str| h5err(&self.path, what);
        let grow = |name: &str| -> Result<Dataset, IoError> {
            let ds = self.dataset(&format!("frames/{name}"))?;
            let mut shape = ds.shape();
            if shape[0] < f + 1 {
                shape[0] = f + 1;
                ds.resize(shape)
                    .map_err(h5err(&self.path, &format!("grow frames/{name}")))?;
            }
            Ok(ds)
        };
        grow("step")?
            .write_slice(ArrayView1::from(&[frame.step as i64]), f..f + 1)
            .map_err(err("write frames/step"))?;
        grow("time")?
            .write_slice(ArrayView1::from(&[frame.time]), f..f + 1)
            .map_err(err("write frames/time"))?;
        if self.record.positions {
            if frame.positions.len() != n || frame.images.len() != n {
                return Err(format_err(
                    &self.path,
                    "frame has the wrong number of cells",
                ));
            }
            let p = ArrayView3::from_shape((1, n, 2), flatten2(frame.positions)).expect("shape");
            grow("positions")?
                .write_slice(p, (f..f + 1, .., ..))
                .map_err(err("write frames/positions"))?;
            let im = ArrayView3::from_shape((1, n, 2), flatten2(frame.images)).expect("shape");
            grow("images")?
                .write_slice(im, (f..f + 1, .., ..))
                .map_err(err("write frames/images"))?;
        }
        if self.record.polarization {
            let a = frame
                .polarization
                .ok_or_else(|| format_err(&self.path, "frame lacks polarization"))?;
            let v = ArrayView2::from_shape((1, n), a).expect("shape");
            grow("polarization")?
                .write_slice(v, (f..f + 1, ..))
                .map_err(err("write frames/polarization"))?;
        }
        if self.record.energy {
            let e = frame
                .energy
                .ok_or_else(|| format_err(&self.path, "frame lacks energy"))?;
            grow("energy")?
                .write_slice(ArrayView1::from(&[e]), f..f + 1)
                .map_err(err("write frames/energy"))?;
        }
        if self.record.shape_index {
            let q = frame
                .shape_index
                .ok_or_else(|| format_err(&self.path, "frame lacks shape_index"))?;
            let v = ArrayView2::from_shape((1, n), q).expect("shape");
            grow("shape_index")?
                .write_slice(v, (f..f + 1, ..))
                .map_err(err("write frames/shape_index"))?;
        }
        self.frames += 1;
        self.file.flush().map_err(err("flush"))
    }

    /// T1 events handed to the writer but not yet in the file (they belong in
    /// a checkpoint).
    pub fn pending_events(&self) -> &[T1Event] {
        &self.pending
    }

    /// Queue T1 events (no-op if the run does not record them): every flip
    /// of the steps before `steps_done` that has not been queued yet. Whole
    /// chunks of `CHUNK_EVENTS` go to the file at once, so a chunk, once
    /// written, is never rewritten: a kill while appending cannot damage
    /// events that an earlier checkpoint counted. The tail waits for
    /// [`Self::finish_t1`]. The root attribute `t1_complete_steps` tells
    /// readers up to which step the file's log is complete.
    pub fn write_t1(&mut self, events: &[T1Event], steps_done: u64) -> Result<(), IoError> {
        if !self.record.t1 {
            return Ok(());
        }
        self.pending.extend_from_slice(events);
        let whole = self.pending.len() / CHUNK_EVENTS * CHUNK_EVENTS;
        if whole > 0 {
            let batch: Vec<T1Event> = self.pending.drain(..whole).collect();
            self.append_t1(&batch)?;
        }
        // Steps before the first queued event are complete in the file.
        let complete = self.pending.first().map_or(steps_done, |e| e.step);
        self.mark_t1_complete(complete)
    }

    /// Write every queued event (at the end of a run, or when it stops):
    /// the file's log is then complete for the steps before `steps_done`.
    pub fn finish_t1(&mut self, steps_done: u64) -> Result<(), IoError> {
        if !self.record.t1 {
            return Ok(());
        }
        let batch = std::mem::take(&mut self.pending);
        if !batch.is_empty() {
            self.append_t1(&batch)?;
        }
        self.mark_t1_complete(steps_done)
    }

    /// When a run stops to be resumed later: write the queued events to the
    /// file as well, so that its log is complete for the steps before
    /// `steps_done` and the file can be read and analysed as it stands,
    /// while they stay queued for the checkpoint ([`Self::pending_events`]),
    /// which still counts only the whole chunks before them. A resume
    /// truncates the log to those chunks and writes the queued events again,
    /// so a kill in the middle of this write, or of the resumed one, cannot
    /// damage events a checkpoint counts (the rule of [`Self::write_t1`]).
    pub fn publish_pending_t1(&mut self, steps_done: u64) -> Result<(), IoError> {
        if !self.record.t1 {
            return Ok(());
        }
        if !self.pending.is_empty() {
            let counted = self.events;
            let pending = std::mem::take(&mut self.pending);
            let written = self.append_t1(&pending);
            self.pending = pending;
            self.events = counted;
            written?;
        }
        self.mark_t1_complete(steps_done)
    }

    /// Record that the log holds every flip of the steps before `steps`
    /// (written after the events themselves, so it never claims more).
    /// Record a minimisation's outcome as root attributes (docs/format.md):
    /// `minimize_converged` (1 or 0), `minimize_max_force` (the largest
    /// force left) and `minimize_iterations`, so that a script reading the
    /// file can tell a minimum from a budget that ran out.
    pub fn record_minimization(
        &mut self,
        converged: bool,
        max_force: f64,
        iterations: u64,
    ) -> Result<(), IoError> {
        ensure_room(&self.path, room_for(0), "the minimisation's outcome")?;
        let path = &self.path;
        set_scalar_attr(&self.file, path, "minimize_converged", u8::from(converged))?;
        set_scalar_attr(&self.file, path, "minimize_max_force", max_force)?;
        set_scalar_attr(&self.file, path, "minimize_iterations", iterations)?;
        self.file.flush().map_err(h5err(path, "flush"))
    }

    fn mark_t1_complete(&mut self, steps: u64) -> Result<(), IoError> {
        if self.t1_complete == Some(steps) {
            return Ok(());
        }
        ensure_room(&self.path, room_for(0), "the T1 log's extent")?;
        set_scalar_attr(&self.file, &self.path, T1_COMPLETE_ATTR, steps)?;
        self.t1_complete = Some(steps);
        self.file.flush().map_err(h5err(&self.path, "flush"))
    }

    fn append_t1(&mut self, events: &[T1Event]) -> Result<(), IoError> {
        // A step, a time and four cells per event; the last chunk of each
        // dataset, partly filled before, is written again whole.
        let raw = 32 * (events.len() + CHUNK_EVENTS) as u64;
        ensure_room(&self.path, room_for(raw), "the next T1 events")?;
        let (e0, e1) = (self.events, self.events + events.len());
        let err = |what: &str| h5err(&self.path, what);
        let steps: Vec<i64> = events.iter().map(|e| e.step as i64).collect();
        // An event of step s happens between the configurations at s and s + 1.
        let times: Vec<f64> = events
            .iter()
            .map(|e| (e.step + 1) as f64 * self.dt)
            .collect();
        let cells: Vec<i32> = events
            .iter()
            .flat_map(|e| [e.lost[0], e.lost[1], e.gained[0], e.gained[1]])
            .map(|c| if c == u32::MAX { -1 } else { c as i32 })
            .collect();
        let grown = |name: &str| -> Result<Dataset, IoError> {
            let ds = self.dataset(name)?;
            let mut shape = ds.shape();
            if shape[0] < e1 {
                shape[0] = e1;
                ds.resize(shape)
                    .map_err(h5err(&self.path, &format!("grow {name}")))?;
            }
            Ok(ds)
        };
        let ds = grown("t1/step")?;
        ds.write_slice(ArrayView1::from(&steps[..]), e0..e1)
            .map_err(err("write t1/step"))?;
        let ds = grown("t1/time")?;
        ds.write_slice(ArrayView1::from(&times[..]), e0..e1)
            .map_err(err("write t1/time"))?;
        let ds = grown("t1/cells")?;
        let v = ArrayView2::from_shape((events.len(), 4), &cells[..]).expect("shape");
        ds.write_slice(v, (e0..e1, ..))
            .map_err(err("write t1/cells"))?;
        self.events = e1;
        self.file.flush().map_err(err("flush"))
    }
}

/// The T1 log of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct T1Table {
    /// Step of each event.
    pub step: Vec<i64>,
    /// Time of each event (`(step + 1) dt`).
    pub time: Vec<f64>,
    /// `[i, j, k, l]`: edge i-j lost, k-l gained (-1 for an unpaired change).
    pub cells: Vec<[i32; 4]>,
}

/// A trajectory opened for reading.
pub struct Trajectory {
    path: PathBuf,
    file: File,
    /// Number of cells.
    pub n: usize,
    /// Box sides.
    pub box_size: [f64; 2],
    /// The resolved scene text.
    pub scene: String,
    /// Time step.
    pub dt: f64,
    /// `T` or `T_eff = T + v0^2 / (2 mu Dr)` of the run.
    pub effective_temperature: f64,
    /// Version of vmsoft that wrote the file.
    pub vmsoft_version: String,
    /// What the file records.
    pub record: Record,
    /// The T1 log holds every flip of the steps before this one (counted
    /// from the start of the run); `None` in files written before vmsoft
    /// recorded it. A killed or still-running run has frames beyond it.
    pub t1_complete_steps: Option<u64>,
    /// How a minimisation ended ([`TrajectoryWriter::record_minimization`]);
    /// `None` for other runs, unfinished ones and files of earlier builds.
    pub minimization: Option<MinimizationOutcome>,
    frames: usize,
    events: usize,
}

/// How a minimisation ended, as its trajectory records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinimizationOutcome {
    /// Whether the largest force fell below `dynamics.tolerance`.
    pub converged: bool,
    /// The largest force left.
    pub max_force: f64,
    /// FIRE iterations made.
    pub iterations: u64,
}

impl Trajectory {
    /// Open a trajectory, checking its layout.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        if !path.exists() {
            return Err(format_err(path, "no such file"));
        }
        let file = File::open(path).map_err(|e| {
            let why = if e.to_string().contains("unable to lock file") {
                "cannot open: another program holds the file locked (a run still writing \
                 it?); wait for it to finish, or read it with HDF5_USE_FILE_LOCKING=FALSE"
            } else {
                "cannot open as HDF5 (truncated or not an HDF5 file?)"
            };
            h5err(path, why)(e)
        })?;
        crate::close_on_exec(&file);
        let attr = |name: &str| {
            file.attr(name).map_err(|_| {
                format_err(
                    path,
                    format!("not a vmsoft trajectory: no attribute `{name}`"),
                )
            })
        };
        let n = attr("n")?
            .read_scalar::<u64>()
            .map_err(h5err(path, "attribute n"))? as usize;
        let box_raw = attr("box")?
            .read_raw::<f64>()
            .map_err(h5err(path, "attribute box"))?;
        let scene = attr("scene")?
            .read_scalar::<VarLenUnicode>()
            .map_err(h5err(path, "attribute scene"))?
            .to_string();
        let dt = attr("dt")?
            .read_scalar::<f64>()
            .map_err(h5err(path, "attribute dt"))?;
        let effective_temperature = attr("effective_temperature")?
            .read_scalar::<f64>()
            .map_err(h5err(path, "attribute effective_temperature"))?;
        let vmsoft_version = attr("vmsoft_version")?
            .read_scalar::<VarLenUnicode>()
            .map_err(h5err(path, "attribute vmsoft_version"))?
            .to_string();
        if box_raw.len() != 2 {
            return Err(format_err(path, "attribute `box` must hold two numbers"));
        }
        // Sizes and rates everything downstream allocates or divides by: a
        // damaged or hand-made header is refused here, not met as a crash.
        let max_cells = vmsoft_geometry::PeriodicTriangulation::MAX_POINTS;
        if n == 0 || n > max_cells {
            return Err(format_err(
                path,
                format!("attribute n = {n} is not a cell count (1 to {max_cells})"),
            ));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format_err(
                path,
                format!("attribute dt = {dt} is not a time step > 0"),
            ));
        }
        if !(effective_temperature.is_finite() && effective_temperature >= 0.0) {
            return Err(format_err(
                path,
                format!("attribute effective_temperature = {effective_temperature} is not >= 0"),
            ));
        }
        let exists = |name: &str| file.link_exists(name);
        if !exists("frames") || !exists("frames/step") {
            return Err(format_err(path, "not a vmsoft trajectory: no /frames/step"));
        }
        let record = Record {
            positions: exists("frames/positions") && exists("frames/images"),
            polarization: exists("frames/polarization"),
            energy: exists("frames/energy"),
            shape_index: exists("frames/shape_index"),
            t1: exists("t1") && exists("t1/step") && exists("t1/cells") && exists("t1/time"),
        };
        let len = |name: &str| -> Result<usize, IoError> {
            Ok(file.dataset(name).map_err(h5err(path, name))?.shape()[0])
        };
        // A run killed in the middle of writing a frame (or event chunk) can
        // leave one dataset a frame longer than another: the shortest counts.
        let mut frame_sets = vec!["frames/step", "frames/time"];
        if record.positions {
            frame_sets.extend(["frames/positions", "frames/images"]);
        }
        for (on, name) in [
            (record.polarization, "frames/polarization"),
            (record.energy, "frames/energy"),
            (record.shape_index, "frames/shape_index"),
        ] {
            if on {
                frame_sets.push(name);
            }
        }
        let shortest = |names: &[&str]| -> Result<usize, IoError> {
            names
                .iter()
                .try_fold(usize::MAX, |m, name| Ok(m.min(len(name)?)))
        };
        for name in frame_sets[2..].iter().filter(|&&n| n != "frames/energy") {
            let cells = file
                .dataset(name)
                .map_err(h5err(path, name))?
                .shape()
                .get(1)
                .copied();
            if cells != Some(n) {
                return Err(format_err(
                    path,
                    format!(
                        "{name} holds {} cells per frame, attribute n says {n}",
                        cells.map_or("no".to_string(), |c| c.to_string())
                    ),
                ));
            }
        }
        let mut frames = shortest(&frame_sets)?;
        // Killed after growing every dataset but before the flush that
        // stores the new chunks: that last frame would read as zeros.
        let stored = |name: &str, frame: usize| -> Result<bool, IoError> {
            let ds = file.dataset(name).map_err(h5err(path, name))?;
            let mut offset = vec![0u64; ds.ndim()];
            offset[0] = frame as u64;
            Ok(crate::chunk_is_stored(&ds, &offset).unwrap_or(true))
        };
        while frames > 0 {
            let mut complete = true;
            for name in &frame_sets {
                complete &= stored(name, frames - 1)?;
            }
            if complete {
                break;
            }
            frames -= 1;
        }
        let events = if record.t1 {
            shortest(&["t1/step", "t1/time", "t1/cells"])?
        } else {
            0
        };
        let t1_complete_steps = file
            .attr(T1_COMPLETE_ATTR)
            .ok()
            .map(|a| a.read_scalar::<u64>())
            .transpose()
            .map_err(h5err(path, "attribute t1_complete_steps"))?;
        let minimization = match (
            file.attr("minimize_converged"),
            file.attr("minimize_max_force"),
            file.attr("minimize_iterations"),
        ) {
            (Ok(c), Ok(f), Ok(i)) => {
                let e = h5err(path, "minimisation attributes");
                Some(MinimizationOutcome {
                    converged: c.read_scalar::<u8>().map_err(&e)? != 0,
                    max_force: f.read_scalar::<f64>().map_err(&e)?,
                    iterations: i.read_scalar::<u64>().map_err(&e)?,
                })
            }
            _ => None,
        };
        Ok(Self {
            path: path.to_path_buf(),
            file,
            n,
            box_size: [box_raw[0], box_raw[1]],
            scene,
            dt,
            effective_temperature,
            vmsoft_version,
            record,
            t1_complete_steps,
            minimization,
            frames,
            events,
        })
    }

    /// Each cell's target area and target perimeter
    /// (`/cells/target_area`, `/cells/target_perimeter`); `None` in files
    /// written before vmsoft stored them.
    pub fn cell_targets(&self) -> Result<Option<CellTargets>, IoError> {
        let exists = |name: &str| self.file.link_exists(name);
        if !exists("cells/target_area") || !exists("cells/target_perimeter") {
            return Ok(None);
        }
        let path = &self.path;
        let read = |name: &str| -> Result<Vec<f64>, IoError> {
            let values = self
                .file
                .dataset(name)
                .and_then(|d| d.read_raw::<f64>())
                .map_err(h5err(path, name))?;
            if values.len() != self.n {
                return Err(format_err(
                    path,
                    format!("{name} holds {} values for {} cells", values.len(), self.n),
                ));
            }
            Ok(values)
        };
        Ok(Some(CellTargets {
            area: read("cells/target_area")?,
            perimeter: read("cells/target_perimeter")?,
        }))
    }

    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        self.frames
    }

    /// Number of T1 events.
    pub fn t1_len(&self) -> usize {
        self.events
    }

    /// A whole frame or T1 dataset, cut to [`Self::n_frames`] or
    /// [`Self::t1_len`] entries (a killed run can leave one a frame longer).
    fn read<T: hdf5::H5Type>(&self, name: &str) -> Result<Vec<T>, IoError> {
        let len = if name.starts_with("t1/") {
            self.events
        } else {
            self.frames
        };
        let ds = self
            .file
            .dataset(name)
            .map_err(h5err(&self.path, &format!("read {name}")))?;
        let width: usize = ds.shape()[1..].iter().product();
        let mut values = ds
            .read_raw::<T>()
            .map_err(h5err(&self.path, &format!("read {name}")))?;
        values.truncate(len * width);
        Ok(values)
    }

    /// Step of every frame.
    pub fn steps(&self) -> Result<Vec<i64>, IoError> {
        self.read("frames/step")
    }

    /// Time of every frame.
    pub fn times(&self) -> Result<Vec<f64>, IoError> {
        self.read("frames/time")
    }

    fn require(&self, what: bool, name: &str) -> Result<(), IoError> {
        if what {
            Ok(())
        } else {
            Err(format_err(
                &self.path,
                format!("this trajectory does not record {name}"),
            ))
        }
    }

    fn frame_index(&self, frame: isize) -> Result<usize, IoError> {
        let k = if frame < 0 {
            self.frames as isize + frame
        } else {
            frame
        };
        if k < 0 || k as usize >= self.frames {
            return Err(format_err(
                &self.path,
                format!(
                    "frame {frame} out of range: the file has {} frames",
                    self.frames
                ),
            ));
        }
        Ok(k as usize)
    }

    /// One frame of an `(F, N, 2)` dataset, checked to hold N pairs.
    fn per_cell_pairs<T: hdf5::H5Type + Copy>(
        &self,
        name: &str,
        frame: isize,
    ) -> Result<Vec<[T; 2]>, IoError> {
        let k = self.frame_index(frame)?;
        let a = self
            .file
            .dataset(name)
            .and_then(|d| d.read_slice::<T, _, ndarray::Ix3>((k..k + 1, .., ..)))
            .map_err(h5err(&self.path, &format!("read {name}")))?;
        let flat = a.as_slice().expect("a fresh array is contiguous");
        if flat.len() != 2 * self.n {
            return Err(format_err(
                &self.path,
                format!(
                    "{name} has {} values per frame, expected {}",
                    flat.len(),
                    2 * self.n
                ),
            ));
        }
        Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }

    /// Wrapped positions of one frame (negative indices count from the end).
    pub fn positions(&self, frame: isize) -> Result<Vec<[f64; 2]>, IoError> {
        self.require(self.record.positions, "positions")?;
        self.per_cell_pairs("frames/positions", frame)
    }

    /// Image counters of one frame.
    pub fn images(&self, frame: isize) -> Result<Vec<[i32; 2]>, IoError> {
        self.require(self.record.positions, "images")?;
        self.per_cell_pairs("frames/images", frame)
    }

    /// One frame of an `(F, N)` dataset.
    fn per_cell(&self, name: &str, frame: isize) -> Result<Vec<f64>, IoError> {
        let k = self.frame_index(frame)?;
        let a = self
            .file
            .dataset(name)
            .and_then(|d| d.read_slice::<f64, _, ndarray::Ix2>((k..k + 1, ..)))
            .map_err(h5err(&self.path, &format!("read {name}")))?;
        if a.len() != self.n {
            return Err(format_err(
                &self.path,
                format!(
                    "{name} has {} values per frame, expected {}",
                    a.len(),
                    self.n
                ),
            ));
        }
        Ok(a.iter().copied().collect())
    }

    /// Polarity angles of one frame.
    pub fn polarization(&self, frame: isize) -> Result<Vec<f64>, IoError> {
        self.require(self.record.polarization, "polarization")?;
        self.per_cell("frames/polarization", frame)
    }

    /// Shape indices of one frame.
    pub fn shape_index(&self, frame: isize) -> Result<Vec<f64>, IoError> {
        self.require(self.record.shape_index, "shape_index")?;
        self.per_cell("frames/shape_index", frame)
    }

    /// Energy of every frame.
    pub fn energies(&self) -> Result<Vec<f64>, IoError> {
        self.require(self.record.energy, "energy")?;
        self.read("frames/energy")
    }

    /// The whole T1 log.
    pub fn t1(&self) -> Result<T1Table, IoError> {
        self.require(self.record.t1, "the T1 log")?;
        let cells: Vec<i32> = self.read("t1/cells")?;
        Ok(T1Table {
            step: self.read("t1/step")?,
            time: self.read("t1/time")?,
            cells: cells.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
        })
    }
}
