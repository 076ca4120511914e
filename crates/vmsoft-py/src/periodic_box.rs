//! `vmsoft.Box`: the rectangular periodic domain.

use std::hash::{Hash, Hasher};

use numpy::PyArray2;
use pyo3::prelude::*;
use vmsoft_geometry::PeriodicBox;

use crate::convert::{geometry_error, points_arg, rows_to_array};

/// A rectangular periodic box ``[0, lx) x [0, ly)`` (a flat torus).
///
/// Exact predicates on a torus need every point and each of its periodic images
/// ``r + (sx lx, sy ly)`` to be exactly representable, so coordinates live on a grid
/// of spacing ``grid = 2**(ceil(log2(max(lx, ly))) - GRID_BITS)`` (``GRID_BITS = 46``).
/// Both sides are rounded ("snapped") to that grid on construction: the longer
/// side changes by less than ``2**-46`` (1.4e-14) relative, the shorter by less
/// than that times the aspect ratio (1.4e-12 at 100:1). :attr:`lx`, :attr:`ly`
/// and :attr:`area` report the snapped values actually used.
///
/// Parameters
/// ----------
/// lx, ly : float
///     Box sides; finite and > 0.
///
/// Raises
/// ------
/// GeometryError
///     (a ``ValueError``) if a side is not finite and positive, or the box is so
///     elongated (beyond about 70,000:1) that snapping would change a side by
///     more than 1e-9 of its length.
#[pyclass(name = "Box", module = "vmsoft", frozen, eq, from_py_object)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PyBox {
    pub(crate) inner: PeriodicBox,
}

#[pymethods]
impl PyBox {
    #[new]
    fn new(lx: f64, ly: f64) -> PyResult<Self> {
        PeriodicBox::new(lx, ly)
            .map(|inner| Self { inner })
            .map_err(geometry_error)
    }

    /// A square box of side ``l`` (``Box(l, l)``).
    #[staticmethod]
    fn square(l: f64) -> PyResult<Self> {
        Self::new(l, l)
    }

    /// Side along x (snapped to the exact grid).
    #[getter]
    fn lx(&self) -> f64 {
        self.inner.lx()
    }

    /// Side along y (snapped to the exact grid).
    #[getter]
    fn ly(&self) -> f64 {
        self.inner.ly()
    }

    /// Box area ``lx * ly`` (of the snapped sides).
    #[getter]
    fn area(&self) -> f64 {
        self.inner.area()
    }

    /// Spacing ``h`` of the exact coordinate grid (a power of two, about ``2**-46 max(lx, ly)``).
    #[getter]
    fn grid(&self) -> f64 {
        self.inner.grid()
    }

    /// Wrap points into the box and onto its grid, as the tessellation does.
    ///
    /// ``x -> x - lx floor(x / lx)`` (likewise for y), then rounded to the grid,
    /// so every result lies in ``[0, lx) x [0, ly)``.
    ///
    /// Parameters
    /// ----------
    /// points : (N, 2) array_like of float
    ///
    /// Returns
    /// -------
    /// (N, 2) numpy.ndarray of float64
    ///
    /// Raises
    /// ------
    /// GeometryError
    ///     for a coordinate that is not finite, or a point more than 2**31 box
    ///     lengths away (as :class:`Tessellation` refuses them).
    fn wrap<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let points = points_arg("points", points)?;
        let b = self.inner;
        for (index, &p) in points.iter().enumerate() {
            b.check_point(index, p).map_err(geometry_error)?;
        }
        let wrapped = py.detach(move || points.iter().map(|&p| b.wrap(p).0).collect());
        rows_to_array(py, wrapped)
    }

    pub(crate) fn __repr__(&self) -> String {
        format!("Box(lx={:?}, ly={:?})", self.inner.lx(), self.inner.ly())
    }

    fn __hash__(&self) -> u64 {
        let mut hasher = std::collections::hash_map::DefaultHasher::new();
        self.inner.lx().to_bits().hash(&mut hasher);
        self.inner.ly().to_bits().hash(&mut hasher);
        hasher.finish()
    }

    fn __getnewargs__(&self) -> (f64, f64) {
        (self.inner.lx(), self.inner.ly())
    }
}

/// A box argument: a :class:`Box`, or a pair ``(lx, ly)`` such as
/// ``Trajectory.box`` returns, built as ``Box(lx, ly)`` (and checked the
/// same way).
#[derive(Debug, Clone, Copy)]
pub struct BoxArg(pub PyBox);

impl<'a, 'py> FromPyObject<'a, 'py> for BoxArg {
    type Error = PyErr;

    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if let Ok(b) = obj.extract::<PyBox>() {
            return Ok(Self(b));
        }
        // Not a string: "ab" would unpack as a pair of characters.
        if !obj.is_instance_of::<pyo3::types::PyString>() {
            if let Ok([lx, ly]) = obj.extract::<Vec<f64>>().as_deref() {
                return PyBox::new(*lx, *ly).map(Self);
            }
        }
        let kind = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default();
        Err(pyo3::exceptions::PyTypeError::new_err(format!(
            "box must be a vmsoft.Box or a pair (lx, ly), got {kind}"
        )))
    }
}
