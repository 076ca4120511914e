//! The softness study from Python: the class `vmsoft.Softness` (a trained
//! model), the exception `vmsoft.FeatureMismatchError`, and the private
//! functions `_train`, `_build_training_set`, `_analyze`, `_isoconf`,
//! `_read_isoconf` and the building blocks (`_hop_indicator`,
//! `_binned_rate`, `_information`, `_arrhenius`, `_self_overlap`, ...) that
//! the pure-Python module `vmsoft.analysis` wraps into its documented API.
//!
//! The Rust side stays thin: arrays arrive as contiguous NumPy arrays of the
//! right dtype (the Python layer converts and checks shapes), structured
//! results leave as the JSON text of their serde form (the Python layer
//! turns it into read-only records with NumPy arrays), options arrive as
//! the JSON of the serde types (`LabelRule`, `AnalyzeOptions`). Every
//! computation runs with the GIL released; `_isoconf` checks for Ctrl-C
//! after every finished frame (the file written so far resumes).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyKeyboardInterrupt, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use serde::Serialize;

use vmsoft_analysis::arrhenius::{arrhenius, weighted_linear_fit};
use vmsoft_analysis::features::{features_of_points, FEATURE_NAMES, FEATURE_SET, N_FEATURES};
use vmsoft_analysis::information::{
    binned_rate, bootstrap_correlation, histogram, information, information_of_rates,
    isoconf_information, pearson, percentile_ranks, rate_by_percentile, spearman, BinnedRate,
    Binning, CorrelationKind,
};
use vmsoft_analysis::rearrangements::{filter_flip_backs, hop_indicator, Participation};
use vmsoft_analysis::relaxation::{
    log_spaced_lags, mean_squared_displacement, relaxation_functions, relaxation_time,
    self_intermediate_scattering, self_overlap, CageNeighbours, Correlator, MAX_LAGS_PER_DECADE,
};
use vmsoft_analysis::softness::SoftnessModel;
use vmsoft_analysis::training::LabelRule;
use vmsoft_analysis::AnalysisError;
use vmsoft_io::Isoconf;
use vmsoft_study::isoconf::IsoconfOptions;
use vmsoft_study::report::AnalyzeOptions;
use vmsoft_study::runs::load_run_headers;
use vmsoft_study::train::TrainOptions;
use vmsoft_study::{Progress, StudyError};

use crate::convert::{analysis_error, io_error, os_error, study_error};
use crate::periodic_box::BoxArg;

pyo3::create_exception!(
    vmsoft,
    FeatureMismatchError,
    PyValueError,
    "A softness model was applied to features of another layout (another \
     feature set, other names or another number of features). Subclass of \
     ValueError; the message names both layouts."
);

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

/// A serde value as the Python object of its JSON form (dicts, lists,
/// floats; `NaN` and infinities become `None`).
fn to_python<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = to_json(value)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A serde value as compact JSON text.
fn to_json<T: Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(|e| PyRuntimeError::new_err(format!("JSON: {e}")))
}

/// Parse the JSON of a serde type handed over by the Python layer.
fn from_json<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> PyResult<T> {
    serde_json::from_str(text).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// Refuse missing input files with `FileNotFoundError` naming them.
fn require_files(paths: &[PathBuf]) -> PyResult<()> {
    match paths.iter().find(|p| !p.exists()) {
        Some(p) => Err(PyFileNotFoundError::new_err(format!(
            "{}: no such file",
            p.display()
        ))),
        None => Ok(()),
    }
}

/// Refuse to overwrite `path` unless `force`.
fn check_output(path: &Path, force: bool) -> PyResult<()> {
    if path.exists() && !force {
        return Err(PyFileExistsError::new_err(format!(
            "{} exists: pass force=True to overwrite it",
            path.display()
        )));
    }
    Ok(())
}

/// Write `text` to `path` through a temporary file in the same directory
/// and a rename, so a failure never leaves a half-written file.
fn write_atomically(path: &Path, text: &str) -> PyResult<()> {
    // Through a symbolic link: its target is the file the user means.
    let path = &std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".to_string());
    let tmp = path.with_file_name(format!(".{name}.tmp-write"));
    if let Err(e) = std::fs::write(&tmp, text) {
        let _ = std::fs::remove_file(&tmp);
        return Err(os_error(
            &e,
            format!("cannot write {}: {e}", path.display()),
        ));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        os_error(&e, format!("cannot write {}: {e}", path.display()))
    })
}

/// A contiguous `(F, N, 2)` array as frames of points.
fn frames_of(array: &PyReadonlyArray3<'_, f64>) -> PyResult<Vec<Vec<[f64; 2]>>> {
    let shape = array.shape();
    if shape[2] != 2 {
        return Err(PyValueError::new_err(format!(
            "frames must have shape (F, N, 2), got ({}, {}, {})",
            shape[0], shape[1], shape[2]
        )));
    }
    let n = shape[1];
    if n == 0 {
        // Else every frame vanished, and the error blamed the frames.
        return Err(PyValueError::new_err(format!(
            "frames must hold at least one cell, got shape ({}, 0, 2)",
            shape[0]
        )));
    }
    let slice = array
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(slice
        .chunks_exact(2 * n)
        .take(shape[0])
        .map(|f| f.chunks_exact(2).map(|p| [p[0], p[1]]).collect())
        .collect())
}

/// A contiguous slice of a 1-d array.
fn slice1<'a, T: numpy::Element>(array: &'a PyReadonlyArray1<'_, T>) -> PyResult<&'a [T]> {
    array
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// A row-major `(rows, cols)` array from a flat vector.
fn matrix<'py, T: numpy::Element>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: Vec<T>,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    Ok(Array2::from_shape_vec((rows, cols), values)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
        .into_pyarray(py))
}

/// The training runs, loaded with the GIL released.
fn load(py: Python<'_>, runs: Vec<PathBuf>) -> PyResult<Vec<vmsoft_study::runs::RunData>> {
    require_files(&runs)?;
    py.detach(move || load_run_headers(&runs))
        .map_err(study_error)
}

/// A model: check that this build can apply it.
fn checked(model: SoftnessModel) -> Result<SoftnessModel, AnalysisError> {
    model.check_layout(FEATURE_SET, &FEATURE_NAMES)?;
    Ok(model)
}

/// Prefix an error message with the file it came from.
fn in_file(path: &Path, e: AnalysisError) -> PyErr {
    let message = format!("{}: {e}", path.display());
    match e {
        AnalysisError::FeatureMismatch(_) => FeatureMismatchError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

// ---------------------------------------------------------------------------
// Softness
// ---------------------------------------------------------------------------

/// A trained softness model: ``S = w . z + b`` on the standardised
/// structure features ``z_k = (x_k - mean_k) / std_k`` (paper Sec. II,
/// "Softness", and Appendix; ``docs/physics.md`` sec. 6).
///
/// ``w`` and ``b`` are the hinge-loss linear SVM fitted to a balanced set of
/// rearranging / non-rearranging (cell, frame) samples, ``mean`` and ``std``
/// that set's feature means and population deviations. ``S > 0`` lies on
/// the rearranging side. The 34 features are those of
/// ``vmsoft.FEATURE_NAMES`` (24 radial functions, 10 Voronoi features), in
/// that order; the model refuses data of another layout.
///
/// Create one with :func:`vmsoft.train`, or read a model file (the JSON
/// written by ``vmsoft train`` or :meth:`save`) with :meth:`load` /
/// :meth:`from_json`. Instances are immutable and picklable.
///
/// Example
/// -------
/// >>> model = vmsoft.Softness.load("model.json")  # doctest: +SKIP
/// >>> s = model.of_configuration(points, box)  # doctest: +SKIP
/// >>> s = model(X)  # raw (N, 34) feature rows  # doctest: +SKIP
#[pyclass(name = "Softness", module = "vmsoft", frozen)]
pub struct PySoftness {
    model: SoftnessModel,
}

impl PySoftness {
    fn json_field<'py, T: Serialize>(&self, py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, v)
    }

    /// Softness of row-major raw feature rows, GIL released.
    fn apply<'py>(&self, py: Python<'py>, x: &[f64]) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let model = &self.model;
        let s = py.detach(|| model.softness(x)).map_err(analysis_error)?;
        Ok(PyArray1::from_vec(py, s))
    }
}

#[pymethods]
impl PySoftness {
    /// Read a model file.
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    ///
    /// Returns
    /// -------
    /// Softness
    ///
    /// Raises
    /// ------
    /// OSError
    ///     (e.g. ``FileNotFoundError``) if the file cannot be read.
    /// ValueError
    ///     if it is not a vmsoft softness model (the message names the file
    ///     and the problem).
    /// FeatureMismatchError
    ///     (a ``ValueError``) if the model was trained on another feature
    ///     layout than this build computes.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        if let Some(problem) = vmsoft_io::not_a_regular_file(&path) {
            return Err(PyValueError::new_err(format!(
                "cannot read the model: {problem}"
            )));
        }
        let text = std::fs::read_to_string(&path)
            .map_err(|e| os_error(&e, format!("cannot read model {}: {e}", path.display())))?;
        let model = py
            .detach(|| SoftnessModel::from_json(&text).and_then(checked))
            .map_err(|e| in_file(&path, e))?;
        Ok(Self { model })
    }

    /// Parse the text of a model file (see :meth:`load`).
    ///
    /// Parameters
    /// ----------
    /// text : str
    ///
    /// Returns
    /// -------
    /// Softness
    #[staticmethod]
    fn from_json(py: Python<'_>, text: &str) -> PyResult<Self> {
        let model = py
            .detach(|| SoftnessModel::from_json(text).and_then(checked))
            .map_err(analysis_error)?;
        Ok(Self { model })
    }

    /// The model file's text (pretty-printed JSON; layout in ``docs/format.md``).
    ///
    /// Returns
    /// -------
    /// str
    fn to_json(&self) -> String {
        self.model.to_json()
    }

    /// Write the model file atomically (a temporary file and a rename).
    ///
    /// Parameters
    /// ----------
    /// path : str or os.PathLike
    /// force : bool, default False
    ///     Overwrite an existing file.
    ///
    /// Raises
    /// ------
    /// FileExistsError
    ///     if ``path`` exists and ``force`` is not set.
    /// OSError
    ///     if the file cannot be written.
    #[pyo3(signature = (path, *, force = false))]
    fn save(&self, path: PathBuf, force: bool) -> PyResult<()> {
        check_output(&path, force)?;
        write_atomically(&path, &self.model.to_json())
    }

    /// Softness ``S = w . (x - mean) / std + b`` of raw feature rows.
    ///
    /// Parameters
    /// ----------
    /// X : (n, 34) array_like of float
    ///     Raw (not standardised) features in :attr:`feature_names` order,
    ///     e.g. from ``vmsoft.features`` or :attr:`TrainingSet.X`.
    ///
    /// Returns
    /// -------
    /// (n,) numpy.ndarray of float64
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     if ``X`` is not 2-d or its number of columns is not the model's.
    #[allow(non_snake_case)]
    fn decision_function<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let numpy = py.import("numpy")?;
        let array = numpy.call_method1("ascontiguousarray", (X, "float64"))?;
        let shape: Vec<usize> = array.getattr("shape")?.extract()?;
        let d = self.model.n_features();
        if shape.len() != 2 {
            return Err(PyValueError::new_err(format!(
                "X must have shape (n, {d}) (one row of {d} features per sample), got shape {}",
                array.getattr("shape")?.repr()?
            )));
        }
        if shape[1] != d {
            return Err(FeatureMismatchError::new_err(format!(
                "X has {} columns, but the model has {d} features ({})",
                shape[1], self.model.feature_set
            )));
        }
        if shape[0] == 0 {
            return Ok(PyArray1::from_vec(py, Vec::new()));
        }
        let array: PyReadonlyArray2<'_, f64> = array.extract()?;
        let x = array
            .as_slice()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        self.apply(py, x)
    }

    /// Same as :meth:`decision_function`.
    #[allow(non_snake_case)]
    fn __call__<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.decision_function(py, X)
    }

    /// Softness of every cell of a configuration: its 34 features (from
    /// the periodic Voronoi tessellation of ``points``) through the model.
    ///
    /// Parameters
    /// ----------
    /// points : (N, 2) array_like of float
    ///     Cell centres (any real coordinates; wrapped into the box); N >= 2.
    /// box : Box or (float, float), optional
    ///     Omitted when ``points`` is a :class:`Tessellation` (its box).
    ///
    /// Returns
    /// -------
    /// (N,) numpy.ndarray of float64
    ///
    /// Raises
    /// ------
    /// GeometryError
    ///     for non-finite or coinciding points.
    /// ValueError
    ///     for fewer than 2 points or a wrong shape.
    #[pyo3(signature = (points, r#box = None))]
    fn of_configuration<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
        r#box: Option<BoxArg>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (points, b) = crate::features::system_arg(points, r#box)?;
        let model = &self.model;
        let s = py
            .detach(move || {
                let rows = features_of_points(&points, &b)?;
                let x: Vec<f64> = rows.into_iter().flatten().collect();
                model.softness(&x)
            })
            .map_err(analysis_error)?;
        Ok(PyArray1::from_vec(py, s))
    }

    /// (34,) float64: the weights ``w`` on the standardised features.
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.model.weights)
    }

    /// The bias ``b``.
    #[getter]
    fn bias(&self) -> f64 {
        self.model.bias
    }

    /// (34,) float64: training mean of each raw feature.
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.model.standardizer.mean)
    }

    /// (34,) float64: training population standard deviation of each raw
    /// feature (1 for a feature that was constant).
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.model.standardizer.std)
    }

    /// The feature names, in the order of :attr:`weights`.
    #[getter]
    fn feature_names(&self) -> Vec<String> {
        self.model.feature_names.clone()
    }

    /// Identifier of the feature layout (``vmsoft-paper-34-v1``).
    #[getter]
    fn feature_set(&self) -> String {
        self.model.feature_set.clone()
    }

    /// Number of features.
    #[getter]
    fn n_features(&self) -> usize {
        self.model.n_features()
    }

    /// The SVM penalty ``C`` of the fit.
    #[getter(C)]
    fn c(&self) -> f64 {
        self.model.c
    }

    /// Samples drawn per class.
    #[getter]
    fn per_class(&self) -> usize {
        self.model.per_class
    }

    /// Seed of the sampling, the folds and the solver order.
    #[getter]
    fn seed(&self) -> u64 {
        self.model.seed
    }

    /// Whether the final fit met the solver tolerance.
    #[getter]
    fn converged(&self) -> bool {
        self.model.converged
    }

    /// The vmsoft version that trained the model.
    #[getter]
    fn vmsoft_version(&self) -> String {
        self.model.vmsoft_version.clone()
    }

    /// Cross-validation scores at :attr:`C`: ``{"c", "accuracy",
    /// "accuracy_std", "balanced_accuracy", "balanced_accuracy_std",
    /// "recall_rearranging", "recall_rearranging_std", "folds": [...]}``.
    #[getter]
    fn cross_validation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.json_field(py, &self.model.cross_validation)
    }

    /// The grid search that chose ``C`` (``{"best_c", "grid": [...]}``), or
    /// ``None`` when ``C`` was given. ``best_c`` is the grid value of best
    /// mean accuracy; :attr:`C` is the smallest within one standard error
    /// of it (:func:`train`), so the two can differ.
    #[getter]
    fn c_selection<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.json_field(py, &self.model.c_selection)
    }

    /// The label rule and its windows, e.g. ``{"kind": "t1",
    /// "positive_window": [4.0, 8.0], "quiet_window": 160.0,
    /// "min_lifetime": 0.0}``.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.json_field(py, &self.model.labels)
    }

    /// One dict per training run: ``{"path", "scene", "effective_temperature",
    /// "n_cells", "positives", "negatives"}``.
    #[getter]
    fn training_runs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.json_field(py, &self.model.training_runs)
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let from_json = slf.get_type().getattr("from_json")?;
        let args = PyTuple::new(py, [slf.get().model.to_json()])?;
        Ok((from_json, args))
    }

    fn __repr__(&self) -> String {
        let m = &self.model;
        format!(
            "Softness(feature_set={:?}, C={:e}, cv_accuracy={:.3}, training_runs={}, labels={})",
            m.feature_set,
            m.c,
            m.cross_validation.accuracy,
            m.training_runs.len(),
            match m.labels {
                LabelRule::T1 { .. } => "t1",
                LabelRule::Hop { .. } => "hop",
            }
        )
    }
}

// ---------------------------------------------------------------------------
// Training, analysis, isoconfigurational ensembles
// ---------------------------------------------------------------------------

/// The JSON of the paper's label rule of `kind` (`LabelRule::paper_t1` or
/// `paper_hop`): what the Python defaults of `vmsoft.train` must give.
#[pyfunction]
fn _paper_label_rule(kind: &str) -> PyResult<String> {
    let rule = match kind {
        "t1" => LabelRule::paper_t1(),
        "hop" => LabelRule::paper_hop(),
        _ => {
            return Err(PyValueError::new_err(format!(
                "labels must be 't1' or 'hop', got {kind:?}"
            )))
        }
    };
    Ok(serde_json::to_string(&rule).expect("a label rule always serialises"))
}

/// Fit a softness model (`vmsoft train`); writes `output` when given.
#[pyfunction]
#[pyo3(signature = (runs, labels, per_class, c, folds, seed, output, force))]
#[allow(clippy::too_many_arguments)]
fn _train(
    py: Python<'_>,
    runs: Vec<PathBuf>,
    labels: &str,
    per_class: usize,
    c: Option<f64>,
    folds: usize,
    seed: u64,
    output: Option<PathBuf>,
    force: bool,
) -> PyResult<PySoftness> {
    let labels: LabelRule = from_json("labels", labels)?;
    if let Some(path) = &output {
        check_output(path, force)?;
        let inputs: Vec<&Path> = runs.iter().map(PathBuf::as_path).collect();
        vmsoft_study::check_output_path(path, &inputs).map_err(study_error)?;
    }
    let runs = load(py, runs)?;
    let options = TrainOptions {
        labels,
        per_class,
        c,
        folds,
        seed,
        ..TrainOptions::default()
    };
    let (model, _) = interruptible(py, |progress| {
        vmsoft_study::train::train(&runs, &options, Some(progress))
    })?;
    if let Some(path) = &output {
        write_atomically(path, &model.to_json())?;
    }
    Ok(PySoftness { model })
}

/// Draw a balanced training set: a dict of `X`, `y`, `samples`, counts.
#[pyfunction]
fn _build_training_set<'py>(
    py: Python<'py>,
    runs: Vec<PathBuf>,
    labels: &str,
    per_class: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let rule: LabelRule = from_json("labels", labels)?;
    let data = load(py, runs)?;
    let set = interruptible(py, |progress| {
        vmsoft_study::train::build_training_set(&data, &rule, per_class, seed, Some(progress))
    })?;
    let n = set.samples.len();
    let d = PyDict::new(py);
    d.set_item("X", matrix(py, n, N_FEATURES, set.features)?)?;
    let y: Vec<i64> = set.labels.iter().map(|&r| if r { 1 } else { -1 }).collect();
    d.set_item("y", PyArray1::from_vec(py, y))?;
    let samples: Vec<i64> = set
        .samples
        .iter()
        .flat_map(|s| [s.run as i64, s.frame as i64, s.cell as i64])
        .collect();
    d.set_item("samples", matrix(py, n, 3, samples)?)?;
    d.set_item("positives_available", set.positives_available)?;
    d.set_item("negatives_available", set.negatives_available)?;
    d.set_item("feature_names", FEATURE_NAMES.to_vec())?;
    d.set_item("labels", to_python(py, &rule)?)?;
    Ok(d)
}

/// `vmsoft analyze`: the report as JSON text; written to `output` when given.
#[pyfunction]
#[pyo3(signature = (runs, model, model_file, isos, options, max_memory, output, force))]
#[allow(clippy::too_many_arguments)] // the Python wrapper's keywords, one to one
fn _analyze(
    py: Python<'_>,
    runs: Vec<PathBuf>,
    model: &Bound<'_, PySoftness>,
    model_file: Option<PathBuf>,
    isos: Vec<PathBuf>,
    options: &str,
    max_memory: Option<u64>,
    output: Option<PathBuf>,
    force: bool,
) -> PyResult<String> {
    let options = AnalyzeOptions {
        memory_budget: max_memory,
        ..from_json("analysis options", options)?
    };
    if let Some(path) = &output {
        check_output(path, force)?;
        // The model's file, if it was read from one, is an input too.
        let inputs: Vec<&Path> = runs
            .iter()
            .chain(&isos)
            .chain(&model_file)
            .map(PathBuf::as_path)
            .collect();
        vmsoft_study::check_output_path(path, &inputs).map_err(study_error)?;
    }
    require_files(&isos)?;
    let data = load(py, runs)?;
    let ensembles: Vec<Isoconf> = py
        .detach(|| {
            isos.iter()
                .map(|p| vmsoft_io::read_isoconf(p))
                .collect::<Result<_, _>>()
        })
        .map_err(io_error)?;
    let model = &model.get().model;
    let text = interruptible(py, |progress| {
        vmsoft_study::report::analyze(&data, model, &ensembles, &options, Some(progress))
            .map(|r| r.to_json())
    })?;
    if let Some(path) = &output {
        write_atomically(path, &text)?;
    }
    Ok(text)
}

/// Run `work` with the GIL released on a helper thread while this thread
/// polls Python's signal handlers every 50 ms; Ctrl-C sets the stop flag
/// that `work`'s progress callback returns, and the Rust side stops at its
/// next frame and reports [`StudyError::Interrupted`] (a `KeyboardInterrupt`).
fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(vmsoft_study::ProgressFn) -> Result<T, StudyError> + Send,
) -> PyResult<T> {
    let stop = AtomicBool::new(false);
    let check = |_: &Progress| !stop.load(Ordering::Relaxed);
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let handle = scope.spawn(|| work(&check));
            while !handle.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(50));
                if Python::attach(|py| py.check_signals().is_err()) {
                    stop.store(true, Ordering::Relaxed);
                }
            }
            handle.join().expect("the study thread does not panic")
        })
    });
    result.map_err(|e| match e {
        StudyError::Interrupted(m) => PyKeyboardInterrupt::new_err(format!("interrupted: {m}")),
        e => study_error(e),
    })
}

/// An ensemble as a dict of its attributes and arrays.
fn isoconf_dict<'py>(py: Python<'py>, iso: Isoconf) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let f = iso.frames.len();
    d.set_item("source", &iso.source)?;
    d.set_item("scene", &iso.scene)?;
    d.set_item("n", iso.n)?;
    d.set_item("box", (iso.box_size[0], iso.box_size[1]))?;
    d.set_item("dt", iso.dt)?;
    d.set_item("effective_temperature", iso.effective_temperature)?;
    d.set_item("window", iso.window)?;
    d.set_item("min_lifetime", iso.min_lifetime)?;
    d.set_item("replicas", iso.replicas)?;
    d.set_item("seed", iso.seed)?;
    d.set_item("frames_planned", PyArray1::from_vec(py, iso.frames_planned))?;
    d.set_item("frames", PyArray1::from_vec(py, iso.frames))?;
    d.set_item("times", PyArray1::from_vec(py, iso.times))?;
    let positions: Vec<f64> = iso.positions.into_iter().flatten().flatten().collect();
    let positions = Array3::from_shape_vec((f, iso.n, 2), positions)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    d.set_item("positions", positions.into_pyarray(py))?;
    let rearranged: Vec<i64> = iso
        .rearranged
        .into_iter()
        .flatten()
        .map(i64::from)
        .collect();
    d.set_item("rearranged", matrix(py, f, iso.n, rearranged)?)?;
    let events: Vec<i64> = iso.events.into_iter().map(|e| e as i64).collect();
    d.set_item("events", PyArray1::from_vec(py, events))?;
    Ok(d)
}

/// `vmsoft isoconf`: run or resume an ensemble; returns it as a dict.
#[pyfunction]
#[pyo3(signature = (run, output, frames, replicas, window, seed, min_lifetime, resume, force))]
#[allow(clippy::too_many_arguments)]
fn _isoconf<'py>(
    py: Python<'py>,
    run: PathBuf,
    output: PathBuf,
    frames: Vec<i64>,
    replicas: usize,
    window: f64,
    seed: u64,
    min_lifetime: f64,
    resume: bool,
    force: bool,
) -> PyResult<Bound<'py, PyDict>> {
    require_files(std::slice::from_ref(&run))?;
    if output.exists() && !resume && !force {
        return Err(PyFileExistsError::new_err(format!(
            "{} exists: pass force=True to overwrite it or resume=True to continue it",
            output.display()
        )));
    }
    let options = IsoconfOptions {
        frames,
        replicas,
        window,
        seed,
        min_lifetime,
    };
    // Ctrl-C is seen within one replica (the study asks before each and
    // every 4096 steps of one); finished frames are kept for a resume.
    let iso = interruptible(py, |progress| {
        vmsoft_study::isoconf::isoconf(&run, &output, &options, resume, force, Some(progress))
            .map_err(|e| match e {
                StudyError::Interrupted(m) if m.ends_with("resume to continue") => {
                    StudyError::Interrupted(format!("{m} (call isoconf(..., resume=True))"))
                }
                e => e,
            })
    })?;
    isoconf_dict(py, iso)
}

/// Read an ensemble file as a dict.
#[pyfunction]
fn _read_isoconf(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    require_files(std::slice::from_ref(&path))?;
    let iso = py
        .detach(|| vmsoft_io::read_isoconf(&path))
        .map_err(io_error)?;
    isoconf_dict(py, iso)
}

// ---------------------------------------------------------------------------
// Building blocks
// ---------------------------------------------------------------------------

/// `P_h(i; t)`: `(frames (K,), values (K, N))`.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn _hop_indicator<'py>(
    py: Python<'py>,
    unwrapped: PyReadonlyArray3<'py, f64>,
    times: PyReadonlyArray1<'py, f64>,
    window: f64,
) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>)> {
    let frames = frames_of(&unwrapped)?;
    let times = slice1(&times)?;
    let hop = py
        .detach(|| hop_indicator(&frames, times, window))
        .map_err(analysis_error)?;
    let k = hop.frames.len();
    let defined: Vec<i64> = hop.frames.iter().map(|&f| f as i64).collect();
    Ok((
        PyArray1::from_vec(py, defined),
        matrix(py, k, hop.n_cells, hop.values)?,
    ))
}

/// Per-cell T1 participation: `(start (N+1,), times (P,), kept (E,), flip_backs)`.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn _t1_participation<'py>(
    py: Python<'py>,
    n_cells: usize,
    times: PyReadonlyArray1<'py, f64>,
    cells: PyReadonlyArray2<'py, i32>,
    min_lifetime: f64,
) -> PyResult<(
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    usize,
)> {
    let times = slice1(&times)?;
    let shape = cells.shape();
    if shape[1] != 4 {
        return Err(PyValueError::new_err(format!(
            "cells must have shape (E, 4), got ({}, {})",
            shape[0], shape[1]
        )));
    }
    let flat = cells
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let quads: Vec<[i32; 4]> = flat
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    let (p, filter) = py
        .detach(|| {
            let filter = filter_flip_backs(times, &quads, min_lifetime)?;
            let p = Participation::from_events(n_cells, times, &quads, Some(&filter.kept))?;
            Ok::<_, AnalysisError>((p, filter))
        })
        .map_err(analysis_error)?;
    let start: Vec<i64> = p.start.iter().map(|&s| s as i64).collect();
    Ok((
        PyArray1::from_vec(py, start),
        PyArray1::from_vec(py, p.times),
        PyArray1::from_vec(py, filter.kept),
        filter.flip_backs,
    ))
}

/// Bin edges: `bins` equal-width bins over the finite range of `x`
/// (`kind = "linear"`, widened by 1/2 on each side when `x` is constant) or
/// equal-count bins (`"quantile"`).
#[pyfunction]
fn _binning(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    bins: usize,
    kind: &str,
) -> PyResult<Vec<f64>> {
    let x = slice1(&x)?;
    let binning = py
        .detach(|| match kind {
            "linear" => {
                let (lo, hi) = x
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                        (lo.min(v), hi.max(v))
                    });
                if lo > hi {
                    return Err(AnalysisError::TooFewSamples(format!(
                        "linear binning: none of {} values is finite",
                        x.len()
                    )));
                }
                let (lo, hi) = if hi > lo {
                    (lo, hi)
                } else {
                    (lo - 0.5, hi + 0.5)
                };
                Binning::linear(lo, hi, bins)
            }
            "quantile" => Binning::quantile(x, bins),
            other => Err(AnalysisError::InvalidInput(format!(
                "binning must be \"linear\" or \"quantile\", got {other:?}"
            ))),
        })
        .map_err(analysis_error)?;
    Ok(binning.edges)
}

fn edges_of(edges: Vec<f64>) -> PyResult<Binning> {
    Binning::from_edges(edges).map_err(analysis_error)
}

/// `P_R(X)` on the given bin edges, as JSON.
#[pyfunction]
fn _binned_rate(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    rearranged: PyReadonlyArray1<'_, bool>,
    edges: Vec<f64>,
) -> PyResult<String> {
    let (x, r) = (slice1(&x)?, slice1(&rearranged)?);
    let binning = edges_of(edges)?;
    let rate = py
        .detach(|| binned_rate(x, r, &binning))
        .map_err(analysis_error)?;
    to_json(&rate)
}

/// Normalised histogram on the given bin edges, as JSON.
#[pyfunction]
fn _histogram(py: Python<'_>, x: PyReadonlyArray1<'_, f64>, edges: Vec<f64>) -> PyResult<String> {
    let x = slice1(&x)?;
    let binning = edges_of(edges)?;
    let h = py
        .detach(|| histogram(x, &binning))
        .map_err(analysis_error)?;
    to_json(&h)
}

/// `I_X` on the given bin edges, as JSON.
#[pyfunction]
fn _information(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    rearranged: PyReadonlyArray1<'_, bool>,
    edges: Vec<f64>,
) -> PyResult<String> {
    let (x, r) = (slice1(&x)?, slice1(&rearranged)?);
    let binning = edges_of(edges)?;
    let info = py
        .detach(|| information(x, r, &binning))
        .map_err(analysis_error)?;
    to_json(&info)
}

/// `(1/N) sum_i [H(mean_rate) - H(rates_i)]`.
#[pyfunction]
fn _information_of_rates(
    py: Python<'_>,
    rates: PyReadonlyArray1<'_, f64>,
    mean_rate: f64,
) -> PyResult<f64> {
    let rates = slice1(&rates)?;
    py.detach(|| information_of_rates(rates, mean_rate))
        .map_err(analysis_error)
}

/// `I_iso` with its finite-`M` estimates, as JSON.
#[pyfunction]
fn _isoconf_information(
    py: Python<'_>,
    counts: PyReadonlyArray1<'_, u32>,
    replicas: u32,
    prior: f64,
) -> PyResult<String> {
    let counts = slice1(&counts)?;
    let info = py
        .detach(|| isoconf_information(counts, replicas, prior))
        .map_err(analysis_error)?;
    to_json(&info)
}

/// Percentile ranks in `[0, 1]`.
#[pyfunction]
fn _percentile_ranks<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let x = slice1(&x)?;
    let ranks = py.detach(|| percentile_ranks(x));
    Ok(Array1::from_vec(ranks).into_pyarray(py))
}

/// `P_R` against percentile rank, as JSON.
#[pyfunction]
fn _rate_by_percentile(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    rearranged: PyReadonlyArray1<'_, bool>,
    bins: usize,
) -> PyResult<String> {
    let (x, r) = (slice1(&x)?, slice1(&rearranged)?);
    let rate = py
        .detach(|| rate_by_percentile(x, r, bins))
        .map_err(analysis_error)?;
    to_json(&rate)
}

/// Pearson or Spearman coefficient; `None` when undefined.
#[pyfunction]
fn _correlation(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    kind: &str,
) -> PyResult<Option<f64>> {
    let (x, y) = (slice1(&x)?, slice1(&y)?);
    match kind {
        "pearson" => Ok(py.detach(|| pearson(x, y))),
        "spearman" => Ok(py.detach(|| spearman(x, y))),
        other => Err(PyValueError::new_err(format!(
            "kind must be \"pearson\" or \"spearman\", got {other:?}"
        ))),
    }
}

/// A correlation coefficient with its bootstrap error, as JSON.
#[pyfunction]
fn _bootstrap_correlation(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    kind: &str,
    resamples: usize,
    seed: u64,
) -> PyResult<String> {
    let (x, y) = (slice1(&x)?, slice1(&y)?);
    let kind = match kind {
        "pearson" => CorrelationKind::Pearson,
        "spearman" => CorrelationKind::Spearman,
        other => {
            return Err(PyValueError::new_err(format!(
                "kind must be \"pearson\" or \"spearman\", got {other:?}"
            )))
        }
    };
    let c = py
        .detach(|| bootstrap_correlation(x, y, kind, resamples, seed))
        .map_err(analysis_error)?;
    to_json(&c)
}

/// Weighted least-squares line, as JSON.
#[pyfunction]
#[pyo3(signature = (x, y, sigma = None))]
fn _weighted_linear_fit(
    py: Python<'_>,
    x: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    sigma: Option<PyReadonlyArray1<'_, f64>>,
) -> PyResult<String> {
    let sigma = match &sigma {
        Some(s) => Some(slice1(s)?),
        None => None,
    };
    let (x, y) = (slice1(&x)?, slice1(&y)?);
    let fit = py
        .detach(|| weighted_linear_fit(x, y, sigma))
        .map_err(analysis_error)?;
    to_json(&fit)
}

/// Arrhenius decomposition of binned rates (given as the JSON list of
/// their serde form), as JSON.
#[pyfunction]
fn _arrhenius(
    py: Python<'_>,
    temperatures: PyReadonlyArray1<'_, f64>,
    rates: &str,
) -> PyResult<String> {
    let temperatures = slice1(&temperatures)?;
    let rates: Vec<BinnedRate> = from_json("rates", rates)?;
    let fit = py
        .detach(|| arrhenius(temperatures, &rates))
        .map_err(analysis_error)?;
    to_json(&fit)
}

/// Lags for a correlator: the given ones, or log-spaced up to `F - 1`.
fn lags_of(frames: usize, lags: Option<Vec<usize>>) -> Vec<usize> {
    lags.unwrap_or_else(|| log_spaced_lags(frames.saturating_sub(1), 10))
}

/// `Q(t)`, as JSON.
#[pyfunction]
#[pyo3(signature = (frames, frame_interval, cutoff, lags = None, origin_stride = 1))]
fn _self_overlap(
    py: Python<'_>,
    frames: PyReadonlyArray3<'_, f64>,
    frame_interval: f64,
    cutoff: f64,
    lags: Option<Vec<usize>>,
    origin_stride: usize,
) -> PyResult<String> {
    let frames = frames_of(&frames)?;
    let lags = lags_of(frames.len(), lags);
    let c = py
        .detach(|| self_overlap(&frames, frame_interval, cutoff, &lags, origin_stride, None))
        .map_err(analysis_error)?;
    to_json(&c)
}

/// `F_s(k, t)`, as JSON.
#[pyfunction]
#[pyo3(signature = (frames, frame_interval, k, lags = None, origin_stride = 1))]
fn _self_intermediate_scattering(
    py: Python<'_>,
    frames: PyReadonlyArray3<'_, f64>,
    frame_interval: f64,
    k: f64,
    lags: Option<Vec<usize>>,
    origin_stride: usize,
) -> PyResult<String> {
    let frames = frames_of(&frames)?;
    let lags = lags_of(frames.len(), lags);
    let c = py
        .detach(|| {
            self_intermediate_scattering(&frames, frame_interval, k, &lags, origin_stride, None)
        })
        .map_err(analysis_error)?;
    to_json(&c)
}

/// Mean squared displacement, as JSON.
#[pyfunction]
#[pyo3(signature = (frames, frame_interval, lags = None, origin_stride = 1))]
fn _mean_squared_displacement(
    py: Python<'_>,
    frames: PyReadonlyArray3<'_, f64>,
    frame_interval: f64,
    lags: Option<Vec<usize>>,
    origin_stride: usize,
) -> PyResult<String> {
    let frames = frames_of(&frames)?;
    let lags = lags_of(frames.len(), lags);
    let c = py
        .detach(|| mean_squared_displacement(&frames, frame_interval, &lags, origin_stride, None))
        .map_err(analysis_error)?;
    to_json(&c)
}

/// The cage neighbours of one origin frame from its Delaunay neighbour
/// pairs `(M, 2)`: each cell's distinct neighbours, ascending.
fn cage_of_pairs(
    pairs: &PyReadonlyArray2<'_, i64>,
    n: usize,
    origin: usize,
) -> PyResult<CageNeighbours> {
    let shape = pairs.shape();
    if shape[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "cage_pairs[{origin}] must have shape (M, 2), got ({}, {})",
            shape[0], shape[1]
        )));
    }
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n];
    for row in pairs.as_array().rows() {
        let cell = |v: i64| {
            usize::try_from(v).ok().filter(|&c| c < n).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "cage_pairs[{origin}]: cell index {v} out of range for {n} cells"
                ))
            })
        };
        let (i, j) = (cell(row[0])?, cell(row[1])?);
        if i != j {
            lists[i].push(j as u32);
            lists[j].push(i as u32);
        }
    }
    for list in &mut lists {
        list.sort_unstable();
        list.dedup();
    }
    Ok(CageNeighbours::from_lists(&lists))
}

/// The three relaxation functions, and with cage pairs their cage-relative
/// forms, as JSON (`relaxation_functions`).
#[derive(Serialize)]
struct RelaxationJson {
    overlap: Correlator,
    scattering: Correlator,
    msd: Correlator,
    overlap_cage: Option<Correlator>,
    scattering_cage: Option<Correlator>,
    msd_cage: Option<Correlator>,
}

/// `Q(t)`, `F_s(k, t)` and the MSD in one pass, with cage-relative forms
/// when `cage_pairs` (one neighbour-pair array per origin frame) is given.
#[pyfunction]
#[pyo3(signature = (frames, frame_interval, cutoff, k, lags = None, origin_stride = 1, cage_pairs = None))]
#[allow(clippy::too_many_arguments)]
fn _relaxation_functions(
    py: Python<'_>,
    frames: PyReadonlyArray3<'_, f64>,
    frame_interval: f64,
    cutoff: f64,
    k: f64,
    lags: Option<Vec<usize>>,
    origin_stride: usize,
    cage_pairs: Option<Vec<PyReadonlyArray2<'_, i64>>>,
) -> PyResult<String> {
    let frames = frames_of(&frames)?;
    let lags = lags_of(frames.len(), lags);
    // No frames: no cells to check the pairs against; the library names
    // the empty trajectory.
    let n = frames.first().map_or(0, Vec::len);
    let cages = cage_pairs
        .filter(|_| n > 0)
        .map(|all| {
            all.iter()
                .enumerate()
                .map(|(o, pairs)| cage_of_pairs(pairs, n, o))
                .collect::<PyResult<Vec<_>>>()
        })
        .transpose()?;
    let f = py
        .detach(|| {
            relaxation_functions(
                &frames,
                frame_interval,
                cutoff,
                k,
                &lags,
                origin_stride,
                cages.as_deref(),
            )
        })
        .map_err(analysis_error)?;
    let [overlap_cage, scattering_cage, msd_cage] = match f.cage_relative {
        Some([o, s, m]) => [Some(o), Some(s), Some(m)],
        None => [None, None, None],
    };
    to_json(&RelaxationJson {
        overlap: f.overlap,
        scattering: f.scattering,
        msd: f.msd,
        overlap_cage,
        scattering_cage,
        msd_cage,
    })
}

/// Write `text` to `path` as the model and report files are written:
/// refused if it exists unless `force`, through a symbolic link, atomically.
#[pyfunction]
fn _save_text(py: Python<'_>, path: PathBuf, text: &str, force: bool) -> PyResult<()> {
    check_output(&path, force)?;
    py.detach(|| write_atomically(&path, text))
}

/// The library's defaults of `vmsoft analyze` (`AnalyzeOptions`) as JSON,
/// and those of `vmsoft train` that Python exposes, for the tests that
/// keep Python's keyword defaults equal to them.
#[pyfunction]
fn _library_defaults() -> PyResult<String> {
    let train = vmsoft_study::train::TrainOptions::default();
    let defaults = serde_json::json!({
        "analyze": AnalyzeOptions::default(),
        "train": {"per_class": train.per_class, "folds": train.folds, "seed": train.seed},
    });
    Ok(defaults.to_string())
}

/// Log-spaced lags `1 ..= max_lag`.
#[pyfunction]
fn _log_spaced_lags(py: Python<'_>, max_lag: usize, per_decade: usize) -> PyResult<Vec<usize>> {
    if per_decade > MAX_LAGS_PER_DECADE {
        return Err(PyValueError::new_err(format!(
            "per_decade must be at most {MAX_LAGS_PER_DECADE}, got {per_decade}"
        )));
    }
    Ok(py.detach(|| log_spaced_lags(max_lag, per_decade)))
}

/// `tau` where a correlator (its serde JSON) first falls to `threshold`.
#[pyfunction]
fn _relaxation_time(py: Python<'_>, correlator: &str, threshold: f64) -> PyResult<Option<f64>> {
    let c: Correlator = from_json("correlator", correlator)?;
    Ok(py.detach(|| relaxation_time(&c, threshold)))
}

/// Add this module's classes and functions to `vmsoft._vmsoft`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<PySoftness>()?;
    m.add(
        "FeatureMismatchError",
        py.get_type::<FeatureMismatchError>(),
    )?;
    m.add_function(wrap_pyfunction!(_paper_label_rule, m)?)?;
    m.add_function(wrap_pyfunction!(_train, m)?)?;
    m.add_function(wrap_pyfunction!(_build_training_set, m)?)?;
    m.add_function(wrap_pyfunction!(_analyze, m)?)?;
    m.add_function(wrap_pyfunction!(_isoconf, m)?)?;
    m.add_function(wrap_pyfunction!(_read_isoconf, m)?)?;
    m.add_function(wrap_pyfunction!(_hop_indicator, m)?)?;
    m.add_function(wrap_pyfunction!(_t1_participation, m)?)?;
    m.add_function(wrap_pyfunction!(_binning, m)?)?;
    m.add_function(wrap_pyfunction!(_binned_rate, m)?)?;
    m.add_function(wrap_pyfunction!(_histogram, m)?)?;
    m.add_function(wrap_pyfunction!(_information, m)?)?;
    m.add_function(wrap_pyfunction!(_information_of_rates, m)?)?;
    m.add_function(wrap_pyfunction!(_isoconf_information, m)?)?;
    m.add_function(wrap_pyfunction!(_percentile_ranks, m)?)?;
    m.add_function(wrap_pyfunction!(_rate_by_percentile, m)?)?;
    m.add_function(wrap_pyfunction!(_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(_bootstrap_correlation, m)?)?;
    m.add_function(wrap_pyfunction!(_weighted_linear_fit, m)?)?;
    m.add_function(wrap_pyfunction!(_arrhenius, m)?)?;
    m.add_function(wrap_pyfunction!(_self_overlap, m)?)?;
    m.add_function(wrap_pyfunction!(_relaxation_functions, m)?)?;
    m.add_function(wrap_pyfunction!(_self_intermediate_scattering, m)?)?;
    m.add_function(wrap_pyfunction!(_mean_squared_displacement, m)?)?;
    m.add_function(wrap_pyfunction!(_log_spaced_lags, m)?)?;
    m.add_function(wrap_pyfunction!(_save_text, m)?)?;
    m.add_function(wrap_pyfunction!(_library_defaults, m)?)?;
    m.add("MAX_LAGS_PER_DECADE", MAX_LAGS_PER_DECADE)?;
    m.add_function(wrap_pyfunction!(_relaxation_time, m)?)?;
    Ok(())
}
