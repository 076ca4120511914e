//! Initial states: random, lattices, files; the model's per-cell parameters.

use std::path::Path;

use vmsoft_dynamics::rng::{uniform_pair, Stream};
use vmsoft_dynamics::VoronoiModel;
use vmsoft_geometry::PeriodicBox;

use crate::scene::{Init, Scene};
use crate::RunError;

/// Positions, box and per-cell model parameters of a scene's first configuration.
#[derive(Debug, Clone)]
pub struct InitialState {
    /// The periodic box.
    pub periodic_box: PeriodicBox,
    /// Positions (may lie outside the box; they are wrapped).
    pub positions: Vec<[f64; 2]>,
    /// Per-cell model parameters.
    pub model: VoronoiModel,
    /// Whether the positions are a raw random draw that needs relaxing.
    pub needs_relaxing: bool,
}

fn init_err(path: &Path, message: impl Into<String>) -> RunError {
    RunError::InitialState {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// The per-cell model parameters of `scene` (cell types drawn from its seed),
/// without reading or building any configuration.
pub fn model_of(scene: &Scene) -> Result<VoronoiModel, RunError> {
    let s = &scene.system;
    let n = s.n;
    let seed = scene.run.seed;
    // Cell types: the first round(fraction n) cells of a seeded random order are type B.
    let mut a0 = vec![s.a0; n];
    let mut p0 = vec![s.p0 * s.a0.sqrt(); n];
    if let Some(sp) = &s.species {
        let mut keys: Vec<(f64, usize)> = (0..n)
            .map(|i| {
                (
                    uniform_pair(seed, Stream::InitialPosition, 1, i as u32)[0],
                    i,
                )
            })
            .collect();
        keys.sort_by(|x, y| x.0.total_cmp(&y.0));
        let count = (sp.fraction * n as f64).round() as usize;
        for &(_, i) in &keys[..count] {
            a0[i] = sp.a0;
            p0[i] = sp.p0 * sp.a0.sqrt();
        }
    }
    Ok(VoronoiModel::new(s.ka, s.kp, a0, p0)?)
}

/// Build the initial state of `scene`.
pub fn initial_state(scene: &Scene) -> Result<InitialState, RunError> {
    let s = &scene.system;
    let n = s.n;
    let seed = scene.run.seed;
    let model = model_of(scene)?;
    let total_area: f64 = model.a0.iter().sum();
    let mean_area = total_area / n as f64;
    let square_side = total_area.sqrt();
    let box_of = |b: [f64; 2]| {
        PeriodicBox::new(b[0], b[1]).map_err(|e| RunError::Scene(format!("system.box: {e}")))
    };
    let (periodic_box, mut positions, needs_relaxing) = match &s.init {
        Init::Random => {
            let b = box_of(s.box_size.unwrap_or([square_side; 2]))?;
            let pts = (0..n)
                .map(|i| {
                    let u = uniform_pair(seed, Stream::InitialPosition, 0, i as u32);
                    [u[0] * b.lx(), u[1] * b.ly()]
                })
                .collect();
            (b, pts, true)
        }
        Init::Square => {
            let m = (n as f64).sqrt().round() as usize;
            if m * m != n {
                return Err(RunError::Scene(format!(
                    "system.init = \"square\" needs a square number of cells, got n = {n}"
                )));
            }
            if s.box_size.is_some() {
                return Err(RunError::Scene(
                    "system.box: not allowed with init = \"square\" (the lattice fixes the box)"
                        .into(),
                ));
            }
            let a = mean_area.sqrt();
            let b = box_of([m as f64 * a; 2])?;
            // Cell k in column k % m of row k / m: x runs fastest, as in the
            // hexagonal lattice and `vmsoft.lattice.square`.
            let pts = (0..n)
                .map(|k| [((k % m) as f64 + 0.5) * a, ((k / m) as f64 + 0.5) * a])
                .collect();
            (b, pts, false)
        }
        Init::Hexagonal => {
            if s.box_size.is_some() {
                return Err(RunError::Scene(
                    "system.box: not allowed with init = \"hexagonal\" (the lattice fixes the box)"
                        .into(),
                ));
            }
            // rows x cols = n, rows even, box as square as possible.
            let ideal = (n as f64 / (3f64.sqrt() / 2.0)).sqrt();
            let rows = (2..=n)
                .step_by(2)
                .filter(|r| n.is_multiple_of(*r))
                .min_by(|a, b| ((*a as f64) - ideal).abs().total_cmp(&((*b as f64) - ideal).abs()))
                .ok_or_else(|| {
                    RunError::Scene(format!(
                        "system.init = \"hexagonal\" needs n = cols x rows with an even number of rows, got n = {n}"
                    ))
                })?;
            let cols = n / rows;
            let a = (2.0 * mean_area / 3f64.sqrt()).sqrt();
            let dy = a * 3f64.sqrt() / 2.0;
            let b = box_of([cols as f64 * a, rows as f64 * dy])?;
            let pts = (0..n)
                .map(|k| {
                    let (r, c) = (k / cols, k % cols);
                    [
                        (c as f64 + 0.5 * (r % 2) as f64 + 0.25) * a,
                        (r as f64 + 0.5) * dy,
                    ]
                })
                .collect();
            (b, pts, false)
        }
        Init::File(path) => {
            let (pts, file_box) = read_positions(path, s.init_frame)?;
            if pts.len() != n {
                return Err(init_err(
                    path,
                    format!("holds {} positions but system.n = {n}", pts.len()),
                ));
            }
            let b = match (s.box_size, file_box) {
                (Some(b), _) => box_of(b)?,
                // The file's box: an error in it is the file's.
                (None, Some(b)) => PeriodicBox::new(b[0], b[1])
                    .map_err(|e| init_err(path, format!("its box attribute: {e}")))?,
                (None, None) => box_of([square_side; 2])?,
            };
            (b, pts, false)
        }
    };
    if s.jitter > 0.0 {
        for (i, p) in positions.iter_mut().enumerate() {
            let u = uniform_pair(seed, Stream::InitialPosition, 2, i as u32);
            p[0] += s.jitter * (2.0 * u[0] - 1.0);
            p[1] += s.jitter * (2.0 * u[1] - 1.0);
        }
    }
    Ok(InitialState {
        periodic_box,
        positions,
        model,
        needs_relaxing,
    })
}

/// Positions read from a file, with the box if the file records one.
type PositionsAndBox = (Vec<[f64; 2]>, Option<[f64; 2]>);

/// Positions from `.npy`, `.h5` (a frame of a vmsoft trajectory) or a text file.
/// Whether a start file is read as a vmsoft trajectory (by its extension,
/// `.h5` or `.hdf5`), whose frames `system.init_frame` picks from.
pub fn is_trajectory(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("h5") || e.eq_ignore_ascii_case("hdf5"))
}

fn read_positions(path: &Path, frame: i64) -> Result<PositionsAndBox, RunError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if let Some(problem) = vmsoft_io::not_a_regular_file(path) {
        return Err(init_err(path, problem));
    }
    if is_trajectory(path) {
        let t = vmsoft_io::Trajectory::open(path)?;
        let p = t.positions(frame as isize)?;
        return Ok((p, Some(t.box_size)));
    }
    let bytes = std::fs::read(path).map_err(|e| init_err(path, e.to_string()))?;
    if ext == "npy" {
        return read_npy(path, &bytes).map(|p| (p, None));
    }
    let text = String::from_utf8(bytes).map_err(|_| init_err(path, "not UTF-8 text"))?;
    let mut out = Vec::new();
    for (line_no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        if fields.len() != 2 {
            return Err(init_err(
                path,
                format!("line {}: expected two columns x y", line_no + 1),
            ));
        }
        let parse = |f: &str| {
            f.parse::<f64>()
                .map_err(|_| init_err(path, format!("line {}: {f:?} is not a number", line_no + 1)))
        };
        out.push([parse(fields[0])?, parse(fields[1])?]);
    }
    Ok((out, None))
}

/// A minimal `.npy` reader: little-endian float64, C order, shape (N, 2).
fn read_npy(path: &Path, bytes: &[u8]) -> Result<Vec<[f64; 2]>, RunError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(init_err(path, "not a .npy file"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(init_err(path, format!("unsupported .npy version {v}"))),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| init_err(path, "truncated .npy header"))?;
    let compact: String = header.chars().filter(|c| !c.is_whitespace()).collect();
    if !compact.contains("'descr':'<f8'") {
        return Err(init_err(path, "the .npy array must be float64 ('<f8')"));
    }
    if compact.contains("'fortran_order':True") {
        return Err(init_err(path, "the .npy array must be in C order"));
    }
    let shape_start = compact
        .find("'shape':(")
        .ok_or_else(|| init_err(path, "no shape in .npy header"))?
        + 9;
    let shape_end = compact[shape_start..]
        .find(')')
        .ok_or_else(|| init_err(path, "bad .npy shape"))?
        + shape_start;
    let dims: Vec<usize> = compact[shape_start..shape_end]
        .split(',')
        .filter(|d| !d.is_empty())
        .map(|d| {
            d.parse::<usize>()
                .map_err(|_| init_err(path, "bad .npy shape"))
        })
        .collect::<Result<_, _>>()?;
    if dims.len() != 2 || dims[1] != 2 {
        return Err(init_err(
            path,
            format!("the .npy array must have shape (N, 2), got {dims:?}"),
        ));
    }
    let data = &bytes[start + header_len..];
    if data.len() != dims[0] * 16 {
        return Err(init_err(path, "truncated .npy data"));
    }
    Ok(data
        .chunks_exact(16)
        .map(|c| {
            let x = f64::from_le_bytes(c[..8].try_into().expect("8 bytes"));
            let y = f64::from_le_bytes(c[8..].try_into().expect("8 bytes"));
            [x, y]
        })
        .collect())
}
