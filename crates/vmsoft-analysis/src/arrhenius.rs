//! Arrhenius decomposition of the rearrangement probability (the paper's
//! Sec. III D, Eq. `P_R(S) = exp(Sigma(S) - DeltaE(S)/T)` and Fig.
//! "Arrhenius"; `docs/physics.md` sec. 8).
//!
//! For every softness bin, `ln P_R(S)` measured at several temperatures (or
//! effective temperatures `T_eff` of the active model) is fitted as a straight
//! line in `1/T`: the intercept is the configurational term `Sigma(S)`, minus
//! the slope the energy barrier `DeltaE(S)`. Where the lines of all bins
//! cross, `P_R` stops depending on `S`: the "onset" temperature `T_0` above
//! which structure no longer predicts rearrangements.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::invalid;
use crate::information::{wilson_interval, BinnedRate, WILSON_Z};
use crate::AnalysisError;

/// A straight line `y = intercept + slope x` fitted by (weighted) least
/// squares, with its parameter uncertainties.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct LinearFit {
    /// Fitted slope `b`.
    pub slope: f64,
    /// Fitted intercept `a` (the value at `x = 0`).
    pub intercept: f64,
    /// Standard error of the slope, `sqrt(var b)`.
    pub slope_error: f64,
    /// Standard error of the intercept, `sqrt(var a)`.
    pub intercept_error: f64,
    /// Covariance of intercept and slope, `cov(a, b)`.
    pub covariance: f64,
    /// `chi^2 = sum_i w_i (y_i - a - b x_i)^2`; with unit weights (no sigma
    /// given) the residual sum of squares.
    pub chi_squared: f64,
    /// Degrees of freedom, `points - 2`.
    pub degrees_of_freedom: usize,
    /// Number of points fitted.
    pub points: usize,
    /// `true` when the points carried standard errors (weights
    /// `w_i = 1 / sigma_i^2`, parameter errors from them alone); `false` for
    /// unit weights with parameter errors scaled by the residual variance
    /// `chi^2 / (points - 2)`.
    pub weighted: bool,
}

impl LinearFit {
    /// The line at `x`: `intercept + slope x`.
    pub fn predict(&self, x: f64) -> f64 {
        self.intercept + self.slope * x
    }

    /// Standard error of the line at `x`:
    /// `sqrt(var a + 2 x cov(a, b) + x^2 var b)`.
    pub fn prediction_error(&self, x: f64) -> f64 {
        let var = self.intercept_error.powi(2)
            + 2.0 * x * self.covariance
            + x * x * self.slope_error.powi(2);
        var.max(0.0).sqrt()
    }
}

/// Weighted least-squares straight line through `(x_i, y_i)`.
///
/// With `sigma`: weights `w_i = 1/sigma_i^2`, `W = sum w`, weighted means
/// `x_w`, `y_w`, `S_xx = sum w (x - x_w)^2`; then `b = sum w (x - x_w)(y - y_w)
/// / S_xx`, `a = y_w - b x_w`, `var b = 1/S_xx`, `var a = 1/W + x_w^2/S_xx`,
/// `cov(a, b) = -x_w/S_xx` (errors from the given sigma alone, not rescaled
/// by `chi^2`). Needs at least 2 points with distinct `x` and all
/// `sigma_i > 0` finite.
///
/// Without `sigma`: unit weights, and the variances above are multiplied by
/// the residual variance `s^2 = chi^2 / (n - 2)`; needs at least 3 points.
pub fn weighted_linear_fit(
    x: &[f64],
    y: &[f64],
    sigma: Option<&[f64]>,
) -> Result<LinearFit, AnalysisError> {
    let n = x.len();
    if y.len() != n {
        return Err(invalid(format!(
            "linear fit: {n} x values but {} y values",
            y.len()
        )));
    }
    if let Some(s) = sigma {
        if s.len() != n {
            return Err(invalid(format!(
                "linear fit: {n} points but {} standard errors",
                s.len()
            )));
        }
        if let Some(i) = s.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(invalid(format!(
                "linear fit: standard error {i} must be finite and positive, got {}",
                s[i]
            )));
        }
    }
    if let Some(i) = x
        .iter()
        .zip(y)
        .position(|(a, b)| !(a.is_finite() && b.is_finite()))
    {
        return Err(invalid(format!(
            "linear fit: point {i} is not finite ({}, {})",
            x[i], y[i]
        )));
    }
    let needed = if sigma.is_some() { 2 } else { 3 };
    if n < needed {
        return Err(AnalysisError::TooFewSamples(format!(
            "linear fit needs at least {needed} points{}, got {n}",
            if sigma.is_some() {
                ""
            } else {
                " without standard errors"
            }
        )));
    }
    let weight = |i: usize| sigma.map_or(1.0, |s| 1.0 / (s[i] * s[i]));
    let w_sum: f64 = (0..n).map(weight).sum();
    let x_mean = (0..n).map(|i| weight(i) * x[i]).sum::<f64>() / w_sum;
    let y_mean = (0..n).map(|i| weight(i) * y[i]).sum::<f64>() / w_sum;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for i in 0..n {
        let dx = x[i] - x_mean;
        sxx += weight(i) * dx * dx;
        sxy += weight(i) * dx * (y[i] - y_mean);
    }
    if sxx.is_nan() || sxx <= 0.0 {
        return Err(AnalysisError::TooFewSamples(
            "linear fit: all x values are equal".into(),
        ));
    }
    let slope = sxy / sxx;
    let intercept = y_mean - slope * x_mean;
    let chi_squared: f64 = (0..n)
        .map(|i| weight(i) * (y[i] - intercept - slope * x[i]).powi(2))
        .sum();
    let dof = n - 2;
    let scale = if sigma.is_some() {
        1.0
    } else {
        chi_squared / dof as f64
    };
    let var_slope = scale / sxx;
    let var_intercept = scale * (1.0 / w_sum + x_mean * x_mean / sxx);
    Ok(LinearFit {
        slope,
        intercept,
        slope_error: var_slope.sqrt(),
        intercept_error: var_intercept.sqrt(),
        covariance: -scale * x_mean / sxx,
        chi_squared,
        degrees_of_freedom: dof,
        points: n,
        weighted: sigma.is_some(),
    })
}

/// The Arrhenius fit of one softness bin:
/// `ln P_R(S) = Sigma(S) - DeltaE(S) / T` (paper Eq. "arr").
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ArrheniusBin {
    /// Softness at the bin centre.
    pub softness: f64,
    /// `Sigma(S)`, the configurational (entropic) term: the intercept of
    /// `ln P_R` against `1/T`; `null` when the bin could not be fitted.
    pub sigma: Option<f64>,
    /// Standard error of `Sigma(S)`.
    pub sigma_error: Option<f64>,
    /// `DeltaE(S)`, the energy barrier: minus the slope of `ln P_R`
    /// against `1/T`.
    pub delta_e: Option<f64>,
    /// Standard error of `DeltaE(S)`.
    pub delta_e_error: Option<f64>,
    /// Temperatures at which the bin had at least one event (the points of
    /// the fit).
    pub temperatures_used: usize,
    /// The underlying fit of `y = ln P_R` against `x = 1/T` (intercept
    /// `Sigma`, slope `-DeltaE`); `null` with fewer than two distinct
    /// temperatures.
    pub fit: Option<LinearFit>,
}

/// The Arrhenius decomposition over all softness bins, with the onset
/// temperature where the lines cross (paper Sec. III D, Fig. "Arrhenius").
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ArrheniusFit {
    /// One fit per softness bin, in bin order.
    pub bins: Vec<ArrheniusBin>,
    /// Onset temperature `T_0 = 1/u*` (see [`onset_of_lines`]); `null`
    /// with fewer than two fitted bins, parallel lines, or `u* <= 0`.
    pub onset_temperature: Option<f64>,
    /// Standard error of `T_0` propagated from the line parameters
    /// (`sigma_T = sigma_u / u*^2`).
    pub onset_temperature_error: Option<f64>,
    /// Jackknife standard error of `T_0` over the fitted bins (leave one
    /// bin out); it also measures how far the lines are from one common
    /// crossing. `null` with fewer than three fitted bins.
    pub onset_temperature_jackknife_error: Option<f64>,
    /// The weighted mean `ln P_R` of the lines at `1/T_0`: the (nearly
    /// softness-independent) log rate at the onset.
    pub onset_log_rate: Option<f64>,
    /// Weighted standard deviation of `ln P_R` across the lines at `1/T_0`;
    /// 0 when all lines cross in one point.
    pub onset_spread: Option<f64>,
    /// Number of bins whose lines entered the onset estimate.
    pub lines_used: usize,
}

/// Where a family of lines `y_b(u) = a_b + s_b u` comes closest to one
/// point (see [`onset_of_lines`]).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Onset {
    /// The abscissa `u*` of minimal weighted spread (for Arrhenius lines,
    /// `1/T_0`).
    pub position: f64,
    /// Standard error of `u*` propagated from the line parameters.
    pub position_error: f64,
    /// Jackknife (leave one line out) standard error of `u*`; `null` with
    /// fewer than three lines.
    pub position_jackknife_error: Option<f64>,
    /// Weighted mean of the lines at `u*`.
    pub value: f64,
    /// Weighted standard deviation of the lines at `u*`.
    pub spread: f64,
    /// Number of lines used.
    pub lines: usize,
}

/// `u*` minimising `V(u) = sum_b w_b (y_b(u) - m(u))^2` with
/// `m(u) = sum_b w_b y_b(u) / W`: writing `da_b = a_b - a_w`,
/// `ds_b = s_b - s_w` (deviations from the weighted means),
/// `V(u) = sum_b w_b (da_b + ds_b u)^2` and
/// `u* = - sum_b w_b da_b ds_b / sum_b w_b ds_b^2`.
fn crossing(a: &[f64], s: &[f64], w: &[f64]) -> Option<(f64, f64, f64)> {
    let w_sum: f64 = w.iter().sum();
    if a.len() < 2 || w_sum.is_nan() || w_sum <= 0.0 {
        return None;
    }
    let a_mean = a.iter().zip(w).map(|(a, w)| a * w).sum::<f64>() / w_sum;
    let s_mean = s.iter().zip(w).map(|(s, w)| s * w).sum::<f64>() / w_sum;
    let (mut c, mut d) = (0.0, 0.0);
    for b in 0..a.len() {
        let (da, ds) = (a[b] - a_mean, s[b] - s_mean);
        c += w[b] * da * ds;
        d += w[b] * ds * ds;
    }
    // Parallel lines (all slopes equal to rounding) never cross.
    let scale = s
        .iter()
        .map(|v| v * v)
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    if d.is_nan() || d <= 1e-24 * scale * w_sum {
        return None;
    }
    Some((-c / d, d, w_sum))
}

/// The point where the lines `y_b(u) = intercept_b + slope_b u` come
/// closest to crossing (paper Sec. III D: the Arrhenius lines of all
/// softness bins cross at the onset temperature, `u* = 1/T_0`).
///
/// `u*` minimises the weighted variance of the lines,
/// `V(u) = sum_b w_b (y_b(u) - m(u))^2`, `m(u) = sum_b w_b y_b(u) / W`, in
/// closed form `u* = - sum_b w_b da_b ds_b / sum_b w_b ds_b^2` with `da_b`,
/// `ds_b` the deviations of intercept and slope from their weighted means.
/// Weights `w_b = 1 / slope_error_b^2` (for lines fitted on the same
/// temperatures the variance of a line is proportional to that of its
/// slope at every `u`); unit weights if any slope error is zero or not
/// finite. For lines through one common point, `u*` is that point exactly.
///
/// Errors: `position_error` by linear propagation with the weights held
/// fixed, `du*/da_b = -w_b ds_b / D`, `du*/ds_b = -w_b (da_b + 2 u* ds_b) / D`,
/// `D = sum_b w_b ds_b^2`, and each line's own `var a`, `var s`, `cov(a, s)`;
/// `position_jackknife_error` from leaving out one line at a time,
/// `sqrt((B - 1)/B sum_b (u*_(b) - mean)^2)`.
///
/// `None` with fewer than two lines or when all slopes are equal.
pub fn onset_of_lines(lines: &[LinearFit]) -> Option<Onset> {
    let a: Vec<f64> = lines.iter().map(|l| l.intercept).collect();
    let s: Vec<f64> = lines.iter().map(|l| l.slope).collect();
    let w: Vec<f64> = if lines
        .iter()
        .all(|l| l.slope_error.is_finite() && l.slope_error > 0.0)
    {
        lines.iter().map(|l| 1.0 / l.slope_error.powi(2)).collect()
    } else {
        vec![1.0; lines.len()]
    };
    let (u, d, w_sum) = crossing(&a, &s, &w)?;
    let a_mean = a.iter().zip(&w).map(|(a, w)| a * w).sum::<f64>() / w_sum;
    let s_mean = s.iter().zip(&w).map(|(s, w)| s * w).sum::<f64>() / w_sum;
    let mut var_u = 0.0;
    let mut spread2 = 0.0;
    for (b, line) in lines.iter().enumerate() {
        let (da, ds) = (a[b] - a_mean, s[b] - s_mean);
        let g_a = -w[b] * ds / d;
        let g_s = -w[b] * (da + 2.0 * u * ds) / d;
        var_u += g_a * g_a * line.intercept_error.powi(2)
            + 2.0 * g_a * g_s * line.covariance
            + g_s * g_s * line.slope_error.powi(2);
        spread2 += w[b] * (da + ds * u).powi(2);
    }
    let jackknife = if lines.len() >= 3 {
        let mut leave_out = Vec::with_capacity(lines.len());
        for b in 0..lines.len() {
            let keep = |v: &[f64]| -> Vec<f64> {
                v.iter()
                    .enumerate()
                    .filter(|&(j, _)| j != b)
                    .map(|(_, &x)| x)
                    .collect()
            };
            leave_out.push(crossing(&keep(&a), &keep(&s), &keep(&w)).map(|r| r.0));
        }
        let values: Option<Vec<f64>> = leave_out.into_iter().collect();
        values.map(|v| {
            let nb = v.len() as f64;
            let mean = v.iter().sum::<f64>() / nb;
            ((nb - 1.0) / nb * v.iter().map(|x| (x - mean).powi(2)).sum::<f64>()).sqrt()
        })
    } else {
        None
    };
    Some(Onset {
        position: u,
        position_error: var_u.max(0.0).sqrt(),
        position_jackknife_error: jackknife,
        value: a_mean + s_mean * u,
        spread: (spread2 / w_sum).max(0.0).sqrt(),
        lines: lines.len(),
    })
}

/// Arrhenius decomposition `ln P_R(S) = Sigma(S) - DeltaE(S)/T` (paper
/// Sec. III D, Eq. "arr", Fig. "Arrhenius"): `rates[k]` is `P_R(S)` measured
/// at `temperatures[k]` (or `T_eff`), all on the same softness bins (edges
/// compared exactly; pool runs with [`BinnedRate::merge`] first).
///
/// Per bin: points `(1/T_k, ln(k_b/n_b))` for the temperatures at which the
/// bin has at least one event, weighted by the log-space error from the
/// Wilson 68 % interval, `sigma_ln = (ln upper - ln lower) / 2`, which tends
/// to the binomial `sqrt((1 - p) / (n p))` for many events and stays finite
/// and symmetric in `ln P_R` for few (recomputed from `counts` and `events`).
/// Fitted by [`weighted_linear_fit`] when there are at least two distinct
/// temperatures: `Sigma = intercept`, `DeltaE = -slope`.
///
/// Onset: [`onset_of_lines`] on the fitted bins, `T_0 = 1/u*` when
/// `u* > 0`, `sigma_T0 = sigma_u / u*^2`.
///
/// Errors for mismatched lengths, fewer than two temperatures, a
/// non-positive temperature, or rates on different bins.
pub fn arrhenius(
    temperatures: &[f64],
    rates: &[BinnedRate],
) -> Result<ArrheniusFit, AnalysisError> {
    if temperatures.len() != rates.len() {
        return Err(invalid(format!(
            "Arrhenius fit: {} temperatures but {} binned rates",
            temperatures.len(),
            rates.len()
        )));
    }
    if temperatures.len() < 2 {
        return Err(AnalysisError::TooFewSamples(format!(
            "Arrhenius fit needs at least two temperatures, got {}",
            temperatures.len()
        )));
    }
    if let Some(k) = temperatures
        .iter()
        .position(|t| !(t.is_finite() && *t > 0.0))
    {
        return Err(invalid(format!(
            "temperature {k} must be finite and positive, got {}",
            temperatures[k]
        )));
    }
    // 1/T is the fit's abscissa: equal temperatures leave no slope.
    if temperatures.iter().all(|&t| t == temperatures[0]) {
        return Err(invalid(format!(
            "Arrhenius fit needs at least two different temperatures, got {} at {}",
            temperatures.len(),
            temperatures[0]
        )));
    }
    let edges = &rates[0].edges;
    if edges.len() < 2 {
        return Err(invalid("Arrhenius fit: binned rate 0 has no bins"));
    }
    let bins = edges.len() - 1;
    for (k, r) in rates.iter().enumerate() {
        if &r.edges != edges {
            return Err(invalid(format!(
                "Arrhenius fit: binned rate {k} is on other softness bins than rate 0"
            )));
        }
        if r.counts.len() != bins || r.events.len() != bins {
            return Err(invalid(format!(
                "Arrhenius fit: binned rate {k} has {} counts and {} event numbers for {bins} bins",
                r.counts.len(),
                r.events.len()
            )));
        }
        if let Some(b) = (0..bins).find(|&b| r.events[b] > r.counts[b]) {
            return Err(invalid(format!(
                "Arrhenius fit: binned rate {k}, bin {b} has more events than cells"
            )));
        }
    }

    let mut out = Vec::with_capacity(bins);
    for b in 0..bins {
        let (mut x, mut y, mut sigma) = (Vec::new(), Vec::new(), Vec::new());
        for (t, r) in temperatures.iter().zip(rates) {
            let (n, k) = (r.counts[b], r.events[b]);
            if k == 0 {
                continue;
            }
            let (lower, upper) = wilson_interval(k, n, WILSON_Z);
            x.push(1.0 / t);
            y.push((k as f64 / n as f64).ln());
            sigma.push(0.5 * (upper.ln() - lower.ln()));
        }
        let distinct = x.iter().any(|&v| v != x[0]);
        let fit = if x.len() >= 2 && distinct {
            weighted_linear_fit(&x, &y, Some(&sigma)).ok()
        } else {
            None
        };
        out.push(ArrheniusBin {
            softness: 0.5 * (edges[b] + edges[b + 1]),
            sigma: fit.as_ref().map(|f| f.intercept),
            sigma_error: fit.as_ref().map(|f| f.intercept_error),
            delta_e: fit.as_ref().map(|f| -f.slope),
            delta_e_error: fit.as_ref().map(|f| f.slope_error),
            temperatures_used: x.len(),
            fit,
        });
    }

    let lines: Vec<LinearFit> = out.iter().filter_map(|b| b.fit.clone()).collect();
    let onset = onset_of_lines(&lines).filter(|o| o.position > 0.0);
    Ok(ArrheniusFit {
        onset_temperature: onset.as_ref().map(|o| 1.0 / o.position),
        onset_temperature_error: onset
            .as_ref()
            .map(|o| o.position_error / (o.position * o.position)),
        onset_temperature_jackknife_error: onset.as_ref().and_then(|o| {
            o.position_jackknife_error
                .map(|e| e / (o.position * o.position))
        }),
        onset_log_rate: onset.as_ref().map(|o| o.value),
        onset_spread: onset.as_ref().map(|o| o.spread),
        lines_used: lines.len(),
        bins: out,
    })
}
