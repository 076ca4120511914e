//! `vmsoft analyze`: every number of the paper's analysis, with the data
//! behind each of its figures, as one JSON report (schema: docs/report.md).
//!
//! Runs are grouped by temperature (`T`, or `T_eff` for active runs). For
//! each group, every `stride`-th frame whose window `[t + a, t + b)` lies in
//! the recorded span is a time origin; every cell at every origin is one
//! sample with its softness `S`, its descriptors and whether it takes part
//! in a T1 in the window. From the pooled samples: `P(S)`, `P(S|R)`,
//! `P_R(S)`, `<P_R>`, `H_max`, the information `I_X` of `S` and of each
//! descriptor, `P_R` against percentile rank, the correlation of each
//! feature with `S`, relaxation functions with `tau_alpha`, and the
//! prediction `tau ~ 1/P_R(<S>)`. Across groups: the Arrhenius
//! decomposition and the Angell data. With isoconfigurational ensembles:
//! `I_iso` with its finite-`M` correction, the ratios of the paper's Table 1
//! and the correlations between `P_R^iso` and `S` (and each descriptor).

use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use vmsoft_analysis::arrhenius::{arrhenius, weighted_linear_fit, ArrheniusFit, LinearFit};
use vmsoft_analysis::features::{descriptors, features, FEATURE_NAMES, FEATURE_SET, N_FEATURES};
use vmsoft_analysis::information::{
    binned_rate, bootstrap_correlation, histogram, information, isoconf_information, pearson,
    rate_by_percentile, BinnedRate, Binning, Correlation, CorrelationKind, Histogram, Information,
    IsoconfInformation,
};
use vmsoft_analysis::rearrangements::window_inside;
use vmsoft_analysis::relaxation::{
    log_spaced_lags, relaxation_functions, relaxation_time, CageNeighbours, Correlator,
    MAX_LAGS_PER_DECADE,
};
use vmsoft_analysis::softness::SoftnessModel;
use vmsoft_analysis::svm::CvScores;
use vmsoft_analysis::training::LabelRule;
use vmsoft_geometry::{PeriodicBox, Tessellation};
use vmsoft_io::Isoconf;

use crate::runs::RunData;
use crate::{Progress, ProgressFn, StudyError};

/// The `format` string of a report.
pub const REPORT_FORMAT: &str = "vmsoft-analysis-report";

/// The report layout version.
pub const REPORT_FORMAT_VERSION: u32 = 1;

/// Names of the scalar structure quantities compared with softness (paper
/// Fig. "Qpercentile" and Table 1), in report order.
pub const QUANTITY_NAMES: [&str; 5] = [
    "softness",
    "shape_index",
    "max_neighbour_shape_index",
    "mean_neighbour_shape_index",
    "inverse_min_edge_length",
];

/// The most bins of any histogram of the analysis: far more than the
/// samples of a study can fill, and few enough that the tables it
/// allocates and scans per bin stay small.
pub const MAX_BINS: usize = 10_000;

/// What `vmsoft analyze` computes, with its defaults (missing keys take
/// them when read from JSON).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(default)]
pub struct AnalyzeOptions {
    /// `P_R` window: a cell rearranges at origin `t` when it takes part in a
    /// T1 during `[t + window.0, t + window.1)` (default `[0, 4)` tau).
    pub window: (f64, f64),
    /// Softness bins of `P(S)`, `P_R(S)` and the Arrhenius fits (equal
    /// widths over the range of all samples).
    pub bins: usize,
    /// Equal-count bins of each quantity for `I_X`.
    pub information_bins: usize,
    /// Bins of the percentile view.
    pub percentile_bins: usize,
    /// Drop T1 flip-backs shorter than this.
    pub min_lifetime: f64,
    /// Use every `stride`-th frame as a time origin, of the samples and of
    /// the relaxation functions.
    pub stride: usize,
    /// Bootstrap resamples of each correlation.
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    pub seed: u64,
    /// Cut-off `a` of the self-overlap `Q(t)`, in units of `sqrt(<A>)`.
    pub overlap_cutoff: f64,
    /// Wave number of `F_s(k, t)`, in units of `1/sqrt(<A>)`.
    pub wave_number: f64,
    /// Lags per decade of the relaxation functions.
    pub lags_per_decade: usize,
    /// `a` of the `Beta(a, a)` prior of the Bayesian isoconfigurational
    /// entropy.
    pub isoconf_prior: f64,
    /// Half-width `w` of the hop-indicator windows of `hop_distribution`.
    pub hop_window: f64,
    /// Bins of `log10(P_h / T)` in `hop_distribution`.
    pub hop_bins: usize,
    /// The most memory the analysis may take, in bytes; `None` for what the
    /// machine and the process's control group have available
    /// ([`vmsoft_io::available_memory`]). An analysis that would need more
    /// ([`memory_needed`]) is refused before it starts. A property of the
    /// machine, not of the results, so not written to the report.
    #[serde(skip)]
    #[schemars(skip)]
    pub memory_budget: Option<u64>,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        Self {
            window: (0.0, 4.0),
            bins: 24,
            information_bins: 50,
            percentile_bins: 20,
            min_lifetime: 0.0,
            stride: 1,
            bootstrap: 200,
            seed: 0,
            overlap_cutoff: 0.5,
            wave_number: std::f64::consts::TAU,
            lags_per_decade: 10,
            isoconf_prior: 0.5,
            hop_window: 5.0,
            hop_bins: 40,
            memory_budget: None,
        }
    }
}

/// The model a report was made with.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ModelSummary {
    /// Feature layout identifier.
    pub feature_set: String,
    /// Feature names, in weight order.
    pub feature_names: Vec<String>,
    /// Weights on the standardised features.
    pub weights: Vec<f64>,
    /// `|w|`: `S / |w|` is the signed distance to the SVM's hyperplane in
    /// standardised feature space (the scale of `S` itself depends on `C`).
    pub weight_norm: f64,
    /// Bias of `S = w . z + b`.
    pub bias: f64,
    /// SVM penalty.
    pub c: f64,
    /// The training labels and windows.
    pub labels: LabelRule,
    /// Cross-validation scores of the model.
    pub cross_validation: CvScores,
    /// Paths of the training runs.
    pub training_runs: Vec<String>,
}

/// One run's share of a group.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct RunSummary {
    /// Trajectory path.
    pub path: String,
    /// Number of cells.
    pub n_cells: usize,
    /// Frames in the file.
    pub frames: usize,
    /// Frames used as time origins.
    pub origins: usize,
    /// T1 events in the log.
    pub t1_events: usize,
    /// Flip-back pairs removed.
    pub flip_backs_removed: usize,
    /// Flip-back pairs found at diagnostic lifetimes `[lifetime, pairs]`
    /// (one and a half steps, 0.1 and 1 time units), filtered or not.
    pub flip_back_census: Vec<(f64, usize)>,
    /// `<P_R>` of this run alone; `null` without origins.
    pub mean_rate: Option<f64>,
}

/// A quantity's information and percentile curve.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct QuantityReport {
    /// One of [`QUANTITY_NAMES`].
    pub name: String,
    /// `I_X` with `P_R(X)` on `information_bins` equal-count bins of `X`
    /// (paper Eq. for `I_S`); `1/l_min` is binned by `-l_min`, so cells on a
    /// zero-length edge (`1/l_min = inf`) fall in its top bin.
    pub information: Option<Information>,
    /// The plug-in bias of `information` for an uninformative `X`,
    /// `(bins - 1) / (2 N ln 2)` bits: values of `I_X` this small are noise.
    pub information_bias_estimate: Option<f64>,
    /// `P_R` against the percentile rank of `X` (paper Fig. "Qpercentile").
    pub rate_by_percentile: Option<BinnedRate>,
    /// Mean of `X` over the samples where it is finite.
    pub mean: Option<f64>,
    /// Samples where `X` is infinite (`1/l_min` on a zero-length edge),
    /// left out of `mean` and `pearson_with_softness` only.
    pub non_finite: usize,
    /// Pearson correlation of `X` with `S` (finite samples).
    pub pearson_with_softness: Option<f64>,
}

/// Pearson correlation of one feature with softness (paper Appendix table).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FeatureCorrelation {
    /// Feature name.
    pub name: String,
    /// Pearson correlation over all samples; `null` for a constant feature.
    pub pearson: Option<f64>,
}

/// Relaxation functions of a group (averaged over its runs, weighted by
/// their time origins) and the times where they fall to `1/e`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct RelaxationReport {
    /// Frame interval of the runs.
    pub frame_interval: f64,
    /// Self-overlap `Q(t)`, cut-off [`AnalyzeOptions::overlap_cutoff`].
    pub overlap: Correlator,
    /// `Q(t)` of cage-relative displacements.
    pub overlap_cage: Correlator,
    /// Self-intermediate scattering `F_s(k, t)`.
    pub scattering: Correlator,
    /// `F_s(k, t)` of cage-relative displacements.
    pub scattering_cage: Correlator,
    /// Mean squared displacement.
    pub msd: Correlator,
    /// Cage-relative mean squared displacement.
    pub msd_cage: Correlator,
    /// `tau_alpha`: `Q(tau_alpha) = 1/e` (the paper's definition); `null`
    /// when `Q` stays above `1/e` over the run.
    pub tau_alpha_overlap: Option<f64>,
    /// The same on cage-relative `Q`.
    pub tau_alpha_overlap_cage: Option<f64>,
    /// `F_s(k, tau) = 1/e`.
    pub tau_alpha_scattering: Option<f64>,
    /// The same on cage-relative `F_s`.
    pub tau_alpha_scattering_cage: Option<f64>,
}

/// Everything measured at one state point: one model family at one temperature.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct GroupReport {
    /// The model family: dynamics kind and cell parameters, everything of
    /// the scene but the temperature (or `v0`), seeds and output (see
    /// [`family_of`]). Arrhenius fits run over the temperatures of a family.
    pub family: String,
    /// `T` or `T_eff` of the group's runs.
    pub effective_temperature: f64,
    /// The resolved scene of the group's first run.
    pub scene: String,
    /// The runs.
    pub runs: Vec<RunSummary>,
    /// (cell, origin) samples.
    pub samples: usize,
    /// `<P_R>`: the fraction of samples that rearrange.
    pub mean_rate: Option<f64>,
    /// `H_max = H(<P_R>)` in bits.
    pub h_max: Option<f64>,
    /// Mean softness `<S>`.
    pub mean_softness: Option<f64>,
    /// Standard deviation of `S`.
    pub softness_std: Option<f64>,
    /// Fraction of samples with `S > 0`.
    pub fraction_soft: Option<f64>,
    /// `P(S)` (paper Fig. "PS_vs_T" a, b).
    pub softness_distribution: Histogram,
    /// `P(S | R)`: softness of the rearranging samples; `null` when no
    /// sample rearranges (a state point too cold for its window and length).
    pub softness_distribution_rearranging: Option<Histogram>,
    /// `P_R(S)` on the report's common softness bins (paper Figs.
    /// "CVM_softness" c, "PS_vs_T" c, d).
    pub rate_by_softness: BinnedRate,
    /// `P_R(<S>)`, interpolated in `ln P_R` between bin centres.
    pub rate_at_mean_softness: Option<f64>,
    /// `1 / P_R(<S>)`: the predicted relaxation time in units of the
    /// window (paper Eq. `tau_alpha ~ 1/P_R(<S>)`, Fig. "StrDyn").
    pub predicted_tau: Option<f64>,
    /// Information and percentile curve of each quantity of [`QUANTITY_NAMES`].
    pub quantities: Vec<QuantityReport>,
    /// Pearson correlation of each of the model's features with `S`.
    pub feature_correlations: Vec<FeatureCorrelation>,
    /// Relaxation functions; `null` when the runs' frames are not equally
    /// spaced or their intervals differ (see `relaxation_note`).
    pub relaxation: Option<RelaxationReport>,
    /// Why `relaxation` is missing, if it is.
    pub relaxation_note: Option<String>,
    /// The distribution of `log10(P_h / T)` over every cell and every frame
    /// where the hop indicator is defined (paper Fig. "fluidSoft", top: it
    /// collapses across temperatures in the fluid regime; `P_h` itself when
    /// `T = 0`); `null` when the frames are too sparse for the window
    /// (see `hop_note`).
    pub hop_distribution: Option<Histogram>,
    /// Samples with `P_h = 0` (left out of the logarithmic histogram).
    pub hop_zero: usize,
    /// Why `hop_distribution` is missing, if it is.
    pub hop_note: Option<String>,
}

/// `log10(P_h / T)` of every cell at every frame where `P_h` is defined,
/// pooled over runs, and the number of zero values.
fn hop_values(runs: &[&RunData], window: f64) -> Result<(Vec<f64>, usize), StudyError> {
    // Reserved at its largest (pages beyond what is written stay unused):
    // grown by doubling, its last copy held twice the values at once
    // ([`BYTES_PER_GROUP_CELL_FRAME`]).
    let most: usize = runs.iter().map(|r| r.n * r.n_frames()).sum();
    let mut out = Vec::with_capacity(most);
    let mut zero = 0;
    for run in runs {
        let run = &*run.with_frames()?;
        let unwrapped: Vec<Vec<[f64; 2]>> = (0..run.n_frames()).map(|f| run.unwrapped(f)).collect();
        let hop = vmsoft_analysis::rearrangements::hop_indicator(&unwrapped, &run.times, window)
            .map_err(|e| StudyError::Input(format!("{}: {e}", run.path.display())))?;
        let t = run.effective_temperature;
        let scale = if t > 0.0 { 1.0 / t } else { 1.0 };
        for &v in &hop.values {
            if v > 0.0 {
                out.push((v * scale).log10());
            } else {
                zero += 1;
            }
        }
    }
    Ok((out, zero))
}

/// A correlation over cells between `P_R^iso` and one quantity.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct IsoCorrelation {
    /// One of [`QUANTITY_NAMES`].
    pub name: String,
    /// Pearson coefficient with bootstrap error.
    pub pearson: Correlation,
    /// Spearman coefficient with bootstrap error.
    pub spearman: Correlation,
}

/// The ratios of the paper's Table 1, from an ensemble and the group at its
/// temperature.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct InformationTable {
    /// `I_iso / H_max` with the plug-in `I_iso` (the paper's estimate).
    pub iso_over_h_max_plug_in: Option<f64>,
    /// `I_iso / H_max` with the recommended (bias-corrected) `I_iso`.
    pub iso_over_h_max: Option<f64>,
    /// `I_X / I_iso` (plug-in `I_iso`) for each quantity of [`QUANTITY_NAMES`].
    pub over_iso_plug_in: Vec<(String, Option<f64>)>,
    /// `I_X / I_iso` (recommended `I_iso`).
    pub over_iso: Vec<(String, Option<f64>)>,
    /// `H_max` of the group (the T1 statistics of the runs).
    pub h_max: Option<f64>,
}

/// An isoconfigurational ensemble's results.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct IsoReport {
    /// The source trajectory.
    pub source: String,
    /// Its model family (see [`GroupReport::family`]).
    pub family: String,
    /// Its `T` or `T_eff`.
    pub effective_temperature: f64,
    /// Replica window.
    pub window: f64,
    /// Replicas per frame `M`.
    pub replicas: usize,
    /// Source frames used.
    pub frames: Vec<i64>,
    /// `I_iso` pooled over all frames and cells, with finite-`M` estimates.
    pub information: IsoconfInformation,
    /// Correlations over (frame, cell) of `P_R^iso` with each quantity.
    pub correlations: Vec<IsoCorrelation>,
    /// Table 1 ratios; `null` without a group at this temperature.
    pub table: Option<InformationTable>,
    /// Warnings (a window other than the report's, no matching group).
    pub notes: Vec<String>,
}

/// The Arrhenius decomposition of one model family.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ArrheniusFamily {
    /// The family (see [`GroupReport::family`]).
    pub family: String,
    /// The fit over the family's temperatures; `null` with fewer than two.
    pub fit: Option<ArrheniusFit>,
    /// Why `fit` is missing, if it is.
    pub note: Option<String>,
}

/// The temperature scale of the paper's Angell plot (Fig. "StrDyn" c):
/// `T_g` where `tau_alpha = 5e4`, from an Arrhenius line
/// `ln tau_alpha = a + b / T` through the family's measured `tau_alpha`
/// (from `Q(t) = 1/e`). The Voronoi model is sub-Arrhenius, so an
/// extrapolated `T_g` is a scale for plotting, not a measurement; it is
/// `null` when the line is not increasing in `1/T`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct GlassTemperature {
    /// The model family.
    pub family: String,
    /// State points with a measured `tau_alpha`.
    pub points: usize,
    /// The fit of `ln tau_alpha` against `1/T` (unit weights; with exactly
    /// two points the line through them, without meaningful errors).
    pub fit: Option<LinearFit>,
    /// `T_g = b / (ln 5e4 - a)`.
    pub glass_temperature: Option<f64>,
    /// Why `fit` or `glass_temperature` is missing, if it is.
    pub note: Option<String>,
}

/// `tau_alpha` that defines the glass temperature of the Angell plot.
pub const GLASS_TAU: f64 = 5e4;

/// [`GlassTemperature`] of one family from its `(T, tau_alpha)` points.
fn glass_temperature(family: &str, points: &[(f64, f64)]) -> GlassTemperature {
    let x: Vec<f64> = points.iter().map(|p| 1.0 / p.0).collect();
    let y: Vec<f64> = points.iter().map(|p| p.1.ln()).collect();
    let fit = match points.len() {
        0 | 1 => Err("needs measured tau_alpha at two or more temperatures".to_string()),
        2 => weighted_linear_fit(&x, &y, Some(&[1.0, 1.0])).map_err(|e| e.to_string()),
        _ => weighted_linear_fit(&x, &y, None).map_err(|e| e.to_string()),
    };
    let (fit, note) = match fit {
        Ok(f) => (Some(f), None),
        Err(e) => (None, Some(e)),
    };
    let tg = fit.as_ref().and_then(|f| {
        let t = f.slope / (GLASS_TAU.ln() - f.intercept);
        (f.slope > 0.0 && t > 0.0 && t.is_finite()).then_some(t)
    });
    let note = note.or_else(|| {
        tg.is_none()
            .then(|| "ln tau_alpha does not grow with 1/T over these points".to_string())
    });
    GlassTemperature {
        family: family.to_string(),
        points: points.len(),
        fit,
        glass_temperature: tg,
        note,
    }
}

/// One point of the Angell plot (paper Fig. "StrDyn" c).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct AngellPoint {
    /// The model family.
    pub family: String,
    /// `T` or `T_eff`.
    pub effective_temperature: f64,
    /// Measured `tau_alpha` from `Q(t) = 1/e`.
    pub tau_alpha: Option<f64>,
    /// Measured cage-relative `tau_alpha`.
    pub tau_alpha_cage: Option<f64>,
    /// `1 / P_R(<S>)`.
    pub predicted_tau: Option<f64>,
    /// `<S>`.
    pub mean_softness: Option<f64>,
}

/// The whole report.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Report {
    /// Always [`REPORT_FORMAT`].
    pub format: String,
    /// [`REPORT_FORMAT_VERSION`].
    pub format_version: u32,
    /// vmsoft version that wrote it.
    pub vmsoft_version: String,
    /// The settings used.
    pub settings: AnalyzeOptions,
    /// The model.
    pub model: ModelSummary,
    /// Edges of the common softness bins.
    pub softness_edges: Vec<f64>,
    /// One entry per state point, by family and increasing temperature.
    pub groups: Vec<GroupReport>,
    /// Arrhenius decomposition of each model family over its temperatures.
    pub arrhenius: Vec<ArrheniusFamily>,
    /// Angell-plot data, one point per group.
    pub angell: Vec<AngellPoint>,
    /// Per family, the glass temperature of the Angell normalisation.
    pub glass_temperature: Vec<GlassTemperature>,
    /// Isoconfigurational ensembles.
    pub isoconf: Vec<IsoReport>,
}

/// The JSON Schema (draft 2020-12) of the report, with every field's
/// description taken from these doc comments (`docs/report.schema.json`).
pub fn report_schema() -> String {
    let schema = schemars::schema_for!(Report);
    serde_json::to_string_pretty(&schema).expect("a schema always serialises") + "\n"
}

impl Report {
    /// The report as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serialises")
    }
}

/// Per-frame samples: softness, the other quantities, rearrangement flags
/// and feature moments.
struct FrameSamples {
    quantities: [Vec<f64>; 5],
    rearranged: Vec<bool>,
    feature_sums: FeatureMoments,
}

/// Sums for Pearson correlations of each feature with `S` (features are
/// O(1-10) and `S` O(1), so raw sums keep ample precision).
#[derive(Clone)]
struct FeatureMoments {
    n: f64,
    sx: Vec<f64>,
    sxx: Vec<f64>,
    sxy: Vec<f64>,
    sy: f64,
    syy: f64,
}

impl FeatureMoments {
    fn new(d: usize) -> Self {
        Self {
            n: 0.0,
            sx: vec![0.0; d],
            sxx: vec![0.0; d],
            sxy: vec![0.0; d],
            sy: 0.0,
            syy: 0.0,
        }
    }

    fn add(&mut self, z: &[f64], s: f64) {
        self.n += 1.0;
        self.sy += s;
        self.syy += s * s;
        for k in 0..z.len() {
            self.sx[k] += z[k];
            self.sxx[k] += z[k] * z[k];
            self.sxy[k] += z[k] * s;
        }
    }

    fn merge(&mut self, o: &Self) {
        self.n += o.n;
        self.sy += o.sy;
        self.syy += o.syy;
        for k in 0..self.sx.len() {
            self.sx[k] += o.sx[k];
            self.sxx[k] += o.sxx[k];
            self.sxy[k] += o.sxy[k];
        }
    }

    fn pearson(&self, k: usize) -> Option<f64> {
        let n = self.n;
        let cxy = self.sxy[k] - self.sx[k] * self.sy / n;
        let cxx = self.sxx[k] - self.sx[k] * self.sx[k] / n;
        let cyy = self.syy - self.sy * self.sy / n;
        let r = cxy / (cxx * cyy).sqrt();
        (n >= 2.0 && cxx > 1e-12 * n && cyy > 0.0 && r.is_finite()).then_some(r.clamp(-1.0, 1.0))
    }
}

/// Softness and descriptors of every cell of one configuration.
fn quantities_of(
    tess: &Tessellation,
    model: &SoftnessModel,
) -> Result<([Vec<f64>; 5], Vec<f64>), StudyError> {
    let x: Vec<f64> = features(tess).into_iter().flatten().collect();
    let s = model.softness(&x)?;
    let d = descriptors(tess);
    let inverse_lmin = d
        .min_edge_length
        .iter()
        .map(|&l| if l > 0.0 { 1.0 / l } else { f64::INFINITY })
        .collect();
    Ok((
        [
            s,
            d.shape_index,
            d.max_neighbour_shape_index,
            d.mean_neighbour_shape_index,
            inverse_lmin,
        ],
        x,
    ))
}

fn mean_std(x: &[f64]) -> (Option<f64>, Option<f64>) {
    if x.is_empty() {
        return (None, None);
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n;
    (Some(m), Some(v.sqrt()))
}

/// `P_R` at `s`, interpolated linearly in `ln P_R` between the centres of
/// the bins around it that have events.
fn rate_at(rate: &BinnedRate, s: f64) -> Option<f64> {
    let points: Vec<(f64, f64)> = rate
        .centres
        .iter()
        .zip(&rate.rate)
        .filter_map(|(&c, r)| r.filter(|&r| r > 0.0).map(|r| (c, r.ln())))
        .collect();
    let after = points.iter().position(|&(c, _)| c >= s)?;
    if after == 0 {
        return (points[0].0 == s).then(|| points[0].1.exp());
    }
    let (c0, l0) = points[after - 1];
    let (c1, l1) = points[after];
    Some((l0 + (l1 - l0) * (s - c0) / (c1 - c0)).exp())
}

/// The model family of a resolved scene: the dynamics kind and every cell
/// parameter (`n`, `p0`, `a0`, `ka`, `kp`, species, mobility, `Dr`),
/// leaving out what varies along a temperature series (`T`, `v0`, and the
/// time step, which the paper adapts to `T`) and what does not change the
/// physics (seeds, lengths, output).
pub fn family_of(scene: &str) -> Result<String, StudyError> {
    match vmsoft_run::Scene::parse_stored(scene) {
        Ok(s) => {
            let sys = &s.system;
            let d = &s.dynamics;
            let mut f = format!(
                "{:?}, n = {}, p0 = {}, a0 = {}, ka = {}, kp = {}, mu = {}, dt = {}",
                d.kind, sys.n, sys.p0, sys.a0, sys.ka, sys.kp, d.mu, d.dt
            )
            .to_lowercase();
            if let Some(sp) = &sys.species {
                f += &format!(
                    ", species = {{fraction = {}, a0 = {}, p0 = {}}}",
                    sp.fraction, sp.a0, sp.p0
                );
            }
            if matches!(d.kind, vmsoft_run::Kind::Active) {
                f += &format!(", dr = {}", d.dr);
                // Runs at one T_eff with different shares of translational
                // noise are different dynamics.
                if d.temperature > 0.0 {
                    f += &format!(", temperature = {}", d.temperature);
                }
            }
            Ok(f)
        }
        Err(e) => Err(StudyError::Input(format!(
            "the scene stored in the file does not parse ({e}); was it written by another vmsoft version?"
        ))),
    }
}

fn same_temperature(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(f64::MIN_POSITIVE)
}

/// State points: runs of one family whose `T` agree to 1e-9 relative,
/// ordered by family and increasing `T`.
fn group_runs(runs: &[RunData], families: &[String]) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by(|&a, &b| {
        families[a].cmp(&families[b]).then(
            runs[a]
                .effective_temperature
                .total_cmp(&runs[b].effective_temperature),
        )
    });
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for r in order {
        let t = runs[r].effective_temperature;
        match groups.last_mut() {
            Some(g)
                if families[g[0]] == families[r]
                    && same_temperature(runs[g[0]].effective_temperature, t) =>
            {
                g.push(r)
            }
            _ => groups.push(vec![r]),
        }
    }
    groups
}

/// The frame interval and lags of one group's relaxation functions, from
/// its runs' headers, or why it has none.
struct RelaxationPlan {
    interval: f64,
    lags: Vec<usize>,
}

/// Parts of each run's relaxation functions, each a unit of the `frames`
/// progress stage beside the run's origins: one pass of
/// `relaxation_functions` over all six correlators per part, since at
/// thousands of frames they are a long part of an analysis (85 s of 106 at
/// N = 1024 and 8000 frames before session 20's speed-ups).
const RELAXATION_PARTS: usize = 6;

fn relaxation_plan(runs: &[&RunData], options: &AnalyzeOptions) -> Result<RelaxationPlan, String> {
    let intervals: Vec<Option<f64>> = runs.iter().map(|r| r.uniform_frame_interval()).collect();
    let Some(interval) = intervals[0] else {
        return Err(format!(
            "{}: frames are not equally spaced (log-spaced output?)",
            runs[0].path.display()
        ));
    };
    if intervals
        .iter()
        .any(|i| i.is_none_or(|i| (i - interval).abs() > 1e-9 * interval))
    {
        return Err("the group's runs have different frame intervals".to_string());
    }
    let max_frames = runs.iter().map(|r| r.n_frames()).min().unwrap_or(0);
    let lags = log_spaced_lags(max_frames.saturating_sub(1), options.lags_per_decade);
    if lags.is_empty() {
        return Err("fewer than two frames".to_string());
    }
    Ok(RelaxationPlan { interval, lags })
}

/// The six relaxation functions of a group (`Q`, `F_s`, MSD, each also
/// cage-relative), summed over its runs with each lag weighted by its
/// number of origins.
#[derive(Default)]
struct RelaxationSums {
    sums: [Option<Correlator>; 6],
}

impl RelaxationSums {
    fn add(&mut self, each: [Correlator; 6]) {
        for (acc, c) in self.sums.iter_mut().zip(each) {
            match acc {
                None => {
                    let mut weighted = c.clone();
                    for (v, &o) in weighted.values.iter_mut().zip(&c.origins) {
                        *v *= o as f64;
                    }
                    *acc = Some(weighted);
                }
                Some(a) => {
                    for l in 0..a.values.len() {
                        a.values[l] += c.values[l] * c.origins[l] as f64;
                        a.origins[l] += c.origins[l];
                    }
                }
            }
        }
    }

    /// The averages over origins, with `tau_alpha` of each.
    fn report(self, interval: f64) -> RelaxationReport {
        let [overlap, overlap_cage, scattering, scattering_cage, msd, msd_cage] =
            self.sums.map(|c| {
                let mut c = c.expect("at least one run");
                for (v, &o) in c.values.iter_mut().zip(&c.origins) {
                    *v /= o.max(1) as f64;
                }
                c
            });
        let e = (-1.0f64).exp();
        RelaxationReport {
            frame_interval: interval,
            tau_alpha_overlap: relaxation_time(&overlap, e),
            tau_alpha_overlap_cage: relaxation_time(&overlap_cage, e),
            tau_alpha_scattering: relaxation_time(&scattering, e),
            tau_alpha_scattering_cage: relaxation_time(&scattering_cage, e),
            overlap,
            overlap_cage,
            scattering,
            scattering_cage,
            msd,
            msd_cage,
        }
    }
}

/// The Voronoi neighbours of every cell of a tessellation, the cages of
/// the cage-relative relaxation functions.
fn cage_of(tess: &Tessellation) -> CageNeighbours {
    let t = tess.triangulation();
    let lists: Vec<Vec<u32>> = (0..t.n_cells())
        .map(|i| {
            let mut l: Vec<u32> = t.neighbours_of(i).into_iter().map(|(j, _)| j).collect();
            l.sort_unstable();
            l.dedup();
            l.retain(|&j| j as usize != i);
            l
        })
        .collect();
    CageNeighbours::from_lists(&lists)
}

/// The samples of every origin frame of a run (with its frames loaded),
/// and with `with_cages` the cages of every `stride`-th frame, the time
/// origins of the relaxation functions ([`relaxation_of_run`]): one
/// tessellation of each frame used for both. The origins of the samples are
/// the `stride`-th frames whose window lies in the recorded span.
fn run_samples(
    run: &RunData,
    model: &SoftnessModel,
    options: &AnalyzeOptions,
    counter: &(dyn Fn() -> bool + Sync),
    with_cages: bool,
) -> Result<(Vec<FrameSamples>, RunSummary, Vec<CageNeighbours>), StudyError> {
    let (participation, flip_backs) = run.participation(options.min_lifetime)?;
    let coverage = run.coverage();
    let t1_origins = run.t1_origins();
    let stride = options.stride.max(1);
    let frames: Vec<usize> = (0..run.n_frames()).step_by(stride).collect();
    let per_frame: Vec<(Option<FrameSamples>, Option<CageNeighbours>)> = frames
        .par_iter()
        .map(|&f| {
            let origin = window_inside(t1_origins[f], options.window, coverage);
            if !origin && !with_cages {
                return Ok((None, None));
            }
            let tess = run.tessellation(f)?;
            let cage = with_cages.then(|| cage_of(&tess));
            if !origin {
                return Ok((None, cage));
            }
            let (quantities, x) = quantities_of(&tess, model)?;
            let rearranged = participation.rearranging_at(t1_origins[f], options.window);
            let mut feature_sums = FeatureMoments::new(N_FEATURES);
            for (row, &s) in x.chunks_exact(N_FEATURES).zip(&quantities[0]) {
                feature_sums.add(row, s);
            }
            if !counter() {
                return Err(StudyError::Interrupted(
                    "analysis stopped by the caller".to_string(),
                ));
            }
            let samples = FrameSamples {
                quantities,
                rearranged,
                feature_sums,
            };
            Ok((Some(samples), cage))
        })
        .collect::<Result<_, StudyError>>()?;
    let (samples, cages): (Vec<Option<FrameSamples>>, Vec<Option<CageNeighbours>>) =
        per_frame.into_iter().unzip();
    let samples: Vec<FrameSamples> = samples.into_iter().flatten().collect();
    let cages: Vec<CageNeighbours> = cages.into_iter().flatten().collect();
    let hits: usize = samples
        .iter()
        .map(|f| f.rearranged.iter().filter(|&&r| r).count())
        .sum();
    let total: usize = samples.iter().map(|f| f.rearranged.len()).sum();
    let origins = samples.len();
    Ok((
        samples,
        RunSummary {
            path: run.path.display().to_string(),
            n_cells: run.n,
            frames: run.n_frames(),
            origins,
            t1_events: run.t1_times.len(),
            flip_backs_removed: flip_backs,
            flip_back_census: run.flip_back_census(),
            mean_rate: (total > 0).then(|| hits as f64 / total as f64),
        },
        cages,
    ))
}

/// Add the relaxation functions of one run (with its frames loaded; time
/// origins every `stride`-th frame, with their `cages`) to its group's sums,
/// in [`RELAXATION_PARTS`] parts of the lags, each a unit of the analysis's
/// progress (`counter`, which also says whether to go on).
fn relaxation_of_run(
    run: &RunData,
    options: &AnalyzeOptions,
    plan: &RelaxationPlan,
    cages: &[CageNeighbours],
    counter: &(dyn Fn() -> bool + Sync),
    sums: &mut RelaxationSums,
) -> Result<(), StudyError> {
    let scale = (run.box_size[0] * run.box_size[1] / run.n as f64).sqrt();
    let frames: Vec<Vec<[f64; 2]>> = (0..run.n_frames()).map(|f| run.unwrapped(f)).collect();
    let k = options.wave_number / scale;
    let a = options.overlap_cutoff * scale;
    let mut each: [Option<Correlator>; 6] = Default::default();
    let chunk = plan.lags.len().div_ceil(RELAXATION_PARTS);
    for part in plan.lags.chunks(chunk) {
        if !counter() {
            return Err(StudyError::Interrupted(
                "analysis stopped by the caller".to_string(),
            ));
        }
        let f = relaxation_functions(
            &frames,
            plan.interval,
            a,
            k,
            part,
            options.stride.max(1),
            Some(cages),
        )?;
        let [overlap_cage, scattering_cage, msd_cage] =
            f.cage_relative.expect("cage neighbours were given");
        let six = [
            f.overlap,
            overlap_cage,
            f.scattering,
            scattering_cage,
            f.msd,
            msd_cage,
        ];
        for (acc, c) in each.iter_mut().zip(six) {
            match acc {
                None => *acc = Some(c),
                Some(acc) => {
                    acc.lag_frames.extend(c.lag_frames);
                    acc.lag_times.extend(c.lag_times);
                    acc.values.extend(c.values);
                    acc.origins.extend(c.origins);
                }
            }
        }
    }
    sums.add(each.map(|c| c.expect("at least one part of the lags")));
    Ok(())
}

/// Pooled samples of one group.
struct GroupSamples {
    quantities: [Vec<f64>; 5],
    rearranged: Vec<bool>,
    moments: FeatureMoments,
    runs: Vec<RunSummary>,
    /// The relaxation functions, or why there are none.
    relaxation: Result<RelaxationReport, String>,
}

/// `I_X` on `bins` equal-count bins of `key`, a monotone image of `X`
/// that is finite for every sample (quantile bins depend on the order only).
fn information_of(key: &[f64], rearranged: &[bool], bins: usize) -> Option<Information> {
    let binning = Binning::quantile(key, bins).ok()?;
    information(key, rearranged, &binning).ok()
}

/// An order-preserving, finite key of a quantity: `1/l_min` is infinite on a
/// zero-length edge (a T1 in progress), so it is ranked by `-l_min`.
fn ranking_key(name: &str, x: &[f64]) -> Vec<f64> {
    if name == "inverse_min_edge_length" {
        x.iter().map(|&v| -1.0 / v).collect()
    } else {
        x.to_vec()
    }
}

/// Memory [`analyze`] holds per (cell, origin) sample to its end: the five
/// quantities and label of every group's pooled samples (41 B).
pub const BYTES_PER_SAMPLE: u64 = 48;

/// Memory [`analyze`] takes per sample of the group it is reporting on, on
/// top of [`BYTES_PER_SAMPLE`]: the copies that the information and
/// percentile views sort.
pub const BYTES_PER_GROUP_SAMPLE: u64 = 40;

/// Memory [`analyze`] takes per cell of every `stride`-th frame of the run
/// it is reading: the cages of the relaxation functions (32 B) and the
/// run's samples before they join the pool.
pub const BYTES_PER_RUN_SAMPLE: u64 = 32;

/// Memory [`analyze`] holds per cell and frame of the run it is reading:
/// positions and image counters, and the unwrapped copies of the
/// relaxation functions and the hop indicator (72 B measured with one run
/// per group, the hop values' 8 B included).
pub const BYTES_PER_CELL_FRAME: u64 = 64;

/// Memory [`analyze`] takes per cell and frame of every run of the group it
/// is reporting on: the hop indicator's values, which do not thin with the
/// stride.
pub const BYTES_PER_GROUP_CELL_FRAME: u64 = 8;

/// Memory [`analyze`] holds whatever its input: the program, its libraries
/// and the threads' stacks (about 15 MB measured), with a margin.
pub const BYTES_FIXED: u64 = 32 << 20;

/// The time origins of `run` that [`analyze`] uses at `stride`: every
/// `stride`-th frame whose window lies inside the span its T1 log covers.
fn origins_of(run: &RunData, stride: usize, window: (f64, f64)) -> usize {
    let t1_origins = run.t1_origins();
    let coverage = run.coverage();
    (0..run.n_frames())
        .step_by(stride.max(1))
        .filter(|&f| window_inside(t1_origins[f], window, coverage))
        .count()
}

/// The memory [`analyze`] needs for `runs` in `groups` (indices into
/// `runs`, as the report groups them) at `stride` with `window`, in bytes:
/// every group's pooled samples are held to the end, the working copies of
/// one group and the frames of one run at a time ([`BYTES_PER_SAMPLE`],
/// [`BYTES_PER_GROUP_SAMPLE`], [`BYTES_PER_RUN_SAMPLE`],
/// [`BYTES_PER_CELL_FRAME`], [`BYTES_PER_GROUP_CELL_FRAME`], [`BYTES_FIXED`]). An estimate from
/// measurements (5-21% above the peaks measured at N = 256 and 1024,
/// docs/benchmarks.md, "The analysis: its memory"), not a bound.
pub fn memory_needed(
    runs: &[RunData],
    groups: &[Vec<usize>],
    stride: usize,
    window: (f64, f64),
) -> u64 {
    let samples_of = |g: &Vec<usize>| -> u64 {
        g.iter()
            .map(|&r| (runs[r].n * origins_of(&runs[r], stride, window)) as u64)
            .sum()
    };
    let per_group: Vec<u64> = groups.iter().map(samples_of).collect();
    let samples: u64 = per_group.iter().sum();
    let largest_group = per_group.iter().copied().max().unwrap_or(0);
    let largest_run = |per_frame: &dyn Fn(&RunData) -> usize| -> u64 {
        runs.iter()
            .map(|r| (r.n * per_frame(r)) as u64)
            .max()
            .unwrap_or(0)
    };
    let run_frames = largest_run(&|r| r.n_frames());
    let run_origins = largest_run(&|r| r.n_frames().div_ceil(stride.max(1)));
    let group_frames = groups
        .iter()
        .map(|g| {
            g.iter()
                .map(|&r| (runs[r].n * runs[r].n_frames()) as u64)
                .sum::<u64>()
        })
        .max()
        .unwrap_or(0);
    BYTES_FIXED
        .saturating_add(group_frames.saturating_mul(BYTES_PER_GROUP_CELL_FRAME))
        .saturating_add(samples.saturating_mul(BYTES_PER_SAMPLE))
        .saturating_add(largest_group.saturating_mul(BYTES_PER_GROUP_SAMPLE))
        .saturating_add(run_origins.saturating_mul(BYTES_PER_RUN_SAMPLE))
        .saturating_add(run_frames.saturating_mul(BYTES_PER_CELL_FRAME))
}

/// The refusal of an analysis without a single (cell, origin) sample.
fn no_samples((a, b): (f64, f64)) -> StudyError {
    StudyError::Input(format!(
        "no (cell, origin) samples: no frame of the runs has its window [t + {a}, t + {b}) \
         inside the recorded span (record longer runs or shorten --window)"
    ))
}

/// Refuse, before any work, an analysis that would need more memory than
/// `options.memory_budget` (or, without one, than is available), naming
/// the smallest `--stride` that would fit.
fn check_memory(
    runs: &[RunData],
    groups: &[Vec<usize>],
    options: &AnalyzeOptions,
) -> Result<(), StudyError> {
    let available = match options.memory_budget {
        Some(bytes) => vmsoft_io::AvailableMemory {
            bytes,
            source: "the memory budget given (--max-memory, or max_memory= in Python)".to_string(),
        },
        None => match vmsoft_io::available_memory() {
            Some(found) => found,
            None => return Ok(()),
        },
    };
    let need = memory_needed(runs, groups, options.stride, options.window);
    if need <= available.bytes {
        return Ok(());
    }
    // The need falls with the stride, though not always monotonically (the
    // origins of a window that starts late can be hit or missed): bisect
    // for a stride that fits, if the largest does, and name it only if it
    // leaves some origin.
    let fits = |k: usize| memory_needed(runs, groups, k, options.window) <= available.bytes;
    let most = runs
        .iter()
        .map(|r| r.n_frames())
        .max()
        .unwrap_or(1)
        .max(options.stride + 1);
    let fitting = fits(most)
        .then(|| {
            let (mut low, mut high) = (options.stride, most);
            while high - low > 1 {
                let mid = low + (high - low) / 2;
                if fits(mid) {
                    high = mid;
                } else {
                    low = mid;
                }
            }
            (high, memory_needed(runs, groups, high, options.window))
        })
        .filter(|&(k, _)| runs.iter().any(|r| origins_of(r, k, options.window) > 0));
    let samples: usize = runs
        .iter()
        .map(|r| r.n * origins_of(r, options.stride, options.window))
        .sum();
    let remedy = match fitting {
        Some((k, bytes)) => format!(
            "--stride {k} (a time origin every {k} frames; stride={k} in Python) would need \
             about {} (or set --max-memory, max_memory= in Python, to override)",
            vmsoft_io::in_units(bytes)
        ),
        None => format!(
            "no stride fits: the frames of the largest run and the program alone need about \
             {}; analyse fewer or shorter runs, or on a machine with more memory (or set \
             --max-memory, max_memory= in Python, to override)",
            vmsoft_io::in_units(memory_needed(runs, groups, most, options.window))
        ),
    };
    Err(StudyError::Input(format!(
        "this analysis would need about {} of memory ({samples} (cell, origin) samples at \
         stride {}, and the frames of the largest run), more than the {} available ({}); {remedy}",
        vmsoft_io::in_units(need),
        options.stride,
        vmsoft_io::in_units(available.bytes),
        available.source
    )))
}

/// Run the analysis.
pub fn analyze(
    runs: &[RunData],
    model: &SoftnessModel,
    isos: &[Isoconf],
    options: &AnalyzeOptions,
    progress: Option<ProgressFn>,
) -> Result<Report, StudyError> {
    model.check_layout(FEATURE_SET, &FEATURE_NAMES)?;
    let (a, b) = options.window;
    if !(a.is_finite() && b.is_finite() && b > a) {
        return Err(StudyError::Input(format!(
            "the P_R window [{a}, {b}) is empty"
        )));
    }
    for (name, value, least) in [
        ("min_lifetime", options.min_lifetime, None),
        ("overlap_cutoff", options.overlap_cutoff, Some(0.0)),
        ("wave_number", options.wave_number, Some(0.0)),
        ("isoconf_prior", options.isoconf_prior, Some(0.0)),
        ("hop_window", options.hop_window, Some(0.0)),
    ] {
        // `least`: the value must exceed it; otherwise be >= 0.
        let fine = value.is_finite()
            && match least {
                Some(bound) => value > bound,
                None => value >= 0.0,
            };
        if !fine {
            let rule = if least.is_some() { "> 0" } else { ">= 0" };
            return Err(StudyError::Input(format!(
                "{name} must be a finite number {rule}, got {value}"
            )));
        }
    }
    // T1 times are whole steps: a window narrower than one holds none at
    // most origins, and every rate would read as zero (isoconf refuses it
    // too).
    if let Some(run) = runs.iter().find(|r| b - a < r.dt) {
        return Err(StudyError::Input(format!(
            "the P_R window [{a}, {b}) is shorter than the time step {} of {}",
            run.dt,
            run.path.display()
        )));
    }
    for (name, bins) in [
        ("bins", options.bins),
        ("percentile bins", options.percentile_bins),
        ("information bins", options.information_bins),
        ("hop bins", options.hop_bins),
    ] {
        if !(2..=MAX_BINS).contains(&bins) {
            return Err(StudyError::Input(format!(
                "{name} must be between 2 and {MAX_BINS}, got {bins}"
            )));
        }
    }
    if options.stride == 0 {
        return Err(StudyError::Input("stride must be at least 1".to_string()));
    }
    if !(1..=MAX_LAGS_PER_DECADE).contains(&options.lags_per_decade) {
        return Err(StudyError::Input(format!(
            "lags_per_decade must be between 1 and {MAX_LAGS_PER_DECADE}, got {}",
            options.lags_per_decade
        )));
    }
    let families: Vec<String> = runs
        .iter()
        .map(|r| {
            family_of(&r.scene).map_err(|e| StudyError::Input(format!("{}: {e}", r.path.display())))
        })
        .collect::<Result<_, _>>()?;
    let groups = group_runs(runs, &families);
    let total_origins: usize = runs
        .iter()
        .map(|r| origins_of(r, options.stride, options.window))
        .sum();
    // Refused before any work (the relaxation functions, the longest part,
    // run in the same pass as the samples).
    if total_origins == 0 {
        return Err(no_samples(options.window));
    }
    check_memory(runs, &groups, options)?;
    // One progress stage for the pass over the runs: its units are the
    // origin frames and the relaxation functions' parts of each run whose
    // group has them, so the bar neither swaps stages nor resets per run.
    let plans: Vec<Result<RelaxationPlan, String>> = groups
        .iter()
        .map(|g| relaxation_plan(&g.iter().map(|&r| &runs[r]).collect::<Vec<_>>(), options))
        .collect();
    let relaxation_units: usize = groups
        .iter()
        .zip(&plans)
        .filter(|(_, p)| p.is_ok())
        .map(|(g, _)| RELAXATION_PARTS * g.len())
        .sum();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let counter = || {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress.is_none_or(|cb| {
            cb(&Progress {
                stage: "frames",
                done: d,
                total: total_origins + relaxation_units,
            })
        })
    };
    // Pass 1: samples and relaxation functions of every group, one run at
    // a time.
    let mut pooled: Vec<GroupSamples> = Vec::with_capacity(groups.len());
    for (g, plan) in groups.iter().zip(plans) {
        let mut sums = RelaxationSums::default();
        let mut acc = GroupSamples {
            quantities: Default::default(),
            rearranged: Vec::new(),
            moments: FeatureMoments::new(N_FEATURES),
            runs: Vec::new(),
            relaxation: Err(String::new()),
        };
        for &r in g {
            // One read of the run's frames for its samples and its
            // relaxation functions, and one tessellation of each frame.
            let run = &*runs[r].with_frames()?;
            let (frames, summary, cages) =
                run_samples(run, model, options, &counter, plan.is_ok())?;
            for f in frames {
                for (q, v) in acc.quantities.iter_mut().zip(f.quantities) {
                    q.extend(v);
                }
                acc.rearranged.extend(f.rearranged);
                acc.moments.merge(&f.feature_sums);
            }
            acc.runs.push(summary);
            if let Ok(plan) = &plan {
                relaxation_of_run(run, options, plan, &cages, &counter, &mut sums)?;
            }
        }
        acc.relaxation = plan.map(|p| sums.report(p.interval));
        pooled.push(acc);
    }
    // Common softness bins over every sample of every group.
    let all_s = pooled.iter().flat_map(|p| p.quantities[0].iter().copied());
    let (lo, hi) = all_s.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
        (lo.min(s), hi.max(s))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(no_samples(options.window));
    }
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, hi + 0.5)
    };
    let softness_bins = Binning::linear(lo, hi, options.bins)?;

    let mut group_reports = Vec::with_capacity(groups.len());
    for (k, (g, p)) in groups.iter().zip(&pooled).enumerate() {
        crate::go_on(progress, "temperatures", k, groups.len())?;
        let s = &p.quantities[0];
        let rearranged = &p.rearranged;
        let n = s.len();
        let hits = rearranged.iter().filter(|&&r| r).count();
        let mean_rate = (n > 0).then(|| hits as f64 / n as f64);
        let (mean_s, std_s) = mean_std(s);
        let soft_r: Vec<f64> = s
            .iter()
            .zip(rearranged)
            .filter(|(_, &r)| r)
            .map(|(&v, _)| v)
            .collect();
        let rate_by_softness = binned_rate(s, rearranged, &softness_bins)?;
        let rate_at_mean = mean_s.and_then(|m| rate_at(&rate_by_softness, m));
        let quantities = QUANTITY_NAMES
            .iter()
            .zip(&p.quantities)
            .map(|(name, x)| {
                let key = ranking_key(name, x);
                let (xs, s_finite): (Vec<f64>, Vec<f64>) = x
                    .iter()
                    .zip(s)
                    .filter(|(v, _)| v.is_finite())
                    .map(|(&v, &sv)| (v, sv))
                    .unzip();
                let information = information_of(&key, rearranged, options.information_bins);
                let bias = information.as_ref().map(|i| {
                    (options.information_bins as f64 - 1.0)
                        / (2.0 * i.n as f64 * std::f64::consts::LN_2)
                });
                QuantityReport {
                    name: name.to_string(),
                    information,
                    information_bias_estimate: bias,
                    rate_by_percentile: rate_by_percentile(
                        &key,
                        rearranged,
                        options.percentile_bins,
                    )
                    .ok(),
                    mean: mean_std(&xs).0,
                    non_finite: x.len() - xs.len(),
                    pearson_with_softness: pearson(&xs, &s_finite),
                }
            })
            .collect();
        let feature_correlations = FEATURE_NAMES
            .iter()
            .enumerate()
            .map(|(k, name)| FeatureCorrelation {
                name: name.to_string(),
                pearson: p.moments.pearson(k),
            })
            .collect();
        let members: Vec<&RunData> = g.iter().map(|&r| &runs[r]).collect();
        let (relaxation, relaxation_note) = match &p.relaxation {
            Ok(r) => (Some(r.clone()), None),
            Err(note) => (None, Some(note.clone())),
        };
        let (hop_distribution, hop_zero, hop_note) = match hop_values(&members, options.hop_window)
        {
            Ok((values, zero)) => {
                let (lo, hi) = values
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                        (l.min(v), h.max(v))
                    });
                if values.is_empty() {
                    (None, zero, Some("every P_h is 0".to_string()))
                } else {
                    let (lo, hi) = if hi > lo {
                        (lo, hi)
                    } else {
                        (lo - 0.5, hi + 0.5)
                    };
                    let binning = Binning::linear(lo, hi, options.hop_bins)?;
                    (Some(histogram(&values, &binning)?), zero, None)
                }
            }
            Err(e) => (None, 0, Some(e.to_string())),
        };
        group_reports.push(GroupReport {
            family: families[g[0]].clone(),
            effective_temperature: runs[g[0]].effective_temperature,
            scene: runs[g[0]].scene.clone(),
            runs: p.runs.clone(),
            samples: n,
            mean_rate,
            h_max: mean_rate.map(vmsoft_analysis::information::binary_entropy),
            mean_softness: mean_s,
            softness_std: std_s,
            fraction_soft: (n > 0)
                .then(|| s.iter().filter(|&&v| v > 0.0).count() as f64 / n as f64),
            softness_distribution: histogram(s, &softness_bins)?,
            softness_distribution_rearranging: if soft_r.is_empty() {
                None
            } else {
                Some(histogram(&soft_r, &softness_bins)?)
            },
            rate_by_softness,
            rate_at_mean_softness: rate_at_mean,
            predicted_tau: rate_at_mean.map(|r| 1.0 / r),
            quantities,
            feature_correlations,
            relaxation,
            relaxation_note,
            hop_distribution,
            hop_zero,
            hop_note,
        });
    }

    let mut arrhenius_families: Vec<ArrheniusFamily> = Vec::new();
    for g in &group_reports {
        if arrhenius_families
            .last()
            .is_some_and(|f| f.family == g.family)
        {
            continue;
        }
        let members: Vec<&GroupReport> = group_reports
            .iter()
            .filter(|h| h.family == g.family)
            .collect();
        let (fit, note) = if members.len() >= 2 {
            let temperatures: Vec<f64> = members.iter().map(|h| h.effective_temperature).collect();
            let rates: Vec<BinnedRate> =
                members.iter().map(|h| h.rate_by_softness.clone()).collect();
            match arrhenius(&temperatures, &rates) {
                Ok(fit) => (Some(fit), None),
                Err(e) => (None, Some(e.to_string())),
            }
        } else {
            (
                None,
                Some(
                    "the Arrhenius decomposition needs runs at two or more temperatures"
                        .to_string(),
                ),
            )
        };
        arrhenius_families.push(ArrheniusFamily {
            family: g.family.clone(),
            fit,
            note,
        });
    }
    let angell = group_reports
        .iter()
        .map(|g| AngellPoint {
            family: g.family.clone(),
            effective_temperature: g.effective_temperature,
            tau_alpha: g.relaxation.as_ref().and_then(|r| r.tau_alpha_overlap),
            tau_alpha_cage: g.relaxation.as_ref().and_then(|r| r.tau_alpha_overlap_cage),
            predicted_tau: g.predicted_tau,
            mean_softness: g.mean_softness,
        })
        .collect();
    let mut glass = Vec::new();
    for family in arrhenius_families.iter().map(|f| f.family.clone()) {
        let points: Vec<(f64, f64)> = group_reports
            .iter()
            .filter(|g| g.family == family)
            .filter_map(|g| {
                let tau = g.relaxation.as_ref()?.tau_alpha_overlap?;
                (g.effective_temperature > 0.0).then_some((g.effective_temperature, tau))
            })
            .collect();
        glass.push(glass_temperature(&family, &points));
    }

    let isoconf = isos
        .iter()
        .enumerate()
        .map(|(k, iso)| {
            crate::go_on(progress, "ensembles", k, isos.len())?;
            iso_report(iso, model, options, &group_reports)
        })
        .collect::<Result<_, _>>()?;
    crate::go_on(progress, "report", 1, 1)?;

    Ok(Report {
        format: REPORT_FORMAT.to_string(),
        format_version: REPORT_FORMAT_VERSION,
        vmsoft_version: env!("CARGO_PKG_VERSION").to_string(),
        settings: options.clone(),
        model: ModelSummary {
            feature_set: model.feature_set.clone(),
            feature_names: model.feature_names.clone(),
            weights: model.weights.clone(),
            weight_norm: model.weights.iter().map(|w| w * w).sum::<f64>().sqrt(),
            bias: model.bias,
            c: model.c,
            labels: model.labels.clone(),
            cross_validation: model.cross_validation.clone(),
            training_runs: model.training_runs.iter().map(|r| r.path.clone()).collect(),
        },
        softness_edges: softness_bins.edges.clone(),
        groups: group_reports,
        arrhenius: arrhenius_families,
        glass_temperature: glass,
        angell,
        isoconf,
    })
}

/// The report of one isoconfigurational ensemble.
fn iso_report(
    iso: &Isoconf,
    model: &SoftnessModel,
    options: &AnalyzeOptions,
    groups: &[GroupReport],
) -> Result<IsoReport, StudyError> {
    if iso.frames.is_empty() {
        return Err(StudyError::Input(format!(
            "isoconfigurational ensemble of {} holds no finished frame",
            iso.source
        )));
    }
    let mut notes = Vec::new();
    if !iso.is_complete() {
        notes.push(format!(
            "partial ensemble: {} of {} planned frames",
            iso.frames.len(),
            iso.frames_planned.len()
        ));
    }
    if iso.min_lifetime != options.min_lifetime {
        notes.push(format!(
            "the ensemble dropped flip-backs shorter than {}, the report those shorter than {}",
            iso.min_lifetime, options.min_lifetime
        ));
    }
    let width = options.window.1 - options.window.0;
    if options.window.0 != 0.0 || (iso.window - width).abs() > 1e-9 * width {
        notes.push(format!(
            "the ensemble's window [0, {}) differs from the report's P_R window [{}, {}): \
             the ratios I_X / I_iso compare different windows",
            iso.window, options.window.0, options.window.1
        ));
    }
    let periodic_box = PeriodicBox::new(iso.box_size[0], iso.box_size[1]).map_err(|e| {
        StudyError::Input(format!(
            "the isoconfigurational ensemble of {} (an --iso file): box: {e}",
            iso.source
        ))
    })?;
    let per_frame: Vec<[Vec<f64>; 5]> = iso
        .positions
        .par_iter()
        .map(|pos| {
            let tess = Tessellation::new(pos, periodic_box).map_err(|e| {
                // The positions are the ensemble file's, not the run's.
                StudyError::Input(format!(
                    "the isoconfigurational ensemble of {} (an --iso file): {e}",
                    iso.source
                ))
            })?;
            Ok(quantities_of(&tess, model)?.0)
        })
        .collect::<Result<_, StudyError>>()?;
    let counts: Vec<u32> = iso.rearranged.iter().flatten().copied().collect();
    let information = isoconf_information(&counts, iso.replicas as u32, options.isoconf_prior)?;
    let propensity: Vec<f64> = counts
        .iter()
        .map(|&k| k as f64 / iso.replicas as f64)
        .collect();
    let correlations = (0..QUANTITY_NAMES.len())
        .map(|q| {
            let x: Vec<f64> = per_frame
                .iter()
                .flat_map(|f| f[q].iter().copied())
                .collect();
            let (xs, ps): (Vec<f64>, Vec<f64>) = x
                .iter()
                .zip(&propensity)
                .filter(|(v, _)| v.is_finite())
                .map(|(&v, &p)| (v, p))
                .unzip();
            let seed = options.seed ^ (q as u64) << 32;
            IsoCorrelation {
                name: QUANTITY_NAMES[q].to_string(),
                pearson: bootstrap_correlation(
                    &xs,
                    &ps,
                    CorrelationKind::Pearson,
                    options.bootstrap,
                    seed,
                )
                .expect("equal lengths"),
                spearman: bootstrap_correlation(
                    &xs,
                    &ps,
                    CorrelationKind::Spearman,
                    options.bootstrap,
                    seed,
                )
                .expect("equal lengths"),
            }
        })
        .collect();
    let t = iso.effective_temperature;
    let family = family_of(&iso.scene)
        .map_err(|e| StudyError::Input(format!("ensemble of {}: {e}", iso.source)))?;
    let group = groups
        .iter()
        .find(|g| g.family == family && same_temperature(g.effective_temperature, t));
    if group.is_none() {
        notes.push(format!(
            "no analysed runs of {family} at T = {t}: Table 1 ratios need runs of the same state point"
        ));
    }
    let table = group.map(|g| {
        let ratio = |x: Option<f64>, y: f64| x.filter(|_| y > 0.0).map(|x| x / y);
        let values: Vec<(String, Option<f64>)> = g
            .quantities
            .iter()
            .map(|q| {
                (
                    q.name.clone(),
                    q.information.as_ref().map(|i| i.information),
                )
            })
            .collect();
        InformationTable {
            iso_over_h_max_plug_in: ratio(Some(information.plug_in), information.h_max),
            iso_over_h_max: ratio(Some(information.recommended_information), information.h_max),
            over_iso_plug_in: values
                .iter()
                .map(|(n, v)| (n.clone(), ratio(*v, information.plug_in)))
                .collect(),
            over_iso: values
                .iter()
                .map(|(n, v)| (n.clone(), ratio(*v, information.recommended_information)))
                .collect(),
            h_max: g.h_max,
        }
    });
    Ok(IsoReport {
        source: iso.source.clone(),
        family,
        effective_temperature: t,
        window: iso.window,
        replicas: iso.replicas,
        frames: iso.frames.clone(),
        information,
        correlations,
        table,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glass_temperature_of_an_exact_arrhenius_law() {
        let tau = |t: f64| (1.0 + 0.01 / t).exp();
        let want = 0.01 / (GLASS_TAU.ln() - 1.0);
        for temps in [vec![0.002, 0.003, 0.004], vec![0.002, 0.004]] {
            let points: Vec<(f64, f64)> = temps.iter().map(|&t| (t, tau(t))).collect();
            let g = glass_temperature("f", &points);
            let tg = g.glass_temperature.unwrap();
            assert!((tg - want).abs() < 1e-12 * want, "{tg} vs {want}");
        }
        let one = glass_temperature("f", &[(0.003, 10.0)]);
        assert!(one.fit.is_none() && one.note.is_some());
        let falling = glass_temperature("f", &[(0.002, 10.0), (0.004, 20.0)]);
        assert!(falling.glass_temperature.is_none() && falling.note.is_some());
    }

    #[test]
    fn runs_of_other_time_steps_or_translational_noise_are_other_families() {
        // Active runs at one T_eff = T + v0^2 / (2 mu Dr) but different T were
        // pooled into one state point, and so were runs of different dt.
        let scene = |sets: &[&str]| {
            let mut overrides = vec!["system.n=64".to_string(), "dynamics.kind=\"active\"".into()];
            overrides.extend(sets.iter().map(|s| s.to_string()));
            vmsoft_run::Scene::parse("", &overrides).unwrap().to_toml()
        };
        let family = |sets: &[&str]| family_of(&scene(sets)).unwrap();
        let t_eff = |sets: &[&str]| crate::runs::effective_temperature_of(&scene(sets), f64::NAN);
        let quiet = ["dynamics.v0=0.2", "dynamics.dr=1.0"];
        let noisy = [
            "dynamics.v0=0.2",
            "dynamics.dr=1.0",
            "dynamics.temperature=0.01",
        ];
        assert_ne!(family(&quiet), family(&noisy));
        assert!((t_eff(&quiet) - 0.02).abs() < 1e-15, "{}", t_eff(&quiet));
        assert!((t_eff(&noisy) - 0.03).abs() < 1e-15, "{}", t_eff(&noisy));
        assert_ne!(
            family(&quiet),
            family(&["dynamics.v0=0.2", "dynamics.dt=0.005"])
        );
    }
}
