//! Conversions between Python objects and the Rust types, and error mapping.

use numpy::ndarray::{Array2, Ix2};
use numpy::{
    Element, IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods,
};
use pyo3::exceptions::{
    PyFileExistsError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use vmsoft_analysis::AnalysisError;
use vmsoft_dynamics::DynamicsError;
use vmsoft_geometry::GeometryError;
use vmsoft_io::IoError;
use vmsoft_run::RunError;
use vmsoft_study::StudyError;

use crate::errors;

/// A geometry error as `vmsoft.GeometryError` (a `ValueError`).
pub fn geometry_error(e: GeometryError) -> PyErr {
    errors::GeometryError::new_err(e.to_string())
}

/// A dynamics error: geometry failures as `vmsoft.GeometryError`, a blown-up
/// run as `RuntimeError`, bad parameters as `ValueError`.
pub fn dynamics_error(e: DynamicsError) -> PyErr {
    match e {
        DynamicsError::Geometry(g) => geometry_error(g),
        DynamicsError::BlowUp(_) => PyRuntimeError::new_err(e.to_string()),
        DynamicsError::Parameter(_) => PyValueError::new_err(e.to_string()),
    }
}

/// An operating-system error as the matching `OSError` subclass
/// (`FileNotFoundError`, `PermissionError`...), carrying `message`.
pub fn os_error(source: &std::io::Error, message: String) -> PyErr {
    match source.raw_os_error() {
        // OSError(errno, strerror) picks the subclass from errno.
        Some(errno) => PyOSError::new_err((errno, message)),
        None => PyOSError::new_err(message),
    }
}

/// `ENOSPC` (a full disk, the same number on Linux, macOS and the BSDs),
/// which `OSError` carries for a disk without room ([`IoError::NoRoom`]).
const ENOSPC: i32 = 28;

/// A file error: HDF5 and file-system failures as `OSError`, a file that is
/// not a valid vmsoft file (or lacks the requested quantity) as `ValueError`.
/// The message names the file.
pub fn io_error(e: IoError) -> PyErr {
    match &e {
        IoError::Hdf5 { .. } | IoError::Busy { .. } => PyOSError::new_err(e.to_string()),
        IoError::Format { .. } => PyValueError::new_err(e.to_string()),
        IoError::File { cause, .. } => os_error(cause, e.to_string()),
        IoError::NoRoom { .. } => PyOSError::new_err((ENOSPC, e.to_string())),
    }
}

/// A run error. Scene and initial-state errors raise `ValueError` (the
/// message names the key or file), an existing output `FileExistsError`,
/// refused resumes and blown-up runs `RuntimeError`, file failures as in
/// [`io_error`].
pub fn run_error(e: RunError) -> PyErr {
    match e {
        RunError::Scene(_) | RunError::InitialState { .. } | RunError::BadOutput(_) => {
            PyValueError::new_err(e.to_string())
        }
        // The library's message names the CLI flags; name the keyword arguments instead.
        RunError::OutputExists(path) => PyFileExistsError::new_err(format!(
            "{path} exists: pass force=True to overwrite it or resume=True to continue it"
        )),
        RunError::Resume(_) | RunError::Interrupted(_) | RunError::Stopped(_) => {
            PyRuntimeError::new_err(e.to_string())
        }
        RunError::Dynamics(d) => dynamics_error(d),
        RunError::Io(io) => io_error(io),
    }
}

/// An analysis error: a tessellation failure as `vmsoft.GeometryError`, a
/// model applied to features of another layout as
/// `vmsoft.FeatureMismatchError` (a `ValueError`), bad arguments, too few
/// samples and unreadable model files as `ValueError`.
pub fn analysis_error(e: AnalysisError) -> PyErr {
    match e {
        AnalysisError::Geometry(g) => geometry_error(g),
        AnalysisError::FeatureMismatch(_) => {
            crate::analysis::FeatureMismatchError::new_err(e.to_string())
        }
        AnalysisError::InvalidInput(_)
        | AnalysisError::TooFewSamples(_)
        | AnalysisError::Model(_) => PyValueError::new_err(e.to_string()),
        AnalysisError::Interrupted(_) => {
            pyo3::exceptions::PyKeyboardInterrupt::new_err(e.to_string())
        }
    }
}

/// A study error: file failures as in [`io_error`], analysis errors as in
/// [`analysis_error`], replay failures as in [`run_error`], missing data or
/// bad arguments as `ValueError`, an interruption as `KeyboardInterrupt`.
pub fn study_error(e: StudyError) -> PyErr {
    match e {
        StudyError::Io(io) => io_error(io),
        StudyError::Analysis(a) => analysis_error(a),
        StudyError::Run(r) => run_error(r),
        StudyError::Input(_) => PyValueError::new_err(e.to_string()),
        StudyError::Interrupted(_) => PyKeyboardInterrupt::new_err(e.to_string()),
    }
}

/// `numpy.asarray(obj, dtype=float64)` without a copy when `obj` already is
/// one. Complex values raise `TypeError` (NumPy would drop their imaginary
/// parts with only a warning).
fn as_float_array<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(array) = obj.cast::<PyArrayDyn<f64>>() {
        return Ok(array.clone());
    }
    let numpy = obj.py().import("numpy")?;
    let array = numpy.call_method1("asarray", (obj,))?;
    let dtype = array.getattr("dtype")?;
    if dtype.getattr("kind")?.extract::<String>()? == "c" {
        return Err(PyTypeError::new_err(format!(
            "{name} must be real, got complex values (dtype {dtype})"
        )));
    }
    let converted = numpy.call_method1("asarray", (array, "float64"))?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>()?)
}

/// Python-style rendering of a shape, e.g. `(3,)` or `(4, 3)`.
fn shape_repr(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => {
            let parts: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
            format!("({})", parts.join(", "))
        }
    }
}

/// An `(N, 2)` array-like of coordinates as owned points (any strides, any
/// real dtype; copied). Other shapes raise `ValueError`.
pub fn points_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 2]>> {
    let array = as_float_array(name, obj)?;
    let shape = array.shape().to_vec();
    if shape.len() != 2 || shape[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape (N, 2), got shape {}",
            shape_repr(&shape)
        )));
    }
    let readonly = array
        .try_readonly()
        .map_err(|e| PyValueError::new_err(format!("cannot read {name}: {e}")))?;
    let view = readonly
        .as_array()
        .into_dimensionality::<Ix2>()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(view.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

/// A per-cell parameter: one value for every cell, or one per cell.
#[derive(Debug, Clone, PartialEq)]
pub enum PerCell {
    /// The same value for every cell (the model adapts to any `N`).
    Scalar(f64),
    /// One value per cell (fixes `N`).
    Array(Vec<f64>),
}

impl PerCell {
    /// Number of cells fixed by this parameter, if any.
    pub fn len(&self) -> Option<usize> {
        match self {
            PerCell::Scalar(_) => None,
            PerCell::Array(v) => Some(v.len()),
        }
    }

    /// Value for cell `i`.
    pub fn get(&self, i: usize) -> f64 {
        match self {
            PerCell::Scalar(x) => *x,
            PerCell::Array(v) => v[i],
        }
    }

    /// As a Python float or a fresh `(N,)` float64 array.
    pub fn to_object(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        Ok(match self {
            PerCell::Scalar(x) => x.into_pyobject(py)?.into_any().unbind(),
            PerCell::Array(v) => PyArray1::from_slice(py, v).into_any().unbind(),
        })
    }
}

/// A float or a 1-d array-like as a [`PerCell`] value; other shapes raise `ValueError`.
pub fn per_cell_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<PerCell> {
    let array = as_float_array(name, obj)?;
    let readonly = array
        .try_readonly()
        .map_err(|e| PyValueError::new_err(format!("cannot read {name}: {e}")))?;
    let view = readonly.as_array();
    match view.ndim() {
        0 => Ok(PerCell::Scalar(
            view.iter().copied().next().unwrap_or(f64::NAN),
        )),
        1 => Ok(PerCell::Array(view.iter().copied().collect())),
        _ => Err(PyValueError::new_err(format!(
            "{name} must be a scalar or have shape (N,), got shape {}",
            shape_repr(view.shape())
        ))),
    }
}

/// Rows of `K` values as a fresh `(rows, K)` NumPy array.
pub fn rows_to_array<T: Element, const K: usize>(
    py: Python<'_>,
    rows: Vec<[T; K]>,
) -> PyResult<Bound<'_, PyArray2<T>>> {
    let n = rows.len();
    let array = Array2::from_shape_vec((n, K), rows.into_flattened())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// Index rows as a fresh int64 `(rows, K)` array.
pub fn index_rows_to_array<'py, const K: usize>(
    py: Python<'py>,
    rows: &[[u32; K]],
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    rows_to_array(py, rows.iter().map(|r| r.map(i64::from)).collect())
}

/// An integer argument that must be `>= 0`, as `u64`: taken signed (an
/// `i128` holds every seed) so that a negative value gets a `ValueError`
/// naming the argument instead of pyo3's unnamed `OverflowError` ("can't
/// convert negative int to unsigned").
pub fn non_negative(name: &str, value: impl Into<i128>) -> PyResult<u64> {
    let value = value.into();
    u64::try_from(value).map_err(|_| {
        PyValueError::new_err(format!(
            "{name} must be an integer from 0 to 2**64 - 1, got {value}"
        ))
    })
}

/// [`non_negative`] as a `usize`.
pub fn non_negative_usize(name: &str, value: impl Into<i128>) -> PyResult<usize> {
    non_negative(name, value).map(|v| v as usize)
}
