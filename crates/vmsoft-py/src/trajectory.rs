//! `vmsoft.Trajectory`: reading the HDF5 trajectory of a run.
//!
//! Everything goes through `vmsoft_io::Trajectory`, which checks the layout
//! documented in `docs/format.md`.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::exceptions::{PyFileNotFoundError, PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFrozenSet};
use vmsoft_io::{IoError, Record, Trajectory};

use crate::convert::{io_error, rows_to_array};

/// A vmsoft trajectory (HDF5), as written by :func:`simulate` or ``vmsoft
/// simulate``; layout in ``docs/format.md``.
///
/// Frames ``f = 0 .. F-1`` hold the state at step ``steps[f]`` (counted from
/// the start of the run, equilibration included), time ``times[f] = steps[f] dt``.
/// Positions are wrapped into ``[0, lx) x [0, ly)``; with the image counters
/// ``s_i`` the unwrapped positions are exactly ``r_i + s_i * (lx, ly)``.
/// The T1 log holds every edge flip after equilibration, logged every step.
///
/// Cell indices are those of the initial state. Data are read from the file
/// on each access (nothing is cached). The file stays open until
/// :meth:`close` (or the end of a ``with`` block); metadata stay available
/// after closing.
///
/// Parameters
/// ----------
/// path : str or os.PathLike
///
/// Raises
/// ------
/// FileNotFoundError
///     if ``path`` does not exist.
/// OSError
///     if it is not a readable HDF5 file (e.g. truncated); the message names it.
/// ValueError
///     if it is HDF5 but not a vmsoft trajectory.
#[pyclass(name = "Trajectory", module = "vmsoft", frozen)]
pub struct PyTrajectory {
    path: PathBuf,
    inner: Mutex<Option<Trajectory>>,
    n: usize,
    box_size: [f64; 2],
    scene: String,
    dt: f64,
    effective_temperature: f64,
    vmsoft_version: String,
    minimization: Option<vmsoft_io::MinimizationOutcome>,
    record: Record,
    frames: usize,
    events: usize,
}

fn closed_error(path: &std::path::Path) -> PyErr {
    PyValueError::new_err(format!("{}: the trajectory is closed", path.display()))
}

impl PyTrajectory {
    /// The cells' target areas and perimeters: stored in the file, or, in
    /// a file of an earlier build, drawn again from its scene and seed as
    /// the run drew them (`vmsoft_run::model_of`).
    fn cell_targets(&self, py: Python<'_>) -> PyResult<(Vec<f64>, Vec<f64>)> {
        if let Some(targets) = self.with(py, |t| t.cell_targets())? {
            return Ok((targets.area, targets.perimeter));
        }
        let model = vmsoft_run::Scene::parse_stored(&self.scene)
            .and_then(|scene| vmsoft_run::model_of(&scene))
            .map_err(crate::convert::run_error)?;
        Ok((model.a0, model.p0))
    }

    /// Run `f` on the open trajectory with the GIL released (the lock is
    /// taken and released while detached, so it never waits on the GIL).
    fn with<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&Trajectory) -> Result<T, IoError> + Send,
    ) -> PyResult<T> {
        py.detach(|| {
            let guard = self
                .inner
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match guard.as_ref() {
                Some(t) => f(t).map_err(io_error),
                None => Err(closed_error(&self.path)),
            }
        })
    }

    /// Check a frame index (negative from the end) and make it absolute.
    fn frame_index(&self, frame: isize) -> PyResult<usize> {
        let f = self.frames as isize;
        let k = if frame < 0 { frame + f } else { frame };
        if k < 0 || k >= f {
            return Err(PyIndexError::new_err(format!(
                "frame {frame} out of range: {} has {} frames",
                self.path.display(),
                self.frames
            )));
        }
        Ok(k as usize)
    }

    fn require(&self, recorded: bool, name: &str) -> PyResult<()> {
        if recorded {
            Ok(())
        } else {
            Err(PyValueError::new_err(format!(
                "{}: this trajectory does not record {name} (it records: {})",
                self.path.display(),
                self.record_names().join(", ")
            )))
        }
    }

    fn record_names(&self) -> Vec<&'static str> {
        let r = self.record;
        [
            (r.positions, "positions"),
            (r.positions, "images"),
            (r.polarization, "polarization"),
            (r.energy, "energy"),
            (r.shape_index, "shape_index"),
            (r.t1, "t1"),
        ]
        .into_iter()
        .filter(|(on, _)| *on)
        .map(|(_, name)| name)
        .collect()
    }
}

#[pymethods]
impl PyTrajectory {
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        if !path.exists() {
            return Err(PyFileNotFoundError::new_err(format!(
                "{}: no such file",
                path.display()
            )));
        }
        let opened = {
            let p = path.clone();
            py.detach(move || Trajectory::open(&p))
        }
        .map_err(io_error)?;
        Ok(Self {
            n: opened.n,
            box_size: opened.box_size,
            scene: opened.scene.clone(),
            dt: opened.dt,
            effective_temperature: opened.effective_temperature,
            vmsoft_version: opened.vmsoft_version.clone(),
            minimization: opened.minimization,
            record: opened.record,
            frames: opened.n_frames(),
            events: opened.t1_len(),
            inner: Mutex::new(Some(opened)),
            path,
        })
    }

    /// The file.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }

    /// Number of cells ``N``.
    #[getter]
    fn n(&self) -> usize {
        self.n
    }

    /// Box sides ``(lx, ly)`` (on vmsoft's exact coordinate grid).
    #[getter]
    fn r#box(&self) -> (f64, f64) {
        (self.box_size[0], self.box_size[1])
    }

    /// The resolved scene (TOML text, every key explicit); ``vmsoft.simulate``
    /// on it reproduces the run.
    #[getter]
    fn scene(&self) -> &str {
        &self.scene
    }

    /// Time step ``dt``.
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    /// ``frozenset`` of the recorded quantities, among ``positions``,
    /// ``images``, ``polarization``, ``energy``, ``shape_index`` and ``t1``.
    #[getter]
    fn record<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyFrozenSet>> {
        PyFrozenSet::new(py, self.record_names())
    }

    /// Number of frames ``F`` (as when the file was opened).
    #[getter]
    fn n_frames(&self) -> usize {
        self.frames
    }

    /// Number of T1 events ``E`` in the log (0 if it is not recorded).
    #[getter]
    fn n_t1(&self) -> usize {
        self.events
    }

    fn __len__(&self) -> usize {
        self.frames
    }

    /// ``T`` (thermal), ``T_eff = T + v0**2 / (2 mu Dr)`` (active) or 0 (minimisation).
    #[getter]
    fn effective_temperature(&self) -> f64 {
        self.effective_temperature
    }

    /// Version of vmsoft that wrote the file.
    #[getter]
    fn vmsoft_version(&self) -> &str {
        &self.vmsoft_version
    }

    /// How a minimisation ended: a dict with ``converged`` (bool),
    /// ``max_force`` (the largest force left) and ``iterations``; ``None``
    /// for other runs, an unfinished one, or a file of an earlier build.
    #[getter]
    fn minimization<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(m) = self.minimization else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("converged", m.converged)?;
        d.set_item("max_force", m.max_force)?;
        d.set_item("iterations", m.iterations)?;
        Ok(Some(d))
    }

    /// (F,) int64: step of every frame.
    #[getter]
    fn steps<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let v = self.with(py, |t| t.steps())?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// (F,) float64: time ``step * dt`` of every frame.
    #[getter]
    fn times<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.with(py, |t| t.times())?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// Wrapped positions of one frame.
    ///
    /// Parameters
    /// ----------
    /// frame : int
    ///     Frame index; negative values count from the end.
    ///
    /// Returns
    /// -------
    /// (N, 2) numpy.ndarray of float64
    ///     In ``[0, lx) x [0, ly)``.
    fn positions<'py>(&self, py: Python<'py>, frame: isize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.require(self.record.positions, "positions")?;
        let k = self.frame_index(frame)? as isize;
        let v = self.with(py, |t| t.positions(k))?;
        rows_to_array(py, v)
    }

    /// Periodic image counters ``s_i`` of one frame.
    ///
    /// Parameters
    /// ----------
    /// frame : int
    ///
    /// Returns
    /// -------
    /// (N, 2) numpy.ndarray of int32
    fn images<'py>(&self, py: Python<'py>, frame: isize) -> PyResult<Bound<'py, PyArray2<i32>>> {
        self.require(self.record.positions, "images")?;
        let k = self.frame_index(frame)? as isize;
        let v = self.with(py, |t| t.images(k))?;
        rows_to_array(py, v)
    }

    /// Unwrapped positions of one frame, ``r_i + s_i * (lx, ly)`` (exact
    /// displacements for mean-square displacements).
    ///
    /// Parameters
    /// ----------
    /// frame : int
    ///
    /// Returns
    /// -------
    /// (N, 2) numpy.ndarray of float64
    fn unwrapped<'py>(&self, py: Python<'py>, frame: isize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.require(self.record.positions, "positions")?;
        let k = self.frame_index(frame)? as isize;
        let [lx, ly] = self.box_size;
        let v = self.with(py, |t| {
            let p = t.positions(k)?;
            let s = t.images(k)?;
            Ok(p.iter()
                .zip(&s)
                .map(|(p, s)| [p[0] + s[0] as f64 * lx, p[1] + s[1] as f64 * ly])
                .collect::<Vec<_>>())
        })?;
        rows_to_array(py, v)
    }

    /// (F, N, 2) float64: the wrapped positions of every frame.
    #[getter]
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        self.require(self.record.positions, "positions")?;
        let (f, n) = (self.frames, self.n);
        let flat = self.with(py, |t| {
            let mut flat = Vec::with_capacity(f * n * 2);
            for k in 0..f {
                flat.extend(t.positions(k as isize)?.into_iter().flatten());
            }
            Ok(flat)
        })?;
        let array = Array3::from_shape_vec((f, n, 2), flat).map_err(|e| {
            PyValueError::new_err(format!(
                "{}: frames have the wrong size: {e}",
                self.path.display()
            ))
        })?;
        Ok(array.into_pyarray(py))
    }

    /// (F,) float64: total energy
    /// ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]`` of every frame.
    #[getter]
    fn energy<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.require(self.record.energy, "energy")?;
        let v = self.with(py, |t| t.energies())?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// (N,) float64: each cell's target area ``A0_i`` (bidisperse runs draw
    /// which cells are of the second type from the seed).
    #[getter]
    fn target_area<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (a0, _) = self.cell_targets(py)?;
        Ok(PyArray1::from_vec(py, a0))
    }

    /// (N,) float64: each cell's target perimeter ``P0_i = p0_i sqrt(A0_i)``,
    /// as the energy uses it.
    #[getter]
    fn target_perimeter<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (_, p0) = self.cell_targets(py)?;
        Ok(PyArray1::from_vec(py, p0))
    }

    /// Self-propulsion angles ``theta_i`` of one frame (active runs).
    ///
    /// Parameters
    /// ----------
    /// frame : int
    ///
    /// Returns
    /// -------
    /// (N,) numpy.ndarray of float64
    fn polarization<'py>(
        &self,
        py: Python<'py>,
        frame: isize,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.require(self.record.polarization, "polarization")?;
        let k = self.frame_index(frame)? as isize;
        let v = self.with(py, |t| t.polarization(k))?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// Shape indices ``p_i = P_i / sqrt(<A>)`` of one frame, ``<A> = lx ly / N``.
    ///
    /// Parameters
    /// ----------
    /// frame : int
    ///
    /// Returns
    /// -------
    /// (N,) numpy.ndarray of float64
    fn shape_index<'py>(
        &self,
        py: Python<'py>,
        frame: isize,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.require(self.record.shape_index, "shape_index")?;
        let k = self.frame_index(frame)? as isize;
        let v = self.with(py, |t| t.shape_index(k))?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// The T1 log: a dict of arrays
    ///
    /// * ``"step"``: (E,) int64, the step during which the edge flip happened
    ///   (between the configurations at ``step`` and ``step + 1``);
    /// * ``"time"``: (E,) float64, ``(step + 1) dt``;
    /// * ``"cells"``: (E, 4) int32, ``[i, j, k, l]``: edge ``i-j`` lost,
    ///   ``k-l`` gained (``-1`` pairs for unpaired changes after a rebuild).
    #[getter]
    fn t1<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.require(self.record.t1, "t1")?;
        let table = self.with(py, |t| t.t1())?;
        let d = PyDict::new(py);
        d.set_item("step", PyArray1::from_vec(py, table.step))?;
        d.set_item("time", PyArray1::from_vec(py, table.time))?;
        let cells = Array2::from_shape_vec((table.cells.len(), 4), table.cells.into_flattened())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        d.set_item("cells", cells.into_pyarray(py))?;
        Ok(d)
    }

    /// Close the file (further data access raises ``ValueError``; metadata remain).
    fn close(&self, py: Python<'_>) {
        py.detach(|| {
            self.inner
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .take();
        });
    }

    /// Whether the file has been closed.
    #[getter]
    fn closed(&self) -> bool {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .is_none()
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&self, py: Python<'_>, _args: &Bound<'_, pyo3::types::PyTuple>) -> bool {
        self.close(py);
        false
    }

    fn __repr__(&self) -> String {
        format!(
            "Trajectory({:?}, n={}, frames={}, t1_events={}, box=({:?}, {:?}))",
            self.path.display().to_string(),
            self.n,
            self.frames,
            self.events,
            self.box_size[0],
            self.box_size[1]
        )
    }
}
