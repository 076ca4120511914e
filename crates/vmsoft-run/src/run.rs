//! The checkpointed run loop behind `vmsoft simulate`.

use std::path::PathBuf;
use std::time::Instant;

use vmsoft_dynamics::{Dynamics, Integrator, MinimizeReport, Motion, Simulation, T1Event};
use vmsoft_geometry::TopologyCounters;
use vmsoft_io::{read_checkpoint, write_checkpoint, Checkpoint, Frame, Header, TrajectoryWriter};

use crate::scene::{Kind, Scene};
use crate::{checkpoint_path, initial_state, RunError};

/// Where a run is, for progress displays.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Steps done.
    pub step: u64,
    /// Steps in the whole run (equilibration included).
    pub total: u64,
    /// T1 events logged so far (recorded part of the run).
    pub t1_events: u64,
    /// Cells in the system.
    pub n_cells: usize,
    /// "relax", "equilibrate", "record" or "minimize".
    pub phase: &'static str,
}

/// How to run.
pub struct RunOptions<'a> {
    /// The trajectory file.
    pub output: PathBuf,
    /// Overwrite an existing trajectory.
    pub force: bool,
    /// Continue from the trajectory's checkpoint.
    pub resume: bool,
    /// Called every few steps; returning `false` stops the run after writing
    /// a checkpoint (the run then ends with [`RunError::Interrupted`] and can
    /// be resumed).
    pub progress: Option<&'a mut dyn FnMut(&Progress) -> bool>,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Steps taken in this call.
    pub steps_taken: u64,
    /// Frames in the trajectory.
    pub frames: usize,
    /// T1 events in the trajectory.
    pub t1_events: usize,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
    /// Cell-steps per second of this call's time stepping.
    pub cell_steps_per_second: f64,
    /// Triangulation counters at the end.
    pub topology: TopologyCounters,
    /// `T` or `T_eff = T + v0^2 / (2 mu Dr)`.
    pub effective_temperature: f64,
    /// The minimisation result, for `kind = "minimize"`.
    pub minimize: Option<MinimizeReport>,
    /// Whether the run had ended before this call (a resume of a finished
    /// run, which changes nothing).
    pub already_complete: bool,
}

/// FIRE iterations (or relaxation moves) between progress reports.
const MINIMIZE_BATCH: u64 = 64;

/// Steepest-descent moves allowed to relax a random start.
const RELAX_BUDGET: u64 = vmsoft_dynamics::RANDOM_START_RELAX_BUDGET;

/// The dynamics `scene` asks for (its motion, mobility, time step and seed).
pub fn dynamics_of(scene: &Scene) -> Dynamics {
    let d = &scene.dynamics;
    let motion = match d.kind {
        Kind::Thermal => Motion::Thermal {
            temperature: d.temperature,
            integrator: d.integrator,
        },
        Kind::Active => Motion::Active {
            v0: d.v0,
            dr: d.dr,
            temperature: d.temperature,
        },
        Kind::Minimize => Motion::Thermal {
            temperature: 0.0,
            integrator: Integrator::EulerMaruyama,
        },
    };
    Dynamics {
        motion,
        mu: d.mu,
        dt: d.dt,
        seed: scene.run.seed,
    }
}

/// Bytes a run needs per cell, with room to spare: its peak resident
/// memory was 753-881 bytes per cell at N = 2^20 (docs/benchmarks.md).
const BYTES_PER_CELL: u64 = 1024;

/// Refuse a run of `n` cells that would need more memory than the process
/// may take ([`vmsoft_io::available_memory`]: the machine's `MemAvailable`,
/// its control group's limit, `ulimit -v`), before anything is allocated:
/// otherwise the allocation fails and the process aborts, or the kernel
/// kills it part-way.
fn check_memory(n: usize) -> Result<(), RunError> {
    let Some(available) = vmsoft_io::available_memory() else {
        return Ok(());
    };
    let needed = n as u64 * BYTES_PER_CELL;
    if needed > available.bytes {
        let in_units = vmsoft_io::in_units;
        return Err(RunError::Scene(format!(
            "system.n: {n} cells need about {} of memory (about {BYTES_PER_CELL} bytes per \
             cell), but only {} are available ({})",
            in_units(needed),
            in_units(available.bytes),
            available.source
        )));
    }
    Ok(())
}

/// Run `scene`, writing its trajectory (and checkpoints) to `options.output`.
pub fn run_scene(scene: &Scene, mut options: RunOptions) -> Result<RunSummary, RunError> {
    let started = Instant::now();
    let output = options.output.clone();
    let ckpt_path = checkpoint_path(&output);
    let scene_text = scene.to_toml();
    let dynamics = dynamics_of(scene);
    let record = scene.output.record;
    check_memory(scene.system.n)?;
    let init = initial_state(scene)?;
    let n = scene.system.n;

    let (mut sim, mut writer) = if options.resume {
        if !output.exists() {
            return Err(RunError::Resume(format!(
                "{} does not exist",
                output.display()
            )));
        }
        let c = read_checkpoint(&ckpt_path).map_err(|e| RunError::Resume(e.to_string()))?;
        // As the run ran: a checkpoint of an earlier version may spell out a
        // motion value its kind ignored (see `Scene::parse_stored`).
        // An earlier version stored a file start's path as spelt, relative
        // to the directory the run began in.
        let as_ran = |text: &str| {
            Scene::parse_stored(text).map(|mut s| {
                s.system.init = s.system.init.resolved();
                s.to_toml()
            })
        };
        let checkpointed = as_ran(&c.scene).ok();
        if c.scene != scene_text && checkpointed.as_deref() != Some(scene_text.as_str()) {
            return Err(RunError::Resume(format!(
                "{} belongs to another scene (resume with the same scene and --set values)",
                ckpt_path.display()
            )));
        }
        if c.noise_stream != vmsoft_dynamics::rng::NOISE_STREAM {
            return Err(RunError::Resume(format!(
                "{} was written by a vmsoft drawing the noise stream \"{}\", this one draws \"{}\": \
                 the resumed run would not match an uninterrupted one (start again with --force, \
                 or finish it with the version that began it)",
                ckpt_path.display(),
                c.noise_stream,
                vmsoft_dynamics::rng::NOISE_STREAM
            )));
        }
        // A second resume of a run still writing (HDF5's lock is off on many
        // clusters) would write the file from two processes at once.
        vmsoft_io::refuse_if_open_elsewhere(&output)?;
        let stored_scene = vmsoft_io::Trajectory::open(&output)?.scene;
        // Spelt alike, or alike as the run ran (see above).
        if stored_scene != c.scene
            && (checkpointed.is_none() || as_ran(&stored_scene).ok() != checkpointed)
        {
            return Err(RunError::Resume(format!(
                "{} and its checkpoint {} belong to different runs (their stored scenes \
                 differ): resuming would mix them; start again with --force",
                output.display(),
                ckpt_path.display()
            )));
        }
        let checkpoint_step = c.state.step;
        let sim = Simulation::resume(init.periodic_box, &init.model, dynamics, c.state)?;
        let writer = TrajectoryWriter::reopen(
            &output,
            c.frames_written,
            c.events_written,
            c.pending_events,
            checkpoint_step,
        )?;
        (sim, writer)
    } else {
        // Before "exists: pass --force", which would not help.
        if let Some(problem) = vmsoft_io::not_a_regular_file(&output) {
            return Err(RunError::BadOutput(format!(
                "cannot write the trajectory: {problem}; choose another output"
            )));
        }
        if output.exists() && !options.force {
            return Err(RunError::OutputExists(output.display().to_string()));
        }
        // Before anything is removed: the checkpoint of a run still writing
        // the output is that run's too.
        vmsoft_io::refuse_if_open_elsewhere(&output)?;
        if let crate::Init::File(start) = &scene.system.init {
            // Hard links too: the same file under another name.
            if vmsoft_io::same_file(start, &output) {
                return Err(RunError::Scene(format!(
                    "system.init: {} is also the output: writing the run would destroy its start; \
                     choose another output",
                    start.display()
                )));
            }
        }
        let mut sim = Simulation::new(&init.positions, init.periodic_box, &init.model, dynamics)?;
        if init.needs_relaxing {
            let spacing = (init.periodic_box.area() / n as f64).sqrt();
            let mut relaxation = sim.start_relaxation(sim.random_start_target_drift())?;
            loop {
                if let Some(cb) = options.progress.as_deref_mut() {
                    if !cb(&Progress {
                        step: relaxation.iterations(),
                        total: RELAX_BUDGET,
                        t1_events: 0,
                        n_cells: n,
                        phase: "relax",
                    }) {
                        return Err(RunError::Stopped(
                            "interrupted while relaxing the random start, before the run \
                             began: nothing was written"
                                .into(),
                        ));
                    }
                }
                if sim.continue_relaxation(&mut relaxation, RELAX_BUDGET, MINIMIZE_BATCH)? {
                    break;
                }
            }
            let drift = sim.largest_drift();
            if drift > 0.5 * spacing {
                // A lattice start sets its own box: suggest it only when the
                // scene does not set one, and name the box when it does.
                let remedy = match scene.system.box_size {
                    None => "use a smaller dynamics.dt or a lattice start".to_string(),
                    Some(_) => format!(
                        "use a smaller dynamics.dt, or a system.box nearer the cells' total \
                         target area (it gives each cell {:.3e}, against a mean a0 of {:.3e})",
                        init.periodic_box.area() / n as f64,
                        init.model.a0.iter().sum::<f64>() / n as f64
                    ),
                };
                return Err(RunError::Dynamics(vmsoft_dynamics::DynamicsError::BlowUp(
                    format!(
                        "the random start could not be relaxed: after {RELAX_BUDGET} steepest-descent \
                         moves the largest drift per step is {drift:.3e}, above half the cell \
                         spacing {:.3e}; {remedy}",
                        0.5 * spacing
                    ),
                )));
            }
            sim.restart_clock();
        }
        let b = init.periodic_box;
        let header = Header {
            scene: scene_text.clone(),
            n,
            box_size: [b.lx(), b.ly()],
            dt: scene.dynamics.dt,
            effective_temperature: dynamics.effective_temperature(),
            cell_targets: Some(vmsoft_io::CellTargets {
                area: init.model.a0.clone(),
                perimeter: init.model.p0.clone(),
            }),
        };
        if ckpt_path.exists() {
            std::fs::remove_file(&ckpt_path).map_err(|cause| vmsoft_io::IoError::File {
                path: ckpt_path.display().to_string(),
                cause,
            })?;
        }
        let writer = TrajectoryWriter::create(&output, &header, record)?;
        (sim, writer)
    };
    sim.set_t1_logging(record.t1);

    let equilibrate = scene.run.equilibrate;
    let total = equilibrate + scene.run.steps;
    let frame_steps: Vec<u64> = scene
        .frame_offsets()
        .iter()
        .map(|s| s + equilibrate)
        .collect();
    if options.resume {
        // A minimisation's frames are its start and its end, not a schedule.
        let schedule = (scene.dynamics.kind != Kind::Minimize)
            .then(|| &frame_steps[..writer.frames_written().min(frame_steps.len())]);
        writer.check_stored(schedule)?;
    }
    let mut next_frame = writer.frames_written();
    let first_step = sim.step_count();
    let write_frame = |sim: &Simulation, writer: &mut TrajectoryWriter| -> Result<(), RunError> {
        let positions = sim.positions();
        let images = sim.images();
        let angles = if record.polarization {
            sim.angles()
        } else {
            Vec::new()
        };
        let shape = if record.shape_index {
            sim.shape_indices()
        } else {
            Vec::new()
        };
        writer.write_frame(&Frame {
            step: sim.step_count(),
            time: sim.time(),
            positions: &positions,
            images: &images,
            polarization: record.polarization.then_some(&angles[..]),
            energy: record.energy.then_some(sim.energy()),
            shape_index: record.shape_index.then_some(&shape[..]),
        })?;
        Ok(())
    };
    let flush_events =
        |sim: &mut Simulation, writer: &mut TrajectoryWriter| -> Result<(), RunError> {
            let events: Vec<T1Event> = sim
                .take_t1_events()
                .into_iter()
                .filter(|e| e.step >= equilibrate)
                .collect();
            writer.write_t1(&events, sim.step_count())?;
            Ok(())
        };
    let checkpoint = |sim: &Simulation, writer: &TrajectoryWriter| -> Result<(), RunError> {
        write_checkpoint(
            &ckpt_path,
            &Checkpoint {
                scene: scene_text.clone(),
                state: sim.checkpoint(),
                frames_written: writer.frames_written(),
                events_written: writer.events_written(),
                pending_events: writer.pending_events().to_vec(),
                noise_stream: vmsoft_dynamics::rng::NOISE_STREAM.to_string(),
            },
        )?;
        Ok(())
    };

    if scene.dynamics.kind == Kind::Minimize {
        // A minimisation's file holds its first frame, then (when it has
        // ended) its last; its checkpoint, the state of the newest frame.
        if writer.frames_written() >= 2 {
            let ended = sim.start_fire(scene.dynamics.tolerance)?;
            let report = sim.fire_report(&ended);
            return Ok(RunSummary {
                steps_taken: 0,
                frames: writer.frames_written(),
                t1_events: writer.events_written(),
                seconds: started.elapsed().as_secs_f64(),
                cell_steps_per_second: 0.0,
                topology: sim.topology_counters(),
                effective_temperature: 0.0,
                minimize: Some(MinimizeReport {
                    iterations: sim.step_count(),
                    ..report
                }),
                already_complete: true,
            });
        }
        if writer.frames_written() == 0 {
            write_frame(&sim, &mut writer)?;
            // FIRE is deterministic: a resumed minimisation runs again from
            // this state and ends where an uninterrupted one does.
            checkpoint(&sim, &writer)?;
        }
        let mut fire = sim.start_fire(scene.dynamics.tolerance)?;
        loop {
            if let Some(cb) = options.progress.as_deref_mut() {
                let go_on = cb(&Progress {
                    step: fire.iterations(),
                    total: scene.run.steps,
                    t1_events: 0,
                    n_cells: n,
                    phase: "minimize",
                });
                if !go_on {
                    return Err(RunError::Stopped(format!(
                        "interrupted after {} FIRE iterations: the file holds the first frame; \
                         resume it to run the minimisation again from there (to the same end)",
                        fire.iterations()
                    )));
                }
            }
            if sim.continue_fire(&mut fire, scene.run.steps, MINIMIZE_BATCH)? {
                break;
            }
        }
        let report = sim.fire_report(&fire);
        flush_events(&mut sim, &mut writer)?;
        writer.finish_t1(sim.step_count())?;
        write_frame(&sim, &mut writer)?;
        writer.record_minimization(report.converged, report.max_force, report.iterations)?;
        checkpoint(&sim, &writer)?;
        return Ok(RunSummary {
            steps_taken: report.iterations,
            frames: writer.frames_written(),
            t1_events: writer.events_written(),
            seconds: started.elapsed().as_secs_f64(),
            cell_steps_per_second: report.iterations as f64 * n as f64
                / started.elapsed().as_secs_f64(),
            topology: sim.topology_counters(),
            effective_temperature: 0.0,
            minimize: Some(report),
            already_complete: false,
        });
    }

    if first_step == 0 && !options.resume {
        checkpoint(&sim, &writer)?;
    }
    let stepping = Instant::now();
    let mut t1_count = writer.events_written() as u64;
    loop {
        let s = sim.step_count();
        if next_frame < frame_steps.len() && frame_steps[next_frame] == s {
            flush_events(&mut sim, &mut writer)?;
            write_frame(&sim, &mut writer)?;
            next_frame += 1;
        }
        if s >= total {
            break;
        }
        if scene.checkpoint_every > 0 && s > first_step && s % scene.checkpoint_every == 0 {
            flush_events(&mut sim, &mut writer)?;
            checkpoint(&sim, &writer)?;
        }
        // Up to the next frame, checkpoint or progress report (after every
        // step count 64 k + 1), in one call: `advance` runs the steps on a
        // worker of the pool.
        let mut stop = total.min(s + 1 + (64 - s % 64) % 64);
        if let Some(&frame) = frame_steps.get(next_frame) {
            stop = stop.min(frame.max(s + 1));
        }
        if let Some(blocks) = s.checked_div(scene.checkpoint_every) {
            stop = stop.min((blocks + 1) * scene.checkpoint_every);
        }
        if let Err(e) = sim.advance(stop - s) {
            // Keep every frame and event written so far; the error says why it stopped.
            flush_events(&mut sim, &mut writer)?;
            writer.finish_t1(sim.step_count())?;
            return Err(e.into());
        }
        let s = stop - 1;
        if s.is_multiple_of(64) {
            if let Some(cb) = options.progress.as_deref_mut() {
                t1_count = (writer.events_written() + writer.pending_events().len()) as u64;
                let phase = if s + 1 < equilibrate {
                    "equilibrate"
                } else {
                    "record"
                };
                let go_on = cb(&Progress {
                    step: s + 1,
                    total,
                    t1_events: t1_count,
                    n_cells: n,
                    phase,
                });
                if !go_on {
                    flush_events(&mut sim, &mut writer)?;
                    checkpoint(&sim, &writer)?;
                    // Then the file holds every event up to the stop, for
                    // anyone who reads it before resuming. After the
                    // checkpoint, which counts only the events before them,
                    // so that a failure here (a full disk) loses nothing:
                    // the file's log then stays complete to its last whole
                    // chunk, as after a kill, and its attribute says so.
                    let _ = writer.publish_pending_t1(sim.step_count());
                    return Err(RunError::Interrupted(sim.step_count()));
                }
            }
        }
    }
    flush_events(&mut sim, &mut writer)?;
    writer.finish_t1(sim.step_count())?;
    checkpoint(&sim, &writer)?;
    if options.resume {
        // Damage an earlier kill hid from the check at the start can still
        // surface while the resumed run writes: a finished file is checked.
        writer.check_stored(Some(
            &frame_steps[..writer.frames_written().min(frame_steps.len())],
        ))?;
    }
    let _ = t1_count;
    let taken = sim.step_count() - first_step;
    let stepping_seconds = stepping.elapsed().as_secs_f64();
    Ok(RunSummary {
        steps_taken: taken,
        frames: writer.frames_written(),
        t1_events: writer.events_written(),
        seconds: started.elapsed().as_secs_f64(),
        cell_steps_per_second: if stepping_seconds > 0.0 {
            taken as f64 * n as f64 / stepping_seconds
        } else {
            0.0
        },
        topology: sim.topology_counters(),
        effective_temperature: dynamics.effective_temperature(),
        minimize: None,
        already_complete: taken == 0 && options.resume,
    })
}
