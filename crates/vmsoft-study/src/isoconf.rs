//! `vmsoft isoconf`: the isoconfigurational ensemble (Widmer-Cooper &
//! Harrowell 2004; the paper's Sec. III, "Information"; physics.md sec. 7).
//!
//! From each chosen frame of a run, `M` replicas start from exactly that
//! configuration with independent noise (and, for active runs, independent
//! polarisations drawn from their own seeds) and run for the window; cell
//! `i`'s propensity is the fraction of replicas in which it takes part in a
//! T1, `P_R^iso(i)`. Replicas run in parallel, each one serially, so the
//! result does not depend on the thread count. The output file is rewritten
//! after every finished frame and an interrupted ensemble resumes there.

use std::path::Path;

use rayon::prelude::*;

use vmsoft_analysis::random::SplitMix64;
use vmsoft_analysis::rearrangements::filter_flip_backs;
use vmsoft_dynamics::{Dynamics, Simulation, VoronoiModel};
use vmsoft_geometry::PeriodicBox;
use vmsoft_io::{read_isoconf, write_isoconf, Isoconf, Trajectory};
use vmsoft_run::{dynamics_of, model_of, Scene};

use crate::{Progress, ProgressFn, StudyError};

/// What `vmsoft isoconf` runs.
#[derive(Debug, Clone)]
pub struct IsoconfOptions {
    /// Source frames (negative counts from the end: -1 is the last frame).
    pub frames: Vec<i64>,
    /// Replicas per frame, `M`.
    pub replicas: usize,
    /// Observation window after the frame, in time units.
    pub window: f64,
    /// Seed of the replicas (mixed with the frame and replica index).
    pub seed: u64,
    /// Drop flip-backs shorter than this from each replica's T1 log.
    pub min_lifetime: f64,
}

/// The seed of replica `r` of frame `f` of a run with seed `run_seed`: the
/// run's own seed is mixed in so that ensembles of different runs never
/// share noise.
fn replica_seed(seed: u64, run_seed: u64, frame: i64, replica: usize) -> u64 {
    let mut mix = SplitMix64::stream(seed, run_seed);
    let base = mix.next_u64() ^ (frame as u64).rotate_left(32);
    SplitMix64::stream(base, replica as u64).next_u64()
}

/// The most replicas per frame: each cell's count of rearranging replicas
/// is stored as a 32-bit integer.
pub const MAX_REPLICAS: usize = u32::MAX as usize;

/// The most time steps one replica runs (its window and flip-back
/// steps): about a day of one core at N = 1024.
pub const MAX_REPLICA_STEPS: u64 = 1_000_000_000;

/// Run one replica: which cells take part in a (kept) T1 during the first
/// `steps` steps, and how many such events there were. With a flip-back
/// filter the replica runs `extra` steps longer, so that a flip undone just
/// after the window is recognised as in the trajectories. `keep_going` is
/// asked every 4096 steps whether to go on.
fn run_replica(
    positions: &[[f64; 2]],
    periodic_box: PeriodicBox,
    model: &VoronoiModel,
    dynamics: Dynamics,
    (steps, extra): (u64, u64),
    min_lifetime: f64,
    keep_going: &dyn Fn() -> Result<(), StudyError>,
) -> Result<(Vec<bool>, u64), StudyError> {
    let mut sim = Simulation::new(positions, periodic_box, model, dynamics)
        .map_err(vmsoft_run::RunError::from)?;
    sim.set_t1_logging(true);
    let mut events = Vec::new();
    for s in 0..steps + extra {
        sim.step().map_err(vmsoft_run::RunError::from)?;
        if s % 4096 == 4095 {
            events.append(&mut sim.take_t1_events());
            // A long window is not waited out after Ctrl-C.
            keep_going()?;
        }
    }
    events.append(&mut sim.take_t1_events());
    let dt = dynamics.dt;
    let times: Vec<f64> = events.iter().map(|e| (e.step + 1) as f64 * dt).collect();
    let cells: Vec<[i32; 4]> = events
        .iter()
        .map(|e| {
            [
                e.lost[0] as i32,
                e.lost[1] as i32,
                e.gained[0] as i32,
                e.gained[1] as i32,
            ]
        })
        .collect();
    let kept = filter_flip_backs(&times, &cells, min_lifetime)?.kept;
    let mut rearranged = vec![false; positions.len()];
    let mut count = 0;
    let inside = events.iter().map(|e| e.step < steps);
    for ((c, _), _) in cells
        .iter()
        .zip(&kept)
        .zip(inside)
        .filter(|((_, &k), inside)| k && *inside)
    {
        count += 1;
        for &x in c {
            if x >= 0 {
                rearranged[x as usize] = true;
            }
        }
    }
    Ok((rearranged, count))
}

/// Run (or resume) the ensemble of `source` into `output`. An existing
/// output is refused unless `resume` (same source, scene and options) or
/// `force`.
pub fn isoconf(
    source: &Path,
    output: &Path,
    options: &IsoconfOptions,
    resume: bool,
    force: bool,
    progress: Option<ProgressFn>,
) -> Result<Isoconf, StudyError> {
    if options.replicas == 0 {
        return Err(StudyError::Input("replicas must be at least 1".to_string()));
    }
    if resume && force {
        return Err(StudyError::Input(
            "resume and force exclude each other: resume continues the output, force \
             replaces it"
                .to_string(),
        ));
    }
    // A mistyped path would otherwise start a new ensemble, as a run
    // without resume does.
    if resume && !output.exists() {
        return Err(StudyError::Input(format!(
            "cannot resume {}: it does not exist (an ensemble stopped before its first frame \
             was done leaves no file; start it without resume)",
            output.display()
        )));
    }
    // Each cell's count of rearranging replicas is stored as a u32.
    if options.replicas > MAX_REPLICAS {
        return Err(StudyError::Input(format!(
            "replicas must be at most {MAX_REPLICAS}, got {}",
            options.replicas
        )));
    }
    if !(options.window > 0.0 && options.window.is_finite()) {
        return Err(StudyError::Input(format!(
            "window must be > 0, got {}",
            options.window
        )));
    }
    if options.frames.is_empty() {
        return Err(StudyError::Input("no frames given".to_string()));
    }
    crate::check_output_path(output, &[source])?;
    let traj = Trajectory::open(source)?;
    if !traj.record.positions {
        return Err(StudyError::Input(format!(
            "{}: the trajectory has no positions",
            source.display()
        )));
    }
    let n_frames = traj.n_frames() as i64;
    let mut planned = Vec::with_capacity(options.frames.len());
    for &f in &options.frames {
        let g = if f < 0 { n_frames + f } else { f };
        if !(0..n_frames).contains(&g) {
            return Err(StudyError::Input(format!(
                "frame {f} does not exist: {} has {n_frames} frames",
                source.display()
            )));
        }
        if planned.contains(&g) {
            return Err(StudyError::Input(format!("frame {f} is given twice")));
        }
        planned.push(g);
    }
    let scene = Scene::parse_stored(&traj.scene)?;
    let base = dynamics_of(&scene);
    if matches!(scene.dynamics.kind, vmsoft_run::Kind::Minimize) {
        return Err(StudyError::Input(format!(
            "{}: a minimisation run has no dynamics to replicate",
            source.display()
        )));
    }
    if !(options.min_lifetime >= 0.0 && options.min_lifetime.is_finite()) {
        return Err(StudyError::Input(format!(
            "min_lifetime must be >= 0, got {}",
            options.min_lifetime
        )));
    }
    // Bounded before the counts are integers: a window of 1e300 saturated
    // the count of steps, which then wrapped when the flip-back steps were
    // added (49 steps ran, and the file said 3.7e17).
    let steps = (options.window / base.dt).round();
    let extra = (options.min_lifetime / base.dt).ceil();
    if steps + extra > MAX_REPLICA_STEPS as f64 {
        return Err(StudyError::Input(format!(
            "window + min_lifetime is {} time steps of {}; at most {MAX_REPLICA_STEPS} are run \
             per replica",
            steps + extra,
            base.dt
        )));
    }
    let (steps, extra) = (steps as u64, extra as u64);
    if steps == 0 {
        return Err(StudyError::Input(format!(
            "window {} is shorter than the time step {}",
            options.window, base.dt
        )));
    }
    let fresh = Isoconf {
        source: source.display().to_string(),
        scene: traj.scene.clone(),
        n: traj.n,
        box_size: traj.box_size,
        dt: base.dt,
        effective_temperature: crate::runs::effective_temperature_of(
            &traj.scene,
            traj.effective_temperature,
        ),
        window: steps as f64 * base.dt,
        min_lifetime: options.min_lifetime,
        replicas: options.replicas,
        seed: options.seed,
        frames_planned: planned.clone(),
        frames: Vec::new(),
        times: Vec::new(),
        positions: Vec::new(),
        rearranged: Vec::new(),
        events: Vec::new(),
    };
    let mut iso = if output.exists() {
        if resume {
            let old = read_isoconf(output)?;
            let same = old.scene == fresh.scene
                && old.window == fresh.window
                && old.min_lifetime == fresh.min_lifetime
                && old.replicas == fresh.replicas
                && old.seed == fresh.seed
                && old.frames_planned == fresh.frames_planned;
            if !same {
                return Err(StudyError::Input(format!(
                    "cannot resume {}: it was made from another scene or with other \
                     frames, replicas, window or seed",
                    output.display()
                )));
            }
            old
        } else if force {
            fresh
        } else {
            return Err(StudyError::Input(format!(
                "{} exists: pass --force to overwrite it or --resume to continue it",
                output.display()
            )));
        }
    } else {
        fresh
    };
    let times = traj.times()?;
    let model = model_of(&scene)?;
    let periodic_box = PeriodicBox::new(traj.box_size[0], traj.box_size[1])
        .map_err(|e| StudyError::Input(format!("{}: box: {e}", source.display())))?;
    let total = planned.len() * options.replicas;
    let interrupted = |frames_done: usize| {
        // With force, the old file is still there until the first frame
        // replaces it: what it holds is not this ensemble.
        StudyError::Interrupted(if resume || frames_done > 0 {
            format!(
                "{} holds {frames_done} of {} frames; resume to continue",
                output.display(),
                planned.len()
            )
        } else {
            format!(
                "stopped before the first frame was done; {} was not written (start again \
                 without resume)",
                output.display()
            )
        })
    };
    let done = std::sync::atomic::AtomicUsize::new(iso.frames.len() * options.replicas);
    for &frame in &planned {
        if iso.frames.contains(&frame) {
            continue;
        }
        let positions = traj.positions(frame as isize)?;
        // Asked before each replica and every 4096 steps of one, so that
        // Ctrl-C stops within one short replica (a frame of 3000 replicas
        // of 400 steps ran 20 s past it when only the frames asked).
        let keep_going = |frames_done: usize| match progress {
            Some(cb)
                if !cb(&Progress {
                    stage: "replicas",
                    done: done.load(std::sync::atomic::Ordering::Relaxed),
                    total,
                }) =>
            {
                Err(interrupted(frames_done))
            }
            _ => Ok(()),
        };
        let before = iso.frames.len();
        let within = || keep_going(before);
        // Counts summed as the replicas finish (integer sums: the same for
        // any order and thread count), not one flag row kept per replica.
        let tally = || (vec![0u32; traj.n], 0u64);
        let (counts, events) = (0..options.replicas)
            .into_par_iter()
            .try_fold(tally, |(mut counts, events), r| {
                within()?;
                let dynamics = Dynamics {
                    seed: replica_seed(options.seed, scene.run.seed, frame, r),
                    ..base
                };
                let (flags, e) = run_replica(
                    &positions,
                    periodic_box,
                    &model,
                    dynamics,
                    (steps, extra),
                    options.min_lifetime,
                    &within,
                )?;
                for (c, &f) in counts.iter_mut().zip(&flags) {
                    *c += u32::from(f);
                }
                done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                Ok::<_, StudyError>((counts, events + e))
            })
            .try_reduce(tally, |(mut a, ea), (b, eb)| {
                for (x, y) in a.iter_mut().zip(&b) {
                    *x += y;
                }
                Ok((a, ea + eb))
            })?;
        iso.frames.push(frame);
        iso.times.push(times[frame as usize]);
        iso.positions.push(positions);
        iso.rearranged.push(counts);
        iso.events.push(events);
        write_isoconf(output, &iso)?;
        // A stop asked for during the last frame finds the ensemble whole.
        let complete = planned.iter().all(|f| iso.frames.contains(f));
        if !complete {
            keep_going(iso.frames.len())?;
        }
    }
    Ok(iso)
}
