//! `vmsoft`: the command line over the vmsoft library crates.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use indicatif::ProgressBar;
use vmsoft_run::{example, run_scene, Progress, RunError, RunOptions, Scene};
use vmsoft_study::StudyError;

mod interrupt;
mod study;

/// Large buffers backed by huge pages (see vmsoft-alloc).
#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

#[derive(Parser)]
#[command(
    name = "vmsoft",
    version,
    about = "Exact, fast simulation of the 2D Voronoi model of tissue, and its softness analysis"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (thermal, active or minimisation) into an HDF5 trajectory.
    Simulate(SimulateArgs),
    /// Train a softness model (linear SVM on the 34 structure features) on trajectories.
    Train(study::TrainArgs),
    /// Apply a softness model to trajectories and write the full analysis report (JSON).
    Analyze(study::AnalyzeArgs),
    /// Run the isoconfigurational ensemble from chosen frames of a trajectory.
    Isoconf(study::IsoconfArgs),
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// Scene file (TOML). See `vmsoft simulate --example thermal`.
    scene: Option<PathBuf>,
    /// Output trajectory (HDF5); its checkpoint is OUTPUT.ckpt.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Override a scene key, e.g. --set dynamics.temperature=0.004 (TOML value; bare words are strings).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Worker threads (default: all cores). Results are identical for any count.
    #[arg(long)]
    threads: Option<usize>,
    /// Continue a killed or interrupted run from its checkpoint.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// Overwrite an existing output file.
    #[arg(long)]
    force: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
    /// Print a commented example scene (thermal, active or minimize) and exit.
    #[arg(
        long,
        value_name = "KIND",
        conflicts_with_all = ["scene", "output", "overrides", "resume", "force"]
    )]
    example: Option<String>,
}

fn main() {
    let cli = Cli::parse();
    interrupt::install();
    let result = match cli.command {
        Command::Simulate(args) => simulate(args),
        Command::Train(args) => study::run_train(args),
        Command::Analyze(args) => study::run_analyze(args),
        Command::Isoconf(args) => study::run_isoconf(args),
    };
    if let Err(e) = result {
        let stopped = matches!(
            e.downcast_ref(),
            Some(RunError::Interrupted(_) | RunError::Stopped(_))
        ) || matches!(e.downcast_ref(), Some(StudyError::Interrupted(_)));
        if stopped {
            eprintln!("vmsoft: {e:#}");
            std::process::exit(interrupt::exit_status());
        }
        eprintln!("vmsoft: error: {e:#}");
        std::process::exit(1);
    }
}

fn simulate(args: SimulateArgs) -> Result<()> {
    if let Some(kind) = &args.example {
        match example(kind) {
            Some(text) => {
                print!("{text}");
                return Ok(());
            }
            None => bail!("unknown example {kind:?}: choose thermal, active or minimize"),
        }
    }
    let Some(scene_path) = args.scene else {
        bail!("no scene file given (try `vmsoft simulate --example thermal > scene.toml`)");
    };
    let Some(output) = args.output else {
        bail!("no output file given (-o RUN.h5)");
    };
    if let Some(problem) = vmsoft_io::not_a_regular_file(&scene_path) {
        bail!("cannot read the scene: {problem}");
    }
    if vmsoft_io::same_file(&scene_path, &output) {
        bail!(
            "{} is also the scene: writing the run would destroy it; choose another output",
            output.display()
        );
    }
    let text = std::fs::read_to_string(&scene_path)
        .with_context(|| format!("cannot read scene {}", scene_path.display()))?;
    let scene_dir = scene_path.parent().unwrap_or(std::path::Path::new(""));
    let scene = Scene::parse_in(&text, scene_dir, &args.overrides)
        .with_context(|| format!("in {}", scene_path.display()))?;
    study::set_threads(args.threads)?;

    let mut display = ProgressDisplay::new(args.quiet);
    let mut callback = |p: &Progress| {
        display.update(p);
        !interrupt::requested()
    };
    let summary = run_scene(
        &scene,
        RunOptions {
            output: output.clone(),
            force: args.force,
            resume: args.resume,
            progress: Some(&mut callback),
        },
    );
    display.finish();
    let summary = summary?;
    let unconverged = summary.minimize.filter(|m| !m.converged);
    if !args.quiet {
        if summary.already_complete {
            eprintln!("{}: the run was already complete", output.display());
        }
        if let Some(m) = summary.minimize {
            eprintln!(
                "minimised in {} iterations: E = {:.12e}, max |F| = {:.3e} ({})",
                m.iterations,
                m.energy,
                m.max_force,
                if m.converged {
                    "converged"
                } else {
                    "NOT converged: raise run.steps"
                }
            );
        }
        eprintln!(
            "{}: {} frames, {} T1 events, {} steps in {:.1} s ({:.3e} cell-steps/s); flips {}, sub-steps {}, rebuilds {}",
            output.display(),
            summary.frames,
            summary.t1_events,
            summary.steps_taken,
            summary.seconds,
            summary.cell_steps_per_second,
            summary.topology.flips,
            summary.topology.substeps,
            summary.topology.rebuilds
        );
    }
    if let Some(m) = unconverged {
        // A failed job for a script, though the file holds the state reached.
        bail!(
            "{}: the minimisation did not converge: after {} iterations the largest force is \
             {:.3e}, above dynamics.tolerance {:e} (the file records minimize_converged = 0); \
             raise run.steps (FIRE can also stall where edges vanish, most above p0 = 4)",
            output.display(),
            m.iterations,
            m.max_force,
            scene.dynamics.tolerance
        );
    }
    Ok(())
}

/// A progress bar on a terminal, a plain line every few seconds when piped,
/// nothing when quiet.
struct ProgressDisplay {
    bar: Option<ProgressBar>,
    plain: bool,
    last_line: Instant,
    // The step of the phase's first report, and when it came: rates count
    // the steps since (a resumed run starts far from step 0, and the
    // relaxation of a random start counts moves of its own).
    first: Option<(u64, Instant)>,
    phase: &'static str,
}

impl ProgressDisplay {
    fn new(quiet: bool) -> Self {
        let (bar, plain) = study::terminal_bar(
            quiet,
            "{prefix:>11} [{bar:30}] {pos}/{len} steps  {msg}  ETA {eta}",
        );
        Self {
            bar,
            plain,
            last_line: Instant::now(),
            first: None,
            phase: "",
        }
    }

    fn update(&mut self, p: &Progress) {
        let new_phase = p.phase != self.phase;
        if new_phase {
            self.phase = p.phase;
            self.first = None;
            if let Some(bar) = &self.bar {
                // Its rate and ETA are the new phase's.
                bar.reset();
            }
        }
        let (first_step, since) = *self.first.get_or_insert((p.step, Instant::now()));
        let elapsed = since.elapsed().as_secs_f64().max(1e-9);
        let rate = p.step.saturating_sub(first_step) as f64 / elapsed;
        let cell_rate = rate * p.n_cells as f64;
        // At a phase's first report no step has been timed yet: say so
        // rather than print a rate of 0.
        let speed = if p.step > first_step {
            format!("{rate:.0} steps/s, {cell_rate:.2e} cell-steps/s")
        } else {
            "starting".to_string()
        };
        if let Some(bar) = &self.bar {
            bar.set_length(p.total);
            bar.set_position(p.step);
            bar.set_prefix(p.phase);
            bar.set_message(format!("{speed}  T1 {}", p.t1_events));
        } else if self.plain
            && (self.last_line.elapsed() >= Duration::from_secs(5)
                || p.step == p.total
                || new_phase)
        {
            eprintln!(
                "{}: step {}/{} ({speed}, T1 {})",
                p.phase, p.step, p.total, p.t1_events
            );
            self.last_line = Instant::now();
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}
