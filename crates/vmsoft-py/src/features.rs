//! `vmsoft.features` and `vmsoft.descriptors`: the 34 structure features of
//! the paper's Appendix and the descriptors softness is compared against
//! (`vmsoft_analysis::features`), with `FEATURE_NAMES` and `FEATURE_SET`.

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use vmsoft_analysis::features::{
    descriptors as compute_descriptors, features_of_points, DESCRIPTOR_NAMES, FEATURE_NAMES,
    FEATURE_SET,
};
use vmsoft_analysis::AnalysisError;
use vmsoft_geometry::{PeriodicBox, Tessellation};

use crate::convert::{geometry_error, points_arg, rows_to_array};
use crate::periodic_box::{BoxArg, PyBox};
use crate::tessellation::PyTessellation;

/// An analysis error: geometry failures as `vmsoft.GeometryError`, the rest
/// (too few points...) as `ValueError`.
fn analysis_error(e: AnalysisError) -> PyErr {
    match e {
        AnalysisError::Geometry(g) => geometry_error(g),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// The points and box of a call: `(points, box)`, or a `Tessellation` (its
/// wrapped positions and box) with `box` omitted.
pub(crate) fn system_arg(
    points: &Bound<'_, PyAny>,
    periodic_box: Option<BoxArg>,
) -> PyResult<(Vec<[f64; 2]>, PeriodicBox)> {
    let periodic_box = periodic_box.map(|b| b.0);
    if let Ok(tessellation) = points.cast::<PyTessellation>() {
        let own: PyBox = tessellation.getattr("box")?.extract()?;
        if let Some(b) = periodic_box {
            if b != own {
                return Err(PyValueError::new_err(format!(
                    "box {} differs from the tessellation's box {}: omit box when passing a \
                     Tessellation",
                    b.__repr__(),
                    own.__repr__()
                )));
            }
        }
        let positions = points_arg("positions", &tessellation.getattr("positions")?)?;
        return Ok((positions, own.inner));
    }
    match periodic_box {
        Some(b) => Ok((points_arg("points", points)?, b.inner)),
        None => Err(PyTypeError::new_err(
            "box is required unless points is a vmsoft.Tessellation",
        )),
    }
}

/// The 34 structure features of every cell (paper, Appendix).
///
/// Columns, named by :data:`FEATURE_NAMES` (layout :data:`FEATURE_SET`):
///
/// * 0-23, radial structure functions
///   ``R(i; a) = sum_{j != i} exp(-(d_ij - mu_a)**2 / (2 sigma**2))`` with
///   ``sigma = 0.1`` and ``mu_a = 0.7, 0.8, ..., 3.0``, where ``d_ij`` is the
///   periodic minimum-image distance in units of ``sqrt(<A>)``,
///   ``<A> = lx ly / N`` (the paper's unit for ``A0 = 1``; makes the
///   features density independent). Pairs beyond ``3.85`` are skipped
///   (terms below 2e-16).
/// * 24, the number of Voronoi edges of nonzero length;
/// * 25, the shape index ``p_i = P_i / sqrt(<A>)``;
/// * 26-33, the shape indices of the neighbours across those edges, sorted
///   ascending, the 8 smallest; 0 where a cell has fewer than 8.
///
/// The points are tessellated first (wrapped into the box and rounded to its
/// grid, as :class:`Tessellation` does). Computed with the GIL released;
/// the result does not depend on the number of threads.
///
/// Parameters
/// ----------
/// points : (N, 2) array_like of float, or Tessellation
///     Cell centres (any real coordinates), N >= 2; or a tessellation, whose
///     positions and box are used (then omit ``box``).
/// box : Box or (float, float), optional
///     The periodic domain; required with a points array.
///
/// Returns
/// -------
/// (N, 34) numpy.ndarray of float64
///
/// Raises
/// ------
/// GeometryError
///     (a ``ValueError``) for a non-finite coordinate (naming its index) or
///     coinciding points.
/// ValueError
///     for fewer than 2 points, a wrong array shape, or a ``box`` that
///     differs from a tessellation's.
/// TypeError
///     if ``box`` is missing with a points array.
///
/// Example
/// -------
/// >>> import numpy as np, vmsoft
/// >>> box = vmsoft.Box.square(16.0)
/// >>> points = np.random.default_rng(0).uniform(0.0, 16.0, size=(256, 2))
/// >>> vmsoft.features(points, box).shape
/// (256, 34)
#[pyfunction]
#[pyo3(signature = (points, r#box = None))]
fn features<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    r#box: Option<BoxArg>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (points, b) = system_arg(points, r#box)?;
    let rows = py
        .detach(move || features_of_points(&points, &b))
        .map_err(analysis_error)?;
    rows_to_array(py, rows)
}

/// Local structure descriptors that softness is compared against (paper
/// Sec. III and its Fig. of ``P_R`` against percentiles); not features.
///
/// Keys, each an (N,) float64 array:
///
/// * ``shape_index``: ``p_i = P_i / sqrt(<A>)``;
/// * ``max_neighbour_shape_index``: ``p_hn``, the largest shape index among
///   the neighbours across nonzero-length edges;
/// * ``mean_neighbour_shape_index``: their mean;
/// * ``min_edge_length``: ``l_min``, the shortest Voronoi edge among the
///   cell's own edges and the edges touching its vertices (the ``j-k`` edge
///   of every Delaunay triangle ``(i, j, k)`` around it), zero-length edges
///   included (an ongoing T1). In the box's length unit, not rescaled.
/// * ``inverse_min_edge_length``: ``1 / l_min`` as plotted in the paper
///   (``inf`` where ``l_min = 0``).
///
/// Parameters
/// ----------
/// points : (N, 2) array_like of float, or Tessellation
///     Cell centres, N >= 2; or a tessellation (then omit ``box``).
/// box : Box or (float, float), optional
///     The periodic domain; required with a points array.
///
/// Returns
/// -------
/// dict[str, numpy.ndarray]
///
/// Raises
/// ------
/// GeometryError, ValueError, TypeError
///     as for :func:`features`.
#[pyfunction]
#[pyo3(signature = (points, r#box = None))]
fn descriptors<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    r#box: Option<BoxArg>,
) -> PyResult<Bound<'py, PyDict>> {
    let (points, b) = system_arg(points, r#box)?;
    let d = py
        .detach(move || -> Result<_, AnalysisError> {
            if points.len() < 2 {
                return Err(AnalysisError::InvalidInput(format!(
                    "descriptors need at least 2 points, got {}",
                    points.len()
                )));
            }
            Ok(compute_descriptors(&Tessellation::new(&points, b)?))
        })
        .map_err(analysis_error)?;
    let out = PyDict::new(py);
    for (name, column) in DESCRIPTOR_NAMES.iter().zip(d.columns()) {
        out.set_item(name, PyArray1::from_slice(py, column))?;
    }
    let inverse: Vec<f64> = d.min_edge_length.iter().map(|l| 1.0 / l).collect();
    out.set_item("inverse_min_edge_length", PyArray1::from_vec(py, inverse))?;
    Ok(out)
}

/// Add this module's classes and functions to `vmsoft._vmsoft`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(features, m)?)?;
    m.add_function(wrap_pyfunction!(descriptors, m)?)?;
    m.add("FEATURE_NAMES", PyTuple::new(py, FEATURE_NAMES)?)?;
    m.add("FEATURE_SET", FEATURE_SET)?;
    Ok(())
}
