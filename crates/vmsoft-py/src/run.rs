//! `vmsoft.simulate`, `vmsoft.resolve_scene`, `vmsoft.example_scene` and
//! `vmsoft.RunSummary`: scenes and checkpointed runs into HDF5 trajectories.
//!
//! A scene is assembled in three layers, each overriding the previous one:
//! the base scene (a dict shaped like the TOML file, TOML text, or a path to
//! a `.toml` file), then the `**sections` keyword dicts, merged key by key,
//! then the `set=["key.path=value", ...]` overrides exactly as the CLI's
//! `--set`. The result is validated by `vmsoft_run::Scene::from_table`.

use std::panic;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use toml::{Table, Value};
use vmsoft_run::{run_scene, RunOptions, RunSummary, Scene};

use crate::convert::{os_error, run_error};
use crate::simulation::SIGNAL_CHECK;

/// Where a scene came from, to prefix its errors (`in FILE: ...`).
struct SceneSource {
    table: Table,
    file: Option<PathBuf>,
}

/// A Python value as a TOML value; `key` names it in errors. `None` is not
/// allowed here (the caller drops keys whose value is `None`).
fn to_toml_value(key: &str, obj: &Bound<'_, PyAny>) -> PyResult<Value> {
    let py = obj.py();
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Boolean(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        let i: i64 = obj.extract().map_err(|_| {
            PyValueError::new_err(format!(
                "scene: {key}: integer {obj} is outside the signed 64-bit range"
            ))
        })?;
        return Ok(Value::Integer(i));
    }
    if let Ok(f) = obj.cast::<PyFloat>() {
        return Ok(Value::Float(f.value()));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.extract::<String>()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = Table::new();
        merge_dict(&mut table, key, d)?;
        return Ok(Value::Table(table));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            let item = item?;
            if item.is_none() {
                return Err(PyTypeError::new_err(format!(
                    "scene: {key}[{i}]: None is not a TOML value"
                )));
            }
            items.push(to_toml_value(&format!("{key}[{i}]"), &item)?);
        }
        return Ok(Value::Array(items));
    }
    let numpy = py.import("numpy")?;
    if obj.is_instance(&numpy.getattr("ndarray")?)?
        || obj.is_instance(&numpy.getattr("generic")?)?
    {
        // NumPy scalars and arrays through their Python equivalents.
        return to_toml_value(key, &obj.call_method0("tolist")?);
    }
    if obj.is_instance(&py.import("os")?.getattr("PathLike")?)? {
        let path: PathBuf = obj.extract()?;
        return Ok(Value::String(path.display().to_string()));
    }
    Err(PyTypeError::new_err(format!(
        "scene: {key}: cannot store a {} in a scene (use bool, int, float, str, \
         a path, a list or a dict)",
        obj.get_type().name()?
    )))
}

/// Merge a Python dict into `table`: nested dicts merge into existing
/// sub-tables, other values replace, and `None` removes the key (so the
/// scene default applies). `prefix` is the dotted path of `table`.
fn merge_dict(table: &mut Table, prefix: &str, dict: &Bound<'_, PyDict>) -> PyResult<()> {
    for (k, v) in dict.iter() {
        let name: String = k.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "scene: keys must be strings, got {} in {}",
                k.repr().map(|r| r.to_string()).unwrap_or_default(),
                if prefix.is_empty() {
                    "the scene"
                } else {
                    prefix
                }
            ))
        })?;
        let key = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        if v.is_none() {
            table.remove(&name);
        } else if let (Ok(sub), Some(Value::Table(existing))) =
            (v.cast::<PyDict>(), table.get_mut(&name))
        {
            merge_dict(existing, &key, sub)?;
        } else {
            table.insert(name, to_toml_value(&key, &v)?);
        }
    }
    Ok(())
}

/// A scene error from the library, prefixed with the scene file if any.
fn scene_error(e: vmsoft_run::RunError, file: Option<&Path>) -> PyErr {
    match (file, e) {
        (Some(path), vmsoft_run::RunError::Scene(m)) => {
            PyValueError::new_err(format!("in {}: scene: {m}", path.display()))
        }
        (_, e) => run_error(e),
    }
}

/// Read the base scene: `None` (all defaults), a dict, TOML text or a path.
///
/// A `str` counts as TOML text when it contains a newline or `=`, and as a
/// path otherwise; an `os.PathLike` is always a path.
fn base_scene(scene: Option<&Bound<'_, PyAny>>) -> PyResult<SceneSource> {
    let Some(obj) = scene.filter(|o| !o.is_none()) else {
        return Ok(SceneSource {
            table: Table::new(),
            file: None,
        });
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut table = Table::new();
        merge_dict(&mut table, "", d)?;
        return Ok(SceneSource { table, file: None });
    }
    let (text, file) = if let Ok(s) = obj.cast::<PyString>() {
        let s: String = s.extract()?;
        if s.contains('\n') || s.contains('=') || s.trim().is_empty() {
            (s, None)
        } else {
            read_scene_file(Path::new(&s))?
        }
    } else if obj.is_instance(&obj.py().import("os")?.getattr("PathLike")?)? {
        let path: PathBuf = obj.extract()?;
        read_scene_file(&path)?
    } else {
        return Err(PyTypeError::new_err(format!(
            "scene must be a dict, TOML text or a path to a .toml file, got {}",
            obj.get_type().name()?
        )));
    };
    let mut table = text.parse::<Table>().map_err(|e| {
        let at = file
            .as_ref()
            .map(|p| format!("in {}: ", p.display()))
            .unwrap_or_default();
        PyValueError::new_err(format!("{at}scene: malformed TOML: {e}"))
    })?;
    if let Some(dir) = file.as_deref().and_then(Path::parent) {
        vmsoft_run::scene::resolve_paths_from(&mut table, dir);
    }
    Ok(SceneSource { table, file })
}

fn read_scene_file(path: &Path) -> PyResult<(String, Option<PathBuf>)> {
    if let Some(problem) = vmsoft_io::not_a_regular_file(path) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "cannot read the scene: {problem}"
        )));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| os_error(&e, format!("cannot read scene {}: {e}", path.display())))?;
    Ok((text, Some(path.to_path_buf())))
}

/// `set=` as a list of `key=value` strings (a single string is one override).
fn overrides_arg(set: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(obj) = set.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(vec![s.extract::<String>()?]);
    }
    let mut out = Vec::new();
    for item in obj.try_iter()? {
        let item = item?;
        let s = item.cast::<PyString>().map_err(|_| {
            PyTypeError::new_err(format!(
                "set must be a list of \"key.path=value\" strings, got an item of type {}",
                item.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        out.push(s.extract::<String>()?);
    }
    Ok(out)
}

/// Assemble and validate a scene (see the module documentation).
fn resolve(
    scene: Option<&Bound<'_, PyAny>>,
    set: Option<&Bound<'_, PyAny>>,
    sections: Option<&Bound<'_, PyDict>>,
) -> PyResult<Scene> {
    let SceneSource { mut table, file } = base_scene(scene)?;
    if let Some(sections) = sections {
        for (name, value) in sections.iter() {
            let name: String = name.extract()?;
            if value.is_none() {
                table.remove(&name);
                continue;
            }
            let dict = value.cast::<PyDict>().map_err(|_| {
                PyTypeError::new_err(format!(
                    "section {name}= must be a dict of its keys, e.g. {name}={{...}}, got {}",
                    value
                        .get_type()
                        .name()
                        .map(|n| n.to_string())
                        .unwrap_or_default()
                ))
            })?;
            match table.get_mut(&name) {
                Some(Value::Table(existing)) => merge_dict(existing, &name, dict)?,
                _ => {
                    let mut section = Table::new();
                    merge_dict(&mut section, &name, dict)?;
                    table.insert(name, Value::Table(section));
                }
            }
        }
    }
    let overrides = overrides_arg(set)?;
    vmsoft_run::scene::apply_overrides(&mut table, &overrides)
        .map_err(|e| scene_error(e, file.as_deref()))?;
    Scene::from_table(&table).map_err(|e| scene_error(e, file.as_deref()))
}

/// The fully resolved scene as TOML text, every key explicit; nothing is run.
///
/// This is the text :func:`simulate` stores in the trajectory (attribute
/// ``scene``): running it again reproduces the run exactly.
///
/// Parameters
/// ----------
/// scene : dict, str or os.PathLike, optional
///     A dict nested like the TOML file (``{"system": {"n": 256}, ...}``),
///     TOML text, or the path of a ``.toml`` file. A ``str`` is TOML text if
///     it contains a newline or ``=``, else a path. ``None``: all defaults.
/// set : list of str, optional
///     ``"key.path=value"`` overrides, exactly like ``vmsoft simulate --set``
///     (the value is TOML; bare words are strings). Applied last.
/// **sections : dict
///     Keys merged into a section, e.g. ``run={"steps": 100}``; applied after
///     ``scene`` and before ``set``. A ``None`` value removes a key (its
///     default applies).
///
/// Returns
/// -------
/// str
///
/// Raises
/// ------
/// ValueError
///     for malformed TOML, an unknown section or key, a wrong type or an
///     out-of-range value; the message names the key (e.g. ``dynamics.dt``).
/// OSError
///     if a scene file cannot be read.
#[pyfunction]
#[pyo3(signature = (scene = None, *, set = None, **sections))]
pub fn resolve_scene(
    scene: Option<&Bound<'_, PyAny>>,
    set: Option<&Bound<'_, PyAny>>,
    sections: Option<&Bound<'_, PyDict>>,
) -> PyResult<String> {
    Ok(resolve(scene, set, sections)?.to_toml())
}

/// A commented example scene as TOML text (what ``vmsoft simulate --example
/// KIND`` prints).
///
/// Parameters
/// ----------
/// kind : {"thermal", "active", "minimize"}
///
/// Returns
/// -------
/// str
#[pyfunction]
pub fn example_scene(kind: &str) -> PyResult<String> {
    vmsoft_run::example(kind)
        .map(str::to_string)
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "unknown example {kind:?}: choose thermal, active or minimize"
            ))
        })
}

/// What a :func:`simulate` call did.
///
/// Attributes
/// ----------
/// output : str
///     The trajectory file.
/// steps_taken : int
///     Steps taken by this call (FIRE iterations for ``kind = "minimize"``;
///     0 when resuming a finished run).
/// frames, t1_events : int
///     Frames and T1 events in the trajectory.
/// seconds : float
///     Wall-clock time of the call.
/// cell_steps_per_second : float
///     ``N * steps_taken`` per second of time stepping.
/// topology : dict
///     Cumulative triangulation counters ``{"flips", "substeps", "rebuilds"}``.
/// effective_temperature : float
///     ``T`` (thermal), ``T_eff = T + v0**2 / (2 mu Dr)`` (active), 0 (minimisation).
/// minimize : dict or None
///     For ``kind = "minimize"``: ``{"iterations", "max_force", "energy",
///     "converged"}``.
#[pyclass(name = "RunSummary", module = "vmsoft", frozen)]
pub struct PyRunSummary {
    output: PathBuf,
    summary: RunSummary,
}

/// A minimisation report as a dict.
pub fn minimize_dict<'py>(
    py: Python<'py>,
    m: &vmsoft_dynamics::MinimizeReport,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("iterations", m.iterations)?;
    d.set_item("max_force", m.max_force)?;
    d.set_item("energy", m.energy)?;
    d.set_item("converged", m.converged)?;
    Ok(d)
}

/// Topology counters as a dict.
pub fn topology_dict<'py>(
    py: Python<'py>,
    t: &vmsoft_geometry::TopologyCounters,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("flips", t.flips)?;
    d.set_item("substeps", t.substeps)?;
    d.set_item("rebuilds", t.rebuilds)?;
    Ok(d)
}

#[pymethods]
impl PyRunSummary {
    /// The trajectory file.
    #[getter]
    fn output(&self) -> String {
        self.output.display().to_string()
    }

    /// Steps taken by this call (FIRE iterations for a minimisation).
    #[getter]
    fn steps_taken(&self) -> u64 {
        self.summary.steps_taken
    }

    /// Frames in the trajectory.
    #[getter]
    fn frames(&self) -> usize {
        self.summary.frames
    }

    /// T1 events in the trajectory.
    #[getter]
    fn t1_events(&self) -> usize {
        self.summary.t1_events
    }

    /// Wall-clock seconds of the call.
    #[getter]
    fn seconds(&self) -> f64 {
        self.summary.seconds
    }

    /// Cell-steps per second of time stepping.
    #[getter]
    fn cell_steps_per_second(&self) -> f64 {
        self.summary.cell_steps_per_second
    }

    /// ``{"flips", "substeps", "rebuilds"}``: cumulative triangulation counters.
    #[getter]
    fn topology<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        topology_dict(py, &self.summary.topology)
    }

    /// ``T`` or ``T_eff = T + v0**2 / (2 mu Dr)``.
    #[getter]
    fn effective_temperature(&self) -> f64 {
        self.summary.effective_temperature
    }

    /// ``{"iterations", "max_force", "energy", "converged"}`` for a minimisation, else ``None``.
    #[getter]
    fn minimize<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.summary
            .minimize
            .as_ref()
            .map(|m| minimize_dict(py, m))
            .transpose()
    }

    /// Whether the run had ended before this call (``resume=True`` on a
    /// finished run: nothing was changed).
    #[getter]
    fn already_complete(&self) -> bool {
        self.summary.already_complete
    }

    /// All fields as a dict.
    fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("output", self.output())?;
        d.set_item("steps_taken", self.steps_taken())?;
        d.set_item("frames", self.frames())?;
        d.set_item("t1_events", self.t1_events())?;
        d.set_item("seconds", self.seconds())?;
        d.set_item("cell_steps_per_second", self.cell_steps_per_second())?;
        d.set_item("topology", self.topology(py)?)?;
        d.set_item("effective_temperature", self.effective_temperature())?;
        d.set_item("minimize", self.minimize(py)?)?;
        d.set_item("already_complete", self.already_complete())?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let s = &self.summary;
        let minimize = match &s.minimize {
            Some(m) => format!(
                ", minimize={{iterations={}, max_force={:e}, energy={:?}, converged={}}}",
                m.iterations,
                m.max_force,
                m.energy,
                if m.converged { "True" } else { "False" }
            ),
            None => String::new(),
        };
        format!(
            "RunSummary(output={:?}, steps_taken={}, frames={}, t1_events={}, seconds={:.3}, \
             flips={}, substeps={}, rebuilds={}{minimize})",
            self.output.display().to_string(),
            s.steps_taken,
            s.frames,
            s.t1_events,
            s.seconds,
            s.topology.flips,
            s.topology.substeps,
            s.topology.rebuilds
        )
    }
}

/// Run a scene into an HDF5 trajectory (and its checkpoint ``OUT.ckpt``).
///
/// The scene is assembled from ``scene``, then ``**sections``, then ``set``
/// (see :func:`resolve_scene`), validated, and run exactly like ``vmsoft
/// simulate``: same defaults, same file layout, bit-identical results. The
/// dynamics are overdamped,
///
///     thermal:  dr_i = mu F_i dt + sqrt(2 mu T dt) xi_i,
///     active:   dr_i = (mu F_i + v0 n_i) dt,  n_i = (cos th_i, sin th_i),
///               dth_i = sqrt(2 Dr dt) eta_i,
///
/// with ``F_i = -dE/dr_i`` and ``E = sum_i [ka/2 (A_i - A0)**2 + kp/2 (P_i - P0)**2]``;
/// ``kind = "minimize"`` runs FIRE to ``max_i |F_i| < dynamics.tolerance``.
/// The GIL is released for the whole run.
///
/// Parameters
/// ----------
/// scene : dict, str or os.PathLike, optional
///     A dict nested like the TOML file, TOML text, or a ``.toml`` path (see
///     :func:`resolve_scene`); ``None``: all defaults.
/// out : str or os.PathLike, default "run.h5"
///     The trajectory (layout: ``docs/format.md``; read it with :class:`Trajectory`).
/// set : list of str, optional
///     ``"key.path=value"`` overrides, like the CLI's ``--set``.
/// force : bool, default False
///     Overwrite an existing ``out``.
/// resume : bool, default False
///     Continue ``out`` from its checkpoint (same scene required); the result
///     is identical to an uninterrupted run.
/// threads : int, optional
///     Run on a dedicated pool of this many threads (default: the global
///     pool, all cores). Results are identical for any count.
/// **sections : dict
///     Keys merged into scene sections, e.g. ``run={"steps": 100}``.
///
/// Returns
/// -------
/// RunSummary
///
/// Raises
/// ------
/// ValueError
///     for an invalid scene (the message names the key) or initial state; no
///     file is created.
/// FileExistsError
///     if ``out`` exists and neither ``force`` nor ``resume`` is set.
/// RuntimeError
///     if resuming is impossible or the run blew up (frames written so far
///     are kept).
/// OSError
///     if a file cannot be read or written.
#[pyfunction]
#[pyo3(
    signature = (scene, out = PathBuf::from("run.h5"), *, set = None, force = false, resume = false, threads = None, **sections),
    text_signature = "(scene, out='run.h5', *, set=None, force=False, resume=False, threads=None, **sections)"
)]
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    py: Python<'_>,
    scene: Option<&Bound<'_, PyAny>>,
    out: PathBuf,
    set: Option<&Bound<'_, PyAny>>,
    force: bool,
    resume: bool,
    threads: Option<i64>,
    sections: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyRunSummary> {
    let most = vmsoft_run::MAX_THREADS;
    let threads = threads
        .map(|t| match usize::try_from(t) {
            Ok(t) if (1..=most).contains(&t) => Ok(t),
            _ => Err(PyValueError::new_err(format!(
                "threads must be an integer from 1 to {most}, got {t}"
            ))),
        })
        .transpose()?;
    let scene_file = scene.and_then(|s| s.extract::<PathBuf>().ok());
    if scene_file.is_some_and(|f| vmsoft_io::same_file(&f, &out)) {
        return Err(PyValueError::new_err(format!(
            "{} is also the scene: writing the run would destroy it; choose another out",
            out.display()
        )));
    }
    let scene = resolve(scene, set, sections)?;
    if force && resume {
        return Err(PyValueError::new_err(
            "force=True and resume=True exclude each other",
        ));
    }
    let pool = match threads {
        Some(t) if !(1..=vmsoft_run::MAX_THREADS).contains(&t) => {
            return Err(PyValueError::new_err(format!(
                "threads must be between 1 and {}, got {t}",
                vmsoft_run::MAX_THREADS
            )))
        }
        Some(t) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| {
                    pyo3::exceptions::PyRuntimeError::new_err(format!(
                        "cannot start a pool of {t} threads: {e}"
                    ))
                })?,
        ),
        None => None,
    };
    let output = out.clone();
    let summary = py
        .detach(move || match pool {
            None => {
                // Ctrl-C reaches Python as a signal: check it every few steps.
                let mut keep_going = |_: &vmsoft_run::Progress| {
                    Python::attach(|py| py.check_signals().is_ok())
                };
                let options = RunOptions {
                    output,
                    force,
                    resume,
                    progress: Some(&mut keep_going),
                };
                run_scene(&scene, options)
            }
            Some(pool) => run_on_pool(&pool, move |keep_going| {
                let options = RunOptions {
                    output,
                    force,
                    resume,
                    progress: Some(keep_going),
                };
                run_scene(&scene, options)
            }),
        })
        .map_err(|e| match e {
            vmsoft_run::RunError::Io(vmsoft_io::IoError::Hdf5 { path, message })
                if message.contains("already open") =>
            {
                pyo3::exceptions::PyOSError::new_err(format!(
                    "{path}: {message} (close the vmsoft.Trajectory or h5py.File reading it first)"
                ))
            }
            vmsoft_run::RunError::Io(busy @ vmsoft_io::IoError::Busy { .. }) => {
                pyo3::exceptions::PyOSError::new_err(format!(
                    "{busy} (close the vmsoft.Trajectory or h5py.File reading it first)"
                ))
            }
            vmsoft_run::RunError::Interrupted(step) => pyo3::exceptions::PyKeyboardInterrupt::new_err(
                format!("interrupted at step {step}; a checkpoint was written: call simulate(..., resume=True) to continue"),
            ),
            vmsoft_run::RunError::Stopped(message) => pyo3::exceptions::PyKeyboardInterrupt::new_err(
                message.replace("resume it", "call simulate(..., resume=True)"),
            ),
            e => run_error(e),
        })?;
    if let Some(m) = summary.minimize.filter(|m| !m.converged) {
        // As `vmsoft simulate` exits nonzero; the file holds the state reached.
        PyErr::warn(
            py,
            &py.get_type::<pyo3::exceptions::PyRuntimeWarning>(),
            &std::ffi::CString::new(format!(
                "{}: the minimisation did not converge: after {} iterations the largest \
                 force is {:.3e}; raise run.steps (FIRE can also stall where edges vanish, \
                 most above p0 = 4)",
                out.display(),
                m.iterations,
                m.max_force
            ))
            .expect("no NUL in the message"),
            1,
        )?;
    }
    Ok(PyRunSummary {
        output: out,
        summary,
    })
}

/// Run `run` on a worker of `pool`, so that its parallel passes use that
/// pool, while this thread waits and checks for Ctrl-C: Python handles
/// signals only on its main thread, so a check made on the worker would
/// never see one. `run` gets the progress callback to pass on; it returns
/// false once a signal has arrived, and the run then stops with a
/// checkpoint ([`vmsoft_run::RunError::Interrupted`]).
fn run_on_pool<R: Send + 'static>(
    pool: &rayon::ThreadPool,
    run: impl FnOnce(&mut dyn FnMut(&vmsoft_run::Progress) -> bool) -> R + Send + 'static,
) -> R {
    let interrupted = Arc::new(AtomicBool::new(false));
    let (done, finished) = mpsc::channel();
    let flag = Arc::clone(&interrupted);
    pool.spawn(move || {
        let mut keep_going = |_: &vmsoft_run::Progress| !flag.load(Ordering::Relaxed);
        // A panic comes back to this thread instead of aborting the process.
        let result = panic::catch_unwind(panic::AssertUnwindSafe(|| run(&mut keep_going)));
        let _ = done.send(result);
    });
    loop {
        match finished.recv_timeout(SIGNAL_CHECK) {
            Ok(Ok(result)) => return result,
            Ok(Err(payload)) => panic::resume_unwind(payload),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if Python::attach(|py| py.check_signals()).is_err() {
                    interrupted.store(true, Ordering::Relaxed);
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                unreachable!("the run sends its result before it ends")
            }
        }
    }
}
