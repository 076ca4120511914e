//! The isoconfigurational-ensemble file written by `vmsoft isoconf`.
//!
//! One file holds, for each chosen frame of a source run, the frame's
//! positions and, for every cell, in how many of the `M` replicas (runs from
//! that exact configuration with independent noise) the cell took part in a
//! T1 within the window. It is rewritten atomically after each finished
//! frame, so an interrupted ensemble resumes at the first missing frame.
//! Layout (docs/format.md): root attributes `format = "vmsoft-isoconf"`,
//! `vmsoft_version`, `source`, `scene`, `n`, `box`, `dt`,
//! `effective_temperature`, `window`, `min_lifetime`, `replicas`, `seed`,
//! `frames_planned`;
//! datasets `frames (F,)`, `times (F,)`, `positions (F, N, 2)`,
//! `rearranged (F, N)` (replica counts), `events (F,)` (T1 events summed
//! over replicas).

use std::path::Path;

use hdf5::types::VarLenUnicode;
use hdf5::File;

use crate::checkpoint::{get, put};
use crate::trajectory::write_text_attr;
use crate::{format_err, h5err, IoError, VMSOFT_VERSION};

/// The format name stored in the `format` attribute.
pub const ISOCONF_FORMAT: &str = "vmsoft-isoconf";

/// An isoconfigurational ensemble, complete or partial.
#[derive(Debug, Clone, PartialEq)]
pub struct Isoconf {
    /// Path of the source trajectory, as given.
    pub source: String,
    /// The source run's resolved scene (TOML).
    pub scene: String,
    /// Number of cells.
    pub n: usize,
    /// Box sides.
    pub box_size: [f64; 2],
    /// Time step of the replicas.
    pub dt: f64,
    /// `T` or `T_eff` of the source run.
    pub effective_temperature: f64,
    /// Observation window after the frame, in time units (the replicas' steps
    /// times `dt`).
    pub window: f64,
    /// Flip-backs shorter than this were dropped from each replica's log
    /// (the replicas ran this much longer than the window to see them).
    pub min_lifetime: f64,
    /// Replicas per frame, `M`.
    pub replicas: usize,
    /// Seed of the replicas' noise.
    pub seed: u64,
    /// The frames asked for (the ensemble is complete when `frames` equals it).
    pub frames_planned: Vec<i64>,
    /// Source-frame indices done so far.
    pub frames: Vec<i64>,
    /// Their times in the source run.
    pub times: Vec<f64>,
    /// Their wrapped positions, one `Vec` of `N` per frame.
    pub positions: Vec<Vec<[f64; 2]>>,
    /// Per frame and cell: replicas in which the cell rearranged.
    pub rearranged: Vec<Vec<u32>>,
    /// Per frame: T1 events summed over the replicas.
    pub events: Vec<u64>,
}

impl Isoconf {
    /// Whether every planned frame is done.
    pub fn is_complete(&self) -> bool {
        self.frames == self.frames_planned
    }
}

/// Write `iso` to `path` through a temporary file beside it (`PATH.tmp-write`,
/// removed on failure) synced to the disk, and a rename; a `path` that is a
/// symbolic link is written through (its target is replaced).
pub fn write_isoconf(path: &Path, iso: &Isoconf) -> Result<(), IoError> {
    let path = &std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp-write");
    let tmp = path.with_file_name(name);
    crate::clear_temporary(&tmp)?;
    let written = write_isoconf_to(&tmp, iso)
        .and_then(|()| crate::sync_to_disk(&tmp))
        .and_then(|()| match read_isoconf(&tmp) {
            Ok(back) if back == *iso => Ok(()),
            _ => Err(format_err(
                &tmp,
                "the ensemble did not read back as written (is the disk full?); the previous \
                 file is kept",
            )),
        });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written?;
    std::fs::rename(&tmp, path).map_err(|cause| IoError::File {
        path: path.display().to_string(),
        cause,
    })
}

fn write_isoconf_to(tmp: &Path, iso: &Isoconf) -> Result<(), IoError> {
    let tmp = tmp.to_path_buf();
    {
        let e = |what: &str| h5err(&tmp, what);
        let file = File::create(&tmp).map_err(e("cannot create isoconf file"))?;
        crate::close_on_exec(&file);
        write_text_attr(&file, &tmp, "format", ISOCONF_FORMAT)?;
        write_text_attr(&file, &tmp, "vmsoft_version", VMSOFT_VERSION)?;
        write_text_attr(&file, &tmp, "source", &iso.source)?;
        write_text_attr(&file, &tmp, "scene", &iso.scene)?;
        for (name, value) in [
            ("n", iso.n as u64),
            ("replicas", iso.replicas as u64),
            ("seed", iso.seed),
        ] {
            file.new_attr::<u64>()
                .create(name)
                .and_then(|a| a.write_scalar(&value))
                .map_err(e(name))?;
        }
        for (name, value) in [
            ("dt", iso.dt),
            ("effective_temperature", iso.effective_temperature),
            ("window", iso.window),
            ("min_lifetime", iso.min_lifetime),
        ] {
            file.new_attr::<f64>()
                .create(name)
                .and_then(|a| a.write_scalar(&value))
                .map_err(e(name))?;
        }
        file.new_attr::<f64>()
            .shape(2)
            .create("box")
            .and_then(|a| a.write_raw(&iso.box_size))
            .map_err(e("box"))?;
        put(&file, &tmp, "frames_planned", &iso.frames_planned)?;
        put(&file, &tmp, "frames", &iso.frames)?;
        put(&file, &tmp, "times", &iso.times)?;
        put(&file, &tmp, "events", &iso.events)?;
        let f = iso.frames.len();
        let positions: Vec<f64> = iso.positions.iter().flatten().flatten().copied().collect();
        file.new_dataset::<f64>()
            .shape([f, iso.n, 2])
            .create("positions")
            .and_then(|d| d.write_raw(&positions))
            .map_err(e("positions"))?;
        let rearranged: Vec<u32> = iso.rearranged.iter().flatten().copied().collect();
        file.new_dataset::<u32>()
            .shape([f, iso.n])
            .create("rearranged")
            .and_then(|d| d.write_raw(&rearranged))
            .map_err(e("rearranged"))?;
        file.new_attr::<u64>()
            .create("digest")
            .and_then(|a| a.write_scalar(&digest_of(iso)))
            .map_err(e("digest"))?;
        file.flush().map_err(e("flush"))?;
    }
    Ok(())
}

/// Read an isoconfigurational file, checking its layout.
pub fn read_isoconf(path: &Path) -> Result<Isoconf, IoError> {
    if !path.exists() {
        return Err(format_err(path, "no such file"));
    }
    let file = File::open(path).map_err(h5err(path, "cannot open (not HDF5, or truncated?)"))?;
    crate::close_on_exec(&file);
    let text = |name: &str| -> Result<String, IoError> {
        file.attr(name)
            .and_then(|a| a.read_scalar::<VarLenUnicode>())
            .map(|s| s.to_string())
            .map_err(|_| {
                format_err(
                    path,
                    format!("missing attribute `{name}`: not a vmsoft isoconf file"),
                )
            })
    };
    let format = text("format")?;
    if format != ISOCONF_FORMAT {
        return Err(format_err(
            path,
            format!("format is `{format}`, expected `{ISOCONF_FORMAT}`"),
        ));
    }
    let int = |name: &str| -> Result<u64, IoError> {
        file.attr(name)
            .and_then(|a| a.read_scalar::<u64>())
            .map_err(h5err(path, &format!("attribute {name}")))
    };
    let real = |name: &str| -> Result<f64, IoError> {
        file.attr(name)
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(h5err(path, &format!("attribute {name}")))
    };
    let n = int("n")? as usize;
    let box_raw = file
        .attr("box")
        .and_then(|a| a.read_raw::<f64>())
        .map_err(h5err(path, "attribute box"))?;
    if box_raw.len() != 2 {
        return Err(format_err(path, "attribute `box` must hold 2 values"));
    }
    let frames: Vec<i64> = get(&file, path, "frames")?;
    let f = frames.len();
    let times: Vec<f64> = get(&file, path, "times")?;
    let events: Vec<u64> = get(&file, path, "events")?;
    let positions: Vec<f64> = get(&file, path, "positions")?;
    let rearranged: Vec<u32> = get(&file, path, "rearranged")?;
    if times.len() != f
        || events.len() != f
        || positions.len() != f * n * 2
        || rearranged.len() != f * n
    {
        return Err(format_err(
            path,
            format!("datasets disagree with {f} frames of {n} cells (truncated or edited file?)"),
        ));
    }
    let replicas = int("replicas")? as usize;
    if let Some(&bad) = rearranged.iter().find(|&&k| k as usize > replicas) {
        return Err(format_err(
            path,
            format!("a cell rearranged in {bad} of {replicas} replicas"),
        ));
    }
    let iso = Isoconf {
        source: text("source")?,
        scene: text("scene")?,
        n,
        box_size: [box_raw[0], box_raw[1]],
        dt: real("dt")?,
        effective_temperature: real("effective_temperature")?,
        window: real("window")?,
        min_lifetime: real("min_lifetime")?,
        replicas,
        seed: int("seed")?,
        frames_planned: get(&file, path, "frames_planned")?,
        frames,
        times,
        positions: positions
            .chunks_exact(2 * n.max(1))
            .map(|c| c.chunks_exact(2).map(|p| [p[0], p[1]]).collect())
            .collect(),
        rearranged: rearranged
            .chunks_exact(n.max(1))
            .map(<[u32]>::to_vec)
            .collect(),
        events,
    };
    // Files written before 2026-12-25 have no digest.
    if let Ok(stored) = file.attr("digest").and_then(|a| a.read_scalar::<u64>()) {
        if stored != digest_of(&iso) {
            return Err(format_err(
                path,
                "the ensemble file is damaged (its contents do not match their digest): run \
                 `vmsoft isoconf` again with --force",
            ));
        }
    }
    Ok(iso)
}

/// The digest ([`crate::Digest`]) of everything an ensemble file holds.
fn digest_of(iso: &Isoconf) -> u64 {
    let mut d = crate::Digest::new();
    d.text(&iso.source);
    d.text(&iso.scene);
    d.text(ISOCONF_FORMAT);
    for w in [iso.n as u64, iso.replicas as u64, iso.seed] {
        d.word(w);
    }
    for v in [
        iso.box_size[0],
        iso.box_size[1],
        iso.dt,
        iso.effective_temperature,
        iso.window,
        iso.min_lifetime,
    ] {
        d.word(v.to_bits());
    }
    d.words(iso.frames_planned.iter().map(|&f| f as u64));
    d.words(iso.frames.iter().map(|&f| f as u64));
    d.words(iso.times.iter().map(|t| t.to_bits()));
    d.words(iso.events.iter().copied());
    let positions: Vec<u64> = iso
        .positions
        .iter()
        .flatten()
        .flatten()
        .map(|v| v.to_bits())
        .collect();
    d.words(positions.into_iter());
    let counts: Vec<u64> = iso
        .rearranged
        .iter()
        .flatten()
        .map(|&k| u64::from(k))
        .collect();
    d.words(counts.into_iter());
    d.value()
}
