//! How much a per-cell scalar tells about T1 rearrangements (the paper's
//! Sec. III B, "Quantifying information gained", and Fig. "Qpercentile";
//! `docs/physics.md` sec. 7).
//!
//! Every cell either takes part in a T1 within the observation window or it
//! does not; the Shannon entropy of that binary outcome is
//! `H(p) = -p log2 p - (1 - p) log2(1 - p)` bits ([`binary_entropy`]).
//! Without any knowledge of the cell, `p = <P_R>` and the entropy per cell
//! is `H_max = H(<P_R>)`. Knowing a scalar `X` of the cell (softness `S`,
//! shape index `p`, largest neighbour shape index `p_hn`, `1/l_min`) replaces
//! `<P_R>` by the binned rate `P_R(X)` ([`binned_rate`]), and the information
//! gained per cell is
//!
//! `I_X = (1/N) sum_i [H_max - H(P_R(X_i))]`  ([`information`]).
//!
//! The upper bound from structure is the isoconfigurational information
//! `I_iso = (1/N) sum_i [H_max - H(P_R^iso(i))]`, with `P_R^iso(i)` the
//! fraction of `M` isoconfigurational replicas in which cell `i` rearranges;
//! finite `M` biases it, and [`isoconf_information`] reports the plug-in
//! value with four corrected estimates.
//!
//! Also here: `P(S)` histograms with Poisson errors ([`histogram`]), the
//! percentile view `P_R` against the percentile rank of `X`
//! ([`rate_by_percentile`]), and Pearson / Spearman correlations with seeded
//! bootstrap errors ([`bootstrap_correlation`], the paper's Appendix
//! "Which structural variables dominate softness").
//!
//! All entropies are in bits; all probabilities are per cell and per window.

use std::cmp::Ordering;

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::random::SplitMix64;

use crate::error::invalid;
use crate::AnalysisError;

/// The `z` of the Wilson score intervals reported by [`binned_rate`]:
/// `z = 1`, i.e. the central 68.27 % ("one sigma") interval.
pub const WILSON_Z: f64 = 1.0;

/// Shannon entropy of a binary outcome with probability `p`, in bits
/// (paper Sec. III B): `H(p) = -p log2 p - (1 - p) log2(1 - p)`.
///
/// `H(0) = H(1) = 0` (the limit `p log p -> 0`); values outside `[0, 1]` are
/// treated as the nearest end point (entropy 0), `NaN` gives `NaN`. Accurate
/// for small `p` (uses `ln_1p`).
pub fn binary_entropy(p: f64) -> f64 {
    if p.is_nan() {
        return f64::NAN;
    }
    if p <= 0.0 || p >= 1.0 {
        return 0.0;
    }
    let q = 1.0 - p;
    -(p * p.ln() + q * (-p).ln_1p()) / std::f64::consts::LN_2
}

/// Bin edges for a scalar per cell: bin `j` is `[edges[j], edges[j + 1])`,
/// the last bin `[edges[n - 1], edges[n]]` includes its upper edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Binning {
    /// Strictly increasing, finite bin edges (`bins + 1` of them).
    pub edges: Vec<f64>,
}

impl Binning {
    /// The most bins [`Self::linear`] and [`Self::quantile`] make: ten
    /// million, 80 MB of edges. A larger count is a mistake (a count of
    /// 10^12 asked for 8 TB, and the allocation failure aborted the process).
    pub const MAX_BINS: usize = 10_000_000;

    /// `bins` equal-width bins over `[min, max]`:
    /// `edges[j] = min + (max - min) j / bins`, with `edges[bins] = max`
    /// exactly.
    pub fn linear(min: f64, max: f64, bins: usize) -> Result<Self, AnalysisError> {
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(invalid(format!(
                "linear binning needs finite min < max, got min = {min}, max = {max}"
            )));
        }
        if bins == 0 || bins > Self::MAX_BINS {
            return Err(invalid(format!(
                "linear binning needs between 1 and {} bins, got {bins}",
                Self::MAX_BINS
            )));
        }
        let mut edges: Vec<f64> = (0..=bins)
            .map(|j| min + (max - min) * (j as f64 / bins as f64))
            .collect();
        edges[bins] = max;
        Self::from_edges(edges)
    }

    /// Equal-count bins: `edges[j]` is the `j / bins` quantile of the finite
    /// values of `x` (linear interpolation between order statistics,
    /// `position = j (n - 1) / bins`, "type 7"), so `edges[0] = min x` and
    /// `edges[bins] = max x` and every value falls in a bin. Where ties make
    /// neighbouring quantiles equal, the duplicate edges are merged, so the
    /// result can have fewer than `bins` bins (a tied value then sits in one
    /// bin). A maximum tied so often that it is also a lower quantile (a
    /// discrete quantity, or a block of equal largest values) gets a bin of
    /// its own, `[max, next_up(max)]`: the closed last bin would otherwise
    /// merge it with the values below (a binary `x` would fall in one bin).
    /// Needs at least two distinct finite values.
    pub fn quantile(x: &[f64], bins: usize) -> Result<Self, AnalysisError> {
        if bins == 0 || bins > Self::MAX_BINS {
            return Err(invalid(format!(
                "quantile binning needs between 1 and {} bins, got {bins}",
                Self::MAX_BINS
            )));
        }
        let mut sorted: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
        // Values equal under `total_cmp` are equal bit for bit, so any
        // sort gives the same array, for any number of threads.
        sorted.par_sort_unstable_by(f64::total_cmp);
        let n = sorted.len();
        if n < 2 || sorted[0] == sorted[n - 1] {
            return Err(AnalysisError::TooFewSamples(format!(
                "quantile binning needs at least two distinct finite values, got {n} finite values"
            )));
        }
        let top = sorted[n - 1];
        let mut top_is_a_quantile = false;
        let mut edges: Vec<f64> = Vec::with_capacity(bins + 2);
        for j in 0..=bins {
            let position = (j * (n - 1)) as f64 / bins as f64;
            let lo = position.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            let frac = position - lo as f64;
            let value = if j == bins {
                sorted[n - 1]
            } else {
                sorted[lo] + frac * (sorted[hi] - sorted[lo])
            };
            top_is_a_quantile |= j < bins && value == top;
            if edges.last().is_none_or(|&last| value > last) {
                edges.push(value);
            }
        }
        // The maximum is always the last edge (it is the largest value).
        if let Some(last) = edges.last_mut() {
            *last = top;
        }
        if top_is_a_quantile && top.next_up().is_finite() {
            edges.push(top.next_up());
        }
        Self::from_edges(edges)
    }

    /// Bins from given edges, checked: at least two, finite, strictly
    /// increasing.
    pub fn from_edges(edges: Vec<f64>) -> Result<Self, AnalysisError> {
        if edges.len() < 2 {
            return Err(invalid(format!(
                "a binning needs at least two edges, got {}",
                edges.len()
            )));
        }
        if let Some(bad) = edges.iter().position(|e| !e.is_finite()) {
            return Err(invalid(format!(
                "bin edge {bad} is not finite ({})",
                edges[bad]
            )));
        }
        if let Some(j) = edges.windows(2).position(|w| w[0] >= w[1]) {
            return Err(invalid(format!(
                "bin edges must be strictly increasing, edge {} = {} >= edge {} = {}",
                j,
                edges[j],
                j + 1,
                edges[j + 1]
            )));
        }
        Ok(Self { edges })
    }

    /// Number of bins (`edges.len() - 1`).
    pub fn bins(&self) -> usize {
        self.edges.len() - 1
    }

    /// Bin centres `(edges[j] + edges[j + 1]) / 2`.
    pub fn centres(&self) -> Vec<f64> {
        self.edges.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect()
    }

    /// The bin holding `x`: `j` with `edges[j] <= x < edges[j + 1]`, or the
    /// last bin for `x == edges[n]`; `None` outside `[edges[0], edges[n]]`
    /// and for `NaN`.
    pub fn bin_of(&self, x: f64) -> Option<usize> {
        let first = self.edges[0];
        let last = self.edges[self.edges.len() - 1];
        if !(x >= first && x <= last) {
            return None;
        }
        let above = self.edges.partition_point(|&e| e <= x);
        Some((above - 1).min(self.bins() - 1))
    }
}

/// Wilson score interval `[lower, upper]` for `k` successes in `n > 0`
/// trials at `z` standard deviations:
/// `(p + z^2/2n -/+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`, `p = k/n`.
/// `lower = 0` exactly for `k = 0`, `upper = 1` exactly for `k = n`.
pub fn wilson_interval(k: u64, n: u64, z: f64) -> (f64, f64) {
    debug_assert!(n > 0 && k <= n);
    let nf = n as f64;
    let p = k as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    let lower = if k == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let upper = if k == n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (lower, upper)
}

/// The rearrangement probability per bin of a scalar, `P_R(X)` (paper
/// Sec. III B and Fig. "Qpercentile"): the fraction of cells in the bin that
/// rearrange in the window, with binomial errors and Wilson intervals.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct BinnedRate {
    /// Bin edges of `X` (`bins + 1` values).
    pub edges: Vec<f64>,
    /// Bin centres of `X`.
    pub centres: Vec<f64>,
    /// Cells per bin, `n_b`.
    pub counts: Vec<u64>,
    /// Rearranging cells per bin, `k_b`.
    pub events: Vec<u64>,
    /// `P_R = k_b / n_b`; `null` for an empty bin.
    pub rate: Vec<Option<f64>>,
    /// Standard error of `P_R`: binomial `sqrt(P_R (1 - P_R) / n_b)` when
    /// `0 < k_b < n_b`; for `k_b = 0` the distance to the Wilson upper bound
    /// (`upper - 0 = 1 / (n_b + 1)` at `z = 1`), for `k_b = n_b` the distance
    /// to the Wilson lower bound (`1 - lower`), so that a bin without events
    /// still carries an upper-limit-like error; `null` for an empty bin.
    pub error: Vec<Option<f64>>,
    /// Lower end of the Wilson 68 % score interval ([`WILSON_Z`] = 1) of
    /// `P_R`; exactly 0 for a bin without events; `null` for an empty bin.
    pub lower: Vec<Option<f64>>,
    /// Upper end of the Wilson 68 % score interval of `P_R`; positive even
    /// for a bin without events, which makes it the bound to draw on log
    /// plots; `null` for an empty bin.
    pub upper: Vec<Option<f64>>,
    /// Cells whose `X` lies outside the bins (or is `NaN`), not counted.
    pub out_of_range: u64,
}

impl BinnedRate {
    /// Builds the rates, errors and Wilson intervals from per-bin counts
    /// `n_b` and events `k_b` (e.g. summed over independent runs); checks
    /// that there is one count and one event number per bin and
    /// `k_b <= n_b`. `out_of_range` is set to 0.
    pub fn from_counts(
        binning: &Binning,
        counts: Vec<u64>,
        events: Vec<u64>,
    ) -> Result<Self, AnalysisError> {
        let bins = binning.bins();
        if counts.len() != bins || events.len() != bins {
            return Err(invalid(format!(
                "binned rate: {bins} bins but {} counts and {} event numbers",
                counts.len(),
                events.len()
            )));
        }
        if let Some(b) = (0..bins).find(|&b| events[b] > counts[b]) {
            return Err(invalid(format!(
                "binned rate: bin {b} has {} events but only {} cells",
                events[b], counts[b]
            )));
        }
        let mut rate = Vec::with_capacity(bins);
        let mut error = Vec::with_capacity(bins);
        let mut lower = Vec::with_capacity(bins);
        let mut upper = Vec::with_capacity(bins);
        for b in 0..bins {
            let (n, k) = (counts[b], events[b]);
            if n == 0 {
                rate.push(None);
                error.push(None);
                lower.push(None);
                upper.push(None);
                continue;
            }
            let p = k as f64 / n as f64;
            let (lo, hi) = wilson_interval(k, n, WILSON_Z);
            let err = if k == 0 {
                hi
            } else if k == n {
                1.0 - lo
            } else {
                (p * (1.0 - p) / n as f64).sqrt()
            };
            rate.push(Some(p));
            error.push(Some(err));
            lower.push(Some(lo));
            upper.push(Some(hi));
        }
        Ok(Self {
            edges: binning.edges.clone(),
            centres: binning.centres(),
            counts,
            events,
            rate,
            error,
            lower,
            upper,
            out_of_range: 0,
        })
    }

    /// Pools two measurements on the same bins (sums counts, events and
    /// `out_of_range`, recomputes rates and intervals); errors when the edges
    /// differ.
    pub fn merge(&self, other: &BinnedRate) -> Result<Self, AnalysisError> {
        if self.edges != other.edges {
            return Err(invalid(
                "cannot merge binned rates measured on different bin edges",
            ));
        }
        let binning = Binning::from_edges(self.edges.clone())?;
        let counts = self.counts.iter().zip(&other.counts).map(|(a, b)| a + b);
        let events = self.events.iter().zip(&other.events).map(|(a, b)| a + b);
        let mut merged = Self::from_counts(&binning, counts.collect(), events.collect())?;
        merged.out_of_range = self.out_of_range + other.out_of_range;
        Ok(merged)
    }

    /// Number of cells inside the bins, `sum_b n_b`.
    pub fn total_counts(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// Number of rearranging cells inside the bins, `sum_b k_b`.
    pub fn total_events(&self) -> u64 {
        self.events.iter().sum()
    }
}

fn check_lengths(x: &[f64], rearranged: &[bool]) -> Result<(), AnalysisError> {
    if x.len() != rearranged.len() {
        return Err(invalid(format!(
            "{} values but {} rearrangement labels",
            x.len(),
            rearranged.len()
        )));
    }
    Ok(())
}

/// `P_R(X)`: per bin of `X`, the number of cells `n_b`, of rearranging
/// cells `k_b`, and `P_R = k_b / n_b` with errors (see [`BinnedRate`]);
/// paper Sec. III B, Fig. "Qpercentile". `x[i]` and `rearranged[i]` belong
/// to cell (or cell-window sample) `i`; values outside the bins are counted
/// in `out_of_range`.
pub fn binned_rate(
    x: &[f64],
    rearranged: &[bool],
    binning: &Binning,
) -> Result<BinnedRate, AnalysisError> {
    check_lengths(x, rearranged)?;
    let bins = binning.bins();
    let mut counts = vec![0u64; bins];
    let mut events = vec![0u64; bins];
    let mut out_of_range = 0u64;
    for (&v, &r) in x.iter().zip(rearranged) {
        match binning.bin_of(v) {
            Some(b) => {
                counts[b] += 1;
                events[b] += u64::from(r);
            }
            None => out_of_range += 1,
        }
    }
    let mut rate = BinnedRate::from_counts(binning, counts, events)?;
    rate.out_of_range = out_of_range;
    Ok(rate)
}

/// A normalised histogram, e.g. the softness distribution `P(S)` (paper
/// Fig. "PS_vs_T"); `P(S|R)` is the histogram of the rearranging cells'
/// softness (select them before calling [`histogram`]).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Histogram {
    /// Bin edges (`bins + 1` values).
    pub edges: Vec<f64>,
    /// Bin centres.
    pub centres: Vec<f64>,
    /// Samples per bin, `c_b`.
    pub counts: Vec<u64>,
    /// Probability density `c_b / (N w_b)` with `N` the samples inside the
    /// bins and `w_b` the bin width, so that `sum_b density_b w_b = 1`.
    pub density: Vec<f64>,
    /// Poisson error of the density, `sqrt(c_b) / (N w_b)` (0 for an empty
    /// bin).
    pub error: Vec<f64>,
    /// Samples inside the bins, `N`.
    pub total: u64,
    /// Samples outside the bins (or `NaN`), not counted.
    pub out_of_range: u64,
}

/// Normalised histogram of `x` with Poisson errors (see [`Histogram`]);
/// errors with [`AnalysisError::TooFewSamples`] when no value falls in the
/// bins (the density is then undefined).
pub fn histogram(x: &[f64], binning: &Binning) -> Result<Histogram, AnalysisError> {
    let bins = binning.bins();
    let mut counts = vec![0u64; bins];
    let mut out_of_range = 0u64;
    for &v in x {
        match binning.bin_of(v) {
            Some(b) => counts[b] += 1,
            None => out_of_range += 1,
        }
    }
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return Err(AnalysisError::TooFewSamples(format!(
            "histogram: none of {} values falls inside [{}, {}]",
            x.len(),
            binning.edges[0],
            binning.edges[bins]
        )));
    }
    let n = total as f64;
    let widths: Vec<f64> = binning.edges.windows(2).map(|w| w[1] - w[0]).collect();
    let density = (0..bins)
        .map(|b| counts[b] as f64 / (n * widths[b]))
        .collect();
    let error = (0..bins)
        .map(|b| (counts[b] as f64).sqrt() / (n * widths[b]))
        .collect();
    Ok(Histogram {
        edges: binning.edges.clone(),
        centres: binning.centres(),
        counts,
        density,
        error,
        total,
        out_of_range,
    })
}

/// Information about rearrangements gained from a scalar `X` (paper
/// Sec. III B, Eq. for `I_S`; Table 1).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Information {
    /// `<P_R>`: fraction of the `n` counted cells that rearrange.
    pub mean_rate: f64,
    /// `H_max = H(<P_R>)` in bits: the entropy per cell without knowledge
    /// of `X`, and the information of a perfect predictor.
    pub h_max: f64,
    /// `I_X = (1/N) sum_i [H_max - H(P_R(X_i))]` in bits per cell, with
    /// `P_R` the binned rate of the bin of `X_i`.
    pub information: f64,
    /// `I_X / H_max`; `null` when `H_max = 0` (no or only rearranging
    /// cells).
    pub information_fraction: Option<f64>,
    /// Number of cells counted, `N` (those inside the bins).
    pub n: usize,
    /// Cells left out because their `X` lies outside the bins (or is
    /// `NaN`).
    pub excluded: usize,
}

/// `I_X = (1/N) sum_i [H_max - H(P_R(X_i))]`, `H_max = H(<P_R>)` (paper
/// Sec. III B, Eq. for `I_S`): the information per cell about whether it
/// rearranges that knowing the bin of `X` gives. `P_R` is the binned rate of
/// [`binned_rate`] on the same `x`, so the sum is evaluated bin by bin as
/// `sum_b (n_b / N) [H_max - H(k_b / n_b)]`. By the concavity of `H`,
/// `I_X >= 0`, and `I_X = 0` exactly when every bin has the rate `<P_R>`.
/// The plug-in estimate is biased upwards by about
/// `(bins - 1) / (2 N ln 2)` bits for an uninformative `X` (finite counts
/// per bin); keep `N / bins` large.
///
/// Cells outside the binning are excluded from `N` and `<P_R>` (and counted
/// in `excluded`); for the paper's `I_X` use a binning covering all values,
/// e.g. [`Binning::quantile`]. Errors for mismatched lengths and when no
/// cell falls in the bins.
pub fn information(
    x: &[f64],
    rearranged: &[bool],
    binning: &Binning,
) -> Result<Information, AnalysisError> {
    let rate = binned_rate(x, rearranged, binning)?;
    let total = rate.total_counts();
    if total == 0 {
        return Err(AnalysisError::TooFewSamples(format!(
            "information: none of {} values falls inside the bins",
            x.len()
        )));
    }
    let n = total as f64;
    let mean_rate = rate.total_events() as f64 / n;
    let h_max = binary_entropy(mean_rate);
    let information = (0..rate.counts.len())
        .filter(|&b| rate.counts[b] > 0)
        .map(|b| {
            let p = rate.events[b] as f64 / rate.counts[b] as f64;
            (rate.counts[b] as f64 / n) * (h_max - binary_entropy(p))
        })
        .sum::<f64>();
    Ok(Information {
        mean_rate,
        h_max,
        information,
        information_fraction: (h_max > 0.0).then(|| information / h_max),
        n: total as usize,
        excluded: rate.out_of_range as usize,
    })
}

/// `I = (1/N) sum_i [H(mean_rate) - H(rates_i)]` for per-cell
/// probabilities, e.g. the isoconfigurational `I_iso` with
/// `rates_i = P_R^iso(i)` (paper Sec. III B, Eq. for `I_iso`). This is the
/// plug-in value; for rates estimated from `M` replicas prefer
/// [`isoconf_information`]. Rates and `mean_rate` must lie in `[0, 1]`;
/// errors for an empty input.
pub fn information_of_rates(rates: &[f64], mean_rate: f64) -> Result<f64, AnalysisError> {
    if rates.is_empty() {
        return Err(AnalysisError::TooFewSamples(
            "information of rates: no rates given".into(),
        ));
    }
    if !(0.0..=1.0).contains(&mean_rate) {
        return Err(invalid(format!(
            "mean rate must lie in [0, 1], got {mean_rate}"
        )));
    }
    if let Some(i) = rates.iter().position(|r| !(0.0..=1.0).contains(r)) {
        return Err(invalid(format!(
            "rate {i} must lie in [0, 1], got {}",
            rates[i]
        )));
    }
    let h_max = binary_entropy(mean_rate);
    let n = rates.len() as f64;
    Ok(rates
        .iter()
        .map(|&r| h_max - binary_entropy(r))
        .sum::<f64>()
        / n)
}

/// Average ranks `0 ..= n - 1` (ties share the mean of their ranks), in the
/// total order of `f64::total_cmp`.
fn average_ranks(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    // `+ 0.0` maps -0.0 to 0.0, so signed zeros tie as they compare equal.
    // Keys sorted beside their indices (not indices by a key read through
    // them: at millions of samples those reads missed the cache); how ties
    // are ordered does not matter, as they share one rank.
    let mut order: Vec<(f64, usize)> = x.iter().map(|&v| v + 0.0).zip(0..).collect();
    order.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let mut ranks = vec![0.0; n];
    let mut start = 0;
    while start < n {
        let mut end = start + 1;
        while end < n && order[end].0.total_cmp(&order[start].0) == Ordering::Equal {
            end += 1;
        }
        let rank = 0.5 * ((start + end - 1) as f64);
        for &(_, i) in &order[start..end] {
            ranks[i] = rank;
        }
        start = end;
    }
    ranks
}

/// Percentile rank of each value in `[0, 1]` (paper Fig. "Qpercentile",
/// the horizontal axis "percentile rank of X"): `r_i / (n - 1)` with `r_i`
/// the 0-based rank of `x_i` in ascending order, ties getting the average
/// of their ranks, so the smallest value has rank 0 and the largest rank 1.
/// A single value gets 0.5; an empty input gives an empty vector. Values
/// are ordered by `f64::total_cmp` (`NaN` last, `-0.0` tied with `0.0`);
/// pass finite values.
pub fn percentile_ranks(x: &[f64]) -> Vec<f64> {
    match x.len() {
        0 => Vec::new(),
        1 => vec![0.5],
        n => {
            let scale = 1.0 / (n - 1) as f64;
            average_ranks(x).into_iter().map(|r| r * scale).collect()
        }
    }
}

/// `P_R` against the percentile rank of `X` (paper Fig. "Qpercentile"):
/// [`binned_rate`] of [`percentile_ranks`]`(x)` on `bins` equal bins of
/// `[0, 1]`. Makes quantities of different units comparable: an
/// uninformative `X` gives the flat line `<P_R>`.
pub fn rate_by_percentile(
    x: &[f64],
    rearranged: &[bool],
    bins: usize,
) -> Result<BinnedRate, AnalysisError> {
    check_lengths(x, rearranged)?;
    let binning = Binning::linear(0.0, 1.0, bins)?;
    binned_rate(&percentile_ranks(x), rearranged, &binning)
}

/// Pearson correlation
/// `r = sum (x - <x>)(y - <y>) / sqrt(sum (x - <x>)^2 sum (y - <y>)^2)`
/// (paper Appendix, Fig. "correlationwithS"). `None` for mismatched
/// lengths, fewer than 2 pairs, a non-finite value, or a constant variable.
pub fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len();
    if n != y.len() || n < 2 || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    // Scaled to at most 1 in magnitude first: the sums of squares of values
    // near 1e77 overflowed (and near 1e-90 underflowed), which returned 0 or
    // 1 for good data. The coefficient does not depend on scale.
    let largest = |v: &[f64]| v.iter().fold(0.0f64, |m, a| m.max(a.abs()));
    let (kx, ky) = (largest(x), largest(y));
    if kx == 0.0 || ky == 0.0 {
        return None;
    }
    let mx = x.iter().map(|a| a / kx).sum::<f64>() / n as f64;
    let my = y.iter().map(|b| b / ky).sum::<f64>() / n as f64;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (&a, &b) in x.iter().zip(y) {
        let (dx, dy) = (a / kx - mx, b / ky - my);
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    Some((sxy / (sxx.sqrt() * syy.sqrt())).clamp(-1.0, 1.0))
}

/// Spearman rank correlation: the Pearson correlation of the average ranks
/// of `x` and of `y` (ties share their mean rank). `None` in the cases of
/// [`pearson`].
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    if x.len() != y.len() || x.iter().chain(y).any(|v| !v.is_finite()) {
        return None;
    }
    pearson(&average_ranks(x), &average_ranks(y))
}

/// Which correlation coefficient [`bootstrap_correlation`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CorrelationKind {
    /// [`pearson`].
    Pearson,
    /// [`spearman`].
    Spearman,
}

impl CorrelationKind {
    fn compute(self, x: &[f64], y: &[f64]) -> Option<f64> {
        match self {
            Self::Pearson => pearson(x, y),
            Self::Spearman => spearman(x, y),
        }
    }
}

/// A correlation coefficient with its bootstrap standard error.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Correlation {
    /// The coefficient computed ("pearson" or "spearman").
    pub kind: CorrelationKind,
    /// The coefficient on the full sample; `null` when undefined (see
    /// [`pearson`]).
    pub value: Option<f64>,
    /// Standard deviation of the coefficient over the bootstrap resamples
    /// (`n - 1` denominator); `null` with fewer than two valid resamples,
    /// and when `value` is (none is then drawn).
    pub bootstrap_error: Option<f64>,
    /// Number of bootstrap resamples requested.
    pub resamples: usize,
    /// Resamples on which the coefficient was defined (a resample can draw
    /// a constant variable); the error uses only these.
    pub valid_resamples: usize,
}

/// Correlation of `x` and `y` with a bootstrap error (paper Appendix,
/// Fig. "correlationwithS"): `resamples` times, draw `n` pairs `(x_j, y_j)`
/// with replacement and recompute the coefficient; the error is the
/// standard deviation of those values. Resample `b` uses its own SplitMix64
/// stream seeded from `(seed, b)`, and the resamples are evaluated in
/// parallel with rayon but combined in index order, so the result is the
/// same for any number of threads. Errors for mismatched lengths and
/// non-finite values.
pub fn bootstrap_correlation(
    x: &[f64],
    y: &[f64],
    kind: CorrelationKind,
    resamples: usize,
    seed: u64,
) -> Result<Correlation, AnalysisError> {
    if x.len() != y.len() {
        return Err(invalid(format!(
            "correlation: {} x values but {} y values",
            x.len(),
            y.len()
        )));
    }
    // Resamples that miss a NaN would give a finite error bar for a
    // coefficient that is undefined on the sample itself.
    for (name, v) in [("x", x), ("y", y)] {
        if let Some(j) = v.iter().position(|a| !a.is_finite()) {
            return Err(invalid(format!(
                "correlation: {name}[{j}] is {}: leave out the non-finite pairs first",
                v[j]
            )));
        }
    }
    let n = x.len();
    let value = kind.compute(x, y);
    let values: Vec<Option<f64>> = if n < 2 || value.is_none() {
        vec![None; resamples]
    } else {
        (0..resamples)
            .into_par_iter()
            .map(|b| {
                let mut rng = SplitMix64::stream(seed, b as u64);
                let mut xs = Vec::with_capacity(n);
                let mut ys = Vec::with_capacity(n);
                for _ in 0..n {
                    let j = rng.below(n as u64) as usize;
                    xs.push(x[j]);
                    ys.push(y[j]);
                }
                kind.compute(&xs, &ys)
            })
            .collect()
    };
    let valid: Vec<f64> = values.into_iter().flatten().collect();
    let bootstrap_error = (valid.len() >= 2).then(|| {
        let m = valid.len() as f64;
        let mean = valid.iter().sum::<f64>() / m;
        (valid.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (m - 1.0)).sqrt()
    });
    Ok(Correlation {
        kind,
        value,
        bootstrap_error,
        resamples,
        valid_resamples: valid.len(),
    })
}

/// The digamma function `psi(x) = d ln Gamma(x) / dx`, needed by the
/// Bayesian entropy estimate of [`isoconf_information`]. For `x >= 10` the
/// asymptotic series
/// `psi(x) = ln x - 1/(2x) - sum_n B_2n / (2n x^2n)` (seven terms), below it
/// the recurrence `psi(x) = psi(x + 1) - 1/x`, for `x < 0` the reflection
/// `psi(x) = psi(1 - x) - pi / tan(pi x)`; absolute accuracy about `1e-14`
/// for `x > 0`. `NaN` at the poles `x = 0, -1, -2, ...`.
pub fn digamma(x: f64) -> f64 {
    if x.is_nan() || x == f64::NEG_INFINITY {
        return f64::NAN;
    }
    if x == f64::INFINITY {
        return f64::INFINITY;
    }
    if x <= 0.0 {
        if x == x.floor() {
            return f64::NAN;
        }
        return digamma(1.0 - x) - std::f64::consts::PI / (std::f64::consts::PI * x).tan();
    }
    let mut shift = 0.0;
    let mut y = x;
    while y < 10.0 {
        shift += 1.0 / y;
        y += 1.0;
    }
    let inv2 = 1.0 / (y * y);
    // B_2n / (2n) for n = 1..7: 1/12, -1/120, 1/252, -1/240, 1/132,
    // -691/32760, 1/12.
    let series = inv2
        * (1.0 / 12.0
            - inv2
                * (1.0 / 120.0
                    - inv2
                        * (1.0 / 252.0
                            - inv2
                                * (1.0 / 240.0
                                    - inv2
                                        * (1.0 / 132.0
                                            - inv2 * (691.0 / 32760.0 - inv2 / 12.0))))));
    y.ln() - 0.5 / y - series - shift
}

/// Posterior mean of the binary entropy, in bits, when `p` has the prior
/// `Beta(alpha, beta)` and `k` of `m` trials succeeded (Wolpert & Wolf
/// 1995): with `A = alpha + k`, `B = beta + m - k`,
/// `E[H] = [psi(A + B + 1) - A/(A+B) psi(A + 1) - B/(A+B) psi(B + 1)] / ln 2`.
pub fn bayesian_binary_entropy(k: u32, m: u32, alpha: f64, beta: f64) -> f64 {
    let a = alpha + f64::from(k);
    let b = beta + f64::from(m - k.min(m));
    let s = a + b;
    let nats = digamma(s + 1.0) - (a / s) * digamma(a + 1.0) - (b / s) * digamma(b + 1.0);
    (nats / std::f64::consts::LN_2).max(0.0)
}

/// An estimator of the isoconfigurational information (see
/// [`IsoconfInformation`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum IsoconfEstimator {
    /// `H(k_i / M)`, uncorrected.
    PlugIn,
    /// Plug-in plus the Miller-Madow term.
    MillerMadow,
    /// Posterior mean entropy under the fixed `Beta(a, a)` prior.
    Bayesian,
    /// Posterior mean entropy under a Beta prior fitted to all cells.
    BetaEmpiricalBayes,
    /// Mean entropy under the nonparametric maximum-likelihood distribution
    /// of the cell probabilities.
    NonparametricEmpiricalBayes,
}

/// Isoconfigurational information `I_iso` (paper Sec. III B, Eq. for
/// `I_iso`, Table 1; `docs/physics.md` sec. 7) from `k_i` rearrangements of
/// cell `i` in `M` replicas, with finite-`M` corrections. All values in bits
/// per cell; every estimate is `H_max - (1/N) sum_i H_est(i)` with
/// `H_max = H(<P_R>)`, `<P_R> = sum_i k_i / (N M)`.
///
/// Why corrections: the plug-in entropy `H(k_i / M)` is biased low (by
/// Jensen's inequality; a cell that never rearranged in `M` runs gets
/// entropy 0 although its `p_i > 0`), so the plug-in `I_iso` is biased high,
/// by up to `H_max` when `M <P_R> << 1`.
///
/// Recommended: `nonparametric_empirical_bayes` (`recommended` names the
/// estimate held in `recommended_information`). If the distribution `g` of
/// the `p_i` over cells were known, the cell average of the posterior mean
/// entropies `E[H(p) | k_i]` would be an unbiased estimate of the mean
/// entropy (law of total expectation); the nonparametric estimate uses for
/// `g` its maximum-likelihood estimate from all `N` cells (Kiefer &
/// Wolfowitz 1956), which adapts to skewed, heavy-tailed or multimodal rate
/// distributions and to cells that never rearranged. On synthetic data
/// (log-normal or two-level rates, `<P_R>` from 0.002 to 0.07, `M` from 10
/// to 100, `N = 4000`) its bias was 6 to 70 times smaller than the plug-in
/// one, and it was the least biased of the five in every case. The Beta-prior empirical
/// Bayes estimate is close behind for unimodal rates but keeps a bias from
/// the mismatch of prior shapes, which decays only once `M <P_R> >> 1`; Miller-Madow corrects only cells with
/// `0 < k_i < M` and so misses the `k_i = 0` cells that dominate at small
/// rates; the fixed-prior Bayesian estimate pulls every cell towards
/// `p = 1/2` by `a` pseudo-counts and so, when `M <P_R> <~ a`, overestimates
/// entropies and underestimates `I_iso` (often below 0): for rare events it
/// is a lower bound where the plug-in value is an upper one. All estimates
/// converge to the true `I_iso` as `M -> infinity`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct IsoconfInformation {
    /// Number of isoconfigurational replicas `M`.
    pub replicas: usize,
    /// Number of cells `N`.
    pub n_cells: usize,
    /// `a` of the fixed `Beta(a, a)` prior of `bayesian` (0.5: Jeffreys).
    pub prior: f64,
    /// `<P_R> = sum_i k_i / (N M)`.
    pub mean_rate: f64,
    /// `H_max = H(<P_R>)` in bits.
    pub h_max: f64,
    /// Plug-in `I_iso = H_max - (1/N) sum_i H(k_i / M)`, the paper's
    /// estimate; biased high.
    pub plug_in: f64,
    /// Miller-Madow: `H_MM(i) = H(k_i / M) + (m_i - 1) / (2 M ln 2)` with
    /// `m_i` the number of outcomes observed (2 when `0 < k_i < M`, else 1).
    /// May be negative (see `bayesian`).
    pub miller_madow: f64,
    /// Fixed-prior Bayesian: `H_est(i)` the posterior mean of `H(p)` under
    /// `Beta(a + k_i, a + M - k_i)` (Wolpert & Wolf 1995). May be negative:
    /// where rearrangements are rare the prior pulls each cell's rate
    /// towards 1/2, so the cells' entropies can exceed `H_max`, which is
    /// taken from the observed mean rate (with no rearrangement at all,
    /// `-0.22` bits at `M = 10`). Not clamped at 0, which would bias it; a
    /// negative value means no information resolved. The `recommended`
    /// estimate is 0 where no cell rearranges.
    pub bayesian: f64,
    /// Beta empirical Bayes: as `bayesian`, but with the prior
    /// `Beta(alpha, beta)` fitted to the `k_i` of all cells by the moments
    /// of the beta-binomial distribution (`alpha / (alpha + beta) = <P_R>`,
    /// `1 / (alpha + beta + 1) = rho`,
    /// `rho = (var(k) / (M <P_R> (1 - <P_R>)) - 1) / (M - 1)`). 0 when the
    /// `k_i` are not overdispersed (`rho <= 0`: all cells look alike) or
    /// `<P_R>` is 0 or 1; `null` when `M < 2` or `N < 2` (the spread of the
    /// `p_i` is then not identifiable).
    pub beta_empirical_bayes: Option<f64>,
    /// `alpha` of the fitted Beta prior; `null` when not fitted or when the
    /// prior is a point mass (`rho <= 0`, or `<P_R>` is 0 or 1).
    pub beta_prior_alpha: Option<f64>,
    /// `beta` of the fitted Beta prior; `null` as `beta_prior_alpha`.
    pub beta_prior_beta: Option<f64>,
    /// Nonparametric empirical Bayes: `H_max - sum_j g_j H(p_j)` with `g`
    /// the maximum-likelihood distribution of the cell probabilities on a
    /// fixed grid of [`NPMLE_GRID`] points `p_j` (0, 1, and points evenly
    /// spaced in `logit p` over `[-16, 16]`), found by the EM iteration
    /// `g_j <- (1/N) sum_i g_j L(k_i | p_j) / sum_l g_l L(k_i | p_l)`,
    /// `L(k | p) = C(M, k) p^k (1 - p)^(M - k)`, from uniform `g`,
    /// accelerated by SQUAREM (Varadhan & Roland 2008). At the
    /// maximum this equals the cell average of the posterior mean
    /// entropies. `null` when `M < 2` or `N < 2`.
    pub nonparametric_empirical_bayes: Option<f64>,
    /// EM steps (evaluations of the EM map, SQUAREM-accelerated) run for
    /// `nonparametric_empirical_bayes`.
    pub nonparametric_iterations: usize,
    /// Whether the iteration met its tolerance ([`NPMLE_TOLERANCE`]: the
    /// log-likelihood rose by less than `1e-8 N` nats in one accelerated
    /// cycle) within [`NPMLE_MAX_ITERATIONS`] EM steps.
    pub nonparametric_converged: bool,
    /// Which estimate is recommended: `nonparametric_empirical_bayes` when
    /// defined, else `bayesian`.
    pub recommended: IsoconfEstimator,
    /// The value of the recommended estimate.
    pub recommended_information: f64,
    /// `plug_in - recommended_information`: the estimated finite-`M` bias
    /// of the plug-in value.
    pub plug_in_bias_estimate: f64,
}

/// Number of grid points of the nonparametric rate distribution in
/// [`isoconf_information`].
pub const NPMLE_GRID: usize = 202;

/// Convergence tolerance of the nonparametric estimate in
/// [`isoconf_information`]: the iteration stops when an accelerated cycle
/// raises the log-likelihood by less than this many nats per cell.
pub const NPMLE_TOLERANCE: f64 = 1e-8;

/// Cap on the EM steps of the nonparametric estimate in
/// [`isoconf_information`].
pub const NPMLE_MAX_ITERATIONS: usize = 10_000;

/// `ln C(m, k)`.
fn ln_binomial(m: u32, k: u32) -> f64 {
    let k = k.min(m - k);
    (0..k)
        .map(|j| f64::from(m - j).ln() - f64::from(j + 1).ln())
        .sum()
}

/// Nonparametric maximum-likelihood mixing distribution of binomial
/// probabilities on a grid (EM), returning `(sum_j g_j H(p_j), iterations,
/// converged)`. `per_k[k]` = number of cells with `k` events.
fn npmle_mean_entropy(per_k: &[u64], m: u32) -> (f64, usize, bool) {
    let mut grid = Vec::with_capacity(NPMLE_GRID);
    grid.push(0.0);
    let inner = NPMLE_GRID - 2;
    for j in 0..inner {
        let t = -16.0 + 32.0 * j as f64 / (inner - 1) as f64;
        grid.push(1.0 / (1.0 + (-t).exp()));
    }
    grid.push(1.0);
    let entropy: Vec<f64> = grid.iter().map(|&p| binary_entropy(p)).collect();
    // Likelihood rows for the k values that occur.
    let observed: Vec<(usize, f64)> = per_k
        .iter()
        .enumerate()
        .filter(|&(_, &c)| c > 0)
        .map(|(k, &c)| (k, c as f64))
        .collect();
    let n: f64 = observed.iter().map(|&(_, c)| c).sum();
    let like: Vec<Vec<f64>> = observed
        .iter()
        .map(|&(k, _)| {
            let k = k as u32;
            let ln_c = ln_binomial(m, k);
            grid.iter()
                .map(|&p| {
                    if p == 0.0 {
                        f64::from(u8::from(k == 0))
                    } else if p == 1.0 {
                        f64::from(u8::from(k == m))
                    } else {
                        (ln_c + f64::from(k) * p.ln() + f64::from(m - k) * (-p).ln_1p()).exp()
                    }
                })
                .collect()
        })
        .collect();
    // One EM step g -> F(g), returning the log-likelihood of g.
    let em_step = |g: &[f64], out: &mut [f64]| -> f64 {
        out.iter_mut().for_each(|v| *v = 0.0);
        let mut log_likelihood = 0.0;
        for (row, &(_, count)) in like.iter().zip(&observed) {
            let z: f64 = row.iter().zip(g).map(|(l, w)| l * w).sum();
            if z > 0.0 {
                log_likelihood += count * z.ln();
                let scale = count / (n * z);
                for ((acc, l), w) in out.iter_mut().zip(row).zip(g) {
                    *acc += scale * l * w;
                }
            } else {
                log_likelihood = f64::NEG_INFINITY;
            }
        }
        log_likelihood
    };
    let log_likelihood = |g: &[f64]| -> f64 {
        like.iter()
            .zip(&observed)
            .map(|(row, &(_, count))| {
                count * row.iter().zip(g).map(|(l, w)| l * w).sum::<f64>().ln()
            })
            .sum()
    };
    let mean_entropy = |g: &[f64]| g.iter().zip(&entropy).map(|(w, h)| w * h).sum::<f64>();
    // Converged when a cycle raises the log-likelihood by less than
    // `NPMLE_TOLERANCE` nats per cell.
    let tolerance = NPMLE_TOLERANCE * n;

    // SQUAREM acceleration of the EM fixed point (Varadhan & Roland 2008,
    // scheme S3), projected back onto the simplex, with a fall-back to the
    // plain EM step whenever the extrapolation lowers the likelihood.
    let mut g = vec![1.0 / NPMLE_GRID as f64; NPMLE_GRID];
    let (mut g1, mut g2) = (vec![0.0; NPMLE_GRID], vec![0.0; NPMLE_GRID]);
    let mut trial = vec![0.0; NPMLE_GRID];
    let mut previous = f64::NEG_INFINITY;
    let mut evaluations = 0;
    while evaluations < NPMLE_MAX_ITERATIONS {
        em_step(&g, &mut g1);
        let ll2 = em_step(&g1, &mut g2);
        evaluations += 2;
        let (mut rr, mut vv) = (0.0, 0.0);
        for j in 0..NPMLE_GRID {
            let r = g1[j] - g[j];
            let v = g2[j] - 2.0 * g1[j] + g[j];
            rr += r * r;
            vv += v * v;
        }
        let mut accepted = false;
        if vv > 0.0 {
            let alpha = -(rr / vv).sqrt();
            if alpha < -1.0 {
                let mut sum = 0.0;
                for j in 0..NPMLE_GRID {
                    let r = g1[j] - g[j];
                    let v = g2[j] - 2.0 * g1[j] + g[j];
                    let value = (g[j] - 2.0 * alpha * r + alpha * alpha * v).max(0.0);
                    trial[j] = value;
                    sum += value;
                }
                if sum > 0.0 {
                    trial.iter_mut().for_each(|v| *v /= sum);
                    // Stabilising EM step from the extrapolated point.
                    em_step(&trial, &mut g1);
                    evaluations += 1;
                    if log_likelihood(&g1) >= log_likelihood(&g2).max(ll2) {
                        std::mem::swap(&mut g, &mut g1);
                        accepted = true;
                    }
                }
            }
        }
        if !accepted {
            std::mem::swap(&mut g, &mut g2);
        }
        let current = log_likelihood(&g);
        if (current - previous).abs() < tolerance {
            return (mean_entropy(&g), evaluations, true);
        }
        previous = current;
    }
    (mean_entropy(&g), evaluations, false)
}

/// Isoconfigurational information with finite-`M` corrections (see
/// [`IsoconfInformation`] for the estimators and which to use):
/// `events_per_cell[i] = k_i`, the number of the `replicas = M` runs in
/// which cell `i` rearranged within the window; `prior = a` of the
/// `Beta(a, a)` prior of the fixed-prior Bayesian estimate (0.5, the
/// Jeffreys prior, is the usual choice). Deterministic. Errors for no
/// cells, `M = 0`, `k_i > M`, or a non-positive prior.
pub fn isoconf_information(
    events_per_cell: &[u32],
    replicas: u32,
    prior: f64,
) -> Result<IsoconfInformation, AnalysisError> {
    if events_per_cell.is_empty() {
        return Err(AnalysisError::TooFewSamples(
            "isoconfigurational information: no cells".into(),
        ));
    }
    if replicas == 0 {
        return Err(invalid(
            "isoconfigurational information needs at least one replica",
        ));
    }
    if !(prior.is_finite() && prior > 0.0) {
        return Err(invalid(format!(
            "the Beta(a, a) prior needs a finite a > 0, got {prior}"
        )));
    }
    if let Some(i) = events_per_cell.iter().position(|&k| k > replicas) {
        return Err(invalid(format!(
            "cell {i} rearranged in {} of only {replicas} replicas",
            events_per_cell[i]
        )));
    }
    let n = events_per_cell.len();
    let nf = n as f64;
    let m = f64::from(replicas);
    let total: u64 = events_per_cell.iter().map(|&k| u64::from(k)).sum();
    let mean_rate = total as f64 / (nf * m);
    let h_max = binary_entropy(mean_rate);

    // Cells share k values, so evaluate each distinct k once.
    let mut per_k = vec![0u64; replicas as usize + 1];
    for &k in events_per_cell {
        per_k[k as usize] += 1;
    }
    let mean_over_cells = |entropy: &dyn Fn(u32) -> f64| -> f64 {
        per_k
            .iter()
            .enumerate()
            .filter(|&(_, &c)| c > 0)
            .map(|(k, &c)| c as f64 * entropy(k as u32))
            .sum::<f64>()
            / nf
    };

    let plug_in_h = mean_over_cells(&|k| binary_entropy(f64::from(k) / m));
    let mm_term = 1.0 / (2.0 * m * std::f64::consts::LN_2);
    let mm_h = mean_over_cells(&|k| {
        let observed_both = k > 0 && k < replicas;
        binary_entropy(f64::from(k) / m) + if observed_both { mm_term } else { 0.0 }
    });
    let bayes_h = mean_over_cells(&|k| bayesian_binary_entropy(k, replicas, prior, prior));

    let identifiable = replicas >= 2 && n >= 2;
    let degenerate = total == 0 || total == n as u64 * u64::from(replicas);
    let (beta_empirical_bayes, beta_prior_alpha, beta_prior_beta) = if !identifiable {
        (None, None, None)
    } else if degenerate {
        // No cell ever (or every cell always) rearranged: the fitted prior
        // is a point mass at 0 (or 1) and every entropy is 0.
        (Some(0.0), None, None)
    } else {
        let mean_k = mean_rate * m;
        let var_k = events_per_cell
            .iter()
            .map(|&k| (f64::from(k) - mean_k).powi(2))
            .sum::<f64>()
            / (nf - 1.0);
        let rho = (var_k / (m * mean_rate * (1.0 - mean_rate)) - 1.0) / (m - 1.0);
        if rho <= 0.0 {
            (Some(0.0), None, None)
        } else {
            // rho -> 1 means every cell always or never rearranges; keep
            // the prior proper.
            let concentration = (1.0 / rho.min(1.0) - 1.0).max(1e-8);
            let alpha = mean_rate * concentration;
            let beta = (1.0 - mean_rate) * concentration;
            let h = mean_over_cells(&|k| bayesian_binary_entropy(k, replicas, alpha, beta));
            (Some(h_max - h), Some(alpha), Some(beta))
        }
    };

    let (nonparametric_empirical_bayes, nonparametric_iterations, nonparametric_converged) =
        if !identifiable {
            (None, 0, false)
        } else if degenerate {
            (Some(0.0), 0, true)
        } else {
            let (h, iterations, converged) = npmle_mean_entropy(&per_k, replicas);
            (Some(h_max - h), iterations, converged)
        };

    let plug_in = h_max - plug_in_h;
    let bayesian = h_max - bayes_h;
    let (recommended, recommended_information) = match nonparametric_empirical_bayes {
        Some(v) => (IsoconfEstimator::NonparametricEmpiricalBayes, v),
        None => (IsoconfEstimator::Bayesian, bayesian),
    };
    Ok(IsoconfInformation {
        replicas: replicas as usize,
        n_cells: n,
        prior,
        mean_rate,
        h_max,
        plug_in,
        miller_madow: h_max - mm_h,
        bayesian,
        beta_empirical_bayes,
        beta_prior_alpha,
        beta_prior_beta,
        nonparametric_empirical_bayes,
        nonparametric_iterations,
        nonparametric_converged,
        recommended,
        recommended_information,
        plug_in_bias_estimate: plug_in - recommended_information,
    })
}
