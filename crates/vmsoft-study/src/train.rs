//! `vmsoft train`: from trajectories to a softness model (paper Sec. II and
//! Appendix; physics.md sec. 6).
//!
//! 1. label every (cell, frame) of every run by the [`LabelRule`];
//! 2. draw a balanced set with the seed;
//! 3. compute the 34 features of the drawn samples (one tessellation per
//!    frame that holds a sample);
//! 4. choose `C` by stratified cross-validation over a log grid with the
//!    one-standard-error rule (or take the given one), cross-validate at
//!    that `C`, and fit on the whole set standardised by its own mean and
//!    deviation, solved to the tolerance.

use rayon::prelude::*;

use vmsoft_analysis::features::{features, FEATURE_NAMES, FEATURE_SET, N_FEATURES};
use vmsoft_analysis::rearrangements::hop_indicator;
use vmsoft_analysis::softness::{SoftnessModel, TrainingRun, MODEL_FORMAT, MODEL_FORMAT_VERSION};
use vmsoft_analysis::svm::{
    cross_validate_or_stop, default_c_grid, CSelection, LinearSvm, Standardizer, SvmOptions,
};
use vmsoft_analysis::training::{sample_balanced, FrameLabels, LabelRule, SampleRef};
use vmsoft_analysis::AnalysisError;

use crate::runs::RunData;
use crate::{Progress, ProgressFn, StudyError};

/// What `vmsoft train` does, with the paper's defaults.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// How samples are labelled.
    pub labels: LabelRule,
    /// Samples drawn per class (paper: 4000).
    pub per_class: usize,
    /// `C`; `None` chooses it by cross-validation over `c_grid`.
    pub c: Option<f64>,
    /// Grid searched when `c` is `None` (default: half-decades from 1e-3
    /// to 10; larger `C` neither helps on standardised features nor
    /// converges in reasonable time, see docs/benchmarks.md).
    pub c_grid: Vec<f64>,
    /// Cross-validation folds (paper: 10).
    pub folds: usize,
    /// Seed of the sampling, the folds and the solver order.
    pub seed: u64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            labels: LabelRule::paper_t1(),
            per_class: 4000,
            c: None,
            c_grid: default_c_grid()
                .into_iter()
                .filter(|&c| c <= 10.0)
                .collect(),
            folds: 10,
            seed: 0,
        }
    }
}

/// A labelled training set with its raw (unstandardised) features.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    /// The drawn samples, sorted by run, frame and cell.
    pub samples: Vec<SampleRef>,
    /// Row-major features, `samples.len() x N_FEATURES`, in
    /// [`FEATURE_NAMES`] order.
    pub features: Vec<f64>,
    /// Labels (true = rearranging), in sample order.
    pub labels: Vec<bool>,
    /// Rearranging (cell, frame) pairs available in all runs.
    pub positives_available: u64,
    /// Non-rearranging pairs available in all runs.
    pub negatives_available: u64,
}

/// Label the runs by `rule` (returns one bitset per run).
pub fn label_runs(runs: &[RunData], rule: &LabelRule) -> Result<Vec<FrameLabels>, StudyError> {
    rule.validate()?;
    runs.par_iter()
        .map(|run| match *rule {
            LabelRule::T1 {
                positive_window,
                quiet_window,
                min_lifetime,
            } => {
                let (participation, _) = run.participation(min_lifetime)?;
                Ok(FrameLabels::from_t1(
                    &participation,
                    &run.t1_origins(),
                    run.coverage(),
                    positive_window,
                    quiet_window,
                ))
            }
            LabelRule::Hop { window, .. } => {
                let run = &*run.with_frames()?;
                let unwrapped: Vec<Vec<[f64; 2]>> =
                    (0..run.n_frames()).map(|f| run.unwrapped(f)).collect();
                let hop = hop_indicator(&unwrapped, &run.times, window)
                    .map_err(|e| StudyError::Input(format!("{}: {e}", run.path.display())))?;
                Ok(FrameLabels::from_hop(
                    &hop,
                    run.n_frames(),
                    &run.times,
                    rule,
                    run.effective_temperature,
                )?)
            }
        })
        .collect()
}

/// Draw a balanced training set from `runs` and compute its features.
pub fn build_training_set(
    runs: &[RunData],
    rule: &LabelRule,
    per_class: usize,
    seed: u64,
    progress: Option<ProgressFn>,
) -> Result<TrainingSet, StudyError> {
    let labels = label_runs(runs, rule)?;
    let samples = sample_balanced(&labels, per_class, seed)?;
    // One tessellation per (run, frame) that holds samples.
    let mut groups: Vec<(usize, usize, std::ops::Range<usize>)> = Vec::new();
    let mut begin = 0;
    for k in 1..=samples.len() {
        if k == samples.len()
            || (samples[k].run, samples[k].frame) != (samples[begin].run, samples[begin].frame)
        {
            groups.push((
                samples[begin].run as usize,
                samples[begin].frame as usize,
                begin..k,
            ));
            begin = k;
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    // Run by run, so that only one run's frames are read at a time when the
    // runs were loaded as headers.
    let mut rows: Vec<Vec<[f64; N_FEATURES]>> = Vec::with_capacity(groups.len());
    for (r, run) in runs.iter().enumerate() {
        let mine: Vec<&(usize, usize, std::ops::Range<usize>)> =
            groups.iter().filter(|g| g.0 == r).collect();
        if mine.is_empty() {
            continue;
        }
        let run = run.with_frames()?;
        let part: Vec<Vec<[f64; N_FEATURES]>> = mine
            .par_iter()
            .map(|(_, frame, range)| {
                let tess = run.tessellation(*frame)?;
                let all = features(&tess);
                let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if let Some(cb) = progress {
                    if !cb(&Progress {
                        stage: "features",
                        done: d,
                        total: groups.len(),
                    }) {
                        return Err(StudyError::Interrupted(
                            "training stopped by the caller".to_string(),
                        ));
                    }
                }
                Ok(samples[range.clone()]
                    .iter()
                    .map(|s| all[s.cell as usize])
                    .collect())
            })
            .collect::<Result<_, StudyError>>()?;
        rows.extend(part);
    }
    let features: Vec<f64> = rows.into_iter().flatten().flatten().collect();
    Ok(TrainingSet {
        labels: samples.iter().map(|s| s.rearranging).collect(),
        samples,
        features,
        positives_available: labels.iter().map(|l| l.positives).sum(),
        negatives_available: labels.iter().map(|l| l.negatives).sum(),
    })
}

/// A stop request for the SVM solver during `stage`: whether the progress
/// callback, told `done` of `total` again, asks to stop (polled once per
/// solver pass, so that Ctrl-C stops a long fit within a pass).
fn stop_asked<'a>(
    progress: Option<ProgressFn<'a>>,
    stage: &'a str,
    done: usize,
    total: usize,
) -> impl Fn() -> bool + Sync + 'a {
    move || progress.is_some_and(|cb| !cb(&Progress { stage, done, total }))
}

/// An SVM error, or the study's own interruption if the solver was stopped.
fn stopped(e: AnalysisError, stage: &str, done: usize, total: usize) -> StudyError {
    match e {
        AnalysisError::Interrupted(_) => StudyError::Interrupted(format!(
            "{stage} stopped at {done}/{total}; nothing was written"
        )),
        e => e.into(),
    }
}

/// Pass cap of the final fit (cross-validation fits keep the solver default).
pub const FINAL_FIT_MAX_ITERATIONS: usize = 200_000;

/// The one-standard-error rule (Hastie, Tibshirani & Friedman, *Elements of
/// Statistical Learning*, sec. 7.10): the smallest `C` whose mean CV
/// accuracy is within one standard error (`std / sqrt(folds)`) of the best.
/// Accuracy is flat over decades of `C` on softness data, and the smallest
/// such `C` gives the most regularised, best-conditioned softness scale.
pub fn one_standard_error_c(selection: &CSelection, folds: usize) -> f64 {
    let best = selection
        .grid
        .iter()
        .max_by(|a, b| a.accuracy.total_cmp(&b.accuracy).then(b.c.total_cmp(&a.c)))
        .expect("a non-empty grid");
    let threshold = best.accuracy - best.accuracy_std / (folds as f64).sqrt();
    selection
        .grid
        .iter()
        .filter(|s| s.accuracy >= threshold)
        .map(|s| s.c)
        .fold(f64::INFINITY, f64::min)
}

/// Fit a softness model on a training set (steps 4 of the module doc).
pub fn fit_model(
    set: &TrainingSet,
    runs: &[RunData],
    options: &TrainOptions,
    progress: Option<ProgressFn>,
) -> Result<SoftnessModel, StudyError> {
    let svm = SvmOptions {
        seed: options.seed,
        ..SvmOptions::default()
    };
    let (c, c_selection) = match options.c {
        Some(c) => (c, None),
        None => {
            if let Some(cb) = progress {
                cb(&Progress {
                    stage: "choosing C",
                    done: 0,
                    total: options.c_grid.len(),
                });
            }
            if options.c_grid.is_empty() {
                return Err(StudyError::Input("the grid of C values is empty".into()));
            }
            // One C at a time (each over its folds in parallel), the same
            // scores as `select_c`, so that progress shows and Ctrl-C stops.
            let mut scores = Vec::with_capacity(options.c_grid.len());
            let total = options.c_grid.len();
            for (k, &c) in options.c_grid.iter().enumerate() {
                let per_c = SvmOptions { c, ..svm };
                let stop = stop_asked(progress, "choosing C", k, total);
                scores.push(
                    cross_validate_or_stop(
                        &set.features,
                        N_FEATURES,
                        &set.labels,
                        &per_c,
                        options.folds,
                        options.seed,
                        Some(&stop),
                    )
                    .map_err(|e| stopped(e, "choosing C", k, total))?,
                );
                crate::go_on(progress, "choosing C", k + 1, total)?;
            }
            let selection = CSelection::of_scores(scores);
            (
                one_standard_error_c(&selection, options.folds),
                Some(selection),
            )
        }
    };
    let svm = SvmOptions { c, ..svm };
    let cross_validation = match &c_selection {
        Some(sel) => sel
            .grid
            .iter()
            .find(|s| s.c == c)
            .cloned()
            .expect("the chosen C is on the grid"),
        None => cross_validate_or_stop(
            &set.features,
            N_FEATURES,
            &set.labels,
            &svm,
            options.folds,
            options.seed,
            Some(&stop_asked(progress, "cross-validation", 0, 1)),
        )
        .map_err(|e| stopped(e, "cross-validation", 0, 1))?,
    };
    if let Some(cb) = progress {
        cb(&Progress {
            stage: "final fit",
            done: 0,
            total: 1,
        });
    }
    let standardizer = Standardizer::fit(&set.features, N_FEATURES)?;
    let z = standardizer.transform(&set.features);
    // The model that is kept is solved to the tolerance, not to a pass cap.
    let final_options = SvmOptions {
        max_iterations: FINAL_FIT_MAX_ITERATIONS,
        ..svm
    };
    let stop = stop_asked(progress, "final fit", 0, 1);
    let fit = LinearSvm::fit_or_stop(&z, N_FEATURES, &set.labels, &final_options, &stop)
        .map_err(|e| stopped(e, "final fit", 0, 1))?;
    crate::go_on(progress, "final fit", 1, 1)?;
    let training_runs = runs
        .iter()
        .enumerate()
        .map(|(r, run)| {
            let mine = set.samples.iter().filter(|s| s.run as usize == r);
            TrainingRun {
                path: run.path.display().to_string(),
                scene: run.scene.clone(),
                effective_temperature: run.effective_temperature,
                n_cells: run.n,
                positives: mine.clone().filter(|s| s.rearranging).count(),
                negatives: mine.filter(|s| !s.rearranging).count(),
            }
        })
        .collect();
    Ok(SoftnessModel {
        format: MODEL_FORMAT.to_string(),
        format_version: MODEL_FORMAT_VERSION,
        vmsoft_version: env!("CARGO_PKG_VERSION").to_string(),
        feature_set: FEATURE_SET.to_string(),
        feature_names: FEATURE_NAMES.iter().map(|s| s.to_string()).collect(),
        standardizer,
        weights: fit.weights,
        bias: fit.bias,
        c,
        labels: options.labels.clone(),
        per_class: options.per_class,
        seed: options.seed,
        cross_validation,
        c_selection,
        converged: fit.converged,
        training_runs,
    })
}

/// `vmsoft train`: build the training set from `runs` and fit the model.
pub fn train(
    runs: &[RunData],
    options: &TrainOptions,
    progress: Option<ProgressFn>,
) -> Result<(SoftnessModel, TrainingSet), StudyError> {
    if options.folds < 2 {
        return Err(StudyError::Input(format!(
            "folds must be at least 2, got {}",
            options.folds
        )));
    }
    let set = build_training_set(
        runs,
        &options.labels,
        options.per_class,
        options.seed,
        progress,
    )?;
    let model = fit_model(&set, runs, options, progress)?;
    Ok((model, set))
}
