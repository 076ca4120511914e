//! `vmsoft.VoronoiModel`: Voronoi-model energy and analytic forces.

use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use vmsoft_dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft_geometry::{PeriodicTriangulation, Tessellation};

use crate::convert::{dynamics_error, per_cell_arg, points_arg, rows_to_array, PerCell};
use crate::periodic_box::{BoxArg, PyBox};

/// The Voronoi model of confluent tissue in a periodic :class:`Box`.
///
/// The energy of cells with Voronoi areas ``A_i`` and perimeters ``P_i`` is
///
///     E = sum_i [ ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2 ],
///
/// with target perimeter ``P0_i = p0_i sqrt(A0_i)`` set by the target shape
/// index ``p0_i``. Forces ``F_i = -dE/dr_i`` are analytic (chain rule through
/// the Voronoi vertices), exact up to rounding wherever the tessellation is
/// not degenerate. cellGPU omits the factors 1/2, so its ``KA = KP = 1``
/// corresponds to ``ka = kp = 2`` here.
///
/// Parameters
/// ----------
/// box : Box or (float, float)
///     The periodic domain.
/// p0 : float or (N,) array_like of float, default 3.75
///     Target shape index ``p0_i`` (>= 0); ``P0_i = p0_i sqrt(A0_i)``.
/// a0 : float or (N,) array_like of float, default 1.0
///     Target area ``A0_i`` (>= 0).
/// ka, kp : float, default 1.0
///     Area and perimeter stiffness (>= 0), the same for every cell.
///
/// With scalar ``p0`` and ``a0`` the model applies to any number of points;
/// if either is an array its length fixes ``N`` (:attr:`n_cells`) and calls
/// with a different number of points raise ``ValueError``.
///
/// Raises
/// ------
/// ValueError
///     for a negative or non-finite parameter, ``a0``/``p0`` arrays of
///     different lengths, or an array ``ka`` or ``kp``.
#[pyclass(name = "VoronoiModel", module = "vmsoft", frozen)]
pub struct PyVoronoiModel {
    pub(crate) periodic_box: PyBox,
    p0: PerCell,
    a0: PerCell,
    ka: f64,
    kp: f64,
    /// The Rust model, when per-cell parameters fix the number of cells.
    fixed: Option<VoronoiModel>,
}

impl PyVoronoiModel {
    /// The Rust model for `n` cells (per-cell target perimeters
    /// `P0_i = p0_i sqrt(A0_i)`); `ValueError` if per-cell parameters fix another `N`.
    pub(crate) fn model_for(&self, n: usize) -> PyResult<VoronoiModel> {
        if let Some(model) = &self.fixed {
            if model.n_cells() != n {
                return Err(PyValueError::new_err(format!(
                    "the model has {} cells (fixed by per-cell a0/p0) but {n} points were given",
                    model.n_cells()
                )));
            }
            return Ok(model.clone());
        }
        build_model(n, &self.a0, &self.p0, self.ka, self.kp)
    }

    /// Points and the model for them.
    fn prepare(&self, points: &Bound<'_, PyAny>) -> PyResult<(Vec<[f64; 2]>, VoronoiModel)> {
        let points = points_arg("points", points)?;
        let model = self.model_for(points.len())?;
        Ok((points, model))
    }

    /// Energy and forces with the GIL released.
    fn compute(&self, py: Python<'_>, points: &Bound<'_, PyAny>) -> PyResult<(f64, Vec<[f64; 2]>)> {
        let (points, model) = self.prepare(points)?;
        let b = self.periodic_box.inner;
        py.detach(move || {
            let mut tri = PeriodicTriangulation::new(&points, b)?;
            let mut forces = vec![[0.0; 2]; points.len()];
            let energy = model.compute(&mut tri, &mut ForceWorkspace::default(), &mut forces)?;
            Ok((energy, forces))
        })
        .map_err(dynamics_error)
    }
}

/// `VoronoiModel` for `n` cells with `P0_i = p0_i sqrt(A0_i)`, after checking the shape indices.
fn build_model(n: usize, a0: &PerCell, p0: &PerCell, ka: f64, kp: f64) -> PyResult<VoronoiModel> {
    let mut areas = Vec::with_capacity(n);
    let mut perimeters = Vec::with_capacity(n);
    for i in 0..n {
        let (a, p) = (a0.get(i), p0.get(i));
        if !(p.is_finite() && p >= 0.0) {
            let at = if p0.len().is_some() {
                format!("[{i}]")
            } else {
                String::new()
            };
            return Err(PyValueError::new_err(format!(
                "invalid parameter: p0{at} (target shape index) must be finite and >= 0, got {p}"
            )));
        }
        areas.push(a);
        perimeters.push(p * a.max(0.0).sqrt());
    }
    VoronoiModel::new(ka, kp, areas, perimeters).map_err(dynamics_error)
}

/// A stiffness: one number for every cell (1 when not given). An array is
/// refused by name, rather than by NumPy's message about 0-d arrays.
fn stiffness_arg(name: &str, obj: Option<&Bound<'_, PyAny>>) -> PyResult<f64> {
    match obj.map(|obj| per_cell_arg(name, obj)).transpose()? {
        None => Ok(1.0),
        Some(PerCell::Scalar(k)) => Ok(k),
        Some(PerCell::Array(_)) => Err(PyValueError::new_err(format!(
            "{name} must be a single number: the stiffnesses are the same for every cell \
             (p0 and a0 may be per cell)"
        ))),
    }
}

#[pymethods]
impl PyVoronoiModel {
    #[new]
    #[pyo3(
        signature = (r#box, p0 = None, a0 = None, ka = None, kp = None),
        text_signature = "(box, p0=3.75, a0=1.0, ka=1.0, kp=1.0)"
    )]
    pub(crate) fn new(
        r#box: BoxArg,
        p0: Option<&Bound<'_, PyAny>>,
        a0: Option<&Bound<'_, PyAny>>,
        ka: Option<&Bound<'_, PyAny>>,
        kp: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let ka = stiffness_arg("ka", ka)?;
        let kp = stiffness_arg("kp", kp)?;
        let p0 = match p0 {
            Some(obj) => per_cell_arg("p0", obj)?,
            None => PerCell::Scalar(3.75),
        };
        let a0 = match a0 {
            Some(obj) => per_cell_arg("a0", obj)?,
            None => PerCell::Scalar(1.0),
        };
        let n = match (a0.len(), p0.len()) {
            (Some(na), Some(np)) if na != np => {
                return Err(PyValueError::new_err(format!(
                    "invalid parameter: a0 has {na} entries but p0 has {np}"
                )))
            }
            (Some(n), _) | (None, Some(n)) => Some(n),
            (None, None) => None,
        };
        // Validate now (for scalars on one representative cell).
        let model = build_model(n.unwrap_or(1), &a0, &p0, ka, kp)?;
        Ok(Self {
            periodic_box: r#box.0,
            p0,
            a0,
            ka,
            kp,
            fixed: n.map(|_| model),
        })
    }

    /// The periodic box.
    #[getter]
    fn r#box(&self) -> PyBox {
        self.periodic_box
    }

    /// Target shape index ``p0`` (float, or a copy of the (N,) array).
    #[getter]
    fn p0(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.p0.to_object(py)
    }

    /// Target area ``A0`` (float, or a copy of the (N,) array).
    #[getter]
    fn a0(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        self.a0.to_object(py)
    }

    /// Area stiffness ``ka``.
    #[getter]
    fn ka(&self) -> f64 {
        self.ka
    }

    /// Perimeter stiffness ``kp``.
    #[getter]
    fn kp(&self) -> f64 {
        self.kp
    }

    /// Number of cells fixed by per-cell parameters, or ``None`` if the model
    /// adapts to any number of points.
    #[getter]
    fn n_cells(&self) -> Option<usize> {
        self.fixed.as_ref().map(VoronoiModel::n_cells)
    }

    /// Energy ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]`` of
    /// the Voronoi tessellation of ``points``.
    ///
    /// Parameters
    /// ----------
    /// points : (N, 2) array_like of float
    ///
    /// Returns
    /// -------
    /// float
    fn energy(&self, py: Python<'_>, points: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (points, model) = self.prepare(points)?;
        let b = self.periodic_box.inner;
        py.detach(move || {
            Tessellation::new(&points, b).map(|t| model.energy_of(t.areas(), t.perimeters()))
        })
        .map_err(crate::convert::geometry_error)
    }

    /// Forces ``F_i = -dE/dr_i`` on every point (analytic).
    ///
    /// ``sum_i F_i = 0`` to rounding (translation invariance).
    ///
    /// Parameters
    /// ----------
    /// points : (N, 2) array_like of float
    ///
    /// Returns
    /// -------
    /// (N, 2) numpy.ndarray of float64
    fn forces<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (_, forces) = self.compute(py, points)?;
        rows_to_array(py, forces)
    }

    /// Energy and forces from one tessellation: ``(E, F)`` as returned by
    /// :meth:`energy` and :meth:`forces`.
    ///
    /// Parameters
    /// ----------
    /// points : (N, 2) array_like of float
    ///
    /// Returns
    /// -------
    /// tuple of (float, (N, 2) numpy.ndarray of float64)
    fn energy_and_forces<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
        let (energy, forces) = self.compute(py, points)?;
        Ok((energy, rows_to_array(py, forces)?))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let show = |p: &PerCell| -> PyResult<String> {
            match p {
                PerCell::Scalar(x) => Ok(format!("{x:?}")),
                PerCell::Array(_) => Ok(p.to_object(py)?.bind(py).repr()?.to_string()),
            }
        };
        Ok(format!(
            "VoronoiModel({}, p0={}, a0={}, ka={:?}, kp={:?})",
            self.periodic_box.__repr__(),
            show(&self.p0)?,
            show(&self.a0)?,
            self.ka,
            self.kp
        ))
    }

    #[allow(clippy::type_complexity)]
    fn __getnewargs__(&self, py: Python<'_>) -> PyResult<(PyBox, Py<PyAny>, Py<PyAny>, f64, f64)> {
        Ok((
            self.periodic_box,
            self.p0.to_object(py)?,
            self.a0.to_object(py)?,
            self.ka,
            self.kp,
        ))
    }
}
