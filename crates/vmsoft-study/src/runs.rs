//! Trajectories loaded for analysis.

use std::path::{Path, PathBuf};

use vmsoft_analysis::rearrangements::{filter_flip_backs, unwrap_positions, Participation};
use vmsoft_geometry::{PeriodicBox, Tessellation};
use vmsoft_io::Trajectory;

use crate::StudyError;

/// One run in memory: its frames (wrapped positions and image counters), its
/// T1 log and the attributes the analysis needs.
#[derive(Debug, Clone)]
pub struct RunData {
    /// The trajectory path as given.
    pub path: PathBuf,
    /// The run's resolved scene (TOML).
    pub scene: String,
    /// Number of cells.
    pub n: usize,
    /// Box sides.
    pub box_size: [f64; 2],
    /// Time step.
    pub dt: f64,
    /// `T`, or `T_eff = T + v0^2 / (2 mu Dr)` for active runs ([`effective_temperature_of`]).
    pub effective_temperature: f64,
    /// Frame times.
    pub times: Vec<f64>,
    /// Wrapped positions per frame.
    pub positions: Vec<Vec<[f64; 2]>>,
    /// Image counters per frame.
    pub images: Vec<Vec<[i32; 2]>>,
    /// T1 event times.
    pub t1_times: Vec<f64>,
    /// T1 cells `[i, j, k, l]`: edge i-j lost, k-l gained.
    pub t1_cells: Vec<[i32; 4]>,
    /// The T1 log holds every flip of the steps before this time (`steps
    /// * dt`); the last frame's time for files that do not record it.
    pub t1_complete_time: f64,
}

impl RunData {
    /// Load a trajectory with its positions, images and T1 log; a file that
    /// lacks any of them is refused with the scene setting that records it.
    pub fn load(path: &Path) -> Result<Self, StudyError> {
        Self::open(path, true)
    }

    /// Load everything but the frames (times, T1 log, attributes): a few
    /// bytes per event instead of 24 per cell and frame. The analysis
    /// reads the frames of such a run when it reaches it
    /// ([`Self::with_frames`]), so only one run's frames are in memory.
    pub fn load_header(path: &Path) -> Result<Self, StudyError> {
        Self::open(path, false)
    }

    fn expect_frames(&self) {
        assert!(
            self.has_frames(),
            "the frames of {} are not loaded: use with_frames()",
            self.path.display()
        );
    }

    /// Whether the frames are in memory.
    pub fn has_frames(&self) -> bool {
        self.positions.len() == self.times.len()
    }

    /// This run with its frames: itself if they are loaded, else a fresh
    /// full load of its file (checked against the header).
    pub fn with_frames(&self) -> Result<std::borrow::Cow<'_, RunData>, StudyError> {
        if self.has_frames() {
            return Ok(std::borrow::Cow::Borrowed(self));
        }
        let full = Self::load(&self.path)?;
        if full.n != self.n || full.times != self.times || full.t1_times != self.t1_times {
            return Err(StudyError::Input(format!(
                "{} changed while it was being analysed",
                self.path.display()
            )));
        }
        Ok(std::borrow::Cow::Owned(full))
    }

    fn open(path: &Path, with_frames: bool) -> Result<Self, StudyError> {
        let traj = Trajectory::open(path)?;
        let name = path.display();
        if !traj.record.positions {
            return Err(StudyError::Input(format!(
                "{name}: the trajectory has no positions or image counters \
                 (record them with output.record = [\"positions\", \"t1\", ...])"
            )));
        }
        if !traj.record.t1 {
            return Err(StudyError::Input(format!(
                "{name}: the trajectory has no T1 log (record it with output.record = [..., \"t1\"])"
            )));
        }
        // Every study groups runs by their scene and records it, so a scene
        // that does not parse is refused here, for all of them; and one
        // edited by hand that still parses would group the run, and give it
        // a temperature, that its frames do not have.
        crate::report::family_of(&traj.scene)
            .map_err(|e| StudyError::Input(format!("{name}: {e}")))?;
        if let Ok(scene) = vmsoft_run::Scene::parse_stored(&traj.scene) {
            let differs = |a: f64, b: f64| (a - b).abs() > 1e-9 * a.abs().max(b.abs());
            let mismatch = if scene.system.n != traj.n {
                Some(format!(
                    "n = {} but the file holds {} cells",
                    scene.system.n, traj.n
                ))
            } else if scene.dynamics.kind != vmsoft_run::Kind::Minimize
                && differs(scene.dynamics.dt, traj.dt)
            {
                Some(format!(
                    "dt = {} but the file's frames are {} apart per step",
                    scene.dynamics.dt, traj.dt
                ))
            } else if scene.dynamics.kind == vmsoft_run::Kind::Thermal
                && differs(scene.dynamics.temperature, traj.effective_temperature)
            {
                Some(format!(
                    "temperature = {} but the file's effective_temperature is {}",
                    scene.dynamics.temperature, traj.effective_temperature
                ))
            } else {
                None
            };
            if let Some(what) = mismatch {
                return Err(StudyError::Input(format!(
                    "{name}: the stored scene says {what}: the file was edited, or its scene \
                     belongs to another run"
                )));
            }
        }
        let frames = traj.n_frames();
        if frames < 2 {
            return Err(StudyError::Input(format!(
                "{name}: {frames} frame(s); the analysis needs at least 2"
            )));
        }
        let times = traj.times()?;
        // The writer stores increasing times and wrapped positions; a file
        // edited since would give wrong windows and unwrapped paths.
        let increases =
            |f: usize| times[f].partial_cmp(&times[f - 1]) == Some(std::cmp::Ordering::Greater);
        if let Some(f) = (1..frames).find(|&f| !increases(f)) {
            return Err(StudyError::Input(format!(
                "{name}: frame {f} at time {} does not come after frame {} at time {}: frame \
                 times must increase",
                times[f],
                f - 1,
                times[f - 1]
            )));
        }
        let mut positions = Vec::new();
        let mut images = Vec::new();
        if with_frames {
            let [lx, ly] = traj.box_size;
            for f in 0..frames {
                let frame = traj.positions(f as isize)?;
                let outside =
                    |p: &[f64; 2]| !((0.0..lx).contains(&p[0]) && (0.0..ly).contains(&p[1]));
                if let Some(i) = frame.iter().position(outside) {
                    return Err(StudyError::Input(format!(
                        "{name}: cell {i} of frame {f} is at ({}, {}), outside the box [0, {lx}) x \
                         [0, {ly}): frames hold wrapped positions",
                        frame[i][0], frame[i][1]
                    )));
                }
                positions.push(frame);
                images.push(traj.images(f as isize)?);
            }
        }
        let t1 = traj.t1()?;
        let last = *times.last().unwrap();
        let t1_complete_time = traj
            .t1_complete_steps
            .map_or(last, |steps| (steps as f64 * traj.dt).min(last));
        if t1_complete_time <= times[0] {
            return Err(StudyError::Input(format!(
                "{name}: the T1 log is not complete past the first frame (a run killed or still \
                 running: resume it with `vmsoft simulate ... --resume` first)"
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            scene: traj.scene.clone(),
            n: traj.n,
            box_size: traj.box_size,
            dt: traj.dt,
            effective_temperature: effective_temperature_of(
                &traj.scene,
                traj.effective_temperature,
            ),
            times,
            positions,
            images,
            t1_times: t1.time,
            t1_cells: t1.cells,
            t1_complete_time,
        })
    }

    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        self.times.len()
    }

    /// Frame times shifted by half a step, the time origins of T1 windows.
    ///
    /// A flip of step `s` is logged at time `(s + 1) dt`, and frame `f` is
    /// the configuration at `s_f dt`, before the flips of step `s_f`. With
    /// origins at `s_f dt + dt/2`, the window `[t + a, t + b)` holds exactly
    /// the flips of steps `s_f + a/dt ..= s_f + b/dt - 1`: those after the
    /// frame, as the replicas of `vmsoft isoconf` count them, with half a
    /// step of margin against rounding.
    pub fn t1_origins(&self) -> Vec<f64> {
        self.times.iter().map(|t| t + 0.5 * self.dt).collect()
    }

    /// The span the T1 log covers, in the shifted times of
    /// [`Self::t1_origins`]: from the first frame to the last step whose
    /// flips are all in the file (the last frame, unless the run was killed
    /// or is still running).
    pub fn coverage(&self) -> (f64, f64) {
        (
            self.times[0] + 0.5 * self.dt,
            self.t1_complete_time + 0.5 * self.dt,
        )
    }

    /// The periodic box.
    pub fn periodic_box(&self) -> Result<PeriodicBox, StudyError> {
        PeriodicBox::new(self.box_size[0], self.box_size[1])
            .map_err(|e| StudyError::Input(format!("{}: box: {e}", self.path.display())))
    }

    /// Tessellation of frame `f`.
    pub fn tessellation(&self, f: usize) -> Result<Tessellation, StudyError> {
        self.expect_frames();
        Tessellation::new(&self.positions[f], self.periodic_box()?)
            .map_err(|e| StudyError::Input(format!("{}: frame {f}: {e}", self.path.display())))
    }

    /// Unwrapped positions of frame `f`.
    pub fn unwrapped(&self, f: usize) -> Vec<[f64; 2]> {
        self.expect_frames();
        unwrap_positions(&self.positions[f], &self.images[f], self.box_size)
    }

    /// Per-cell T1 participation times, after dropping flip-backs shorter
    /// than `min_lifetime`; also returns the number of flip-back pairs removed.
    pub fn participation(&self, min_lifetime: f64) -> Result<(Participation, usize), StudyError> {
        let named = |e: vmsoft_analysis::AnalysisError| {
            StudyError::Input(format!("{}: {e}", self.path.display()))
        };
        let filter =
            filter_flip_backs(&self.t1_times, &self.t1_cells, min_lifetime).map_err(named)?;
        let p =
            Participation::from_events(self.n, &self.t1_times, &self.t1_cells, Some(&filter.kept))
                .map_err(named)?;
        Ok((p, filter.flip_backs))
    }

    /// Flip-back pairs at a few diagnostic lifetimes (one step, 0.1 and 1
    /// time units), whatever filter the analysis uses: how much of the T1
    /// log is rapid back-and-forth flipping (physics.md sec. 4).
    pub fn flip_back_census(&self) -> Vec<(f64, usize)> {
        [self.dt * 1.5, 0.1, 1.0]
            .into_iter()
            .map(|life| {
                let n = filter_flip_backs(&self.t1_times, &self.t1_cells, life)
                    .map_or(0, |f| f.flip_backs);
                (life, n)
            })
            .collect()
    }

    /// The frame interval when frames are equally spaced (to 1e-9
    /// relative), as relaxation functions need.
    pub fn uniform_frame_interval(&self) -> Option<f64> {
        let dt = self.times[1] - self.times[0];
        let ok = dt > 0.0
            && self
                .times
                .windows(2)
                .all(|w| ((w[1] - w[0]) - dt).abs() <= 1e-9 * dt);
        ok.then_some(dt)
    }
}

/// Refuse a run given twice, by any spelling of its path: its samples
/// would count twice, and the same ones could fall in both the training
/// and the test folds of the cross-validation.
pub fn check_distinct(paths: &[PathBuf]) -> Result<(), StudyError> {
    let resolved: Vec<PathBuf> = paths
        .iter()
        .map(|p| std::fs::canonicalize(p).unwrap_or_else(|_| p.clone()))
        .collect();
    for (k, path) in resolved.iter().enumerate() {
        if let Some(first) = resolved[..k].iter().position(|q| q == path) {
            return Err(StudyError::Input(format!(
                "{} is the same run as {}: give each run once",
                paths[k].display(),
                paths[first].display()
            )));
        }
    }
    Ok(())
}

/// Load several runs, in the given order (HDF5 serialises reads anyway);
/// a run given twice is refused ([`check_distinct`]).
pub fn load_runs(paths: &[PathBuf]) -> Result<Vec<RunData>, StudyError> {
    load_each(paths, RunData::load)
}

/// `load` of every path, in order, after refusing an empty list and a run
/// given twice ([`check_distinct`]), then copies of one run
/// ([`check_not_copies`]).
fn load_each(
    paths: &[PathBuf],
    load: impl Fn(&Path) -> Result<RunData, StudyError>,
) -> Result<Vec<RunData>, StudyError> {
    if paths.is_empty() {
        return Err(StudyError::Input("no trajectories given".to_string()));
    }
    check_distinct(paths)?;
    let runs: Vec<RunData> = paths.iter().map(|p| load(p)).collect::<Result<_, _>>()?;
    check_not_copies(&runs)?;
    Ok(runs)
}

/// Refuse two runs of one stored scene (seed included): copies of one
/// file, whose samples would count twice as [`check_distinct`] explains.
/// Every start is a function of the scene, so such runs are the same run.
pub fn check_not_copies(runs: &[RunData]) -> Result<(), StudyError> {
    for (k, run) in runs.iter().enumerate() {
        if let Some(first) = runs[..k].iter().find(|r| r.scene == run.scene) {
            return Err(StudyError::Input(format!(
                "{} and {} hold the same run (the same scene and seed): copies of one \
                 trajectory; give each run once",
                first.path.display(),
                run.path.display()
            )));
        }
    }
    Ok(())
}

/// The headers of several runs ([`RunData::load_header`]): what `train` and
/// `analyze` take when the frames of every run would not fit in memory.
pub fn load_run_headers(paths: &[PathBuf]) -> Result<Vec<RunData>, StudyError> {
    load_each(paths, RunData::load_header)
}

/// The run's `T`, or `T_eff = T + v0^2 / (2 mu Dr)` for an active run, from
/// its stored `scene`: files of active runs with translational noise
/// written before 2026-12-25 stored `v0^2 / (2 mu Dr)` alone. `stored` (the
/// file's attribute) if the scene does not parse.
pub fn effective_temperature_of(scene: &str, stored: f64) -> f64 {
    vmsoft_run::Scene::parse_stored(scene).map_or(stored, |s| {
        vmsoft_run::dynamics_of(&s).effective_temperature()
    })
}
