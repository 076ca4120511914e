//! Standardisation, the linear support vector machine, stratified
//! cross-validation and the choice of `C` (paper, Methods "Calculation of
//! softness" and Appendix; `docs/physics.md` sec. 6).
//!
//! The classifier is the L2-regularised, L1-loss (hinge) linear SVM
//!
//! ```text
//! min_w  1/2 |w|^2 + C sum_i max(0, 1 - y_i w . x_i)                  (P)
//! ```
//!
//! solved in its dual by the coordinate descent of Hsieh, Chang, Lin, Keerthi
//! and Sundararajan, "A Dual Coordinate Descent Method for Large-scale Linear
//! SVM" (ICML 2008; "Hsieh et al." below):
//!
//! ```text
//! min_a  f(a) = 1/2 a^T Q a - e^T a,   0 <= a_i <= C,   Q_ij = y_i y_j x_i . x_j     (D)
//! ```
//!
//! keeping `w = sum_i y_i a_i x_i` up to date, so that one coordinate step
//! costs two passes over one sample (Hsieh et al. Algorithm 1, eq. (4)-(6)),
//! and with the shrinking of their Sec. 3.2 (Algorithm 3 there): a variable at
//! a bound whose gradient points outwards by more than last pass's extreme
//! projected gradient (`M-bar`, `m-bar`) leaves the active set.
//!
//! The bias is fitted as scikit-learn's `LinearSVC` and liblinear fit it:
//! every sample gets an extra constant feature `intercept_scaling`, so the
//! bias `b = w_{d+1} * intercept_scaling` is regularised together with `w`.
//! With the same `C` and tolerance, weights are therefore comparable with
//! scikit-learn's `LinearSVC(loss="hinge", dual=True)`.
//!
//! Softness (paper eq. in the Appendix, `S = W . F - b`; here `S = w . z + b`
//! with `z` the standardised features) is the decision value of the fitted
//! machine: `S > 0` on the rearranging side (`y = +1`, label `true`).
//!
//! Cross-validation follows the paper's "ten-fold CV accuracy" (Sec.
//! "Properties of softness and cross-validation accuracy"): the data are cut
//! into stratified folds, each fold is predicted by a machine trained on the
//! others with the features standardised by the *training part's* mean and
//! deviation. The paper's accuracy is "the fraction of cells in the
//! rearranging test subset with S > 0", which is [`FoldScore::recall_rearranging`];
//! the overall accuracy and the balanced accuracy are reported beside it.
//!
//! Samples are passed as row-major slices: `x[i * n_features + j]` is feature
//! `j` of sample `i`.

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::random::SplitMix64;

use crate::error::invalid;
use crate::AnalysisError;

/// Width of the blocks the dot products are accumulated in; the solver's
/// rows are zero-padded to a multiple of it.
const LANES: usize = 4;

/// A coordinate whose projected gradient is below this is left alone (it is
/// zero up to rounding; Hsieh et al. Algorithm 1 updates only when `PG != 0`).
const PG_ZERO: f64 = 1e-12;

/// Stream constant that separates the fold shuffle from the solver's
/// permutations when both use the same seed.
const FOLD_STREAM: u64 = 0x5EED_F01D_5EED_F01D;

// ---------------------------------------------------------------------------
// Standardisation
// ---------------------------------------------------------------------------

/// Per-feature standardisation `z_j = (x_j - mean_j) / std_j` (paper,
/// Methods: "We standardize all structural features, so that they all have
/// zero mean and unit variance for the training set").
///
/// `std` is the population deviation (`ddof = 0`, as scikit-learn's
/// `StandardScaler`). A constant feature (all training values equal) gets
/// `mean` = that value and `std = 1`, so it standardises to exactly 0 instead
/// of dividing by zero.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Standardizer {
    /// Training mean of each feature.
    pub mean: Vec<f64>,
    /// Training population standard deviation of each feature (1 for a
    /// constant feature).
    pub std: Vec<f64>,
}

impl Standardizer {
    /// Mean and deviation of each column of the row-major `x`
    /// (`n_samples * n_features` values).
    ///
    /// # Errors
    /// [`AnalysisError::InvalidInput`] for `n_features == 0`, a length that
    /// is not a multiple of `n_features`, or a non-finite value (named by row
    /// and column); [`AnalysisError::TooFewSamples`] for no samples.
    pub fn fit(x: &[f64], n_features: usize) -> Result<Self, AnalysisError> {
        let n = check_matrix(x, n_features, "x")?;
        if n == 0 {
            return Err(AnalysisError::TooFewSamples(
                "cannot standardise: x has no samples".into(),
            ));
        }
        let rows: Vec<usize> = (0..n).collect();
        Ok(Self::fit_rows(x, n_features, &rows))
    }

    /// The standardiser of the selected rows (non-empty, finite values).
    fn fit_rows(x: &[f64], d: usize, rows: &[usize]) -> Self {
        let inv_n = 1.0 / rows.len() as f64;
        let mut sum = vec![0.0; d];
        let mut lo = vec![f64::INFINITY; d];
        let mut hi = vec![f64::NEG_INFINITY; d];
        for &i in rows {
            let row = &x[i * d..(i + 1) * d];
            for j in 0..d {
                sum[j] += row[j];
                lo[j] = lo[j].min(row[j]);
                hi[j] = hi[j].max(row[j]);
            }
        }
        let mean: Vec<f64> = (0..d)
            .map(|j| {
                if lo[j] == hi[j] {
                    lo[j]
                } else {
                    sum[j] * inv_n
                }
            })
            .collect();
        // Second pass on the deviations: no cancellation for large means.
        let mut squares = vec![0.0; d];
        for &i in rows {
            let row = &x[i * d..(i + 1) * d];
            for j in 0..d {
                let dev = row[j] - mean[j];
                squares[j] += dev * dev;
            }
        }
        let std = (0..d)
            .map(|j| {
                let s = (squares[j] * inv_n).sqrt();
                if lo[j] == hi[j] || s == 0.0 {
                    1.0
                } else {
                    s
                }
            })
            .collect();
        Self { mean, std }
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.mean.len()
    }

    /// The standardised copy `(x - mean) / std` of the row-major `x`.
    ///
    /// # Panics
    /// If `x.len()` is not a multiple of the number of features.
    pub fn transform(&self, x: &[f64]) -> Vec<f64> {
        let mut out = x.to_vec();
        self.transform_in_place(&mut out);
        out
    }

    /// Standardise the row-major `x` in place: `x_ij <- (x_ij - mean_j) / std_j`.
    ///
    /// # Panics
    /// If `x.len()` is not a multiple of the number of features.
    pub fn transform_in_place(&self, x: &mut [f64]) {
        let d = self.n_features();
        assert!(
            d > 0 && x.len().is_multiple_of(d),
            "Standardizer: {} values are not whole rows of {d} features",
            x.len()
        );
        for row in x.chunks_exact_mut(d) {
            self.transform_row(row);
        }
    }

    fn transform_row(&self, row: &mut [f64]) {
        for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

// ---------------------------------------------------------------------------
// Options and the fitted machine
// ---------------------------------------------------------------------------

/// Parameters of the dual coordinate descent (Hsieh et al. 2008, Sec. 3).
#[derive(Debug, Clone, Copy)]
pub struct SvmOptions {
    /// Penalty `C` of the hinge loss in (P), the box `0 <= a_i <= C` of (D).
    pub c: f64,
    /// Stop when `max PG - min PG < tolerance` over all variables (the
    /// projected gradient gap, Hsieh et al. Sec. 3.2; scikit-learn's `tol`).
    pub tolerance: f64,
    /// Most passes over the (active) variables.
    pub max_iterations: usize,
    /// Shrink the active set (Hsieh et al. Sec. 3.2).
    pub shrinking: bool,
    /// Fit a bias through an extra constant feature `intercept_scaling`
    /// (regularised, as liblinear and scikit-learn `LinearSVC`).
    pub fit_intercept: bool,
    /// Value of the constant feature when `fit_intercept`.
    pub intercept_scaling: f64,
    /// Seed of the random order of coordinates in each pass.
    pub seed: u64,
}

impl Default for SvmOptions {
    /// `C = 1`, tolerance `1e-4` (scikit-learn `LinearSVC`'s default `tol`),
    /// 1000 passes, shrinking on, a bias with `intercept_scaling = 1`, seed 0.
    fn default() -> Self {
        Self {
            c: 1.0,
            tolerance: 1e-4,
            max_iterations: 1000,
            shrinking: true,
            fit_intercept: true,
            intercept_scaling: 1.0,
            seed: 0,
        }
    }
}

impl SvmOptions {
    /// Check the options as [`LinearSvm::fit`] does: `C`, the tolerance and
    /// (with a bias) `intercept_scaling` positive and finite,
    /// `max_iterations >= 1`.
    ///
    /// # Errors
    /// [`AnalysisError::InvalidInput`] naming the offending option.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        if !(self.c.is_finite() && self.c > 0.0) {
            return Err(invalid(format!(
                "C must be positive and finite, got {}",
                self.c
            )));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(invalid(format!(
                "tolerance must be positive and finite, got {}",
                self.tolerance
            )));
        }
        if self.max_iterations == 0 {
            return Err(invalid("max_iterations must be at least 1"));
        }
        if self.fit_intercept
            && !(self.intercept_scaling.is_finite() && self.intercept_scaling > 0.0)
        {
            return Err(invalid(format!(
                "intercept_scaling must be positive and finite, got {}",
                self.intercept_scaling
            )));
        }
        Ok(())
    }
}

/// A fitted linear SVM: the decision function `f(x) = w . x + b` (softness,
/// paper Appendix `S = W . F - b` with `b -> -b`), positive on the
/// rearranging side.
#[derive(Debug, Clone)]
pub struct LinearSvm {
    /// `w`, one weight per feature.
    pub weights: Vec<f64>,
    /// `b = w_{d+1} * intercept_scaling` (0 without an intercept).
    pub bias: f64,
    /// Passes over the active variables made by the solver.
    pub iterations: usize,
    /// Whether the projected-gradient gap fell below the tolerance over the
    /// whole set before `max_iterations` passes.
    pub converged: bool,
}

impl LinearSvm {
    /// Solve (D) for the row-major `x` (`y.len() * n_features` values) and
    /// labels `y` (`true` = rearranging = `+1`) by dual coordinate descent
    /// (Hsieh et al. Algorithm 1, with the shrinking of Sec. 3.2 if
    /// `options.shrinking`). The data are used as given: standardise first.
    ///
    /// Not reaching the tolerance is no error: see [`LinearSvm::converged`].
    ///
    /// # Errors
    /// [`AnalysisError::InvalidInput`] for inconsistent lengths, a non-finite
    /// value (named by row and column) or bad options (`C <= 0`...);
    /// [`AnalysisError::TooFewSamples`] unless both classes are present.
    pub fn fit(
        x: &[f64],
        n_features: usize,
        y: &[bool],
        options: &SvmOptions,
    ) -> Result<Self, AnalysisError> {
        Self::fit_with_dual(x, n_features, y, options).map(|(model, _)| model)
    }

    /// [`LinearSvm::fit`] that polls `stop` once per pass and ends with
    /// [`AnalysisError::Interrupted`] when it returns `true` (Ctrl-C in an
    /// interactive session). The same model when it is not stopped.
    ///
    /// # Errors
    /// As [`LinearSvm::fit`], and [`AnalysisError::Interrupted`].
    pub fn fit_or_stop(
        x: &[f64],
        n_features: usize,
        y: &[bool],
        options: &SvmOptions,
        stop: Stop<'_>,
    ) -> Result<Self, AnalysisError> {
        Self::solve_rows(x, n_features, y, options, Some(stop)).map(|(model, _)| model)
    }

    /// [`LinearSvm::fit`], also returning the dual solution `a` of (D), one
    /// coefficient per sample in `[0, C]`, with `w = sum_i y_i a_i x_i`
    /// (bias feature included). Samples with `a_i > 0` are the support
    /// vectors; the KKT conditions read `a_i = 0 => y_i f(x_i) >= 1`,
    /// `a_i = C => y_i f(x_i) <= 1`, otherwise `y_i f(x_i) = 1` (to the
    /// tolerance).
    ///
    /// # Errors
    /// As [`LinearSvm::fit`].
    pub fn fit_with_dual(
        x: &[f64],
        n_features: usize,
        y: &[bool],
        options: &SvmOptions,
    ) -> Result<(Self, Vec<f64>), AnalysisError> {
        Self::solve_rows(x, n_features, y, options, None)
    }

    fn solve_rows(
        x: &[f64],
        n_features: usize,
        y: &[bool],
        options: &SvmOptions,
        stop: Option<Stop<'_>>,
    ) -> Result<(Self, Vec<f64>), AnalysisError> {
        let n = check_matrix(x, n_features, "x")?;
        check_labels(y, n)?;
        options.validate()?;
        let rows: Vec<usize> = (0..n).collect();
        let problem = Problem::new(x, n_features, &rows, y, None, options);
        let solution = problem
            .solve(options, stop)
            .ok_or_else(|| interrupted("the SVM fit"))?;
        let model = Self::from_solution(&solution, n_features, options);
        Ok((model, solution.alpha))
    }

    fn from_solution(solution: &Solution, d: usize, options: &SvmOptions) -> Self {
        let bias = if options.fit_intercept {
            solution.w[d] * options.intercept_scaling
        } else {
            0.0
        };
        Self {
            weights: solution.w[..d].to_vec(),
            bias,
            iterations: solution.iterations,
            converged: solution.converged,
        }
    }

    /// Number of features.
    pub fn n_features(&self) -> usize {
        self.weights.len()
    }

    /// The decision value `f(x) = w . x + b` of one sample (`n_features` values).
    pub fn decide(&self, sample: &[f64]) -> f64 {
        sample
            .iter()
            .zip(&self.weights)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            + self.bias
    }

    /// Decision values `f(x_i) = w . x_i + b` of the row-major `x` (the
    /// softness of each sample if `x` is standardised like the training data).
    ///
    /// # Panics
    /// If `x.len()` is not a multiple of the number of features.
    pub fn decision_function(&self, x: &[f64]) -> Vec<f64> {
        let d = self.n_features();
        assert!(
            d > 0 && x.len().is_multiple_of(d),
            "LinearSvm: {} values are not whole rows of {d} features",
            x.len()
        );
        x.chunks_exact(d).map(|row| self.decide(row)).collect()
    }

    /// Predicted labels `f(x_i) > 0` (`true` = rearranging).
    ///
    /// # Panics
    /// If `x.len()` is not a multiple of the number of features.
    pub fn predict(&self, x: &[f64]) -> Vec<bool> {
        self.decision_function(x)
            .into_iter()
            .map(|f| f > 0.0)
            .collect()
    }
}

// ---------------------------------------------------------------------------
// The solver
// ---------------------------------------------------------------------------

/// The training problem in the solver's layout: every sample one contiguous,
/// zero-padded row of `stride` values (features, then the bias feature).
struct Problem {
    rows: Vec<f64>,
    stride: usize,
    /// `y_i = +-1`.
    y: Vec<f64>,
    /// `Q_ii = x_i . x_i` (bias feature included).
    q_diag: Vec<f64>,
}

/// The result of [`Problem::solve`].
struct Solution {
    /// `w` over the padded row layout (bias weight at index `d`).
    w: Vec<f64>,
    alpha: Vec<f64>,
    iterations: usize,
    converged: bool,
}

impl Problem {
    /// The selected rows of `x`, standardised by `scaler` if given.
    fn new(
        x: &[f64],
        d: usize,
        rows: &[usize],
        y: &[bool],
        scaler: Option<&Standardizer>,
        options: &SvmOptions,
    ) -> Self {
        let width = d + usize::from(options.fit_intercept);
        let stride = width.div_ceil(LANES) * LANES;
        let mut data = vec![0.0; rows.len() * stride];
        let mut labels = Vec::with_capacity(rows.len());
        let mut q_diag = Vec::with_capacity(rows.len());
        for (out, &i) in data.chunks_exact_mut(stride).zip(rows) {
            out[..d].copy_from_slice(&x[i * d..(i + 1) * d]);
            if let Some(s) = scaler {
                s.transform_row(&mut out[..d]);
            }
            if options.fit_intercept {
                out[d] = options.intercept_scaling;
            }
            q_diag.push(dot(out, out));
            labels.push(if y[i] { 1.0 } else { -1.0 });
        }
        Self {
            rows: data,
            stride,
            y: labels,
            q_diag,
        }
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.stride..(i + 1) * self.stride]
    }

    /// Dual coordinate descent on (D) (Hsieh et al. Algorithm 1; with
    /// `options.shrinking`, their Algorithm 3 of Sec. 3.2).
    ///
    /// One pass visits the active variables in a fresh random order. For
    /// variable `i`, `G = y_i w . x_i - 1` is the gradient of (D), `PG` its
    /// projection on the box (`min(G, 0)` at `a_i = 0`, `max(G, 0)` at
    /// `a_i = C`), and the step `a_i <- clip(a_i - G / Q_ii, 0, C)` solves
    /// the one-variable problem exactly (eq. (4)-(6)). With shrinking, a
    /// variable at 0 with `G > M-bar`, or at `C` with `G < m-bar`, leaves the
    /// active set, `M-bar` / `m-bar` being the previous pass's largest /
    /// smallest `PG` (replaced by `+inf` / `-inf` when not positive / not
    /// negative). When `max PG - min PG < tolerance` over the active set, the
    /// set is restored and the bounds reset; the solver stops only when the
    /// gap is below the tolerance in a pass over all variables.
    fn solve(&self, options: &SvmOptions, stop: Option<Stop<'_>>) -> Option<Solution> {
        let n = self.y.len();
        let c = options.c;
        let mut w = vec![0.0; self.stride];
        let mut alpha = vec![0.0; n];
        let mut active: Vec<usize> = (0..n).collect();
        let mut rng = SplitMix64::new(options.seed);
        let mut bound_max = f64::INFINITY;
        let mut bound_min = f64::NEG_INFINITY;
        let mut iterations = 0;
        let mut converged = false;

        while iterations < options.max_iterations {
            if stop.is_some_and(|stop| stop()) {
                return None;
            }
            iterations += 1;
            rng.shuffle(&mut active);
            let mut pg_max = f64::NEG_INFINITY;
            let mut pg_min = f64::INFINITY;
            let mut kept = 0;
            for s in 0..active.len() {
                let i = active[s];
                let xi = self.row(i);
                let yi = self.y[i];
                let g = yi * dot(&w, xi) - 1.0;
                let a = alpha[i];
                let pg = if a == 0.0 {
                    if options.shrinking && g > bound_max {
                        continue;
                    }
                    g.min(0.0)
                } else if a == c {
                    if options.shrinking && g < bound_min {
                        continue;
                    }
                    g.max(0.0)
                } else {
                    g
                };
                active[kept] = i;
                kept += 1;
                pg_max = pg_max.max(pg);
                pg_min = pg_min.min(pg);
                if pg.abs() > PG_ZERO {
                    let q = self.q_diag[i];
                    // A zero sample (possible without a bias feature) has
                    // G = -1 whatever w: (D) is linear in a_i, minimal at C.
                    let updated = if q > 0.0 {
                        (a - g / q).clamp(0.0, c)
                    } else {
                        c
                    };
                    alpha[i] = updated;
                    axpy(&mut w, (updated - a) * yi, xi);
                }
            }
            active.truncate(kept);

            if pg_max - pg_min < options.tolerance {
                if active.len() == n {
                    converged = true;
                    break;
                }
                active.clear();
                active.extend(0..n);
                bound_max = f64::INFINITY;
                bound_min = f64::NEG_INFINITY;
                continue;
            }
            bound_max = if pg_max <= 0.0 { f64::INFINITY } else { pg_max };
            bound_min = if pg_min >= 0.0 {
                f64::NEG_INFINITY
            } else {
                pg_min
            };
        }
        Some(Solution {
            w,
            alpha,
            iterations,
            converged,
        })
    }
}

/// A request to stop, polled once per pass of the solver: `true` stops it
/// (the caller then gets [`AnalysisError::Interrupted`]). It may be called
/// from worker threads.
pub type Stop<'a> = &'a (dyn Fn() -> bool + Sync);

fn interrupted(what: &str) -> AnalysisError {
    AnalysisError::Interrupted(format!("{what} stopped before it finished"))
}

/// `a . b` over rows padded to whole blocks of [`LANES`], in a fixed order
/// (so results do not depend on the thread running it).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; LANES];
    for (ca, cb) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for k in 0..LANES {
            acc[k] += ca[k] * cb[k];
        }
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3])
}

/// `w += t x` over padded rows.
#[inline]
fn axpy(w: &mut [f64], t: f64, x: &[f64]) {
    for (wk, xk) in w.iter_mut().zip(x) {
        *wk += t * xk;
    }
}

// ---------------------------------------------------------------------------
// Input checks
// ---------------------------------------------------------------------------

/// Number of rows of the row-major `x`; every value must be finite.
fn check_matrix(x: &[f64], d: usize, name: &str) -> Result<usize, AnalysisError> {
    if d == 0 {
        return Err(invalid("n_features must be at least 1"));
    }
    if !x.len().is_multiple_of(d) {
        return Err(invalid(format!(
            "{name} has {} values, not a whole number of rows of n_features = {d}",
            x.len()
        )));
    }
    if let Some(k) = x.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!(
            "{name}[row {}, column {}] = {} is not finite",
            k / d,
            k % d,
            x[k]
        )));
    }
    Ok(x.len() / d)
}

/// Class counts `(rearranging, non-rearranging)`.
fn class_counts(y: &[bool]) -> (usize, usize) {
    let positives = y.iter().filter(|&&v| v).count();
    (positives, y.len() - positives)
}

/// `y` must have one label per row and contain both classes.
fn check_labels(y: &[bool], n: usize) -> Result<(), AnalysisError> {
    if y.len() != n {
        return Err(invalid(format!(
            "y has {} labels but x has {n} rows",
            y.len()
        )));
    }
    let (positives, negatives) = class_counts(y);
    if positives == 0 || negatives == 0 {
        return Err(AnalysisError::TooFewSamples(format!(
            "an SVM needs both classes, got {positives} rearranging (true) and \
             {negatives} non-rearranging (false) samples"
        )));
    }
    Ok(())
}

// ---------------------------------------------------------------------------
// Cross-validation
// ---------------------------------------------------------------------------

/// Stratified fold assignment for `folds`-fold cross-validation: the fold
/// index (`0..folds`) of every sample.
///
/// The rearranging samples are shuffled with `seed` and dealt round-robin to
/// folds `0, 1, ...`; the non-rearranging ones likewise, continuing with the
/// fold after the last rearranging one, so every fold gets `n_c / folds` or
/// one more of each class `c` and fold sizes differ by at most one.
///
/// # Errors
/// [`AnalysisError::InvalidInput`] for `folds < 2`;
/// [`AnalysisError::TooFewSamples`] (with the counts) if a class has fewer
/// samples than folds.
pub fn stratified_folds(y: &[bool], folds: usize, seed: u64) -> Result<Vec<usize>, AnalysisError> {
    if folds < 2 {
        return Err(invalid(format!(
            "cross-validation needs at least 2 folds, got {folds}"
        )));
    }
    let mut positives: Vec<usize> = (0..y.len()).filter(|&i| y[i]).collect();
    let mut negatives: Vec<usize> = (0..y.len()).filter(|&i| !y[i]).collect();
    if positives.len() < folds || negatives.len() < folds {
        return Err(AnalysisError::TooFewSamples(format!(
            "{folds}-fold cross-validation needs at least {folds} samples of each class, \
             got {} rearranging and {} non-rearranging",
            positives.len(),
            negatives.len()
        )));
    }
    let mut rng = SplitMix64::new(seed ^ FOLD_STREAM);
    rng.shuffle(&mut positives);
    rng.shuffle(&mut negatives);
    let mut fold = vec![0; y.len()];
    for (k, &i) in positives.iter().enumerate() {
        fold[i] = k % folds;
    }
    let offset = positives.len() % folds;
    for (k, &i) in negatives.iter().enumerate() {
        fold[i] = (offset + k) % folds;
    }
    Ok(fold)
}

/// Scores of the machine trained on all folds but one, on that fold.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FoldScore {
    /// Fraction of test samples classified correctly.
    pub accuracy: f64,
    /// Mean of the two recalls (insensitive to class imbalance).
    pub balanced_accuracy: f64,
    /// Fraction of rearranging test samples with `S > 0`: the paper's
    /// "classification accuracy" (Sec. "Properties of softness and
    /// cross-validation accuracy").
    pub recall_rearranging: f64,
    /// Fraction of non-rearranging test samples with `S <= 0`.
    pub recall_non_rearranging: f64,
    /// Number of test samples.
    pub n_test: usize,
}

/// `folds`-fold cross-validation scores at one `C` (paper, "ten-fold CV
/// accuracy"): per-fold scores and their means and population standard
/// deviations (`ddof = 0`) over folds.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CvScores {
    /// The penalty `C`.
    pub c: f64,
    /// Scores of each fold, in fold order.
    pub folds: Vec<FoldScore>,
    /// Mean accuracy over folds.
    pub accuracy: f64,
    /// Standard deviation of the accuracy over folds.
    pub accuracy_std: f64,
    /// Mean balanced accuracy over folds.
    pub balanced_accuracy: f64,
    /// Standard deviation of the balanced accuracy over folds.
    pub balanced_accuracy_std: f64,
    /// Mean recall of the rearranging class (the paper's CV accuracy).
    pub recall_rearranging: f64,
    /// Standard deviation of that recall over folds.
    pub recall_rearranging_std: f64,
}

impl CvScores {
    fn from_folds(c: f64, folds: Vec<FoldScore>) -> Self {
        let (accuracy, accuracy_std) = mean_std(folds.iter().map(|f| f.accuracy));
        let (balanced_accuracy, balanced_accuracy_std) =
            mean_std(folds.iter().map(|f| f.balanced_accuracy));
        let (recall_rearranging, recall_rearranging_std) =
            mean_std(folds.iter().map(|f| f.recall_rearranging));
        Self {
            c,
            folds,
            accuracy,
            accuracy_std,
            balanced_accuracy,
            balanced_accuracy_std,
            recall_rearranging,
            recall_rearranging_std,
        }
    }
}

/// Mean and population standard deviation.
fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    let var = values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Train on every fold but `k` (standardised with the training part's mean
/// and deviation) and score fold `k`.
fn fold_score(
    x: &[f64],
    d: usize,
    y: &[bool],
    assignment: &[usize],
    k: usize,
    options: &SvmOptions,
    stop: Option<Stop<'_>>,
) -> Option<FoldScore> {
    let train: Vec<usize> = (0..y.len()).filter(|&i| assignment[i] != k).collect();
    let scaler = Standardizer::fit_rows(x, d, &train);
    let problem = Problem::new(x, d, &train, y, Some(&scaler), options);
    let model = LinearSvm::from_solution(&problem.solve(options, stop)?, d, options);

    let mut sample = vec![0.0; d];
    let (mut tp, mut positives, mut tn, mut negatives) = (0usize, 0usize, 0usize, 0usize);
    for i in (0..y.len()).filter(|&i| assignment[i] == k) {
        sample.copy_from_slice(&x[i * d..(i + 1) * d]);
        scaler.transform_row(&mut sample);
        let predicted = model.decide(&sample) > 0.0;
        if y[i] {
            positives += 1;
            tp += usize::from(predicted);
        } else {
            negatives += 1;
            tn += usize::from(!predicted);
        }
    }
    let n_test = positives + negatives;
    let recall_rearranging = tp as f64 / positives as f64;
    let recall_non_rearranging = tn as f64 / negatives as f64;
    Some(FoldScore {
        accuracy: (tp + tn) as f64 / n_test as f64,
        balanced_accuracy: 0.5 * (recall_rearranging + recall_non_rearranging),
        recall_rearranging,
        recall_non_rearranging,
        n_test,
    })
}

/// Cross-validation scores for every `C` of `grid` (all (C, fold) pairs in
/// parallel; collected in order, so independent of the thread count).
#[allow(clippy::too_many_arguments)]
fn cross_validate_grid(
    x: &[f64],
    d: usize,
    y: &[bool],
    grid: &[f64],
    options: &SvmOptions,
    folds: usize,
    seed: u64,
    stop: Option<Stop<'_>>,
) -> Result<Vec<CvScores>, AnalysisError> {
    let n = check_matrix(x, d, "x")?;
    check_labels(y, n)?;
    options.validate()?;
    let per_c: Vec<SvmOptions> = grid.iter().map(|&c| SvmOptions { c, ..*options }).collect();
    for o in &per_c {
        o.validate()?;
    }
    let assignment = stratified_folds(y, folds, seed)?;
    let scores: Vec<FoldScore> = (0..per_c.len() * folds)
        .into_par_iter()
        .map(|job| fold_score(x, d, y, &assignment, job % folds, &per_c[job / folds], stop))
        .collect::<Option<_>>()
        .ok_or_else(|| interrupted("the cross-validation"))?;
    let mut scores = scores.into_iter();
    Ok(per_c
        .iter()
        .map(|o| CvScores::from_folds(o.c, scores.by_ref().take(folds).collect()))
        .collect())
}

/// `folds`-fold stratified cross-validation ([`stratified_folds`] with
/// `seed`) of the SVM with `options` (paper, "ten-fold CV accuracy";
/// `docs/physics.md` sec. 6). Each fold's machine is trained on the other
/// folds standardised with *their* mean and deviation ([`Standardizer`]),
/// and the test fold is standardised the same way. Folds run in parallel
/// (rayon); the result does not depend on the number of threads.
///
/// # Errors
/// As [`LinearSvm::fit`] and [`stratified_folds`].
pub fn cross_validate(
    x: &[f64],
    n_features: usize,
    y: &[bool],
    options: &SvmOptions,
    folds: usize,
    seed: u64,
) -> Result<CvScores, AnalysisError> {
    cross_validate_or_stop(x, n_features, y, options, folds, seed, None)
}

/// [`cross_validate`], polling `stop` once per pass of each fold's solver
/// ([`LinearSvm::fit_or_stop`]); `None` never stops.
///
/// # Errors
/// As [`cross_validate`], and [`AnalysisError::Interrupted`].
pub fn cross_validate_or_stop(
    x: &[f64],
    n_features: usize,
    y: &[bool],
    options: &SvmOptions,
    folds: usize,
    seed: u64,
    stop: Option<Stop<'_>>,
) -> Result<CvScores, AnalysisError> {
    let mut grid = cross_validate_grid(x, n_features, y, &[options.c], options, folds, seed, stop)?;
    Ok(grid.remove(0))
}

/// The default grid of `C` for [`select_c`]: half-decades from `1e-3` to
/// `1e2` (11 values, ascending).
pub fn default_c_grid() -> Vec<f64> {
    const SQRT_10: f64 = 3.162_277_660_168_379_5;
    let decades = [1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2];
    let mut grid = Vec::with_capacity(11);
    for (k, &c) in decades.iter().enumerate() {
        grid.push(c);
        if k + 1 < decades.len() {
            grid.push(c * SQRT_10);
        }
    }
    grid
}

/// The cross-validated choice of `C` (paper, Methods; `docs/physics.md`
/// sec. 6: "parameter C chosen by cross-validation").
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CSelection {
    /// The `C` of highest mean CV accuracy (the smallest such `C` on ties).
    pub best_c: f64,
    /// Scores of every `C`, in grid order.
    pub grid: Vec<CvScores>,
}

/// [`cross_validate`] for every `C` of `grid` (same folds for all; other
/// options from `options`) and the `C` of best mean accuracy; ties go to the
/// smaller `C` (stronger regularisation).
///
/// # Errors
/// [`AnalysisError::InvalidInput`] for an empty grid or a `C <= 0` in it;
/// otherwise as [`cross_validate`].
pub fn select_c(
    x: &[f64],
    n_features: usize,
    y: &[bool],
    grid: &[f64],
    options: &SvmOptions,
    folds: usize,
    seed: u64,
) -> Result<CSelection, AnalysisError> {
    select_c_or_stop(x, n_features, y, grid, options, folds, seed, None)
}

/// [`select_c`], polling `stop` as [`cross_validate_or_stop`] does.
///
/// # Errors
/// As [`select_c`], and [`AnalysisError::Interrupted`].
#[allow(clippy::too_many_arguments)]
pub fn select_c_or_stop(
    x: &[f64],
    n_features: usize,
    y: &[bool],
    grid: &[f64],
    options: &SvmOptions,
    folds: usize,
    seed: u64,
    stop: Option<Stop<'_>>,
) -> Result<CSelection, AnalysisError> {
    if grid.is_empty() {
        return Err(invalid("the grid of C values is empty"));
    }
    let scores = cross_validate_grid(x, n_features, y, grid, options, folds, seed, stop)?;
    Ok(CSelection::of_scores(scores))
}

impl CSelection {
    /// The selection among `scores` (the [`cross_validate`] scores of each
    /// `C`, in grid order, not empty): the `C` of best mean accuracy, ties
    /// to the smaller `C`, as [`select_c`] chooses. For a caller that
    /// scores the grid one `C` at a time (to report progress, or stop).
    pub fn of_scores(scores: Vec<CvScores>) -> Self {
        let mut best = &scores[0];
        for s in &scores[1..] {
            if s.accuracy > best.accuracy || (s.accuracy == best.accuracy && s.c < best.c) {
                best = s;
            }
        }
        Self {
            best_c: best.c,
            grid: scores,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_dot_matches_plain_sum() {
        let a: Vec<f64> = (0..8).map(|k| k as f64 * 0.5).collect();
        let b: Vec<f64> = (0..8).map(|k| 1.0 - k as f64).collect();
        let plain: f64 = a.iter().zip(&b).map(|(p, q)| p * q).sum();
        assert!((dot(&a, &b) - plain).abs() < 1e-12);
    }

    #[test]
    fn default_grid_is_half_decades() {
        let g = default_c_grid();
        assert_eq!(g.len(), 11);
        assert_eq!(g[0], 1e-3);
        assert_eq!(g[10], 1e2);
        for pair in g.windows(2) {
            assert!((pair[1] / pair[0] - 10f64.sqrt()).abs() < 1e-12);
        }
    }
}
