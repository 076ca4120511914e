//! `vmsoft.Tessellation`: the exact periodic Voronoi tessellation of a point set.

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use vmsoft_geometry::Tessellation;

use crate::convert::{geometry_error, index_rows_to_array, points_arg, rows_to_array};
use crate::periodic_box::{BoxArg, PyBox};

/// The exact Voronoi tessellation of ``N`` points in a periodic :class:`Box`.
///
/// The points are wrapped into the box and rounded to its exact grid, then
/// triangulated with exact predicates (cocircular ties, e.g. on lattices, are
/// broken symbolically) into the unique periodic Delaunay triangulation with
/// ``2N`` triangles and ``3N`` edges. Cell ``i`` is the polygon of circumcentres
/// ``h_1 .. h_k`` of the triangles around point ``i``, counter-clockwise, with
///
/// * area ``A_i = 1/2 sum_s h_s x h_{s+1}``,
/// * perimeter ``P_i = sum_s |h_{s+1} - h_s|``,
///
/// both computed relative to the cell centre, so ``sum_i A_i = lx ly`` to
/// rounding. Cell order is the caller's point order throughout.
///
/// Parameters
/// ----------
/// points : (N, 2) array_like of float
///     Any real coordinates (wrapped into the box); N >= 1.
/// box : Box or (float, float)
///     The periodic domain.
///
/// Raises
/// ------
/// GeometryError
///     (a ``ValueError``) for no points, a non-finite coordinate, or two points
///     that coincide on the torus after wrapping and rounding.
/// ValueError
///     if ``points`` does not have shape (N, 2).
#[pyclass(name = "Tessellation", module = "vmsoft", frozen)]
pub struct PyTessellation {
    inner: Tessellation,
    periodic_box: PyBox,
    pairs: Vec<[u32; 2]>,
    edge_lengths: Vec<f64>,
}

impl PyTessellation {
    /// Build from owned points with the GIL released.
    pub fn build(py: Python<'_>, points: Vec<[f64; 2]>, periodic_box: PyBox) -> PyResult<Self> {
        let b = periodic_box.inner;
        let (inner, pairs, edge_lengths) = py
            .detach(move || {
                Tessellation::new(&points, b).map(|t| {
                    let (pairs, lengths) = t.neighbor_pairs();
                    (t, pairs, lengths)
                })
            })
            .map_err(geometry_error)?;
        Ok(Self {
            inner,
            periodic_box,
            pairs,
            edge_lengths,
        })
    }

    fn n(&self) -> usize {
        self.inner.areas().len()
    }
}

#[pymethods]
impl PyTessellation {
    #[new]
    #[pyo3(signature = (points, r#box))]
    fn new(py: Python<'_>, points: &Bound<'_, PyAny>, r#box: BoxArg) -> PyResult<Self> {
        let points = points_arg("points", points)?;
        Self::build(py, points, r#box.0)
    }

    /// The periodic box.
    #[getter]
    fn r#box(&self) -> PyBox {
        self.periodic_box
    }

    /// Number of cells ``N``.
    #[getter]
    fn n_cells(&self) -> usize {
        self.n()
    }

    fn __len__(&self) -> usize {
        self.n()
    }

    /// (N, 2) float64: the points as used, wrapped into ``[0, lx) x [0, ly)``
    /// and rounded to the box grid.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_array(py, self.inner.triangulation().positions().to_vec())
    }

    /// (N,) float64: cell areas ``A_i = 1/2 sum_s h_s x h_{s+1}``.
    #[getter]
    fn areas<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.areas())
    }

    /// (N,) float64: cell perimeters ``P_i = sum_s |h_{s+1} - h_s|``.
    #[getter]
    fn perimeters<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.perimeters())
    }

    /// (N,) float64: shape indices ``p_i = P_i / sqrt(<A>)``, with
    /// ``<A> = lx ly / N`` the mean cell area.
    #[getter]
    fn shape_indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.shape_indices())
    }

    /// (3N, 2) int64: every Delaunay edge once, as cell pairs ``[i, j]`` with
    /// ``i <= j``, sorted lexicographically.
    ///
    /// ``i == j`` only for very few points, where a cell borders its own image;
    /// a pair appears more than once when two cells share several edges (again
    /// only for very few points). Row ``k`` is dual to the Voronoi edge of length
    /// ``edge_lengths[k]``, which is 0 where the Voronoi vertex is degenerate
    /// (e.g. the diagonals of a square lattice): filter with ``edge_lengths > tol``
    /// for the geometric neighbours.
    #[getter]
    fn neighbor_pairs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        index_rows_to_array(py, &self.pairs)
    }

    /// (3N,) float64: length ``|h_a - h_b|`` of the Voronoi edge dual to each row
    /// of :attr:`neighbor_pairs` (``h_a``, ``h_b``: circumcentres of the two
    /// triangles sharing the Delaunay edge).
    #[getter]
    fn edge_lengths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.edge_lengths)
    }

    /// (2N, 3) int64: Delaunay triangles as cell triples, counter-clockwise
    /// (through the periodic images closest to the triangle).
    #[getter]
    fn triangles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        index_rows_to_array(py, self.inner.triangles())
    }

    /// (2N, 2) float64: Voronoi vertices, one per row of :attr:`triangles` (its
    /// circumcentre), wrapped into the box.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        rows_to_array(py, self.inner.vertices())
    }

    /// (N,) int64: number of Voronoi edges of each cell with non-zero length
    /// (``|h_{s+1} - h_s| > 0``), i.e. polygon sides; degenerate zero-length
    /// edges, such as the four extra ones of a square-lattice cell, are not counted.
    #[getter]
    fn edge_counts<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.count_edges(py, 0.0)
            .expect("a zero minimum length is a number")
    }

    /// Number of Voronoi edges of each cell longer than ``min_length``.
    ///
    /// Parameters
    /// ----------
    /// min_length : float
    ///     Edges with ``|h_{s+1} - h_s| <= min_length`` are not counted.
    ///
    /// Returns
    /// -------
    /// (N,) numpy.ndarray of int64
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     if ``min_length`` is NaN (no edge would compare longer).
    fn count_edges<'py>(
        &self,
        py: Python<'py>,
        min_length: f64,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        if min_length.is_nan() {
            return Err(PyValueError::new_err(
                "min_length must be a number, got NaN",
            ));
        }
        let counts: Vec<i64> = self
            .inner
            .edge_counts(min_length)
            .into_iter()
            .map(i64::from)
            .collect();
        Ok(PyArray1::from_vec(py, counts))
    }

    /// Cell ``i``'s polygon: its Voronoi vertices counter-clockwise, in absolute
    /// coordinates around the wrapped centre ``positions[i]`` (vertices may lie
    /// outside the box; zero-length edges give repeated vertices).
    ///
    /// Parameters
    /// ----------
    /// i : int
    ///     Cell index; negative values count from the end.
    ///
    /// Returns
    /// -------
    /// (k, 2) numpy.ndarray of float64
    fn polygon<'py>(&self, py: Python<'py>, i: isize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.n();
        let index = if i < 0 { i + n as isize } else { i };
        if index < 0 || index as usize >= n {
            return Err(PyIndexError::new_err(format!(
                "cell index {i} out of range for {n} cells"
            )));
        }
        rows_to_array(py, self.inner.polygon(index as usize))
    }

    /// List of the ``N`` cell polygons (see :meth:`polygon`).
    #[getter]
    fn polygons<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
        (0..self.n())
            .map(|i| rows_to_array(py, self.inner.polygon(i)))
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Tessellation(<{} cells>, box=Box(lx={:?}, ly={:?}))",
            self.n(),
            self.periodic_box.inner.lx(),
            self.periodic_box.inner.ly()
        )
    }

    fn __getnewargs__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyArray2<f64>>, PyBox)> {
        Ok((self.positions(py)?, self.periodic_box))
    }
}
