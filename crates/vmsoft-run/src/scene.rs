//! Scene files: the TOML description of one run, with `--set key=value`
//! overrides, strict validation (unknown keys, wrong types and out-of-range
//! values are rejected with the key named) and a fully resolved form that is
//! stored in every trajectory.

use std::collections::BTreeSet;
use std::path::PathBuf;

use toml::{Table, Value};
use vmsoft_io::Record;

use crate::RunError;

/// Smallest number of cells a scene may ask for.
pub const MIN_CELLS: usize = 3;

/// The most frames a run may write: a bound far beyond any study's, which
/// keeps a typing slip (`output.every = 1` on 1e12 steps) from asking
/// for the list of frame steps in memory before the run starts.
pub const MAX_FRAMES: u64 = 10_000_000;

/// The most log-spaced frames per decade (`output.per_decade`); steps are
/// integers, so more than this can only repeat frames.
pub const MAX_PER_DECADE: u64 = 10_000;

/// How the initial positions are made.
#[derive(Debug, Clone, PartialEq)]
pub enum Init {
    /// Uniform random positions, then relaxed by steepest descent until the largest drift
    /// per step is below a tenth of the cell spacing.
    Random,
    /// A triangular lattice (hexagonal cells) in its own rectangular box.
    Hexagonal,
    /// A square lattice (needs a square number of cells), cell `k` in
    /// column `k % m` of row `k / m` (`m = sqrt(n)`).
    Square,
    /// Positions from a file: `.npy` (float64, shape (N, 2)), text with two
    /// columns, or a frame of an earlier vmsoft trajectory (`.h5`). A scene
    /// given by a user holds the path made absolute (and canonical where
    /// the file exists), so that its resolved text names the same file from
    /// any directory, and a resume matches however the path was spelt.
    File(PathBuf),
}

impl Init {
    /// This start with a file's path made absolute and canonical
    /// ([`Init::File`]); keywords as they are. A path that cannot be
    /// resolved (a missing file) is made absolute against the working
    /// directory; reading it will name it.
    pub fn resolved(&self) -> Self {
        match self {
            Init::File(path) => Init::File(
                std::fs::canonicalize(path)
                    .or_else(|_| std::path::absolute(path))
                    .unwrap_or_else(|_| path.clone()),
            ),
            other => other.clone(),
        }
    }
}

/// The optional second cell type of a bidisperse tissue.
#[derive(Debug, Clone, PartialEq)]
pub struct Species {
    /// Fraction of cells of the second type.
    pub fraction: f64,
    /// Their preferred area.
    pub a0: f64,
    /// Their target shape index.
    pub p0: f64,
}

/// `[system]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemSpec {
    /// Number of cells.
    pub n: usize,
    /// Target shape index.
    pub p0: f64,
    /// Preferred area.
    pub a0: f64,
    /// Area stiffness.
    pub ka: f64,
    /// Perimeter stiffness.
    pub kp: f64,
    /// Box sides. `None`: the lattice's own box for `square` and `hexagonal`
    /// starts (which refuse a box given here), an `.h5` start's stored box,
    /// else a square of area sum A0 (docs/physics.md).
    pub box_size: Option<[f64; 2]>,
    /// Initial state.
    pub init: Init,
    /// Frame of an `.h5` initial state (negative from the end).
    pub init_frame: i64,
    /// Uniform random displacement amplitude added to the initial positions.
    pub jitter: f64,
    /// Second cell type, if any.
    pub species: Option<Species>,
}

/// `dynamics.kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Brownian dynamics at a temperature.
    Thermal,
    /// Self-propelled cells.
    Active,
    /// FIRE energy minimisation.
    Minimize,
}

/// `[dynamics]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsSpec {
    /// Kind of motion.
    pub kind: Kind,
    /// Temperature (thermal; optional translational noise for active).
    pub temperature: f64,
    /// Self-propulsion speed.
    pub v0: f64,
    /// Rotational diffusion.
    pub dr: f64,
    /// Mobility.
    pub mu: f64,
    /// Time step (initial step for FIRE).
    pub dt: f64,
    /// "euler" or "lm".
    pub integrator: vmsoft_dynamics::Integrator,
    /// Force tolerance of minimisation.
    pub tolerance: f64,
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Recorded steps (iterations for minimisation).
    pub steps: u64,
    /// Steps before recording starts.
    pub equilibrate: u64,
    /// Seed of every random number.
    pub seed: u64,
}

/// When frames are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schedule {
    /// Every `k` recorded steps.
    Every(u64),
    /// `k` frames per decade of recorded steps, log-spaced.
    PerDecade(u32),
}

/// `[output]`.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputSpec {
    /// Frame schedule.
    pub schedule: Schedule,
    /// Quantities recorded.
    pub record: Record,
}

/// A whole validated scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// `[system]`.
    pub system: SystemSpec,
    /// `[dynamics]`.
    pub dynamics: DynamicsSpec,
    /// `[run]`.
    pub run: RunSpec,
    /// `[output]`.
    pub output: OutputSpec,
    /// `checkpoint.every` (0: none but those at the start, an interruption and the end).
    pub checkpoint_every: u64,
}

/// Where a scene's text comes from, which decides what happens to a value
/// its kind would ignore ([`settle_unused_motion`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    /// A scene file, `--set` values or a Python dict: such a value is
    /// refused, naming its key.
    User,
    /// A resolved scene read back from a trajectory or checkpoint: earlier
    /// versions accepted (and stored) such values, so they are reset to
    /// the inert default, which is what those runs used.
    Stored,
}

/// The motion keys of the other kinds: self-propulsion (`v0`, `dr`) outside
/// active runs, a temperature in a minimisation, the Leimkuhler-Matthews
/// integrator outside thermal runs (active runs step by Euler-Maruyama),
/// the force tolerance outside minimisations. Each must hold its inert
/// default (0, 1, 0, Euler-Maruyama, 1e-10); from a [`Source::User`] another
/// value is refused, from a [`Source::Stored`] scene it is reset to it. So
/// every resolved scene reads back, whichever version wrote it.
#[allow(clippy::too_many_arguments)]
fn settle_unused_motion(
    kind: Kind,
    source: Source,
    temperature: &mut f64,
    v0: &mut f64,
    dr: &mut f64,
    integrator: &mut vmsoft_dynamics::Integrator,
    tolerance: &mut f64,
) -> Result<(), RunError> {
    use vmsoft_dynamics::Integrator::{EulerMaruyama, LeimkuhlerMatthews};
    let run = match kind {
        Kind::Thermal => "a thermal run",
        Kind::Active => "an active run",
        Kind::Minimize => "a minimisation",
    };
    let refuse = |key: &str, value: String, applies: &str| {
        Err(bad(
            key,
            format!(
                "{value} has no effect in {run} (it applies to {applies}); \
                 drop it or change dynamics.kind"
            ),
        ))
    };
    let active = kind == Kind::Active;
    let minimize = kind == Kind::Minimize;
    let checks: [(bool, &str, &str, String); 5] = [
        (
            !active && *v0 != 0.0,
            "dynamics.v0",
            "active runs",
            v0.to_string(),
        ),
        (
            !active && *dr != 1.0,
            "dynamics.dr",
            "active runs",
            dr.to_string(),
        ),
        (
            minimize && *temperature != 0.0,
            "dynamics.temperature",
            "thermal and active runs",
            temperature.to_string(),
        ),
        (
            kind != Kind::Thermal && *integrator == LeimkuhlerMatthews,
            "dynamics.integrator",
            "thermal runs",
            "\"lm\"".into(),
        ),
        (
            !minimize && *tolerance != DEFAULT_TOLERANCE,
            "dynamics.tolerance",
            "minimisations",
            tolerance.to_string(),
        ),
    ];
    if source == Source::User {
        if let Some((_, key, applies, value)) = checks.into_iter().find(|check| check.0) {
            return refuse(key, value, applies);
        }
        return Ok(());
    }
    if !active {
        (*v0, *dr) = (0.0, 1.0);
    }
    if minimize {
        *temperature = 0.0;
    }
    if kind != Kind::Thermal {
        *integrator = EulerMaruyama;
    }
    if !minimize {
        *tolerance = DEFAULT_TOLERANCE;
    }
    Ok(())
}

/// `dynamics.tolerance` when the scene does not set it.
const DEFAULT_TOLERANCE: f64 = 1e-10;

fn bad(key: &str, message: impl std::fmt::Display) -> RunError {
    RunError::Scene(format!("{key}: {message}"))
}

/// Parse a `--set` value: TOML syntax, or a bare word taken as a string.
fn parse_value(text: &str) -> Value {
    match format!("v = {text}").parse::<Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| Value::String(text.to_string())),
        Err(_) => Value::String(text.to_string()),
    }
}

/// Resolve a relative `system.init` path in a scene read from a file against
/// the file's directory, as a scene file's own paths are meant (so a scene and
/// its initial state can move together). Keywords, absolute paths and paths
/// given later by `--set` (relative to the working directory) are untouched.
pub fn resolve_paths_from(table: &mut Table, scene_dir: &std::path::Path) {
    let Some(Value::Table(system)) = table.get_mut("system") else {
        return;
    };
    let Some(Value::String(init)) = system.get_mut("init") else {
        return;
    };
    if ["random", "hexagonal", "square", ""].contains(&init.as_str()) {
        return;
    }
    let path = std::path::Path::new(init.as_str());
    if path.is_relative() && !scene_dir.as_os_str().is_empty() {
        *init = scene_dir.join(path).display().to_string();
    }
}

/// Apply `key.path=value` overrides to a table.
pub fn apply_overrides(table: &mut Table, overrides: &[String]) -> Result<(), RunError> {
    for item in overrides {
        let (key, value) = item
            .split_once('=')
            .ok_or_else(|| RunError::Scene(format!("--set {item}: expected key=value")))?;
        let key = key.trim();
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(RunError::Scene(format!("--set {item}: malformed key")));
        }
        let mut current = &mut *table;
        for part in &parts[..parts.len() - 1] {
            let entry = current
                .entry(part.to_string())
                .or_insert_with(|| Value::Table(Table::new()));
            current = match entry {
                Value::Table(t) => t,
                _ => return Err(bad(key, format!("`{part}` is not a table"))),
            };
        }
        current.insert(
            parts[parts.len() - 1].to_string(),
            parse_value(value.trim()),
        );
    }
    Ok(())
}

/// Reads one section, remembering which keys were used.
struct Section<'a> {
    name: String,
    table: Option<&'a Table>,
    used: BTreeSet<String>,
}

impl<'a> Section<'a> {
    fn new(root: &'a Table, name: &str) -> Result<Self, RunError> {
        let table = match root.get(name) {
            None => None,
            Some(Value::Table(t)) => Some(t),
            Some(_) => return Err(bad(name, "must be a table")),
        };
        Ok(Self {
            name: name.to_string(),
            table,
            used: BTreeSet::new(),
        })
    }

    fn key(&self, key: &str) -> String {
        format!("{}.{key}", self.name)
    }

    fn get(&mut self, key: &str) -> Option<&'a Value> {
        self.used.insert(key.to_string());
        self.table.and_then(|t| t.get(key))
    }

    fn float(&mut self, key: &str, default: f64) -> Result<f64, RunError> {
        let full = self.key(key);
        match self.get(key) {
            None => Ok(default),
            Some(Value::Float(x)) => Ok(*x),
            Some(Value::Integer(i)) => Ok(*i as f64),
            Some(other) => Err(bad(
                &full,
                format!("expected a number, got {}", other.type_str()),
            )),
        }
    }

    fn int(&mut self, key: &str, default: i64) -> Result<i64, RunError> {
        let full = self.key(key);
        match self.get(key) {
            None => Ok(default),
            Some(Value::Integer(i)) => Ok(*i),
            Some(Value::Float(x)) if x.fract() == 0.0 && x.abs() < 9e15 => Ok(*x as i64),
            // A `--set` value that TOML could not read as an integer arrives
            // as a bare word: all digits, it overflowed TOML's 64-bit range.
            Some(Value::String(s)) if is_integer_word(s) => Err(bad(
                &full,
                format!(
                    "{s} is out of range (integers here are at most {})",
                    i64::MAX
                ),
            )),
            Some(other) => Err(bad(&full, format!("expected an integer, got {other}"))),
        }
    }

    fn uint(&mut self, key: &str, default: u64) -> Result<u64, RunError> {
        let full = self.key(key);
        let v = self.int(key, default as i64)?;
        u64::try_from(v).map_err(|_| bad(&full, format!("must be >= 0, got {v}")))
    }

    fn string(&mut self, key: &str, default: &str) -> Result<String, RunError> {
        let full = self.key(key);
        match self.get(key) {
            None => Ok(default.to_string()),
            Some(Value::String(s)) => Ok(s.clone()),
            Some(other) => Err(bad(
                &full,
                format!("expected a string, got {}", other.type_str()),
            )),
        }
    }

    fn finish(self) -> Result<(), RunError> {
        if let Some(t) = self.table {
            for key in t.keys() {
                if !self.used.contains(key) {
                    let known: Vec<&str> = self.used.iter().map(String::as_str).collect();
                    return Err(bad(
                        &format!("{}.{key}", self.name),
                        format!("unknown key (known keys: {})", known.join(", ")),
                    ));
                }
            }
        }
        Ok(())
    }
}

fn finite(key: &str, v: f64) -> Result<f64, RunError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(key, format!("must be finite, got {v}")))
    }
}

fn positive(key: &str, v: f64) -> Result<f64, RunError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(bad(key, format!("must be > 0, got {v}")))
    }
}

/// Whether `s` is an integer written out (digits, perhaps signed).
fn is_integer_word(s: &str) -> bool {
    let digits = s.strip_prefix(['-', '+']).unwrap_or(s);
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())
}

fn non_negative(key: &str, v: f64) -> Result<f64, RunError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(bad(key, format!("must be finite and >= 0, got {v}")))
    }
}

impl Scene {
    /// Parse and validate a scene from TOML text plus `--set` overrides.
    pub fn parse(text: &str, overrides: &[String]) -> Result<Self, RunError> {
        Self::parse_in(text, std::path::Path::new(""), overrides)
    }

    /// Parse a scene file's text whose relative paths are relative to
    /// `scene_dir` (see [`resolve_paths_from`]), then apply `--set` overrides.
    pub fn parse_in(
        text: &str,
        scene_dir: &std::path::Path,
        overrides: &[String],
    ) -> Result<Self, RunError> {
        let mut root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| RunError::Scene(format!("malformed TOML: {e}")))?;
        resolve_paths_from(&mut root, scene_dir);
        apply_overrides(&mut root, overrides)?;
        Self::from_table(&root)
    }

    /// Parse a resolved scene read back from a trajectory or checkpoint (its
    /// `scene` attribute). As [`Self::parse`], except that a motion value the
    /// run's kind ignored, which earlier versions accepted and stored, is
    /// reset to its inert default instead of refused (see
    /// [`settle_unused_motion`]): the scene of the run as it ran.
    pub fn parse_stored(text: &str) -> Result<Self, RunError> {
        let root: Table = text
            .parse()
            .map_err(|e: toml::de::Error| RunError::Scene(format!("malformed TOML: {e}")))?;
        Self::from_table_of(&root, Source::Stored)
    }

    /// Validate a parsed table of user input (a scene file with its `--set`
    /// values, or a Python dict).
    pub fn from_table(root: &Table) -> Result<Self, RunError> {
        Self::from_table_of(root, Source::User)
    }

    fn from_table_of(root: &Table, source: Source) -> Result<Self, RunError> {
        for key in root.keys() {
            if !["system", "dynamics", "run", "output", "checkpoint"].contains(&key.as_str()) {
                return Err(bad(
                    key,
                    "unknown section (known: system, dynamics, run, output, checkpoint)",
                ));
            }
        }
        let mut sys = Section::new(root, "system")?;
        let n_raw = sys.int("n", 1024)?;
        if n_raw < MIN_CELLS as i64 {
            return Err(bad(
                "system.n",
                format!("must be >= {MIN_CELLS} (a tissue needs cells with distinct neighbours), got {n_raw}"),
            ));
        }
        let most = vmsoft_geometry::PeriodicTriangulation::MAX_POINTS;
        if n_raw as u64 > most as u64 {
            return Err(bad(
                "system.n",
                format!("must be <= {most} (the triangulation's indices are 32-bit), got {n_raw}"),
            ));
        }
        let n = n_raw as usize;
        let p0 = positive("system.p0", sys.float("p0", 3.75)?)?;
        let a0 = positive("system.a0", sys.float("a0", 1.0)?)?;
        let ka = non_negative("system.ka", sys.float("ka", 1.0)?)?;
        let kp = non_negative("system.kp", sys.float("kp", 1.0)?)?;
        let box_size = match sys.get("box") {
            None => None,
            Some(Value::Array(a)) if a.len() == 2 => {
                let mut out = [0.0; 2];
                for (k, v) in a.iter().enumerate() {
                    out[k] = match v {
                        Value::Float(x) => *x,
                        Value::Integer(i) => *i as f64,
                        _ => return Err(bad("system.box", "expected two numbers [lx, ly]")),
                    };
                    positive("system.box", out[k])?;
                }
                Some(out)
            }
            Some(Value::Float(x)) => Some([positive("system.box", *x)?; 2]),
            Some(Value::Integer(i)) => Some([positive("system.box", *i as f64)?; 2]),
            Some(_) => return Err(bad("system.box", "expected [lx, ly] or a number")),
        };
        if let Some([lx, ly]) = box_size {
            let b = vmsoft_geometry::PeriodicBox::new(lx, ly).map_err(|e| bad("system.box", e))?;
            vmsoft_geometry::PeriodicTriangulation::check_box(&b, n)
                .map_err(|e| bad("system.box", e))?;
        }
        let init_text = sys.string("init", "random")?;
        let init = match init_text.as_str() {
            "random" => Init::Random,
            "hexagonal" => Init::Hexagonal,
            "square" => Init::Square,
            "" => return Err(bad("system.init", "must not be empty")),
            path => match source {
                Source::User => Init::File(PathBuf::from(path)).resolved(),
                // As the run ran: no file-system lookup.
                Source::Stored => Init::File(PathBuf::from(path)),
            },
        };
        let mut init_frame = sys.int("init_frame", -1)?;
        let from_trajectory = matches!(&init, Init::File(path) if crate::init::is_trajectory(path));
        if init_frame != -1 && !from_trajectory {
            if source == Source::User {
                return Err(bad(
                    "system.init_frame",
                    format!(
                        "{init_frame} has no effect with init = \"{init_text}\" (it picks the \
                         frame of an .h5 trajectory start); drop it or give system.init a \
                         trajectory"
                    ),
                ));
            }
            init_frame = -1;
        }
        let jitter = non_negative("system.jitter", sys.float("jitter", 0.0)?)?;
        let species = match sys.get("species") {
            None => None,
            Some(Value::Table(t)) => {
                let mut wrapper = Table::new();
                wrapper.insert("system.species".into(), Value::Table(t.clone()));
                let mut sp = Section::new(&wrapper, "system.species")?;
                let fraction = sp.float("fraction", 0.5)?;
                if !(0.0..=1.0).contains(&fraction) {
                    return Err(bad(
                        "system.species.fraction",
                        format!("must be in [0, 1], got {fraction}"),
                    ));
                }
                let s = Species {
                    fraction,
                    a0: positive("system.species.a0", sp.float("a0", a0)?)?,
                    p0: positive("system.species.p0", sp.float("p0", p0)?)?,
                };
                sp.finish()?;
                Some(s)
            }
            Some(_) => return Err(bad("system.species", "must be a table")),
        };
        sys.finish()?;

        let mut dy = Section::new(root, "dynamics")?;
        let kind = match dy.string("kind", "thermal")?.as_str() {
            "thermal" => Kind::Thermal,
            "active" => Kind::Active,
            "minimize" | "minimise" => Kind::Minimize,
            other => {
                return Err(bad(
                    "dynamics.kind",
                    format!("expected thermal, active or minimize, got {other:?}"),
                ))
            }
        };
        let mut temperature = non_negative(
            "dynamics.temperature",
            dy.float(
                "temperature",
                if kind == Kind::Thermal { 0.002 } else { 0.0 },
            )?,
        )?;
        let mut v0 = non_negative(
            "dynamics.v0",
            dy.float("v0", if kind == Kind::Active { 0.1 } else { 0.0 })?,
        )?;
        let mut dr = positive("dynamics.dr", dy.float("dr", 1.0)?)?;
        let mu = positive("dynamics.mu", dy.float("mu", 1.0)?)?;
        let dt = positive("dynamics.dt", dy.float("dt", 0.01)?)?;
        let mut integrator = match dy.string("integrator", "euler")?.as_str() {
            "euler" | "em" => vmsoft_dynamics::Integrator::EulerMaruyama,
            "lm" | "leimkuhler-matthews" => vmsoft_dynamics::Integrator::LeimkuhlerMatthews,
            other => {
                return Err(bad(
                    "dynamics.integrator",
                    format!("expected \"euler\" or \"lm\", got {other:?}"),
                ))
            }
        };
        let mut tolerance = positive(
            "dynamics.tolerance",
            dy.float("tolerance", DEFAULT_TOLERANCE)?,
        )?;
        dy.finish()?;
        settle_unused_motion(
            kind,
            source,
            &mut temperature,
            &mut v0,
            &mut dr,
            &mut integrator,
            &mut tolerance,
        )?;

        let mut run = Section::new(root, "run")?;
        let steps = run.uint("steps", 10_000)?;
        let mut equilibrate = run.uint("equilibrate", 0)?;
        // A minimisation's frames are its start and its minimum: no
        // equilibration before them, no schedule between them.
        let minimize = kind == Kind::Minimize;
        if minimize && equilibrate != 0 {
            if source == Source::User {
                return Err(bad(
                    "run.equilibrate",
                    format!(
                        "{equilibrate} has no effect in a minimisation (its frames are the \
                         start and the minimum); drop it or change dynamics.kind"
                    ),
                ));
            }
            equilibrate = 0;
        }
        if steps
            .checked_add(equilibrate)
            .is_none_or(|total| total > i64::MAX as u64)
        {
            return Err(bad(
                "run.steps",
                "run.steps + run.equilibrate is beyond the largest step count (2^63 - 1)",
            ));
        }
        let seed = run.uint("seed", 1)?;
        run.finish()?;

        let mut out = Section::new(root, "output")?;
        if minimize && source == Source::User {
            if let Some(key) = ["every", "per_decade"]
                .into_iter()
                .find(|key| out.get(key).is_some())
            {
                return Err(bad(
                    &format!("output.{key}"),
                    "has no effect in a minimisation (its frames are the start and the \
                     minimum); drop it or change dynamics.kind",
                ));
            }
        }
        let zero = ["every", "per_decade"].into_iter().find(|key| {
            source == Source::User && out.get(key).is_some_and(|v| v.as_integer() == Some(0))
        });
        if let Some(key) = zero {
            // 0 stands for "not set" inside; typed, it read as a request
            // that the default silently replaced.
            return Err(bad(
                &format!("output.{key}"),
                "must be >= 1 (leave it out for the default, a frame every run.steps / 100 \
                 steps)",
            ));
        }
        let every = out.uint("every", 0)?;
        let per_decade = out.uint("per_decade", 0)?;
        let schedule = match (every, per_decade) {
            (0, 0) => Schedule::Every((steps / 100).max(1)),
            (e, 0) => Schedule::Every(e),
            (0, d) if d > MAX_PER_DECADE => {
                return Err(bad(
                    "output.per_decade",
                    format!("must be <= {MAX_PER_DECADE} (steps are integers), got {d}"),
                ))
            }
            (0, d) => Schedule::PerDecade(d as u32),
            _ => {
                return Err(bad(
                    "output",
                    "set either `every` or `per_decade`, not both",
                ))
            }
        };
        let mut record = Record::default();
        let names: Vec<String> = match out.get("record") {
            None => vec!["positions".into(), "energy".into(), "t1".into()],
            Some(Value::Array(items)) => items
                .iter()
                .map(|v| match v {
                    Value::String(s) => Ok(s.clone()),
                    other => Err(bad(
                        "output.record",
                        format!("expected strings, got {other}"),
                    )),
                })
                .collect::<Result<_, _>>()?,
            Some(Value::String(s)) => vec![s.clone()],
            Some(other) => {
                return Err(bad(
                    "output.record",
                    format!("expected a list of names, got {other}"),
                ))
            }
        };
        for name in &names {
            match name.as_str() {
                "positions" => record.positions = true,
                "polarization" => record.polarization = true,
                "energy" => record.energy = true,
                "shape_index" => record.shape_index = true,
                "t1" => record.t1 = true,
                other => {
                    return Err(bad(
                        "output.record",
                        format!("unknown quantity {other:?} (known: positions, polarization, energy, shape_index, t1)"),
                    ))
                }
            }
        }
        if record.polarization && kind != Kind::Active {
            return Err(bad(
                "output.record",
                "polarization exists only for dynamics.kind = \"active\"",
            ));
        }
        out.finish()?;
        if let Schedule::Every(every) = schedule {
            let frames = steps / every + 1;
            if frames > MAX_FRAMES {
                return Err(bad(
                    "output.every",
                    format!(
                        "{steps} steps every {every} would write {frames} frames, more than \
                         {MAX_FRAMES}; raise output.every"
                    ),
                ));
            }
        }

        let mut ck = Section::new(root, "checkpoint")?;
        let checkpoint_every = ck.uint("every", ((steps + equilibrate) / 10).max(1000))?;
        ck.finish()?;

        finite("system.p0", p0)?;
        Ok(Self {
            system: SystemSpec {
                n,
                p0,
                a0,
                ka,
                kp,
                box_size,
                init,
                init_frame,
                jitter,
                species,
            },
            dynamics: DynamicsSpec {
                kind,
                temperature,
                v0,
                dr,
                mu,
                dt,
                integrator,
                tolerance,
            },
            run: RunSpec {
                steps,
                equilibrate,
                seed,
            },
            output: OutputSpec { schedule, record },
            checkpoint_every,
        })
    }

    /// The resolved scene as TOML, every key explicit (stored in trajectories;
    /// parsing it gives back the same scene).
    pub fn to_toml(&self) -> String {
        let s = &self.system;
        let d = &self.dynamics;
        let mut system = Table::new();
        system.insert("n".into(), Value::Integer(s.n as i64));
        system.insert("p0".into(), Value::Float(s.p0));
        system.insert("a0".into(), Value::Float(s.a0));
        system.insert("ka".into(), Value::Float(s.ka));
        system.insert("kp".into(), Value::Float(s.kp));
        if let Some(b) = s.box_size {
            system.insert(
                "box".into(),
                Value::Array(vec![Value::Float(b[0]), Value::Float(b[1])]),
            );
        }
        let init = match &s.init {
            Init::Random => "random".to_string(),
            Init::Hexagonal => "hexagonal".to_string(),
            Init::Square => "square".to_string(),
            Init::File(p) => p.display().to_string(),
        };
        system.insert("init".into(), Value::String(init));
        system.insert("init_frame".into(), Value::Integer(s.init_frame));
        system.insert("jitter".into(), Value::Float(s.jitter));
        if let Some(sp) = &s.species {
            let mut t = Table::new();
            t.insert("fraction".into(), Value::Float(sp.fraction));
            t.insert("a0".into(), Value::Float(sp.a0));
            t.insert("p0".into(), Value::Float(sp.p0));
            system.insert("species".into(), Value::Table(t));
        }
        let mut dynamics = Table::new();
        let kind = match d.kind {
            Kind::Thermal => "thermal",
            Kind::Active => "active",
            Kind::Minimize => "minimize",
        };
        dynamics.insert("kind".into(), Value::String(kind.into()));
        dynamics.insert("temperature".into(), Value::Float(d.temperature));
        dynamics.insert("v0".into(), Value::Float(d.v0));
        dynamics.insert("dr".into(), Value::Float(d.dr));
        dynamics.insert("mu".into(), Value::Float(d.mu));
        dynamics.insert("dt".into(), Value::Float(d.dt));
        let integrator = match d.integrator {
            vmsoft_dynamics::Integrator::EulerMaruyama => "euler",
            vmsoft_dynamics::Integrator::LeimkuhlerMatthews => "lm",
        };
        dynamics.insert("integrator".into(), Value::String(integrator.into()));
        dynamics.insert("tolerance".into(), Value::Float(d.tolerance));
        let mut run = Table::new();
        run.insert("steps".into(), Value::Integer(self.run.steps as i64));
        run.insert(
            "equilibrate".into(),
            Value::Integer(self.run.equilibrate as i64),
        );
        run.insert("seed".into(), Value::Integer(self.run.seed as i64));
        let mut output = Table::new();
        // A minimisation has no schedule (and refuses one).
        if d.kind != Kind::Minimize {
            match self.output.schedule {
                Schedule::Every(k) => output.insert("every".into(), Value::Integer(k as i64)),
                Schedule::PerDecade(k) => {
                    output.insert("per_decade".into(), Value::Integer(k as i64))
                }
            };
        }
        let r = self.output.record;
        let names: Vec<Value> = [
            (r.positions, "positions"),
            (r.polarization, "polarization"),
            (r.energy, "energy"),
            (r.shape_index, "shape_index"),
            (r.t1, "t1"),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .map(|(_, name)| Value::String((*name).into()))
        .collect();
        output.insert("record".into(), Value::Array(names));
        let mut checkpoint = Table::new();
        checkpoint.insert("every".into(), Value::Integer(self.checkpoint_every as i64));
        let mut root = Table::new();
        root.insert("system".into(), Value::Table(system));
        root.insert("dynamics".into(), Value::Table(dynamics));
        root.insert("run".into(), Value::Table(run));
        root.insert("output".into(), Value::Table(output));
        root.insert("checkpoint".into(), Value::Table(checkpoint));
        toml::to_string(&root).expect("a TOML table always serialises")
    }

    /// Recorded-step offsets (from the end of equilibration) at which frames are written.
    pub fn frame_offsets(&self) -> Vec<u64> {
        let steps = self.run.steps;
        match self.output.schedule {
            Schedule::Every(k) => (0..=steps).step_by(k as usize).collect(),
            Schedule::PerDecade(per) => {
                let mut out = vec![0u64];
                let mut j = 0u32;
                loop {
                    // Portable (docs/physics.md): the same frames on every machine.
                    let s = libm::pow(10.0, j as f64 / per as f64).round() as u64;
                    if s > steps {
                        break;
                    }
                    if *out.last().unwrap() != s {
                        out.push(s);
                    }
                    j += 1;
                }
                if *out.last().unwrap() != steps {
                    out.push(steps);
                }
                out
            }
        }
    }
}

/// A commented example scene for `vmsoft simulate --example KIND`.
pub fn example(kind: &str) -> Option<&'static str> {
    match kind {
        "thermal" => Some(include_str!("../examples/thermal.toml")),
        "active" => Some(include_str!("../examples/active.toml")),
        "minimize" => Some(include_str!("../examples/minimize.toml")),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error of `text` with `overrides`, which must be one.
    fn refusal(text: &str, overrides: &[&str]) -> String {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        match Scene::parse(text, &overrides) {
            Ok(_) => panic!("{overrides:?} was accepted"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn an_integer_beyond_toml_s_range_is_named_as_such() {
        let scene = "[system]\nn = 64\n[run]\nsteps = 100\n";
        let message = refusal(scene, &["run.seed=18446744073709551615"]);
        assert!(
            message.contains("run.seed: 18446744073709551615 is out of range"),
            "{message}"
        );
        let message = refusal(scene, &["run.seed=-"]);
        assert!(message.contains("expected an integer"), "{message}");
    }

    #[test]
    fn a_frame_interval_typed_as_zero_is_refused_not_replaced() {
        let scene = "[system]\nn = 64\n[run]\nsteps = 100\n";
        for key in ["output.every", "output.per_decade"] {
            let message = refusal(scene, &[&format!("{key}=0")]);
            assert!(
                message.contains(&format!("{key}: must be >= 1")),
                "{message}"
            );
        }
        // Left out, the default applies: a frame every steps / 100.
        let resolved = Scene::parse(scene, &[]).unwrap();
        assert!(matches!(resolved.output.schedule, Schedule::Every(1)));
    }

    #[test]
    fn sizes_beyond_what_a_run_can_hold_are_refused_with_the_key() {
        let scene = "[system]\nn = 64\n[run]\nsteps = 100\n";
        let most = vmsoft_geometry::PeriodicTriangulation::MAX_POINTS;
        assert!(Scene::parse(scene, &[format!("system.n={most}")]).is_ok());
        for (set, key) in [
            (format!("system.n={}", most + 1), "system.n"),
            ("system.n=1000000000000".into(), "system.n"),
            ("system.box=[1e-80, 1e-80]".into(), "system.box"),
            ("system.box=1e200".into(), "system.box"),
            // 64 cells in a strip a hundredth of a cell wide: the build
            // once ran for minutes.
            ("system.box=[0.01, 6400]".into(), "system.box: periodic box"),
            ("output.per_decade=1000000000".into(), "output.per_decade"),
        ] {
            let message = refusal(scene, &[&set]);
            assert!(message.contains(key), "{set}: {message}");
        }
        let total = refusal(
            scene,
            &["run.steps=9223372036854775807", "run.equilibrate=1"],
        );
        assert!(total.contains("run.steps"), "{total}");
        let frames = refusal(scene, &["run.steps=1000000000000", "output.every=1"]);
        assert!(frames.contains("output.every"), "{frames}");
        // At the limits they are accepted, and so are their frame lists.
        for set in [
            "system.box=[1e-50, 1e-50]",
            "system.box=[1e50, 1e50]",
            "system.box=[2, 128]",
        ] {
            assert!(Scene::parse(scene, &[set.into()]).is_ok(), "{set}");
        }
        let decades = Scene::parse(scene, &[format!("output.per_decade={MAX_PER_DECADE}")]);
        let offsets = decades.unwrap().frame_offsets();
        assert_eq!((offsets[0], *offsets.last().unwrap()), (0, 100));
        assert_eq!(offsets.len(), 101, "every step up to 100 is a frame");
    }

    #[test]
    fn motion_keys_that_the_kind_would_ignore_are_refused_with_the_key() {
        let scene = "[system]\nn = 64\n[run]\nsteps = 100\n";
        for (set, key) in [
            (&["dynamics.v0=0.5"][..], "dynamics.v0"),
            (
                &["dynamics.kind=minimize", "dynamics.v0=0.5"],
                "dynamics.v0",
            ),
            (&["dynamics.dr=3.0"], "dynamics.dr"),
            (
                &["dynamics.kind=minimize", "dynamics.temperature=0.01"],
                "dynamics.temperature",
            ),
            (
                &["dynamics.kind=active", "dynamics.integrator=lm"],
                "dynamics.integrator",
            ),
            (
                &["dynamics.kind=minimize", "dynamics.integrator=lm"],
                "dynamics.integrator",
            ),
            (&["dynamics.tolerance=1e-6"], "dynamics.tolerance"),
            (
                &["dynamics.kind=minimize", "run.equilibrate=500"],
                "run.equilibrate",
            ),
            (
                &["dynamics.kind=minimize", "output.every=10"],
                "output.every",
            ),
            (
                &["dynamics.kind=minimize", "output.per_decade=5"],
                "output.per_decade",
            ),
            (&["system.init_frame=99"], "system.init_frame"),
            (
                &["system.init=hexagonal", "system.init_frame=0"],
                "system.init_frame",
            ),
            (
                &["system.init=start.npy", "system.init_frame=3"],
                "system.init_frame",
            ),
            (
                &["system.init=start.txt", "system.init_frame=-2"],
                "system.init_frame",
            ),
        ] {
            let message = refusal(scene, set);
            assert!(
                message.contains(key) && message.contains("no effect"),
                "{set:?}: {message}"
            );
        }
        // Where they apply they are taken, and every kind's resolved scene,
        // which spells out all of them, reads back.
        for set in [
            &["dynamics.kind=active", "dynamics.v0=0.5", "dynamics.dr=3.0"][..],
            &["dynamics.integrator=lm", "dynamics.temperature=0.01"],
            &["dynamics.kind=active", "dynamics.temperature=0.01"],
            &["dynamics.kind=minimize"],
            &["system.init=run.h5", "system.init_frame=3"],
        ] {
            let overrides: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            let parsed = Scene::parse(scene, &overrides).unwrap();
            let again = Scene::parse(&parsed.to_toml(), &[]).unwrap();
            assert_eq!(again.to_toml(), parsed.to_toml(), "{set:?}");
        }
        // A resolved scene an earlier version stored with such values reads
        // back as the run ran (the values its kind ignored at their inert
        // defaults), so resuming it and studying it still work.
        for (kind, ignored) in [
            ("thermal", "v0 = 0.1\ndr = 3.0\ntolerance = 1e-6\n"),
            ("active", "integrator = \"lm\"\ntolerance = 1e-6\n"),
            (
                "minimize",
                "temperature = 0.01\nv0 = 0.1\nintegrator = \"lm\"\n",
            ),
        ] {
            let plain = format!("{scene}[dynamics]\nkind = \"{kind}\"\n");
            let old = format!("{plain}{ignored}");
            // Also the keys of other tables its kind ignored.
            let old = if kind == "minimize" {
                old.replace("steps = 100\n", "steps = 100\nequilibrate = 7\n")
                    + "[output]\nevery = 10\n"
            } else {
                old.replace("n = 64\n", "n = 64\ninit_frame = 3\n")
            };
            assert!(Scene::parse(&old, &[]).is_err(), "{kind}: refused as input");
            let stored = Scene::parse_stored(&old).unwrap();
            let as_ran = Scene::parse(&plain, &[]).unwrap();
            assert_eq!(stored.to_toml(), as_ran.to_toml(), "{kind}");
        }
        // The values its kind uses are kept.
        let active = Scene::parse_stored(&format!(
            "{scene}[dynamics]\nkind = \"active\"\nv0 = 0.3\ndr = 2.0\ntemperature = 0.01\n"
        ))
        .unwrap();
        let d = &active.dynamics;
        assert_eq!((d.v0, d.dr, d.temperature), (0.3, 2.0, 0.01));
    }
}
