//! `vmsoft train`, `vmsoft isoconf` and `vmsoft analyze`: thin shells over
//! `vmsoft-study`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use vmsoft_analysis::softness::SoftnessModel;
use vmsoft_analysis::training::{HopThreshold, LabelRule};
use vmsoft_study::isoconf::{isoconf, IsoconfOptions};
use vmsoft_study::report::{analyze, AnalyzeOptions};
use vmsoft_study::runs::load_run_headers;
use vmsoft_study::train::{train, TrainOptions};
use vmsoft_study::Progress;

/// Arguments of `vmsoft train`.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Trajectories to train on (with positions and the T1 log).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Output model file (JSON).
    #[arg(short, long)]
    output: PathBuf,
    /// Labels: `t1` (T1 events, the glassy regime) or `hop` (hop indicator, the fluid regime).
    #[arg(long, default_value = "t1")]
    labels: String,
    /// Samples per class.
    #[arg(long, default_value_t = 4000)]
    per_class: usize,
    /// SVM penalty: `auto` (cross-validated over a log grid) or a value.
    #[arg(long, default_value = "auto")]
    c: String,
    /// Cross-validation folds.
    #[arg(long, default_value_t = 10)]
    folds: usize,
    /// Seed of the sampling, folds and solver.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// T1 labels: positives rearrange during [t + A, t + B) (time units;
    /// default 4,8).
    #[arg(long, value_name = "A,B", allow_hyphen_values = true)]
    positive_window: Option<String>,
    /// T1 labels: negatives have no T1 during a window this wide centred on
    /// t (default 160).
    #[arg(long)]
    quiet_window: Option<f64>,
    /// T1 labels: drop T1 flip-backs shorter than this (time units; default
    /// 0, which keeps all).
    #[arg(long)]
    min_lifetime: Option<f64>,
    /// Hop labels: half-width w of the P_h windows (default 5).
    #[arg(long)]
    hop_window: Option<f64>,
    /// Hop labels: active above this quantile of P_h (default 0.95)...
    #[arg(long, conflicts_with = "active_threshold")]
    active_quantile: Option<f64>,
    /// ...or above this value of P_h (of P_h / T with --scale-by-temperature).
    #[arg(long)]
    active_threshold: Option<f64>,
    /// Hop labels: quiet below this quantile of P_h (default 0.25)...
    #[arg(long, conflicts_with = "inactive_threshold")]
    inactive_quantile: Option<f64>,
    /// ...or below this value.
    #[arg(long)]
    inactive_threshold: Option<f64>,
    /// Hop labels: how long a quiet cell stays below the threshold (default
    /// 200).
    #[arg(long)]
    inactive_duration: Option<f64>,
    /// Hop labels: read fixed thresholds in units of T.
    #[arg(long)]
    scale_by_temperature: bool,
    /// Worker threads (default: all cores). Results are identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Overwrite an existing model file.
    #[arg(long)]
    force: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

/// Arguments of `vmsoft isoconf`.
#[derive(clap::Args)]
pub struct IsoconfArgs {
    /// Source trajectory.
    run: PathBuf,
    /// Frames to start from, comma-separated (negative counts from the end).
    #[arg(long, value_name = "K1,K2,...", allow_hyphen_values = true)]
    frames: String,
    /// Replicas per frame.
    #[arg(long, default_value_t = 100)]
    replicas: usize,
    /// Observation window after the frame (time units).
    #[arg(long, default_value_t = 4.0)]
    window: f64,
    /// Output ensemble file (HDF5).
    #[arg(short, long)]
    output: PathBuf,
    /// Seed of the replicas' noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Drop T1 flip-backs shorter than this (time units).
    #[arg(long, default_value_t = 0.0)]
    min_lifetime: f64,
    /// Continue an interrupted ensemble.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Overwrite an existing output.
    #[arg(long)]
    force: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

/// Arguments of `vmsoft analyze`.
#[derive(clap::Args)]
pub struct AnalyzeArgs {
    /// Trajectories to analyse (grouped by model family and temperature in the report).
    #[arg(required_unless_present = "schema")]
    runs: Vec<PathBuf>,
    /// Softness model (from `vmsoft train`).
    #[arg(long, required_unless_present = "schema")]
    model: Option<PathBuf>,
    /// Output report (JSON; described in docs/report.md).
    #[arg(short, long, required_unless_present = "schema")]
    output: Option<PathBuf>,
    /// Print the report's JSON Schema and exit.
    #[arg(long, conflicts_with = "output")]
    schema: bool,
    /// Isoconfigurational ensembles (from `vmsoft isoconf`).
    #[arg(long)]
    iso: Vec<PathBuf>,
    /// P_R window: a cell rearranges at t if it takes part in a T1 during [t + A, t + B).
    #[arg(
        long,
        value_name = "A,B",
        default_value = "0,4",
        allow_hyphen_values = true
    )]
    window: String,
    /// Softness bins of P(S), P_R(S) and the Arrhenius fits.
    #[arg(long, default_value_t = 24)]
    bins: usize,
    /// Equal-count bins of each quantity for the information I_X.
    #[arg(long, default_value_t = 50)]
    information_bins: usize,
    /// Bins of the percentile view P_R(percentile of X).
    #[arg(long, default_value_t = 20)]
    percentile_bins: usize,
    /// Drop T1 flip-backs shorter than this (time units).
    #[arg(long, default_value_t = 0.0)]
    min_lifetime: f64,
    /// Use every k-th frame as a time origin (of the samples and of the
    /// relaxation functions).
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Bootstrap resamples for correlation errors.
    #[arg(long, default_value_t = 200)]
    bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Cut-off a of the self-overlap Q(t), in units of sqrt(<A>).
    #[arg(long, default_value_t = AnalyzeOptions::default().overlap_cutoff)]
    overlap_cutoff: f64,
    /// Wave number k of F_s(k, t), in units of 1/sqrt(<A>) (2 pi).
    #[arg(long, default_value_t = AnalyzeOptions::default().wave_number)]
    wave_number: f64,
    /// Lags per decade of the relaxation functions.
    #[arg(long, default_value_t = AnalyzeOptions::default().lags_per_decade)]
    lags_per_decade: usize,
    /// a of the Beta(a, a) prior of the Bayesian I_iso (0.5: Jeffreys).
    #[arg(long, default_value_t = AnalyzeOptions::default().isoconf_prior)]
    isoconf_prior: f64,
    /// Half-width w of the hop-indicator windows of hop_distribution (time units).
    #[arg(long, default_value_t = AnalyzeOptions::default().hop_window)]
    hop_window: f64,
    /// Bins of log10(P_h / T) in hop_distribution.
    #[arg(long, default_value_t = AnalyzeOptions::default().hop_bins)]
    hop_bins: usize,
    /// The most memory the analysis may take, in GiB (default: what the
    /// machine and this job's control group have available). An analysis
    /// that needs more is refused before it starts, with the --stride that fits.
    #[arg(long, value_name = "GIB")]
    max_memory: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Overwrite an existing report.
    #[arg(long)]
    force: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

/// `--max-memory` in bytes: a positive, finite number of GiB.
fn memory_budget(gib: f64) -> Result<u64> {
    if !(gib.is_finite() && gib > 0.0) {
        bail!("--max-memory must be a positive number of GiB, got {gib}");
    }
    Ok((gib * (1u64 << 30) as f64).min(u64::MAX as f64) as u64)
}

/// Use `threads` worker threads for the whole process (default: rayon's,
/// `RAYON_NUM_THREADS` or one per core). The pool is started here either
/// way, so that a failure to start its threads (under a tight `ulimit -v`,
/// say) is an error message rather than a panic at its first use.
pub fn set_threads(threads: Option<usize>) -> Result<()> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        let most = vmsoft_run::MAX_THREADS;
        if !(1..=most).contains(&t) {
            bail!("--threads must be between 1 and {most}, got {t}");
        }
        pool = pool.num_threads(t);
    }
    pool.build_global()
        .context("cannot start the thread pool")?;
    Ok(())
}

/// A progress bar per stage on a terminal, a line every few seconds when
/// piped, nothing when quiet. Safe to update from worker threads.
struct StageDisplay {
    bar: Option<ProgressBar>,
    plain: bool,
    last_line: Mutex<(Instant, String)>,
}

/// A progress bar on stderr when it is a terminal and output is not quiet
/// (`None` otherwise, with `true` when plain lines should be printed instead).
pub fn terminal_bar(quiet: bool, template: &str) -> (Option<ProgressBar>, bool) {
    let terminal = std::io::stderr().is_terminal();
    let bar = (!quiet && terminal).then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(template)
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar.enable_steady_tick(Duration::from_millis(250));
        bar
    });
    (bar, !quiet && !terminal)
}

impl StageDisplay {
    fn new(quiet: bool) -> Self {
        let (bar, plain) = terminal_bar(quiet, "{prefix:>16} [{bar:30}] {pos}/{len}  ETA {eta}");
        Self {
            bar,
            plain,
            last_line: Mutex::new((Instant::now() - Duration::from_secs(60), String::new())),
        }
    }

    fn update(&self, p: &Progress) -> bool {
        if let Some(bar) = &self.bar {
            bar.set_prefix(p.stage.to_string());
            bar.set_length(p.total as u64);
            bar.set_position(p.done as u64);
        } else if self.plain {
            let mut last = self.last_line.lock().expect("progress lock");
            if last.0.elapsed() >= Duration::from_secs(5) || last.1 != p.stage || p.done == p.total
            {
                eprintln!("{}: {}/{}", p.stage, p.done, p.total);
                *last = (Instant::now(), p.stage.to_string());
            }
        }
        !crate::interrupt::requested()
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Refuse to overwrite `path` unless `force`.
fn check_output(path: &Path, force: bool) -> Result<()> {
    if path.exists() && !force {
        bail!("{} exists: pass --force to overwrite it", path.display());
    }
    Ok(())
}

/// Write `text` to `path` through a temporary file and a rename, so a
/// failure never leaves a half-written file.
fn write_atomically(path: &Path, text: &str) -> Result<()> {
    // Through a symbolic link: its target is the file the user means.
    let path = &std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp-write");
    let tmp = path.with_file_name(name);
    let written = std::fs::write(&tmp, text)
        .with_context(|| format!("cannot write {}", tmp.display()))
        .and_then(|()| {
            std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
        });
    if written.is_err() {
        // Never leave the temporary file behind.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

fn parse_pair(text: &str, what: &str) -> Result<(f64, f64)> {
    let parts: Vec<&str> = text.split(',').collect();
    if parts.len() != 2 {
        bail!("{what}: expected A,B, got {text:?}");
    }
    let a = parts[0]
        .trim()
        .parse::<f64>()
        .with_context(|| format!("{what}: {:?} is not a number", parts[0]))?;
    let b = parts[1]
        .trim()
        .parse::<f64>()
        .with_context(|| format!("{what}: {:?} is not a number", parts[1]))?;
    Ok((a, b))
}

/// The labelling rule `args` ask for: the paper's rule of the chosen kind
/// ([`LabelRule::paper_t1`], [`LabelRule::paper_hop`]) with the options
/// given. An option of the other kind is refused rather than ignored.
fn label_rule(args: &TrainArgs) -> Result<LabelRule> {
    let t1_options = [
        ("--positive-window", args.positive_window.is_some()),
        ("--quiet-window", args.quiet_window.is_some()),
        ("--min-lifetime", args.min_lifetime.is_some()),
    ];
    let hop_options = [
        ("--hop-window", args.hop_window.is_some()),
        ("--active-quantile", args.active_quantile.is_some()),
        ("--active-threshold", args.active_threshold.is_some()),
        ("--inactive-quantile", args.inactive_quantile.is_some()),
        ("--inactive-threshold", args.inactive_threshold.is_some()),
        ("--inactive-duration", args.inactive_duration.is_some()),
        ("--scale-by-temperature", args.scale_by_temperature),
    ];
    let (rule, others, other_kind) = match args.labels.as_str() {
        "t1" => (LabelRule::paper_t1(), &hop_options[..], "hop"),
        "hop" => (LabelRule::paper_hop(), &t1_options[..], "t1"),
        other => bail!("--labels: unknown kind {other:?}: choose t1 or hop"),
    };
    if let Some((flag, _)) = others.iter().find(|(_, given)| *given) {
        bail!(
            "{flag} applies to --labels {other_kind}, not to --labels {}",
            args.labels
        );
    }
    Ok(match rule {
        LabelRule::T1 {
            positive_window,
            quiet_window,
            min_lifetime,
        } => LabelRule::T1 {
            positive_window: match &args.positive_window {
                Some(text) => parse_pair(text, "--positive-window")?,
                None => positive_window,
            },
            quiet_window: args.quiet_window.unwrap_or(quiet_window),
            min_lifetime: args.min_lifetime.unwrap_or(min_lifetime),
        },
        LabelRule::Hop {
            window,
            active,
            inactive,
            inactive_duration,
            scale_by_temperature: _,
        } => {
            let threshold =
                |value: Option<f64>, quantile: Option<f64>, default| match (value, quantile) {
                    (Some(v), _) => HopThreshold::Value(v),
                    (None, Some(q)) => HopThreshold::Quantile(q),
                    (None, None) => default,
                };
            LabelRule::Hop {
                window: args.hop_window.unwrap_or(window),
                active: threshold(args.active_threshold, args.active_quantile, active),
                inactive: threshold(args.inactive_threshold, args.inactive_quantile, inactive),
                inactive_duration: args.inactive_duration.unwrap_or(inactive_duration),
                scale_by_temperature: args.scale_by_temperature,
            }
        }
    })
}

/// `vmsoft train`.
pub fn run_train(args: TrainArgs) -> Result<()> {
    set_threads(args.threads)?;
    check_output(&args.output, args.force)?;
    vmsoft_study::runs::check_distinct(&args.runs)?;
    let inputs: Vec<&Path> = args.runs.iter().map(PathBuf::as_path).collect();
    vmsoft_study::check_output_path(&args.output, &inputs)?;
    let labels = label_rule(&args)?;
    let c = match args.c.as_str() {
        "auto" => None,
        v => {
            let c: f64 = v
                .parse()
                .with_context(|| format!("--c: {v:?} is neither auto nor a number"))?;
            if !(c > 0.0 && c.is_finite()) {
                bail!("--c must be > 0, got {c}");
            }
            Some(c)
        }
    };
    let options = TrainOptions {
        labels,
        per_class: args.per_class,
        c,
        folds: args.folds,
        seed: args.seed,
        ..TrainOptions::default()
    };
    let runs = load_run_headers(&args.runs)?;
    let display = StageDisplay::new(args.quiet);
    let callback = |p: &Progress| display.update(p);
    let result = train(&runs, &options, Some(&callback));
    display.finish();
    let (model, set) = result?;
    write_atomically(&args.output, &model.to_json())?;
    if !args.quiet {
        let cv = &model.cross_validation;
        eprintln!(
            "{}: {} + {} samples from {} run(s) (of {} rearranging, {} quiet available); C = {:.3e}",
            args.output.display(),
            model.per_class,
            model.per_class,
            runs.len(),
            set.positives_available,
            set.negatives_available,
            model.c
        );
        eprintln!(
            "{}-fold CV: accuracy {:.2} +- {:.2} %, balanced {:.2} %, rearranging recall {:.2} %{}",
            cv.folds.len(),
            100.0 * cv.accuracy,
            100.0 * cv.accuracy_std,
            100.0 * cv.balanced_accuracy,
            100.0 * cv.recall_rearranging,
            if model.converged {
                ""
            } else {
                "  (final fit did NOT converge)"
            }
        );
    }
    Ok(())
}

/// `vmsoft isoconf`.
pub fn run_isoconf(args: IsoconfArgs) -> Result<()> {
    set_threads(args.threads)?;
    let frames = args
        .frames
        .split(',')
        .map(|f| {
            f.trim()
                .parse::<i64>()
                .with_context(|| format!("--frames: {f:?} is not a frame index"))
        })
        .collect::<Result<Vec<_>>>()?;
    let options = IsoconfOptions {
        frames,
        replicas: args.replicas,
        window: args.window,
        seed: args.seed,
        min_lifetime: args.min_lifetime,
    };
    let display = StageDisplay::new(args.quiet);
    let callback = |p: &Progress| display.update(p);
    let result = isoconf(
        &args.run,
        &args.output,
        &options,
        args.resume,
        args.force,
        Some(&callback),
    );
    display.finish();
    let iso = result?;
    if !args.quiet {
        let n_frames = iso.frames.len();
        let rearranged: u64 = iso.rearranged.iter().flatten().map(|&k| k as u64).sum();
        eprintln!(
            "{}: {n_frames} frame(s) x {} replicas over {} time units: mean P_R^iso = {:.4e}",
            args.output.display(),
            iso.replicas,
            iso.window,
            rearranged as f64 / (n_frames * iso.replicas * iso.n).max(1) as f64
        );
    }
    Ok(())
}

/// `vmsoft analyze`.
pub fn run_analyze(args: AnalyzeArgs) -> Result<()> {
    if args.schema {
        print!("{}", vmsoft_study::report::report_schema());
        return Ok(());
    }
    let (Some(model_path), Some(output)) = (args.model, args.output) else {
        bail!("--model and -o are required");
    };
    set_threads(args.threads)?;
    check_output(&output, args.force)?;
    vmsoft_study::runs::check_distinct(&args.runs)?;
    let mut inputs: Vec<&Path> = args.runs.iter().map(PathBuf::as_path).collect();
    inputs.push(&model_path);
    inputs.extend(args.iso.iter().map(PathBuf::as_path));
    vmsoft_study::check_output_path(&output, &inputs)?;
    if let Some(problem) = vmsoft_io::not_a_regular_file(&model_path) {
        bail!("cannot read the model: {problem}");
    }
    let text = std::fs::read_to_string(&model_path)
        .with_context(|| format!("cannot read model {}", model_path.display()))?;
    let model =
        SoftnessModel::from_json(&text).with_context(|| format!("in {}", model_path.display()))?;
    let options = AnalyzeOptions {
        window: parse_pair(&args.window, "--window")?,
        bins: args.bins,
        information_bins: args.information_bins,
        percentile_bins: args.percentile_bins,
        min_lifetime: args.min_lifetime,
        stride: args.stride,
        bootstrap: args.bootstrap,
        seed: args.seed,
        overlap_cutoff: args.overlap_cutoff,
        wave_number: args.wave_number,
        lags_per_decade: args.lags_per_decade,
        isoconf_prior: args.isoconf_prior,
        hop_window: args.hop_window,
        hop_bins: args.hop_bins,
        memory_budget: args.max_memory.map(memory_budget).transpose()?,
    };
    let runs = load_run_headers(&args.runs)?;
    let isos = args
        .iso
        .iter()
        .map(|p| vmsoft_io::read_isoconf(p))
        .collect::<Result<Vec<_>, _>>()?;
    let display = StageDisplay::new(args.quiet);
    let callback = |p: &Progress| display.update(p);
    let result = analyze(&runs, &model, &isos, &options, Some(&callback));
    display.finish();
    let report = result?;
    write_atomically(&output, &report.to_json())?;
    if !args.quiet {
        for g in &report.groups {
            eprintln!(
                "T = {:.4e}: {} run(s), <P_R> = {:.4e}, H_max = {:.4}, I_S/H_max = {}",
                g.effective_temperature,
                g.runs.len(),
                g.mean_rate.unwrap_or(f64::NAN),
                g.h_max.unwrap_or(f64::NAN),
                g.quantities[0]
                    .information
                    .as_ref()
                    .and_then(|i| i.information_fraction)
                    .map_or("n/a".to_string(), |f| format!("{f:.3}"))
            );
        }
        eprintln!("{}: report written", output.display());
    }
    Ok(())
}
