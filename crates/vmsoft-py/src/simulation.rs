//! `vmsoft.Simulation`: step a Voronoi-model system from Python.

use std::time::{Duration, Instant};

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vmsoft_dynamics::{DynamicsError, Integrator, Motion, Simulation};
use vmsoft_geometry::NO_CELL;

use crate::convert::{dynamics_error, points_arg, rows_to_array};
use crate::model::PyVoronoiModel;
use crate::periodic_box::{BoxArg, PyBox};
use crate::run::{minimize_dict, topology_dict};

/// How often a long `step(n)` looks for Ctrl-C.
pub(crate) const SIGNAL_CHECK: Duration = Duration::from_millis(100);

/// FIRE iterations per batch of [`PySimulation::minimize`] between checks
/// of the signal-check clock.
const MINIMIZE_BATCH: u64 = 16;

/// An overdamped Voronoi-model system, stepped in place.
///
/// Equations of motion, with forces ``F_i = -dE/dr_i`` of the
/// :class:`VoronoiModel` energy ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]``:
///
/// * ``kind="thermal"``: ``dr_i = mu F_i dt + sqrt(2 mu T dt) xi_i`` with
///   Gaussian ``xi_i``; ``integrator="lm"`` (Leimkuhler-Matthews) uses
///   ``(xi_n + xi_{n+1}) / 2`` instead of ``xi_n``, second order for
///   configurational averages at the same cost;
/// * ``kind="active"``: ``dr_i = (mu F_i + v0 n_i) dt [+ sqrt(2 mu T dt) xi_i]``,
///   ``n_i = (cos th_i, sin th_i)``, ``dth_i = sqrt(2 Dr dt) eta_i``;
///   effective temperature ``T_eff = T + v0**2 / (2 mu Dr)``.
///
/// Every random number is keyed by ``(seed, step, cell)``: results depend
/// only on the seed, not on the thread count. Cell indices are those of
/// ``points`` throughout. Each Delaunay edge flip is logged as a T1 event
/// (see :meth:`take_t1_events`).
///
/// :meth:`step` and :meth:`minimize` release the GIL, so other Python
/// threads run meanwhile; the ``Simulation`` itself is busy until they
/// return, and any use of it from another thread in that time raises
/// ``RuntimeError: Already borrowed`` (run one simulation per thread).
///
/// Parameters
/// ----------
/// points : (N, 2) array_like of float
///     Initial positions (wrapped into the box; the image counters start
///     from the wrapping, so unwrapped positions continue ``points``).
/// box : Box or (float, float)
/// model : VoronoiModel, optional
///     Default ``VoronoiModel(box)`` (``p0 = 3.75``, ``a0 = ka = kp = 1``).
///     Its box must be ``box``.
/// kind : {"thermal", "active"}, default "thermal"
/// temperature : float, optional
///     ``T >= 0``; default 0.002 (thermal), 0 (active).
/// v0 : float, optional
///     Self-propulsion speed (active only); default 0.1.
/// dr : float, optional
///     Rotational diffusion ``Dr > 0`` (active only); default 1.0.
/// mu : float, default 1.0
///     Mobility.
/// dt : float, default 0.01
///     Time step.
/// integrator : {"euler", "lm"}, optional
///     Thermal integrator (thermal only); default "euler" (Euler-Maruyama).
/// seed : int, default 0
/// log_t1 : bool, default True
///     Log T1 events (they accumulate until :meth:`take_t1_events`).
///
/// Raises
/// ------
/// ValueError
///     for a bad parameter, a parameter that does not apply to ``kind``, or
///     a model of another box or cell count.
/// GeometryError
///     for non-finite or coinciding points.
#[pyclass(name = "Simulation", module = "vmsoft")]
pub struct PySimulation {
    inner: Simulation,
    periodic_box: PyBox,
    model: Py<PyVoronoiModel>,
    log_t1: bool,
}

/// Why `step(n)` stopped early.
enum StepStop {
    Dynamics(DynamicsError),
    Signal(PyErr),
}

/// Runs `batch` until it reports that it is done, checking for Ctrl-C (and
/// other signals) between batches every [`SIGNAL_CHECK`]. Called without
/// the GIL (inside `py.detach`): it takes the GIL only for those checks.
fn in_batches(mut batch: impl FnMut() -> Result<bool, DynamicsError>) -> Result<(), StepStop> {
    let mut last_check = Instant::now();
    while !batch().map_err(StepStop::Dynamics)? {
        if last_check.elapsed() >= SIGNAL_CHECK {
            last_check = Instant::now();
            Python::attach(|py| py.check_signals()).map_err(StepStop::Signal)?;
        }
    }
    Ok(())
}

fn kind_name(motion: &Motion) -> &'static str {
    match motion {
        Motion::Thermal { .. } => "thermal",
        Motion::Active { .. } => "active",
    }
}

#[pymethods]
impl PySimulation {
    #[new]
    #[pyo3(signature = (
        points, r#box, model = None, *, kind = "thermal", temperature = None, v0 = None,
        dr = None, mu = 1.0, dt = 0.01, integrator = None, seed = 0, log_t1 = true
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        r#box: BoxArg,
        model: Option<Bound<'_, PyVoronoiModel>>,
        kind: &str,
        temperature: Option<f64>,
        v0: Option<f64>,
        dr: Option<f64>,
        mu: f64,
        dt: f64,
        integrator: Option<&str>,
        seed: i128,
        log_t1: bool,
    ) -> PyResult<Self> {
        let r#box = r#box.0;
        let seed = crate::convert::non_negative("seed", seed)?;
        let not_for = |name: &str| {
            PyValueError::new_err(format!(
                "{name} does not apply to kind={kind:?} (only to kind=\"active\")"
            ))
        };
        let motion = match kind {
            "thermal" => {
                if v0.is_some() {
                    return Err(not_for("v0"));
                }
                if dr.is_some() {
                    return Err(not_for("dr"));
                }
                let integrator = match integrator.unwrap_or("euler") {
                    "euler" | "em" => Integrator::EulerMaruyama,
                    "lm" | "leimkuhler-matthews" => Integrator::LeimkuhlerMatthews,
                    other => {
                        return Err(PyValueError::new_err(format!(
                            "integrator must be \"euler\" or \"lm\", got {other:?}"
                        )))
                    }
                };
                Motion::Thermal {
                    temperature: temperature.unwrap_or(0.002),
                    integrator,
                }
            }
            "active" => {
                if integrator.is_some() {
                    return Err(PyValueError::new_err(
                        "integrator does not apply to kind=\"active\" (only to kind=\"thermal\")",
                    ));
                }
                Motion::Active {
                    v0: v0.unwrap_or(0.1),
                    dr: dr.unwrap_or(1.0),
                    temperature: temperature.unwrap_or(0.0),
                }
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "kind must be \"thermal\" or \"active\", got {other:?} \
                     (minimise with Simulation.minimize)"
                )))
            }
        };
        let dynamics = vmsoft_dynamics::Dynamics {
            motion,
            mu,
            dt,
            seed,
        };
        let points = points_arg("points", points)?;
        let model = match model {
            Some(m) => m.unbind(),
            None => Py::new(
                py,
                PyVoronoiModel::new(BoxArg(r#box), None, None, None, None)?,
            )?,
        };
        let py_model = model.get();
        if py_model.periodic_box != r#box {
            return Err(PyValueError::new_err(format!(
                "the model's box {} differs from the simulation's {}",
                py_model.periodic_box.__repr__(),
                r#box.__repr__()
            )));
        }
        let rust_model = py_model.model_for(points.len())?;
        let b = r#box.inner;
        let mut inner = py
            .detach(move || Simulation::new(&points, b, &rust_model, dynamics))
            .map_err(dynamics_error)?;
        inner.set_t1_logging(log_t1);
        Ok(Self {
            inner,
            periodic_box: r#box,
            model,
            log_t1,
        })
    }

    /// Advance ``n`` time steps (the GIL is released; Ctrl-C stops between steps).
    ///
    /// Parameters
    /// ----------
    /// n : int, default 1
    ///
    /// Raises
    /// ------
    /// RuntimeError
    ///     if the run blew up (non-finite forces, a step longer than a cell);
    ///     the system stays at the last good step.
    #[pyo3(signature = (n = 1))]
    fn step(&mut self, py: Python<'_>, n: i64) -> PyResult<()> {
        let n = crate::convert::non_negative("n", n)?;
        let sim = &mut self.inner;
        // The steps run on a worker of the pool (`Simulation::advance`), in
        // chunks that grow while they take well under the signal-check
        // interval; the signals are checked here, between chunks, because
        // Python handles them only on its main thread.
        let result = py.detach(move || {
            let mut last_check = Instant::now();
            let (mut done, mut chunk) = (0, 1);
            while done < n {
                let steps = chunk.min(n - done);
                let started = Instant::now();
                sim.advance(steps).map_err(StepStop::Dynamics)?;
                done += steps;
                if started.elapsed() < SIGNAL_CHECK / 4 {
                    chunk *= 2;
                }
                if last_check.elapsed() >= SIGNAL_CHECK {
                    last_check = Instant::now();
                    Python::attach(|py| py.check_signals()).map_err(StepStop::Signal)?;
                }
            }
            Ok(())
        });
        match result {
            Ok(()) => Ok(()),
            Err(StepStop::Dynamics(e)) => Err(dynamics_error(e)),
            Err(StepStop::Signal(e)) => Err(e),
        }
    }

    /// Steepest descent with a backtracking step until the largest drift
    /// ``mu |F| dt`` of one time step is below ``target_drift``, as
    /// ``vmsoft simulate`` relaxes a random start before any dynamics or
    /// minimisation (uniform random points hold slivers whose forces make the
    /// first steps blow up, and can stall FIRE far from a minimum). The
    /// energy decreases at every accepted move. The GIL is released.
    ///
    /// The descent's moves advance :attr:`step_count` and :attr:`time` (and
    /// T1 events are logged with those steps), as :meth:`minimize` does; call
    /// :meth:`restart_clock` afterwards to count the dynamics from 0.
    ///
    /// Parameters
    /// ----------
    /// target_drift : float, optional
    ///     Default: a tenth of the mean cell spacing ``sqrt(area / n)``, the
    ///     simulator's.
    /// max_iterations : int, default 20000
    ///
    /// Returns
    /// -------
    /// float
    ///     The largest drift left (it can stay above the target where edges
    ///     vanish: the energy has kinks there).
    ///
    /// Raises
    /// ------
    /// KeyboardInterrupt
    ///     on Ctrl-C, leaving the system where the descent had brought it.
    #[pyo3(signature = (target_drift = None, max_iterations = vmsoft_dynamics::RANDOM_START_RELAX_BUDGET as i64))]
    fn relax(
        &mut self,
        py: Python<'_>,
        target_drift: Option<f64>,
        max_iterations: i64,
    ) -> PyResult<f64> {
        let max_iterations = crate::convert::non_negative("max_iterations", max_iterations)?;
        let sim = &mut self.inner;
        let target = target_drift.unwrap_or_else(|| sim.random_start_target_drift());
        let result = py.detach(move || {
            let mut relaxation = sim.start_relaxation(target).map_err(StepStop::Dynamics)?;
            in_batches(|| {
                sim.continue_relaxation(&mut relaxation, max_iterations, MINIMIZE_BATCH)
            })?;
            Ok(sim.largest_drift())
        });
        match result {
            Ok(drift) => Ok(drift),
            Err(StepStop::Dynamics(e)) => Err(dynamics_error(e)),
            Err(StepStop::Signal(e)) => Err(e),
        }
    }

    /// FIRE energy minimisation (Bitzek et al., PRL 97, 170201, 2006) until
    /// ``max_i |F_i| < tolerance``; the energy never increases (a trial move
    /// that raises it is undone and the FIRE step halved). The GIL is released.
    /// From uniform random points call :meth:`relax` first, as ``vmsoft
    /// simulate`` does: FIRE alone stalled there in 2 of 16 random sets of
    /// 256 cells (E/N near 0.7, forces of hundreds).
    ///
    /// Every trial move, and every undone one, advances :attr:`step_count`
    /// (and T1 events are logged with those steps); call :meth:`restart_clock`
    /// afterwards to count the dynamics from 0.
    ///
    /// Parameters
    /// ----------
    /// tolerance : float, default 1e-10
    /// max_iterations : int, default 100000
    ///
    /// Returns
    /// -------
    /// dict
    ///     ``{"iterations": int, "max_force": float, "energy": float, "converged": bool}``.
    ///
    /// Raises
    /// ------
    /// KeyboardInterrupt
    ///     on Ctrl-C, leaving the system where FIRE had brought it.
    #[pyo3(signature = (tolerance = 1e-10, max_iterations = 100_000))]
    fn minimize<'py>(
        &mut self,
        py: Python<'py>,
        tolerance: f64,
        max_iterations: i64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let max_iterations = crate::convert::non_negative("max_iterations", max_iterations)?;
        let sim = &mut self.inner;
        // In batches, as `step`: the signals are checked between them. A
        // Ctrl-C leaves the system where FIRE had brought it.
        let result = py.detach(move || {
            let mut fire = sim.start_fire(tolerance).map_err(StepStop::Dynamics)?;
            in_batches(|| sim.continue_fire(&mut fire, max_iterations, MINIMIZE_BATCH))?;
            Ok(sim.fire_report(&fire))
        });
        match result {
            Ok(report) => minimize_dict(py, &report),
            Err(StepStop::Dynamics(e)) => Err(dynamics_error(e)),
            Err(StepStop::Signal(e)) => Err(e),
        }
    }

    /// The T1 events logged since the last call, as an (E, 5) int64 array of
    /// rows ``[step, i, j, k, l]``: during step ``step`` (between the
    /// configurations at ``step`` and ``step + 1``) edge ``i-j`` was lost and
    /// ``k-l`` gained; ``-1`` pairs mark unpaired changes after a rare full rebuild.
    ///
    /// Returns
    /// -------
    /// (E, 5) numpy.ndarray of int64
    fn take_t1_events<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let cell = |c: u32| if c == NO_CELL { -1 } else { i64::from(c) };
        let rows: Vec<[i64; 5]> = self
            .inner
            .take_t1_events()
            .into_iter()
            .map(|e| {
                [
                    e.step as i64,
                    cell(e.lost[0]),
                    cell(e.lost[1]),
                    cell(e.gained[0]),
                    cell(e.gained[1]),
                ]
            })
            .collect();
        rows_to_array(py, rows)
    }

    /// Reset the step counter and clock to 0 and drop pending T1 events
    /// (e.g. after an equilibration or a minimisation).
    fn restart_clock(&mut self) {
        self.inner.restart_clock();
    }

    /// Whether T1 events are logged.
    #[getter]
    fn log_t1(&self) -> bool {
        self.log_t1
    }

    #[setter]
    fn set_log_t1(&mut self, on: bool) {
        self.inner.set_t1_logging(on);
        self.log_t1 = on;
    }

    /// Share the Brownian path with a run ``noise_refinement`` times finer
    /// (same seed, ``dt / noise_refinement``): each step's noise is the
    /// normalised sum of the draws that run makes over the same interval.
    /// Runs at several ``dt`` coupled to the finest one measure time-step
    /// errors with far less statistical noise (docs/benchmarks.md, section
    /// 3). Each run alone is still an ordinary run. Default 1.
    #[getter]
    fn noise_refinement(&self) -> u32 {
        self.inner.noise_refinement()
    }

    #[setter]
    fn set_noise_refinement(&mut self, refinement: i64) -> PyResult<()> {
        let refinement = u32::try_from(refinement).map_err(|_| {
            PyValueError::new_err(format!(
                "noise_refinement must be an integer from 1 to {}, got {refinement}",
                u32::MAX
            ))
        })?;
        self.inner
            .set_noise_refinement(refinement)
            .map_err(dynamics_error)
    }

    /// (N, 2) float64: positions wrapped into ``[0, lx) x [0, ly)``.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_array(py, self.inner.positions())
    }

    /// (N, 2) float64: unwrapped positions ``r_i + s_i * (lx, ly)`` (exact
    /// displacements for mean-square displacements).
    #[getter]
    fn unwrapped_positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_array(py, self.inner.unwrapped_positions())
    }

    /// (N, 2) int32: periodic image counters ``s_i``.
    #[getter]
    fn images<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i32>>> {
        rows_to_array(py, self.inner.images())
    }

    /// (N,) float64: self-propulsion angles ``th_i`` (``kind="active"`` only;
    /// ``ValueError`` otherwise).
    #[getter]
    fn angles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        if !matches!(self.inner.dynamics().motion, Motion::Active { .. }) {
            return Err(PyValueError::new_err(
                "angles exist only for kind=\"active\"",
            ));
        }
        Ok(PyArray1::from_vec(py, self.inner.angles()))
    }

    /// (N, 2) float64: forces ``F_i = -dE/dr_i`` at the current configuration.
    #[getter]
    fn forces<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_array(py, self.inner.forces())
    }

    /// Energy ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]``.
    #[getter]
    fn energy(&self) -> f64 {
        self.inner.energy()
    }

    /// (N,) float64: cell areas ``A_i``.
    #[getter]
    fn areas<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.areas())
    }

    /// (N,) float64: shape indices ``p_i = P_i / sqrt(<A>)``, ``<A> = lx ly / N``.
    #[getter]
    fn shape_indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.shape_indices())
    }

    /// Steps taken.
    #[getter]
    fn step_count(&self) -> u64 {
        self.inner.step_count()
    }

    /// Simulated time ``step_count * dt``.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// Number of cells ``N``.
    #[getter]
    fn n_cells(&self) -> usize {
        self.inner.n_cells()
    }

    fn __len__(&self) -> usize {
        self.inner.n_cells()
    }

    /// The periodic box.
    #[getter]
    fn r#box(&self) -> PyBox {
        self.periodic_box
    }

    /// The :class:`VoronoiModel`.
    #[getter]
    fn model(&self, py: Python<'_>) -> Py<PyVoronoiModel> {
        self.model.clone_ref(py)
    }

    /// ``"thermal"`` or ``"active"``.
    #[getter]
    fn kind(&self) -> &'static str {
        kind_name(&self.inner.dynamics().motion)
    }

    /// Temperature ``T``.
    #[getter]
    fn temperature(&self) -> f64 {
        match self.inner.dynamics().motion {
            Motion::Thermal { temperature, .. } | Motion::Active { temperature, .. } => temperature,
        }
    }

    /// Self-propulsion speed ``v0`` (``None`` for thermal motion).
    #[getter]
    fn v0(&self) -> Option<f64> {
        match self.inner.dynamics().motion {
            Motion::Active { v0, .. } => Some(v0),
            Motion::Thermal { .. } => None,
        }
    }

    /// Rotational diffusion ``Dr`` (``None`` for thermal motion).
    #[getter]
    fn dr(&self) -> Option<f64> {
        match self.inner.dynamics().motion {
            Motion::Active { dr, .. } => Some(dr),
            Motion::Thermal { .. } => None,
        }
    }

    /// ``"euler"`` or ``"lm"`` (``None`` for active motion).
    #[getter]
    fn integrator(&self) -> Option<&'static str> {
        match self.inner.dynamics().motion {
            Motion::Thermal {
                integrator: Integrator::EulerMaruyama,
                ..
            } => Some("euler"),
            Motion::Thermal {
                integrator: Integrator::LeimkuhlerMatthews,
                ..
            } => Some("lm"),
            Motion::Active { .. } => None,
        }
    }

    /// Mobility ``mu``.
    #[getter]
    fn mu(&self) -> f64 {
        self.inner.dynamics().mu
    }

    /// Time step ``dt``.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dynamics().dt
    }

    /// Seed of every random number.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.dynamics().seed
    }

    /// ``T`` (thermal) or ``T_eff = T + v0**2 / (2 mu Dr)`` (active).
    #[getter]
    fn effective_temperature(&self) -> f64 {
        self.inner.dynamics().effective_temperature()
    }

    /// ``{"flips", "substeps", "rebuilds"}``: cumulative triangulation counters.
    #[getter]
    fn topology<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        topology_dict(py, &self.inner.topology_counters())
    }

    fn __repr__(&self) -> String {
        format!(
            "Simulation(<{} cells>, kind={:?}, step={}, box={})",
            self.inner.n_cells(),
            self.kind(),
            self.inner.step_count(),
            self.periodic_box.__repr__()
        )
    }
}
