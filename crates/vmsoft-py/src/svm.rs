//! `vmsoft.LinearSVM`, `vmsoft.cross_validate`, `vmsoft.select_c` and
//! `vmsoft.stratified_folds`: the linear SVM of the softness analysis
//! (paper, Methods "Calculation of softness"; `docs/physics.md` sec. 6),
//! solved by the dual coordinate descent of Hsieh et al. (ICML 2008) in
//! `vmsoft_analysis::svm`.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyAttributeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vmsoft_analysis::svm::{self, default_c_grid, CSelection, CvScores, LinearSvm, SvmOptions};
use vmsoft_analysis::AnalysisError;

use crate::convert::{non_negative, non_negative_usize};

/// An analysis error as `ValueError` (the message names the input), or a
/// `KeyboardInterrupt` for a stopped computation.
fn analysis_error(e: AnalysisError) -> PyErr {
    match e {
        AnalysisError::Interrupted(_) => {
            pyo3::exceptions::PyKeyboardInterrupt::new_err(e.to_string())
        }
        e => PyValueError::new_err(e.to_string()),
    }
}

/// Run `work` with the GIL released on a helper thread while this thread
/// checks Python's signal handlers every 50 ms (they run only on the main
/// thread): Ctrl-C raises the stop flag that `work` hands the solver,
/// which stops within a pass ([`svm::Stop`]). Returns as soon as `work`
/// ends.
fn stoppable<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(svm::Stop<'_>) -> Result<T, AnalysisError> + Send,
) -> PyResult<T> {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::mpsc::{channel, RecvTimeoutError};
    let stop = AtomicBool::new(false);
    let asked = || stop.load(Ordering::Relaxed);
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let (done, finished) = channel();
            scope.spawn(move || done.send(work(&asked)));
            loop {
                match finished.recv_timeout(std::time::Duration::from_millis(50)) {
                    Ok(result) => return result,
                    Err(RecvTimeoutError::Timeout) => {
                        if Python::attach(|py| py.check_signals().is_err()) {
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    Err(RecvTimeoutError::Disconnected) => {
                        panic!("the SVM thread ended without a result")
                    }
                }
            }
        })
    });
    result.map_err(analysis_error)
}

/// A 2-d array-like of samples as a row-major copy: `(values, n_samples,
/// n_features)`. Other shapes raise `ValueError`.
fn samples_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f64>, usize, usize)> {
    let numpy = obj.py().import("numpy")?;
    let array = numpy.call_method1("ascontiguousarray", (obj, "float64"))?;
    let ndim: usize = array.getattr("ndim")?.extract()?;
    if ndim != 2 {
        let shape = array.getattr("shape")?.repr()?;
        return Err(PyValueError::new_err(format!(
            "{name} must be a 2-d array of shape (n_samples, n_features), got shape {shape}"
        )));
    }
    let array: PyReadonlyArray2<'_, f64> = array.extract()?;
    let (n, d) = (array.shape()[0], array.shape()[1]);
    let values = array
        .as_slice()
        .map_err(|e| PyValueError::new_err(format!("cannot read {name}: {e}")))?
        .to_vec();
    Ok((values, n, d))
}

/// Labels of two classes as `(positive, classes)`: `positive[i]` is whether
/// `y[i]` is the larger label (`classes[1]`, "rearranging"); `classes` are
/// the sorted distinct labels (`numpy.unique`).
fn labels_arg<'py>(
    y: &Bound<'py, PyAny>,
    n_samples: usize,
) -> PyResult<(Vec<bool>, Bound<'py, PyAny>)> {
    let numpy = y.py().import("numpy")?;
    let array = numpy.call_method1("asarray", (y,))?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    if shape.len() != 1 || shape[0] != n_samples {
        return Err(PyValueError::new_err(format!(
            "y must have shape ({n_samples},) (one label per row of X), got shape {}",
            array.getattr("shape")?.repr()?
        )));
    }
    let classes = numpy.call_method1("unique", (&array,))?;
    let n_classes = classes.len()?;
    if n_classes != 2 {
        return Err(PyValueError::new_err(format!(
            "y must contain exactly two classes, got {n_classes}: {}",
            classes.repr()?
        )));
    }
    let positive = numpy.call_method1("equal", (&array, classes.get_item(1)?))?;
    let positive: PyReadonlyArray1<'_, bool> = positive.extract()?;
    let positive = positive.as_array().to_vec();
    Ok((positive, classes))
}

/// Per-fold and mean scores as a dict.
fn cv_dict<'py>(py: Python<'py>, s: &CvScores) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("C", s.c)?;
    d.set_item("accuracy", s.accuracy)?;
    d.set_item("accuracy_std", s.accuracy_std)?;
    d.set_item("balanced_accuracy", s.balanced_accuracy)?;
    d.set_item("balanced_accuracy_std", s.balanced_accuracy_std)?;
    d.set_item("recall_rearranging", s.recall_rearranging)?;
    d.set_item("recall_rearranging_std", s.recall_rearranging_std)?;
    let column = |f: fn(&svm::FoldScore) -> f64| s.folds.iter().map(f).collect::<Vec<f64>>();
    d.set_item("fold_accuracy", column(|f| f.accuracy))?;
    d.set_item("fold_balanced_accuracy", column(|f| f.balanced_accuracy))?;
    d.set_item("fold_recall_rearranging", column(|f| f.recall_rearranging))?;
    d.set_item(
        "fold_recall_non_rearranging",
        column(|f| f.recall_non_rearranging),
    )?;
    d.set_item(
        "fold_n_test",
        s.folds.iter().map(|f| f.n_test).collect::<Vec<usize>>(),
    )?;
    Ok(d)
}

/// Options for the cross-validation functions.
fn cv_options(c: f64, tol: f64, max_iter: usize, seed: u64) -> SvmOptions {
    SvmOptions {
        c,
        tolerance: tol,
        max_iterations: max_iter,
        seed,
        ..SvmOptions::default()
    }
}

/// The fitted state of a `LinearSVM`.
struct Fitted {
    model: LinearSvm,
    classes: Py<PyAny>,
}

/// Linear support vector machine with hinge loss and L2 regularisation
/// (paper, Methods "Calculation of softness"), shaped like scikit-learn's
/// ``LinearSVC(loss="hinge", dual=True)``.
///
/// ``fit`` minimises ``1/2 |w|^2 + C sum_i max(0, 1 - y_i (w . x_i + b))``
/// through its dual, by the coordinate descent of Hsieh et al. (ICML 2008,
/// Algorithm 1 with the shrinking of Sec. 3.2), stopping when the
/// projected-gradient gap is below ``tol``. As in scikit-learn and liblinear,
/// the bias is a weight on an extra constant feature ``intercept_scaling``
/// and is regularised with ``w``. The data are used as given (standardise
/// first, e.g. with the training mean and deviation; :func:`cross_validate`
/// does it inside each fold). The decision value ``w . x + b`` is the
/// softness ``S`` when ``x`` are standardised structure features.
///
/// Parameters
/// ----------
/// C : float, default 1.0
///     Penalty of the hinge loss (> 0).
/// tol : float, default 1e-4
///     Stop when ``max PG - min PG < tol`` over all dual variables.
/// max_iter : int, default 1000
///     Most passes over the (active) dual variables.
/// fit_intercept : bool, default True
/// intercept_scaling : float, default 1.0
///     Value of the constant feature carrying the bias.
/// shrinking : bool, default True
///     Shrink the active set (Hsieh et al. Sec. 3.2).
/// random_state : int, default 0
///     Seed of the order in which dual variables are visited.
///
/// Attributes (after ``fit``)
/// --------------------------
/// coef_ : (1, n_features) float64
/// intercept_ : (1,) float64
/// classes_ : (2,) array of the labels seen by ``fit``; ``classes_[1]`` is
///     the positive ("rearranging") class
/// n_iter_ : int
/// converged_ : bool
/// n_features_in_ : int
///
/// Example
/// -------
/// >>> import numpy as np, vmsoft
/// >>> rng = np.random.default_rng(0)
/// >>> X = rng.standard_normal((200, 3)); y = X[:, 0] + 0.3 * rng.standard_normal(200) > 0
/// >>> svm = vmsoft.LinearSVM(C=1.0).fit(X, y)
/// >>> bool((svm.predict(X) == y).mean() > 0.8)
/// True
#[pyclass(name = "LinearSVM", module = "vmsoft")]
pub struct PyLinearSvm {
    options: SvmOptions,
    fitted: Option<Fitted>,
}

impl PyLinearSvm {
    fn fitted(&self, what: &str) -> PyResult<&Fitted> {
        self.fitted.as_ref().ok_or_else(|| {
            PyAttributeError::new_err(format!(
                "this LinearSVM is not fitted yet: call fit(X, y) before using {what}"
            ))
        })
    }

    /// Samples of a fitted model's feature count.
    fn samples_for(&self, what: &str, x: &Bound<'_, PyAny>) -> PyResult<(&Fitted, Vec<f64>)> {
        let fitted = self.fitted(what)?;
        let (values, _, d) = samples_arg("X", x)?;
        if d != fitted.model.n_features() {
            return Err(PyValueError::new_err(format!(
                "X has {d} features, but this LinearSVM was fitted with {}",
                fitted.model.n_features()
            )));
        }
        Ok((fitted, values))
    }
}

#[pymethods]
impl PyLinearSvm {
    #[new]
    #[pyo3(signature = (
        C = 1.0,
        tol = 1e-4,
        max_iter = 1000,
        fit_intercept = true,
        intercept_scaling = 1.0,
        shrinking = true,
        random_state = 0,
    ))]
    #[allow(non_snake_case)]
    fn new(
        C: f64,
        tol: f64,
        max_iter: i64,
        fit_intercept: bool,
        intercept_scaling: f64,
        shrinking: bool,
        random_state: i128,
    ) -> PyResult<Self> {
        let max_iter = non_negative_usize("max_iter", max_iter)?;
        let random_state = non_negative("random_state", random_state)?;
        let options = SvmOptions {
            c: C,
            tolerance: tol,
            max_iterations: max_iter,
            shrinking,
            fit_intercept,
            intercept_scaling,
            seed: random_state,
        };
        options.validate().map_err(analysis_error)?;
        Ok(Self {
            options,
            fitted: None,
        })
    }

    /// Fit to samples ``X`` (n_samples, n_features) and labels ``y`` of two
    /// classes (``+1/-1``, ``0/1``, booleans or any two sortable labels; the
    /// larger one is the positive, "rearranging" class). Returns ``self``.
    ///
    /// Raises ``ValueError`` for a non-finite value (naming its row and
    /// column), mismatched shapes, or not exactly two classes.
    fn fit<'py>(
        slf: &Bound<'py, Self>,
        #[allow(non_snake_case)] X: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, Self>> {
        let py = slf.py();
        let (values, n, d) = samples_arg("X", X)?;
        let (positive, classes) = labels_arg(y, n)?;
        let options = slf.borrow().options;
        let model = stoppable(py, move |stop| {
            LinearSvm::fit_or_stop(&values, d, &positive, &options, stop)
        })?;
        slf.borrow_mut().fitted = Some(Fitted {
            model,
            classes: classes.unbind(),
        });
        Ok(slf.clone())
    }

    /// (n_samples,) float64: decision values ``w . x + b`` (the softness for
    /// standardised structure features); positive on the ``classes_[1]`` side.
    #[allow(non_snake_case)]
    fn decision_function<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (fitted, values) = self.samples_for("decision_function", X)?;
        let model = &fitted.model;
        let f = py.detach(|| model.decision_function(&values));
        Ok(PyArray1::from_vec(py, f))
    }

    /// (n_samples,) labels: ``classes_[1]`` where the decision value is > 0,
    /// else ``classes_[0]`` (same encoding and dtype as the ``y`` of ``fit``).
    #[allow(non_snake_case)]
    fn predict<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let (fitted, values) = self.samples_for("predict", X)?;
        let model = &fitted.model;
        let side: Vec<i64> =
            py.detach(|| model.predict(&values).into_iter().map(i64::from).collect());
        fitted
            .classes
            .bind(py)
            .call_method1("take", (PyArray1::from_vec(py, side),))
    }

    /// Mean accuracy of :meth:`predict` on ``(X, y)``.
    #[allow(non_snake_case)]
    fn score(&self, py: Python<'_>, X: &Bound<'_, PyAny>, y: &Bound<'_, PyAny>) -> PyResult<f64> {
        let predicted = self.predict(py, X)?;
        let numpy = py.import("numpy")?;
        let equal =
            numpy.call_method1("equal", (predicted, numpy.call_method1("asarray", (y,))?))?;
        numpy.call_method1("mean", (equal,))?.extract()
    }

    /// (1, n_features) float64: the weights ``w``.
    #[getter]
    fn coef_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let w = &self.fitted("coef_")?.model.weights;
        Ok(PyArray1::from_slice(py, w)
            .reshape([1, w.len()])?
            .into_any())
    }

    /// (1,) float64: the bias ``b`` (0 without ``fit_intercept``).
    #[getter]
    fn intercept_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(PyArray1::from_vec(
            py,
            vec![self.fitted("intercept_")?.model.bias],
        ))
    }

    /// The two labels seen by ``fit``, sorted; ``classes_[1]`` is positive.
    #[getter]
    fn classes_<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(self.fitted("classes_")?.classes.bind(py).clone())
    }

    /// Passes over the dual variables made by the solver.
    #[getter]
    fn n_iter_(&self) -> PyResult<usize> {
        Ok(self.fitted("n_iter_")?.model.iterations)
    }

    /// Whether the projected-gradient gap fell below ``tol`` within ``max_iter``.
    #[getter]
    fn converged_(&self) -> PyResult<bool> {
        Ok(self.fitted("converged_")?.model.converged)
    }

    /// Number of features seen by ``fit``.
    #[getter]
    fn n_features_in_(&self) -> PyResult<usize> {
        Ok(self.fitted("n_features_in_")?.model.n_features())
    }

    /// Penalty ``C``.
    #[getter(C)]
    fn c(&self) -> f64 {
        self.options.c
    }

    /// Stopping tolerance on the projected-gradient gap.
    #[getter]
    fn tol(&self) -> f64 {
        self.options.tolerance
    }

    /// Most passes over the dual variables.
    #[getter]
    fn max_iter(&self) -> usize {
        self.options.max_iterations
    }

    /// Whether a (regularised) bias is fitted.
    #[getter]
    fn fit_intercept(&self) -> bool {
        self.options.fit_intercept
    }

    /// Value of the constant bias feature.
    #[getter]
    fn intercept_scaling(&self) -> f64 {
        self.options.intercept_scaling
    }

    /// Whether the active set is shrunk.
    #[getter]
    fn shrinking(&self) -> bool {
        self.options.shrinking
    }

    /// Seed of the coordinate order.
    #[getter]
    fn random_state(&self) -> u64 {
        self.options.seed
    }

    fn __repr__(&self) -> String {
        let o = &self.options;
        format!(
            "LinearSVM(C={}, tol={}, max_iter={}, fit_intercept={}, intercept_scaling={}, \
             shrinking={}, random_state={})",
            o.c,
            o.tolerance,
            o.max_iterations,
            if o.fit_intercept { "True" } else { "False" },
            o.intercept_scaling,
            if o.shrinking { "True" } else { "False" },
            o.seed
        )
    }
}

/// Stratified fold assignment for ``folds``-fold cross-validation.
///
/// Each class (the larger label of ``y`` is "rearranging") is shuffled with
/// ``seed`` and dealt round-robin over the folds, the second class continuing
/// where the first stopped, so each fold holds ``n_c // folds`` or one more
/// of each class ``c`` and fold sizes differ by at most one. This is the
/// split :func:`cross_validate` uses (pass it to scikit-learn as
/// ``PredefinedSplit(folds)`` for the same folds).
///
/// Returns
/// -------
/// (n_samples,) int64 array of fold indices in ``0 .. folds - 1``.
///
/// Raises
/// ------
/// ValueError
///     for ``folds < 2``, not exactly two classes, or a class with fewer
///     samples than folds (the message gives the counts).
#[pyfunction]
#[pyo3(signature = (y, folds = 10, seed = 0))]
pub fn stratified_folds<'py>(
    py: Python<'py>,
    y: &Bound<'py, PyAny>,
    folds: i64,
    seed: i128,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let (folds, seed) = (
        non_negative_usize("folds", folds)?,
        non_negative("seed", seed)?,
    );
    let n = y.len()?;
    let (positive, _) = labels_arg(y, n)?;
    let assignment = py
        .detach(|| svm::stratified_folds(&positive, folds, seed))
        .map_err(analysis_error)?;
    Ok(PyArray1::from_vec(
        py,
        assignment.into_iter().map(|k| k as i64).collect(),
    ))
}

/// ``folds``-fold stratified cross-validation of a :class:`LinearSVM` with
/// penalty ``C`` (paper, "ten-fold CV accuracy"; folds of
/// :func:`stratified_folds` with ``seed``).
///
/// Each fold's machine is trained on the other folds, standardised with
/// *their* mean and population deviation; the test fold is standardised the
/// same way. Folds run in parallel with the GIL released; results do not
/// depend on the thread count. The solver's ``random_state`` is ``seed``.
///
/// Returns
/// -------
/// dict with ``C``; the means over folds ``accuracy``, ``balanced_accuracy``,
/// ``recall_rearranging`` (the paper's CV accuracy: the fraction of
/// rearranging test samples with ``S > 0``) and their population standard
/// deviations ``*_std``; and per-fold lists ``fold_accuracy``,
/// ``fold_balanced_accuracy``, ``fold_recall_rearranging``,
/// ``fold_recall_non_rearranging``, ``fold_n_test``.
///
/// Raises
/// ------
/// ValueError
///     as :meth:`LinearSVM.fit` and :func:`stratified_folds`.
#[pyfunction]
#[pyo3(signature = (X, y, C = 1.0, folds = 10, seed = 0, *, tol = 1e-4, max_iter = 1000))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub fn cross_validate<'py>(
    py: Python<'py>,
    X: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    C: f64,
    folds: i64,
    seed: i128,
    tol: f64,
    max_iter: i64,
) -> PyResult<Bound<'py, PyDict>> {
    let (folds, seed) = (
        non_negative_usize("folds", folds)?,
        non_negative("seed", seed)?,
    );
    let max_iter = non_negative_usize("max_iter", max_iter)?;
    let (values, n, d) = samples_arg("X", X)?;
    let (positive, _) = labels_arg(y, n)?;
    let options = cv_options(C, tol, max_iter, seed);
    let scores = stoppable(py, move |stop| {
        svm::cross_validate_or_stop(&values, d, &positive, &options, folds, seed, Some(stop))
    })?;
    cv_dict(py, &scores)
}

/// Choose ``C`` by cross-validation: :func:`cross_validate` (same folds)
/// for every ``C`` of ``grid`` (default: half-decades ``1e-3 .. 1e2``,
/// 11 values); the best is the highest mean accuracy, ties going to the
/// smaller ``C`` (stronger regularisation).
///
/// Returns
/// -------
/// dict with ``best_c`` and ``grid``, the list of :func:`cross_validate`
/// dicts in grid order.
///
/// Raises
/// ------
/// ValueError
///     for an empty grid or a ``C <= 0``, and as :func:`cross_validate`.
#[pyfunction]
#[pyo3(signature = (X, y, grid = None, folds = 10, seed = 0, *, tol = 1e-4, max_iter = 1000))]
#[allow(non_snake_case, clippy::too_many_arguments)]
pub fn select_c<'py>(
    py: Python<'py>,
    X: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    grid: Option<Vec<f64>>,
    folds: i64,
    seed: i128,
    tol: f64,
    max_iter: i64,
) -> PyResult<Bound<'py, PyDict>> {
    let (folds, seed) = (
        non_negative_usize("folds", folds)?,
        non_negative("seed", seed)?,
    );
    let max_iter = non_negative_usize("max_iter", max_iter)?;
    let (values, n, d) = samples_arg("X", X)?;
    let (positive, _) = labels_arg(y, n)?;
    let grid = grid.unwrap_or_else(default_c_grid);
    let options = cv_options(1.0, tol, max_iter, seed);
    let selection: CSelection = stoppable(py, move |stop| {
        svm::select_c_or_stop(
            &values,
            d,
            &positive,
            &grid,
            &options,
            folds,
            seed,
            Some(stop),
        )
    })?;
    let out = PyDict::new(py);
    out.set_item("best_c", selection.best_c)?;
    let list = PyList::empty(py);
    for s in &selection.grid {
        list.append(cv_dict(py, s)?)?;
    }
    out.set_item("grid", list)?;
    Ok(out)
}

/// Add this module's classes and functions to `vmsoft._vmsoft`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyLinearSvm>()?;
    m.add_function(wrap_pyfunction!(stratified_folds, m)?)?;
    m.add_function(wrap_pyfunction!(cross_validate, m)?)?;
    m.add_function(wrap_pyfunction!(select_c, m)?)?;
    Ok(())
}
