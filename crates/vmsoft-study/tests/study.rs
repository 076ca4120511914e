//! The softness study end to end on small simulated runs: training,
//! reproducibility, the report against independent computations, the
//! isoconfigurational ensemble and its resumption, and bad input.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use vmsoft_analysis::softness::SoftnessModel;
use vmsoft_analysis::svm::{LinearSvm, Standardizer, SvmOptions};
use vmsoft_analysis::training::LabelRule;
use vmsoft_analysis::AnalysisError;
use vmsoft_io::read_isoconf;
use vmsoft_run::{run_scene, RunOptions, Scene};
use vmsoft_study::isoconf::{isoconf, IsoconfOptions};
use vmsoft_study::report::{analyze, AnalyzeOptions};
use vmsoft_study::runs::{load_runs, RunData};
use vmsoft_study::train::{train, TrainOptions};
use vmsoft_study::StudyError;

const SCENE: &str = r#"
[system]
n = 64
p0 = 3.8
ka = 2.0
kp = 2.0
[dynamics]
kind = "thermal"
temperature = 0.006
dt = 0.02
[run]
steps = 12000
equilibrate = 500
seed = 3
[output]
every = 50
record = ["positions", "t1"]
"#;

/// Simulate `SCENE` with overrides into `dir/name` (once per process).
fn simulate(dir: &Path, name: &str, overrides: &[&str]) -> PathBuf {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let scene = Scene::parse(SCENE, &overrides).unwrap();
    let out = dir.join(name);
    run_scene(
        &scene,
        RunOptions {
            output: out.clone(),
            force: true,
            resume: false,
            progress: None,
        },
    )
    .unwrap();
    out
}

struct Fixture {
    _dir: tempfile::TempDir,
    cold: PathBuf,
    cold_b: PathBuf,
    hot: PathBuf,
    no_t1: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cold = simulate(dir.path(), "cold.h5", &[]);
        let cold_b = simulate(dir.path(), "cold_b.h5", &["run.seed=4"]);
        let hot = simulate(dir.path(), "hot.h5", &["dynamics.temperature=0.009"]);
        let no_t1 = simulate(
            dir.path(),
            "no_t1.h5",
            &["output.record=[\"positions\"]", "run.steps=1000"],
        );
        Fixture {
            cold,
            cold_b,
            hot,
            no_t1,
            _dir: dir,
        }
    })
}

fn small_options() -> TrainOptions {
    TrainOptions {
        labels: LabelRule::T1 {
            positive_window: (4.0, 8.0),
            quiet_window: 20.0,
            min_lifetime: 0.0,
        },
        per_class: 200,
        folds: 5,
        seed: 11,
        ..TrainOptions::default()
    }
}

fn trained() -> &'static (SoftnessModel, Vec<RunData>) {
    static M: OnceLock<(SoftnessModel, Vec<RunData>)> = OnceLock::new();
    M.get_or_init(|| {
        let f = fixture();
        let runs = load_runs(&[f.cold.clone(), f.cold_b.clone()]).unwrap();
        let (model, _) = train(&runs, &small_options(), None).unwrap();
        (model, runs)
    })
}

#[test]
fn training_gives_a_consistent_model_file() {
    let (model, runs) = trained();
    assert_eq!(model.weights.len(), 34);
    assert_eq!(model.training_runs.len(), 2);
    let drawn: usize = model
        .training_runs
        .iter()
        .map(|r| r.positives + r.negatives)
        .sum();
    assert_eq!(drawn, 400);
    assert!(
        model.cross_validation.accuracy > 0.55,
        "softness should beat chance: {:?}",
        model.cross_validation.accuracy
    );
    assert!(model.c_selection.is_some());
    // The JSON round-trips exactly.
    let back = SoftnessModel::from_json(&model.to_json()).unwrap();
    assert!(
        back.to_json() == model.to_json(),
        "model JSON does not round-trip"
    );
    // Softness equals the SVM decision on features standardised by the model.
    let set = vmsoft_study::train::build_training_set(runs, &small_options().labels, 200, 11, None)
        .unwrap();
    let s = model.softness(&set.features).unwrap();
    let st = Standardizer::fit(&set.features, 34).unwrap();
    for (a, b) in st.mean.iter().zip(&model.standardizer.mean) {
        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
    }
    let z = st.transform(&set.features);
    let svm = LinearSvm::fit(
        &z,
        34,
        &set.labels,
        &SvmOptions {
            c: model.c,
            seed: 11,
            ..SvmOptions::default()
        },
    )
    .unwrap();
    let d = svm.decision_function(&z);
    for (a, b) in s.iter().zip(&d) {
        assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn hop_labels_train_a_model() {
    use vmsoft_analysis::training::HopThreshold;
    let f = fixture();
    let runs = load_runs(std::slice::from_ref(&f.cold)).unwrap();
    let options = TrainOptions {
        labels: LabelRule::Hop {
            window: 2.0,
            active: HopThreshold::Quantile(0.95),
            inactive: HopThreshold::Quantile(0.5),
            inactive_duration: 4.0,
            scale_by_temperature: false,
        },
        per_class: 700,
        folds: 5,
        c: Some(0.1),
        seed: 2,
        ..TrainOptions::default()
    };
    let (model, set) = train(&runs, &options, None).unwrap();
    assert_eq!(set.samples.len(), 1400);
    assert!(matches!(model.labels, LabelRule::Hop { .. }));
    // Roughly 5% of the defined (cell, frame) pairs are active.
    let defined = (runs[0].n_frames() - 2 * 2) * runs[0].n;
    let share = set.positives_available as f64 / defined as f64;
    assert!((0.04..0.06).contains(&share), "active share {share}");
    // Hops in this small, warm fixture are only weakly structural (about 54%
    // here); with 1400 samples chance would stay below 0.515 at 1 sigma.
    assert!(
        model.cross_validation.accuracy > 0.515,
        "{:?}",
        model.cross_validation
    );
}

#[test]
fn training_is_reproducible_for_any_thread_count() {
    let f = fixture();
    let runs = load_runs(std::slice::from_ref(&f.cold)).unwrap();
    let opts = TrainOptions {
        c: Some(0.1),
        ..small_options()
    };
    let fit = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| train(&runs, &opts, None).unwrap().0.to_json())
    };
    let one = fit(1);
    assert!(one == fit(2), "1 and 2 threads differ");
    let other_seed = train(
        &runs,
        &TrainOptions {
            seed: 12,
            ..opts.clone()
        },
        None,
    )
    .unwrap()
    .0;
    assert_ne!(other_seed.to_json(), one);
}

#[test]
fn report_rate_matches_the_t1_log() {
    let (model, _) = trained();
    let f = fixture();
    let runs = load_runs(&[f.cold.clone(), f.cold_b.clone(), f.hot.clone()]).unwrap();
    let options = AnalyzeOptions {
        stride: 4,
        bootstrap: 20,
        ..AnalyzeOptions::default()
    };
    let report = analyze(&runs, model, &[], &options, None).unwrap();
    assert_eq!(report.groups.len(), 2, "two temperatures");
    let cold = &report.groups[0];
    assert_eq!(cold.runs.len(), 2);
    // Independent <P_R>, in integer steps: a cell rearranges at the frame of
    // step s_f if it takes part in a flip of a step s_f <= s < s_f + 4/dt
    // (a flip of step s is logged at time (s + 1) dt); origins every 4th
    // frame whose window ends inside the run.
    let mut hits = 0usize;
    let mut samples = 0usize;
    for run in &runs[..2] {
        let step_of = |t: f64| (t / run.dt).round() as i64;
        let window = step_of(4.0);
        let last = step_of(*run.times.last().unwrap());
        for f in (0..run.times.len()).step_by(4) {
            let s_f = step_of(run.times[f]);
            if s_f + window > last {
                continue;
            }
            for i in 0..run.n as i32 {
                samples += 1;
                let hit = run.t1_times.iter().zip(&run.t1_cells).any(|(&te, c)| {
                    let s = step_of(te) - 1;
                    s_f <= s && s < s_f + window && c.contains(&i)
                });
                hits += hit as usize;
            }
        }
    }
    assert_eq!(cold.samples, samples);
    let want = hits as f64 / samples as f64;
    assert!((cold.mean_rate.unwrap() - want).abs() < 1e-15);
    assert_eq!(cold.rate_by_softness.total_events() as usize, hits);
    let s_info = cold.quantities[0].information.as_ref().unwrap();
    assert!(s_info.information > 0.0 && s_info.information < s_info.h_max);
    assert_eq!(report.arrhenius.len(), 1, "one family");
    assert!(
        report.arrhenius[0].fit.is_some(),
        "{:?}",
        report.arrhenius[0].note
    );
    assert_eq!(report.groups[0].family, report.groups[1].family);
    assert_eq!(report.angell.len(), 2);
    let hop = cold.hop_distribution.as_ref().expect("frames every tau");
    // Every cell at every frame with both 5-tau windows inside the run.
    let defined: usize = runs[..2].iter().map(|r| (r.n_frames() - 10) * r.n).sum();
    assert_eq!(hop.total as usize + cold.hop_zero, defined);
    let relax = cold.relaxation.as_ref().expect("uniform frames");
    assert!(
        relax.overlap.values[0] <= 1.0 && relax.msd.values.windows(2).all(|w| w[1] >= w[0] * 0.5)
    );
    // The JSON is valid and complete.
    let v: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    assert_eq!(v["format"], "vmsoft-analysis-report");
    assert_eq!(
        v["groups"][0]["feature_correlations"]
            .as_array()
            .unwrap()
            .len(),
        34
    );
}

#[test]
fn isoconf_is_reproducible_and_resumes() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let options = IsoconfOptions {
        frames: vec![10, -1],
        replicas: 3,
        window: 2.0,
        seed: 5,
        min_lifetime: 0.0,
    };
    let whole = dir.path().join("whole.h5");
    let a = isoconf(&f.cold, &whole, &options, false, false, None).unwrap();
    assert!(a.is_complete());
    assert_eq!(a.frames, vec![10, 240]);
    assert!(a.rearranged.iter().flatten().all(|&k| k <= 3));
    assert!(
        a.events.iter().sum::<u64>() > 0,
        "some T1s in 3 x 2 tau at T = 0.006"
    );
    // Interrupt after the first frame, then resume.
    let part = dir.path().join("part.h5");
    let stop = |p: &vmsoft_study::Progress| p.done < 3;
    let err = isoconf(&f.cold, &part, &options, false, false, Some(&stop)).unwrap_err();
    assert!(matches!(err, StudyError::Interrupted(_)), "{err}");
    assert_eq!(read_isoconf(&part).unwrap().frames, vec![10]);
    let refused = isoconf(&f.cold, &part, &options, false, false, None).unwrap_err();
    assert!(refused.to_string().contains("--resume"), "{refused}");
    let b = isoconf(&f.cold, &part, &options, true, false, None).unwrap();
    assert_eq!(
        a,
        Isoconf {
            source: a.source.clone(),
            ..b
        }
    );
    // Resuming with other options is refused.
    let other = IsoconfOptions {
        replicas: 4,
        ..options.clone()
    };
    assert!(isoconf(&f.cold, &part, &other, true, false, None).is_err());
    let other = IsoconfOptions {
        min_lifetime: 0.5,
        ..options.clone()
    };
    assert!(isoconf(&f.cold, &part, &other, true, false, None).is_err());
    // A flip-back filter can only remove rearrangements.
    let filtered = isoconf(
        &f.cold,
        &dir.path().join("f.h5"),
        &other,
        false,
        false,
        None,
    )
    .unwrap();
    assert_eq!(filtered.min_lifetime, 0.5);
    for (k, kf) in a
        .rearranged
        .iter()
        .flatten()
        .zip(filtered.rearranged.iter().flatten())
    {
        assert!(kf <= k);
    }
    // The report uses the ensemble.
    let (model, _) = trained();
    let runs = load_runs(&[f.cold.clone(), f.cold_b.clone()]).unwrap();
    let options = AnalyzeOptions {
        window: (0.0, 2.0),
        stride: 8,
        bootstrap: 10,
        ..AnalyzeOptions::default()
    };
    let report = analyze(&runs, model, &[a], &options, None).unwrap();
    let iso = &report.isoconf[0];
    assert_eq!(iso.information.replicas, 3);
    assert!(iso.table.is_some(), "{:?}", iso.notes);
    assert_eq!(iso.correlations.len(), 5);
}

use vmsoft_io::Isoconf;

#[test]
fn bad_input_is_refused_with_a_clear_message() {
    let f = fixture();
    let err = RunData::load(&f.no_t1).unwrap_err().to_string();
    assert!(err.contains("no T1 log"), "{err}");

    let runs = load_runs(std::slice::from_ref(&f.cold)).unwrap();
    let too_many = TrainOptions {
        per_class: 1_000_000,
        ..small_options()
    };
    let err = train(&runs, &too_many, None).unwrap_err();
    assert!(
        matches!(err, StudyError::Analysis(AnalysisError::TooFewSamples(_))),
        "{err}"
    );
    assert!(err.to_string().contains("rearranging"), "{err}");

    let (model, _) = trained();
    let mut other = model.clone();
    other.feature_set = "someone-elses-features".into();
    let err = analyze(&runs, &other, &[], &AnalyzeOptions::default(), None).unwrap_err();
    assert!(err.to_string().contains("someone-elses-features"), "{err}");

    let long = AnalyzeOptions {
        window: (0.0, 1e6),
        ..AnalyzeOptions::default()
    };
    let err = analyze(&runs, model, &[], &long, None).unwrap_err();
    assert!(
        err.to_string().contains("no (cell, origin) samples"),
        "{err}"
    );

    let empty = AnalyzeOptions {
        window: (4.0, 4.0),
        ..AnalyzeOptions::default()
    };
    assert!(analyze(&runs, model, &[], &empty, None).is_err());

    // A truncated ensemble file.
    let dir = tempfile::tempdir().unwrap();
    let iso = dir.path().join("iso.h5");
    isoconf(
        &f.cold,
        &iso,
        &IsoconfOptions {
            frames: vec![0],
            replicas: 1,
            window: 0.5,
            seed: 0,
            min_lifetime: 0.0,
        },
        false,
        false,
        None,
    )
    .unwrap();
    let bytes = std::fs::read(&iso).unwrap();
    std::fs::write(&iso, &bytes[..bytes.len() / 2]).unwrap();
    assert!(read_isoconf(&iso).is_err());
    let err = isoconf(
        &f.cold,
        &iso,
        &IsoconfOptions {
            frames: vec![999],
            replicas: 1,
            window: 0.5,
            seed: 0,
            min_lifetime: 0.0,
        },
        false,
        true,
        None,
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("frame 999 does not exist"),
        "{err}"
    );
    // A model file of another format.
    let err = SoftnessModel::from_json("{\"format\": \"x\"}").unwrap_err();
    assert!(err.to_string().contains("format is `x`"), "{err}");
}

#[test]
fn committed_report_schema_matches_the_code() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/report.schema.json");
    let committed = std::fs::read_to_string(&path).unwrap();
    assert!(
        committed == vmsoft_study::report::report_schema(),
        "docs/report.schema.json is stale: regenerate it with `vmsoft analyze --schema > docs/report.schema.json`"
    );
}

#[test]
fn a_caller_can_stop_training_and_analysis() {
    let f = fixture();
    let runs = load_runs(std::slice::from_ref(&f.cold)).unwrap();
    let stop = |_: &vmsoft_study::Progress| false;
    let err = train(&runs, &small_options(), Some(&stop)).unwrap_err();
    assert!(matches!(err, StudyError::Interrupted(_)), "{err}");
    // Also in the later stages: the search for C (which once reported
    // "choosing C 0/9" only, and ran to its end), the final fit, and the
    // analysis after its pass over the frames.
    for stage in ["choosing C", "final fit"] {
        let stop_there = |p: &vmsoft_study::Progress| !(p.stage == stage && p.done > 0);
        let err = train(&runs, &small_options(), Some(&stop_there)).unwrap_err();
        assert!(
            matches!(&err, StudyError::Interrupted(m) if m.contains(stage)),
            "{stage}: {err}"
        );
    }
    let stages = std::sync::Mutex::new(Vec::new());
    let watch = |p: &vmsoft_study::Progress| {
        stages
            .lock()
            .unwrap()
            .push((p.stage.to_string(), p.done, p.total));
        true
    };
    let _ = train(&runs, &small_options(), Some(&watch));
    let seen = stages.into_inner().unwrap();
    let grid = small_options().c_grid.len();
    assert!(
        seen.contains(&("choosing C".to_string(), grid, grid)),
        "{seen:?}"
    );
    let (model, _) = trained();
    let err = analyze(&runs, model, &[], &AnalyzeOptions::default(), Some(&stop)).unwrap_err();
    assert!(matches!(err, StudyError::Interrupted(_)), "{err}");
    let after_frames = |p: &vmsoft_study::Progress| p.stage == "frames";
    let err = analyze(
        &runs,
        model,
        &[],
        &AnalyzeOptions::default(),
        Some(&after_frames),
    )
    .unwrap_err();
    assert!(matches!(err, StudyError::Interrupted(_)), "{err}");
}

#[test]
fn a_killed_run_is_analysed_only_where_its_t1_log_is_complete() {
    let dir = tempfile::tempdir().unwrap();
    let scene = Scene::parse(SCENE, &["run.seed=21".to_string()]).unwrap();
    let out = dir.path().join("part.h5");
    let mut stop_late = |p: &vmsoft_run::Progress| p.step < 9000;
    let err = run_scene(
        &scene,
        RunOptions {
            output: out.clone(),
            force: true,
            resume: false,
            progress: Some(&mut stop_late),
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("interrupted"), "{err}");
    let part = RunData::load(&out).unwrap();
    let last_frame = *part.times.last().unwrap();
    assert!(part.t1_complete_time <= last_frame);
    // Everything the partial log claims complete agrees with the finished run.
    run_scene(
        &scene,
        RunOptions {
            output: out.clone(),
            force: false,
            resume: true,
            progress: None,
        },
    )
    .unwrap();
    let full = RunData::load(&out).unwrap();
    assert_eq!(full.t1_complete_time, *full.times.last().unwrap());
    let upto = |r: &RunData, t: f64| -> Vec<(u64, [i32; 4])> {
        r.t1_times
            .iter()
            .zip(&r.t1_cells)
            .filter(|(&te, _)| te <= t + 1e-9)
            .map(|(&te, &c)| ((te / r.dt).round() as u64, c))
            .collect()
    };
    let claimed = part.t1_complete_time;
    assert_eq!(upto(&part, claimed), upto(&full, claimed));
    let (_, hi) = part.coverage();
    assert!(hi <= claimed + part.dt);
}

#[test]
fn runs_loaded_as_headers_give_identical_results() {
    use vmsoft_study::runs::load_run_headers;
    let f = fixture();
    let paths = [f.cold.clone(), f.hot.clone()];
    let full = load_runs(&paths).unwrap();
    let headers = load_run_headers(&paths).unwrap();
    assert!(full.iter().all(RunData::has_frames));
    assert!(!headers.iter().any(RunData::has_frames));
    let opts = TrainOptions {
        c: Some(0.1),
        ..small_options()
    };
    let a = train(&full[..1], &opts, None).unwrap().0.to_json();
    let b = train(&headers[..1], &opts, None).unwrap().0.to_json();
    assert!(a == b, "training from headers differs");
    let (model, _) = trained();
    let options = AnalyzeOptions {
        stride: 6,
        bootstrap: 10,
        ..AnalyzeOptions::default()
    };
    let x = analyze(&full, model, &[], &options, None)
        .unwrap()
        .to_json();
    let y = analyze(&headers, model, &[], &options, None)
        .unwrap()
        .to_json();
    assert!(x == y, "analysis from headers differs");
}

#[test]
fn an_analysis_that_would_not_fit_in_memory_is_refused_with_a_stride_that_fits() {
    use vmsoft_study::report::memory_needed;
    let f = fixture();
    let (model, _) = trained();
    let runs = load_runs(&[f.cold.clone(), f.hot.clone()]).unwrap();
    let groups = [vec![0], vec![1]];
    let window = AnalyzeOptions::default().window;
    let need = memory_needed(&runs, &groups, 1, window);
    let at_four = memory_needed(&runs, &groups, 4, window);
    assert!(at_four < need, "{at_four} {need}");
    // Pooled samples of both groups, the working copies of one, the frames
    // of one run.
    let samples = |stride: usize| -> u64 {
        runs.iter()
            .map(|r| {
                let o = (0..r.n_frames())
                    .step_by(stride)
                    .filter(|&fr| {
                        vmsoft_analysis::rearrangements::window_inside(
                            r.t1_origins()[fr],
                            window,
                            r.coverage(),
                        )
                    })
                    .count();
                (o * r.n) as u64
            })
            .sum()
    };
    let frames = runs
        .iter()
        .map(|r| (r.n * r.n_frames()) as u64)
        .max()
        .unwrap();
    let per_sample = (need - at_four) as f64 / (samples(1) - samples(4)) as f64;
    // Both groups hold about equal samples: 48 B each, plus 40 B for one
    // group's working copies and 32 B for one run's cages.
    assert!((75.0..=95.0).contains(&per_sample), "{per_sample}");
    assert!(need > 72 * frames, "{need} {frames}");

    // A budget between the need at stride 4 and at stride 1: refused, with
    // a stride that fits, which then runs.
    let budget = (at_four + need) / 2;
    let tight = AnalyzeOptions {
        memory_budget: Some(budget),
        bootstrap: 0,
        ..AnalyzeOptions::default()
    };
    let err = analyze(&runs, model, &[], &tight, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("would need about"), "{err}");
    let suggested: usize = err
        .split("--stride ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|k| k.parse().ok())
        .unwrap_or_else(|| panic!("no stride suggested: {err}"));
    assert!((2..=4).contains(&suggested), "{err}");
    assert!(memory_needed(&runs, &groups, suggested, window) <= budget);
    assert!(memory_needed(&runs, &groups, suggested - 1, window) > budget);
    let fits = AnalyzeOptions {
        stride: suggested,
        ..tight.clone()
    };
    let report = analyze(&runs, model, &[], &fits, None).unwrap();
    assert_eq!(report.groups.len(), 2);

    // Below what the frames of one run take, no stride helps.
    let tiny = AnalyzeOptions {
        memory_budget: Some(frames),
        ..tight
    };
    let err = analyze(&runs, model, &[], &tiny, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no stride fits"), "{err}");
}
