//! Training sets for the softness classifier (paper Sec. II and Appendix;
//! physics.md sec. 6 and 8).
//!
//! Every (cell, frame) of every run is labelled rearranging, non-rearranging
//! or neither by a [`LabelRule`]; the labels are held as bitsets
//! ([`FrameLabels`], two bits per cell and frame), and a balanced set is drawn
//! uniformly from all runs and frames with a seed ([`sample_balanced`]). The
//! features of the drawn samples are computed by the caller, which only has
//! to tessellate the frames that were drawn.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::error::invalid;
use crate::random::SplitMix64;
use crate::rearrangements::{window_inside, HopIndicator, Participation};
use crate::AnalysisError;

/// A threshold on the hop indicator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(
    tag = "kind",
    content = "value",
    rename_all = "snake_case",
    deny_unknown_fields
)]
pub enum HopThreshold {
    /// The given quantile of all `P_h` values of the run (e.g. 0.95 marks the
    /// top 5% as active). Quantiles scale with temperature by construction.
    Quantile(f64),
    /// A fixed value of `P_h`, or of `P_h / T` when the rule scales by
    /// temperature.
    Value(f64),
}

/// How (cell, frame) pairs are labelled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum LabelRule {
    /// T1 labels (paper Sec. II, Appendix): rearranging when the cell takes
    /// part in a T1 during `[t + positive_window.0, t + positive_window.1)`
    /// (default 4 to 8 tau after the frame, so the structure is seen before
    /// the event); non-rearranging when it takes part in none during
    /// `[t - quiet_window / 2, t + quiet_window / 2)` (default 160 tau).
    /// Windows are counted in steps from the frame's step `s_f`: `[t + a, t + b)`
    /// holds the flips of steps `s_f + a/dt ... s_f + b/dt - 1`, logged at
    /// `(s + 1) dt`, so in logged times it is `(t + a, t + b]` (the time
    /// origin is `t + dt/2`; docs/report.md).
    /// Flip-backs shorter than `min_lifetime` are dropped first
    /// ([`crate::rearrangements::filter_flip_backs`]).
    T1 {
        /// Window after the frame, in time units.
        positive_window: (f64, f64),
        /// Full width of the quiet window centred on the frame.
        quiet_window: f64,
        /// Flip-back filter lifetime (0 keeps every flip).
        min_lifetime: f64,
    },
    /// Hop-indicator labels for the fluid regime (paper Sec. IV, after
    /// Schoenholz et al. 2016): active when `P_h(i; t)` exceeds `active`;
    /// inactive when `P_h` stays below `inactive` at every defined frame within
    /// `inactive_duration / 2` of `t`. With `scale_by_temperature`, fixed
    /// thresholds are in units of `P_h / T` (the paper's collapse).
    Hop {
        /// Half-width `w` of the `P_h` windows `A = [t - w, t]`, `B = [t, t + w]`.
        window: f64,
        /// Threshold above which a cell is active.
        active: HopThreshold,
        /// Threshold below which a cell is quiet.
        inactive: HopThreshold,
        /// How long a cell must stay quiet, centred on the frame.
        inactive_duration: f64,
        /// Read [`HopThreshold::Value`] thresholds as multiples of `T`.
        scale_by_temperature: bool,
    },
}

impl LabelRule {
    /// The paper's T1 rule: positives 4 to 8 tau before a T1, negatives quiet
    /// for 160 tau, no flip-back filter.
    pub fn paper_t1() -> Self {
        Self::T1 {
            positive_window: (4.0, 8.0),
            quiet_window: 160.0,
            min_lifetime: 0.0,
        }
    }

    /// The paper's hop rule: `w = 5 tau`, top 5% active, quiet below the
    /// run's 25th percentile of `P_h` for 200 tau.
    pub fn paper_hop() -> Self {
        Self::Hop {
            window: 5.0,
            active: HopThreshold::Quantile(0.95),
            inactive: HopThreshold::Quantile(0.25),
            inactive_duration: 200.0,
            scale_by_temperature: false,
        }
    }

    /// Check the windows and thresholds, naming the bad one.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        let positive = |name: &str, x: f64| {
            if x > 0.0 && x.is_finite() {
                Ok(())
            } else {
                Err(invalid(format!("labels: {name} must be > 0, got {x}")))
            }
        };
        match *self {
            Self::T1 {
                positive_window: (a, b),
                quiet_window,
                min_lifetime,
            } => {
                if !(a.is_finite() && b.is_finite() && b > a) {
                    return Err(invalid(format!(
                        "labels: the positive window [{a}, {b}) is empty"
                    )));
                }
                positive("quiet_window", quiet_window)?;
                // A quiet window that does not hold the positive window would
                // let one (cell, frame) be drawn into both classes.
                if a < -0.5 * quiet_window || b > 0.5 * quiet_window {
                    return Err(invalid(format!(
                        "labels: the positive window [{a}, {b}) must lie inside the quiet window \
                         [-{h}, {h}) (quiet_window = {quiet_window})",
                        h = 0.5 * quiet_window
                    )));
                }
                if !(min_lifetime >= 0.0 && min_lifetime.is_finite()) {
                    return Err(invalid(format!(
                        "labels: min_lifetime must be >= 0, got {min_lifetime}"
                    )));
                }
            }
            Self::Hop {
                window,
                active,
                inactive,
                inactive_duration,
                scale_by_temperature,
            } => {
                positive("hop window", window)?;
                let quantiles = |th| matches!(th, HopThreshold::Quantile(_));
                if scale_by_temperature && quantiles(active) && quantiles(inactive) {
                    return Err(invalid(
                        "labels: scale_by_temperature scales threshold values, and both \
                         thresholds are quantiles: give a value, or drop it"
                            .to_string(),
                    ));
                }
                positive("inactive_duration", inactive_duration)?;
                for (name, th) in [("active", active), ("inactive", inactive)] {
                    match th {
                        HopThreshold::Quantile(q) if !(0.0..=1.0).contains(&q) => {
                            return Err(invalid(format!(
                                "labels: {name} quantile must lie in [0, 1], got {q}"
                            )));
                        }
                        HopThreshold::Value(v) if !(v >= 0.0 && v.is_finite()) => {
                            return Err(invalid(format!(
                                "labels: {name} threshold must be >= 0, got {v}"
                            )));
                        }
                        _ => {}
                    }
                }
                // Thresholds of one kind must leave a gap between the two
                // classes, or a cell could be labelled both ways.
                let ordered = match (active, inactive) {
                    (HopThreshold::Quantile(a), HopThreshold::Quantile(b))
                    | (HopThreshold::Value(a), HopThreshold::Value(b)) => a > b,
                    _ => true,
                };
                if !ordered {
                    return Err(invalid(format!(
                        "labels: the active threshold ({active:?}) must lie above the \
                         inactive one ({inactive:?})"
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Rearranging and non-rearranging flags for every (frame, cell) of one run,
/// as two bitsets.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLabels {
    /// Frames of the run.
    pub n_frames: usize,
    /// Cells of the run.
    pub n_cells: usize,
    positive: Vec<u64>,
    negative: Vec<u64>,
    /// Number of rearranging (cell, frame) pairs.
    pub positives: u64,
    /// Number of non-rearranging (cell, frame) pairs.
    pub negatives: u64,
}

impl FrameLabels {
    fn empty(n_frames: usize, n_cells: usize) -> Self {
        let words = (n_frames * n_cells).div_ceil(64);
        Self {
            n_frames,
            n_cells,
            positive: vec![0; words],
            negative: vec![0; words],
            positives: 0,
            negatives: 0,
        }
    }

    fn set(bits: &mut [u64], k: usize) {
        bits[k / 64] |= 1 << (k % 64);
    }

    fn get(bits: &[u64], k: usize) -> bool {
        bits[k / 64] >> (k % 64) & 1 == 1
    }

    /// Whether (frame, cell) is labelled rearranging.
    pub fn is_positive(&self, frame: usize, cell: usize) -> bool {
        Self::get(&self.positive, frame * self.n_cells + cell)
    }

    /// Whether (frame, cell) is labelled non-rearranging.
    pub fn is_negative(&self, frame: usize, cell: usize) -> bool {
        Self::get(&self.negative, frame * self.n_cells + cell)
    }

    /// T1 labels ([`LabelRule::T1`]) of one run from its participation times.
    /// `frame_times` are the run's frame times and `coverage` the span of
    /// time its T1 log covers; a frame whose window leaves the span gets no
    /// label of that class.
    pub fn from_t1(
        participation: &Participation,
        frame_times: &[f64],
        coverage: (f64, f64),
        positive_window: (f64, f64),
        quiet_window: f64,
    ) -> Self {
        let n = participation.n_cells;
        let mut out = Self::empty(frame_times.len(), n);
        let quiet = (-0.5 * quiet_window, 0.5 * quiet_window);
        for (f, &t) in frame_times.iter().enumerate() {
            let can_positive = window_inside(t, positive_window, coverage);
            let can_negative = window_inside(t, quiet, coverage);
            for i in 0..n {
                let k = f * n + i;
                if can_positive
                    && participation.any_in(i, t + positive_window.0, t + positive_window.1)
                {
                    Self::set(&mut out.positive, k);
                    out.positives += 1;
                }
                if can_negative && !participation.any_in(i, t + quiet.0, t + quiet.1) {
                    Self::set(&mut out.negative, k);
                    out.negatives += 1;
                }
            }
        }
        out
    }

    /// Hop labels ([`LabelRule::Hop`]) of one run from its hop indicator;
    /// frames where `P_h` is undefined get no label. `temperature` scales
    /// fixed thresholds when the rule asks for it.
    pub fn from_hop(
        hop: &HopIndicator,
        n_frames: usize,
        frame_times: &[f64],
        rule: &LabelRule,
        temperature: f64,
    ) -> Result<Self, AnalysisError> {
        let LabelRule::Hop {
            active,
            inactive,
            inactive_duration,
            scale_by_temperature,
            ..
        } = *rule
        else {
            return Err(invalid("from_hop needs a hop label rule".to_string()));
        };
        let n = hop.n_cells;
        let mut sorted: Vec<f64> = hop.values.clone();
        sorted.sort_by(f64::total_cmp);
        let resolve = |th: HopThreshold| match th {
            HopThreshold::Quantile(q) => {
                let k = ((sorted.len() - 1) as f64 * q).round() as usize;
                sorted[k.min(sorted.len() - 1)]
            }
            HopThreshold::Value(v) if scale_by_temperature => v * temperature,
            HopThreshold::Value(v) => v,
        };
        let mut out = Self::empty(n_frames, n);
        if sorted.is_empty() {
            return Ok(out);
        }
        let active = resolve(active);
        let inactive = resolve(inactive);
        let defined_times: Vec<f64> = hop.frames.iter().map(|&f| frame_times[f]).collect();
        let half = 0.5 * inactive_duration;
        let slack = 1e-9 * half.max(1.0);
        let (first, last) = (defined_times[0], *defined_times.last().unwrap());
        for (k, &f) in hop.frames.iter().enumerate() {
            let t = frame_times[f];
            let row = hop.row(k);
            let quiet_span = t - half >= first - slack && t + half <= last + slack;
            let a = defined_times.partition_point(|&x| x < t - half - slack);
            let b = defined_times.partition_point(|&x| x <= t + half + slack);
            for (i, &value) in row.iter().enumerate() {
                let bit = f * n + i;
                if value > active {
                    Self::set(&mut out.positive, bit);
                    out.positives += 1;
                } else if quiet_span && (a..b).all(|g| hop.row(g)[i] < inactive) {
                    Self::set(&mut out.negative, bit);
                    out.negatives += 1;
                }
            }
        }
        Ok(out)
    }
}

/// One drawn training sample: cell `cell` of frame `frame` of run `run`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema,
)]
pub struct SampleRef {
    /// Index of the run in the list given to [`sample_balanced`].
    pub run: u32,
    /// Frame index within the run.
    pub frame: u32,
    /// Cell index (the run's own order).
    pub cell: u32,
    /// Label: true for rearranging.
    pub rearranging: bool,
}

/// Draw `per_class` rearranging and `per_class` non-rearranging samples
/// uniformly, without replacement, from all labelled (run, frame, cell)
/// triples of `runs`, reproducibly from `seed`. The result is sorted by run,
/// frame and cell. Fails with the counts found when a class has fewer than
/// `per_class` candidates.
pub fn sample_balanced(
    runs: &[FrameLabels],
    per_class: usize,
    seed: u64,
) -> Result<Vec<SampleRef>, AnalysisError> {
    if per_class == 0 {
        return Err(invalid("per_class must be at least 1".to_string()));
    }
    let positives: u64 = runs.iter().map(|r| r.positives).sum();
    let negatives: u64 = runs.iter().map(|r| r.negatives).sum();
    let frames: usize = runs.iter().map(|r| r.n_frames).sum();
    let (few_positives, few_negatives) =
        (positives < per_class as u64, negatives < per_class as u64);
    if few_positives || few_negatives {
        // Widening a window gives more samples of one class and fewer of
        // the other, so the advice names the window of the short class.
        let windows = match (few_positives, few_negatives) {
            (true, false) => {
                "; or, for more rearranging samples, widen the positive window (T1 labels) or \
                 lower the active threshold (hop labels)"
            }
            (false, true) => {
                "; or, for more non-rearranging samples, shorten the quiet window (T1 labels) \
                 or the inactive duration, or raise the inactive threshold (hop labels)"
            }
            _ => "",
        };
        return Err(AnalysisError::TooFewSamples(format!(
            "found {positives} rearranging and {negatives} non-rearranging (cell, frame) \
             samples in {} run(s) ({frames} frames), but {per_class} of each were requested: \
             lower the per-class count, add runs or record longer runs{windows}",
            runs.len()
        )));
    }
    let mut out = Vec::with_capacity(2 * per_class);
    for (class, total, stream) in [(true, positives, 1u64), (false, negatives, 2u64)] {
        let mut rng = SplitMix64::stream(seed, stream);
        let picks = rng.sample_indices(total, per_class as u64);
        // Walk the bitsets once, emitting the picked ranks in order.
        let mut next = picks.iter().peekable();
        let mut rank = 0u64;
        'runs: for (r, labels) in runs.iter().enumerate() {
            let bits = if class {
                &labels.positive
            } else {
                &labels.negative
            };
            let count = if class {
                labels.positives
            } else {
                labels.negatives
            };
            match next.peek() {
                None => break 'runs,
                Some(&&p) if p >= rank + count => {
                    rank += count;
                    continue;
                }
                _ => {}
            }
            for (w, &word) in bits.iter().enumerate() {
                let mut word = word;
                while word != 0 {
                    let b = word.trailing_zeros() as usize;
                    word &= word - 1;
                    if next.peek() == Some(&&rank) {
                        next.next();
                        let k = w * 64 + b;
                        out.push(SampleRef {
                            run: r as u32,
                            frame: (k / labels.n_cells) as u32,
                            cell: (k % labels.n_cells) as u32,
                            rearranging: class,
                        });
                    }
                    rank += 1;
                }
            }
        }
    }
    out.sort();
    Ok(out)
}
