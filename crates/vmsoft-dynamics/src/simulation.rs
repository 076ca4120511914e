//! Overdamped Voronoi-model dynamics: thermal Brownian (Euler-Maruyama or
//! Leimkuhler-Matthews), active self-propulsion, and FIRE minimisation.
//!
//! Equations of motion (physics.md sec. 3, paper Methods):
//! * thermal: `dr = mu F dt + sqrt(2 mu T dt) xi`;
//!   Leimkuhler-Matthews uses `(xi_n + xi_{n+1}) / 2` in place of `xi_n`
//!   (same cost, second order for configurational averages);
//! * active: `dr = (mu F + v0 n) dt [+ sqrt(2 mu T dt) xi]`, `n = (cos th, sin th)`,
//!   `d th = sqrt(2 Dr dt) eta`; effective temperature `T_eff = T + v0^2 / (2 mu Dr)`.
//!
//! Noise comes from [`crate::rng`], keyed by `(seed, stream, step, user cell
//! index)`: a run depends only on its seed, whatever the thread count or the
//! internal cell order. Cells are stored internally in Hilbert-curve order for
//! memory locality; every input and output uses the caller's order.

use rayon::prelude::*;
use vmsoft_geometry::kernel::{on_pool_worker, parallel, PARALLEL_GRAIN};
use vmsoft_geometry::{
    hilbert_order, wide_lanes, FanSlots, PeriodicBox, PeriodicTriangulation, TriangulationParts,
    NO_CELL,
};

use crate::model::{exceeds, force_on};
use crate::rng::{coarse_normal_pair, normal_pairs8, uniform_pair, Stream};
use crate::{DynamicsError, ForceWorkspace, VoronoiModel};

/// Stochastic integrator for thermal motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    /// Euler-Maruyama (what cellGPU uses): weak order 1.
    EulerMaruyama,
    /// Leimkuhler-Matthews: noise `(xi_n + xi_{n+1})/2`, second order for
    /// configurational averages at the same cost.
    LeimkuhlerMatthews,
}

/// How cells move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Overdamped Brownian motion at temperature `temperature`.
    Thermal {
        /// Temperature `T` (energy units, `k_B = 1`).
        temperature: f64,
        /// Integrator.
        integrator: Integrator,
    },
    /// Self-propelled cells with rotational diffusion.
    Active {
        /// Self-propulsion speed `v0`.
        v0: f64,
        /// Rotational diffusion constant `Dr`.
        dr: f64,
        /// Optional translational temperature (0 for the paper's model).
        temperature: f64,
    },
}

/// Integrator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    /// The equations of motion.
    pub motion: Motion,
    /// Mobility `mu`.
    pub mu: f64,
    /// Time step.
    pub dt: f64,
    /// Seed of all random numbers of the run.
    pub seed: u64,
}

impl Dynamics {
    /// Check every parameter, naming the bad one.
    pub fn validate(&self) -> Result<(), DynamicsError> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(DynamicsError::Parameter(format!(
                    "{name} must be finite and > 0, got {v}"
                )))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(DynamicsError::Parameter(format!(
                    "{name} must be finite and >= 0, got {v}"
                )))
            }
        };
        positive("dynamics.mu", self.mu)?;
        positive("dynamics.dt", self.dt)?;
        match self.motion {
            Motion::Thermal { temperature, .. } => {
                non_negative("dynamics.temperature", temperature)
            }
            Motion::Active {
                v0,
                dr,
                temperature,
            } => {
                non_negative("dynamics.v0", v0)?;
                positive("dynamics.dr", dr)?;
                non_negative("dynamics.temperature", temperature)
            }
        }
    }

    /// `T` for thermal motion; for active motion `T_eff = T + v0^2 / (2 mu Dr)`,
    /// the long-time diffusion constant of a free cell over `mu` (its
    /// translational noise, if any, adds `mu T` to the self-propulsion's
    /// `v0^2 / (2 Dr)`).
    pub fn effective_temperature(&self) -> f64 {
        match self.motion {
            Motion::Thermal { temperature, .. } => temperature,
            Motion::Active {
                v0,
                dr,
                temperature,
            } => temperature + v0 * v0 / (2.0 * self.mu * dr),
        }
    }
}

/// One T1 event: the Delaunay edge `lost` disappeared and `gained` appeared
/// during step `step` (counted from 0; the event happened between the
/// configurations at steps `step` and `step + 1`). Cell indices are the
/// caller's. An unpaired change after a rare full rebuild has `NO_CELL` in
/// one of the pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct T1Event {
    /// Step during which the flip happened.
    pub step: u64,
    /// The pair that stopped being neighbours.
    pub lost: [u32; 2],
    /// The pair that became neighbours.
    pub gained: [u32; 2],
}

/// What [`Simulation::minimize`] achieved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinimizeReport {
    /// Iterations used.
    pub iterations: u64,
    /// Largest force component norm at the end.
    pub max_force: f64,
    /// Energy at the end.
    pub energy: f64,
    /// Whether `max_force < tolerance` was reached.
    pub converged: bool,
}

/// A FIRE minimisation in progress ([`Simulation::start_fire`]): the
/// velocities and the adaptive step and mixing of Bitzek et al. (2006).
#[derive(Debug, Clone)]
pub struct Fire {
    tolerance: f64,
    velocity: Vec<[f64; 2]>,
    dt: f64,
    alpha: f64,
    since_negative: u32,
    iterations: u64,
    start: u64,
    finished: bool,
}

impl Fire {
    /// FIRE's initial mixing parameter, restored after every uphill move.
    const ALPHA_START: f64 = 0.1;

    /// Iterations run so far.
    pub fn iterations(&self) -> u64 {
        self.iterations
    }

    /// Whether the minimisation has ended ([`Simulation::continue_fire`]).
    pub fn finished(&self) -> bool {
        self.finished
    }
}

/// The steepest-descent moves `vmsoft simulate` allows the relaxation of a
/// random start ([`Simulation::random_start_target_drift`]).
pub const RANDOM_START_RELAX_BUDGET: u64 = 20_000;

/// A steepest-descent relaxation in progress ([`Simulation::start_relaxation`]).
#[derive(Debug, Clone)]
pub struct Relaxation {
    target_drift: f64,
    alpha: f64,
    iterations: u64,
    finished: bool,
}

impl Relaxation {
    /// Moves made so far (undone ones included).
    pub fn iterations(&self) -> u64 {
        self.iterations
    }
}

/// Everything needed to continue a run exactly (see [`Simulation::checkpoint`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SimulationState {
    /// Steps taken so far.
    pub step: u64,
    /// Internal cell order: internal index -> caller's index.
    pub order: Vec<u32>,
    /// Image counters (internal order).
    pub images: Vec<[i32; 2]>,
    /// Polarity angles (internal order; empty for thermal runs).
    pub angles: Vec<f64>,
    /// The triangulation, exactly.
    pub triangulation: TriangulationParts,
}

/// A Voronoi-model system and its equations of motion.
#[derive(Debug, Clone)]
pub struct Simulation {
    tri: PeriodicTriangulation,
    model: VoronoiModel,
    dynamics: Dynamics,
    order: Vec<u32>,
    ws: ForceWorkspace,
    forces: Vec<[f64; 2]>,
    // Whether `forces` are those of the current configuration. Within
    // `advance`, a step leaves only the corner forces, in the fan slots of
    // `tri`, and the next step sums each cell's as it moves it; they are
    // gathered into `forces` only when wanted (`ensure_forces`).
    forces_fresh: bool,
    images: Vec<[i32; 2]>,
    angles: Vec<f64>,
    // The angles a step turns to, adopted only if its update moves the
    // cells: a refused step leaves the angles as they were.
    turned_angles: Vec<f64>,
    displacement: Vec<[f64; 2]>,
    // Leimkuhler-Matthews uses xi_{n+1} in step n and again in step n+1: the
    // draw is kept (for the step it belongs to) instead of being made twice.
    // A pure function of (seed, step, cell, noise refinement), so it is a
    // cache, never state; changing the refinement drops it.
    next_noise: Vec<[f64; 2]>,
    next_noise_step: Option<u64>,
    noise_refinement: u32,
    step: u64,
    t1_events: Vec<T1Event>,
    log_t1: bool,
    max_step_length: f64,
    max_displacement: f64,
    // Set with the forces: the first cell whose drift exceeds the spacing.
    drift_beyond_spacing: Option<usize>,
}

impl Simulation {
    /// A system of `points` (caller's order) with per-cell `model` parameters
    /// in the same order. Active runs start from polarity angles drawn from the seed.
    pub fn new(
        points: &[[f64; 2]],
        periodic_box: PeriodicBox,
        model: &VoronoiModel,
        dynamics: Dynamics,
    ) -> Result<Self, DynamicsError> {
        dynamics.validate()?;
        if model.n_cells() != points.len() {
            return Err(DynamicsError::Parameter(format!(
                "the model describes {} cells but {} positions were given",
                model.n_cells(),
                points.len()
            )));
        }
        for (index, &p) in points.iter().enumerate() {
            periodic_box.check_point(index, p)?;
        }
        let wrapped: Vec<[f64; 2]> = points.iter().map(|&p| periodic_box.wrap(p).0).collect();
        let order = hilbert_order(&wrapped);
        let internal: Vec<[f64; 2]> = order.iter().map(|&u| wrapped[u as usize]).collect();
        let tri = PeriodicTriangulation::new(&internal, periodic_box)
            .map_err(|e| remap_error(e, &order))?;
        let angles = match dynamics.motion {
            Motion::Active { .. } => order
                .iter()
                .map(|&u| {
                    std::f64::consts::TAU
                        * uniform_pair(dynamics.seed, Stream::InitialAngle, 0, u)[0]
                })
                .collect(),
            Motion::Thermal { .. } => Vec::new(),
        };
        let images = order
            .iter()
            .map(|&u| periodic_box.wrap(points[u as usize]).1)
            .collect();
        Self::assemble(tri, model, dynamics, order, images, angles, 0)
    }

    /// Continue from a [`SimulationState`] (bit-identical to never stopping,
    /// for the ordinary noise: a [`Self::set_noise_refinement`] is not part of
    /// the state and must be set again).
    pub fn resume(
        periodic_box: PeriodicBox,
        model: &VoronoiModel,
        dynamics: Dynamics,
        state: SimulationState,
    ) -> Result<Self, DynamicsError> {
        dynamics.validate()?;
        let n = state.order.len();
        let mut seen = vec![false; n];
        for &u in &state.order {
            if u as usize >= n || std::mem::replace(&mut seen[u as usize], true) {
                return Err(DynamicsError::Parameter(
                    "checkpoint cell order is not a permutation".into(),
                ));
            }
        }
        if state.images.len() != n || model.n_cells() != n {
            return Err(DynamicsError::Parameter(
                "checkpoint arrays do not match the cell count".into(),
            ));
        }
        let active = matches!(dynamics.motion, Motion::Active { .. });
        if active != (state.angles.len() == n) || (!active && !state.angles.is_empty()) {
            return Err(DynamicsError::Parameter(
                "checkpoint polarities do not match the dynamics".into(),
            ));
        }
        let tri = PeriodicTriangulation::from_parts(periodic_box, state.triangulation)?;
        if tri.n_cells() != n {
            return Err(DynamicsError::Parameter(
                "checkpoint triangulation has another cell count".into(),
            ));
        }
        Self::assemble(
            tri,
            model,
            dynamics,
            state.order,
            state.images,
            state.angles,
            state.step,
        )
    }

    fn assemble(
        tri: PeriodicTriangulation,
        model: &VoronoiModel,
        dynamics: Dynamics,
        order: Vec<u32>,
        images: Vec<[i32; 2]>,
        angles: Vec<f64>,
        step: u64,
    ) -> Result<Self, DynamicsError> {
        let n = order.len();
        let internal_model = VoronoiModel::new(
            model.ka,
            model.kp,
            order.iter().map(|&u| model.a0[u as usize]).collect(),
            order.iter().map(|&u| model.p0[u as usize]).collect(),
        )?;
        let b = tri.periodic_box();
        let max_displacement = 0.25 * b.lx().min(b.ly());
        let max_step_length = (b.area() / n as f64).sqrt().min(max_displacement);
        let mut sim = Self {
            tri,
            model: internal_model,
            dynamics,
            order,
            ws: ForceWorkspace::default(),
            forces: vec![[0.0; 2]; n],
            forces_fresh: false,
            images,
            angles,
            turned_angles: Vec::new(),
            displacement: vec![[0.0; 2]; n],
            next_noise: Vec::new(),
            next_noise_step: None,
            noise_refinement: 1,
            step,
            t1_events: Vec::new(),
            log_t1: true,
            max_step_length,
            max_displacement,
            drift_beyond_spacing: None,
        };
        sim.update_forces()?;
        Ok(sim)
    }

    /// Energy and forces of the current triangulation; an error if a force
    /// is not finite. Also finds the first cell whose drift would be refused
    /// by the next step ([`Self::check_drift`]). The force gather flags
    /// whether there is one (a non-finite force fails the bound too); only
    /// then are the forces scanned.
    fn update_forces(&mut self) -> Result<(), DynamicsError> {
        let bound = Some(self.drift_bound());
        let any_beyond =
            self.model
                .forces_bounded(&mut self.tri, &mut self.ws, &mut self.forces, bound)?;
        self.forces_fresh = true;
        self.check_forces(any_beyond)
    }

    /// `(mu dt, spacing)`: a step refuses a drift `mu F dt` beyond the
    /// spacing in a coordinate ([`Self::check_drift`]).
    fn drift_bound(&self) -> (f64, f64) {
        (self.dynamics.mu * self.dynamics.dt, self.max_step_length)
    }

    /// Only the corner forces of the current triangulation, into its fan slots
    /// (see `forces_fresh`).
    fn update_corner_forces(&mut self) -> Result<(), DynamicsError> {
        self.model.corner_forces(&mut self.tri, &mut self.ws)?;
        self.forces_fresh = false;
        self.drift_beyond_spacing = None;
        Ok(())
    }

    /// The forces of the current configuration into `forces`, if a step
    /// left only the corner forces, and their checks ([`Self::update_forces`]).
    fn ensure_forces(&mut self) -> Result<(), DynamicsError> {
        if self.forces_fresh {
            return Ok(());
        }
        let bound = Some(self.drift_bound());
        let any_beyond = VoronoiModel::gather_bounded(&self.tri, &mut self.forces, bound);
        self.forces_fresh = true;
        self.check_forces(any_beyond)
    }

    /// After the forces were gathered, `any_beyond` saying whether one may
    /// fail the drift bound (`false` skips the scan): find the first such
    /// cell, and refuse a force that is not finite.
    fn check_forces(&mut self, any_beyond: bool) -> Result<(), DynamicsError> {
        let bound = self.drift_bound();
        let beyond = |f: &[f64; 2]| exceeds(*f, bound);
        // The gather flagged it: only then is the first such cell looked for.
        self.drift_beyond_spacing = if any_beyond {
            first_position(&self.forces, beyond)
        } else {
            None
        };
        if self.drift_beyond_spacing.is_some() {
            if let Some(i) = self
                .forces
                .iter()
                .position(|f| !(f[0].is_finite() && f[1].is_finite()))
            {
                return Err(DynamicsError::BlowUp(format!(
                    "step {}: the force on cell {} is not finite",
                    self.step, self.order[i]
                )));
            }
        }
        Ok(())
    }

    /// Whether T1 events are logged (on by default; off saves the bookkeeping).
    pub fn set_t1_logging(&mut self, on: bool) {
        self.log_t1 = on;
    }

    /// Share the Brownian path with a run `refinement` times finer: every
    /// step's noise becomes the normalised sum of the `refinement` draws that
    /// a run with the same seed and time step `dt / refinement` makes over
    /// the same interval ([`crate::rng::coarse_normal_pair`]). Runs at
    /// several time steps coupled this way to the finest one measure the
    /// time-step error with far less statistical noise (docs/benchmarks.md,
    /// section 3). `1` (the default) is the ordinary run. The setting is not
    /// part of a [`SimulationState`]; a resumed simulation starts at 1.
    pub fn set_noise_refinement(&mut self, refinement: u32) -> Result<(), DynamicsError> {
        if refinement == 0 {
            return Err(DynamicsError::Parameter(
                "noise refinement must be at least 1".into(),
            ));
        }
        self.noise_refinement = refinement;
        self.next_noise_step = None;
        Ok(())
    }

    /// The current noise refinement ([`Self::set_noise_refinement`]).
    pub fn noise_refinement(&self) -> u32 {
        self.noise_refinement
    }

    /// Advance `steps` time steps ([`Self::step`]), stopping at the first
    /// error. The steps run on a worker of the current rayon pool
    /// ([`vmsoft_geometry::kernel::on_pool_worker`]): called in a loop from the main
    /// thread, [`Self::step`] would wake the pool for every pass. Between
    /// the steps, each cell's force is summed from its corner forces as the
    /// next step moves it, in its candidate pass, rather than in a pass of
    /// its own; all of them are gathered after the last step. The same bits
    /// either way, and the same errors at the same steps.
    pub fn advance(&mut self, steps: u64) -> Result<(), DynamicsError> {
        on_pool_worker(|| {
            (0..steps).try_for_each(|_| self.step_once(true))?;
            self.ensure_forces()
        })
    }

    /// Advance one time step.
    pub fn step(&mut self) -> Result<(), DynamicsError> {
        self.ensure_forces()?;
        self.step_once(false)
    }

    /// One time step. With `deferred`, only the corner forces of the new
    /// configuration are computed (see `forces_fresh`).
    fn step_once(&mut self, deferred: bool) -> Result<(), DynamicsError> {
        let fresh = self.forces_fresh;
        if fresh {
            self.check_drift()?;
        }
        let Dynamics {
            motion,
            mu,
            dt,
            seed,
        } = self.dynamics;
        let refinement = self.noise_refinement;
        let step = self.step;
        let order = &self.order;
        let bound = self.drift_bound();
        let stored = &self.forces;
        // The force on cell `i`: the stored one, or summed from the corner
        // forces in the fan slots, and not stored (an update that moves the
        // cells leaves new corner forces to sum, and a refused one leaves the
        // slots as they were, see `moved` below); NaN if its drift is beyond
        // the spacing, so that the update refuses every move.
        let force = |slots: FanSlots<'_>, i: usize| {
            if fresh {
                return stored[i];
            }
            let f = force_on(slots, i);
            if exceeds(f, bound) {
                [f64::NAN; 2]
            } else {
                f
            }
        };
        let wide = wide_lanes();
        // The integrators run inside the update's candidate pass
        // (`PeriodicTriangulation::displace_with`), which refuses a move of
        // `max_displacement` or more before any cell moves.
        let (tri, displacement) = (&mut self.tri, &mut self.displacement);
        let (limit, images) = (self.max_displacement, &mut self.images[..]);
        // The normal pairs of cells `i..i + count` (count <= GROUP) for one
        // stream and step, eight Philox blocks at a time when it can.
        let noise = |stream: Stream, step: u64, i: usize, count: usize| {
            if count == GROUP && refinement == 1 {
                let cells = std::array::from_fn(|j| order[i + j]);
                return normal_pairs8(seed, stream, step, cells, wide);
            }
            let mut xi = [[0.0; 2]; GROUP];
            for (j, pair) in xi.iter_mut().enumerate().take(count) {
                *pair = coarse_normal_pair(seed, stream, step, order[i + j], refinement);
            }
            xi
        };
        let moved = match motion {
            Motion::Thermal {
                temperature,
                integrator,
            } => {
                let amplitude = (2.0 * mu * temperature * dt).sqrt();
                if integrator == Integrator::LeimkuhlerMatthews {
                    let cached = self.next_noise_step == Some(step);
                    self.next_noise.resize(displacement.len(), [0.0; 2]);
                    let kernel = |i: usize,
                                  d: &mut [[f64; 2]],
                                  pending: &mut [[f64; 2]],
                                  slots: FanSlots<'_>| {
                        let now = if cached {
                            let mut now = [[0.0; 2]; GROUP];
                            now[..pending.len()].copy_from_slice(pending);
                            now
                        } else {
                            noise(Stream::Translation, step, i, d.len())
                        };
                        let next = noise(Stream::Translation, step + 1, i, d.len());
                        for j in 0..d.len() {
                            let f = force(slots, i + j);
                            pending[j] = next[j];
                            d[j] = [
                                mu * f[0] * dt + amplitude * 0.5 * (now[j][0] + next[j][0]),
                                mu * f[1] * dt + amplitude * 0.5 * (now[j][1] + next[j][1]),
                            ];
                        }
                    };
                    self.next_noise_step = Some(step + 1);
                    in_groups(
                        tri,
                        displacement,
                        &mut self.next_noise,
                        limit,
                        images,
                        kernel,
                    )
                } else {
                    let kernel =
                        |i: usize, d: &mut [[f64; 2]], _: &mut [()], slots: FanSlots<'_>| {
                            let xi = noise(Stream::Translation, step, i, d.len());
                            for j in 0..d.len() {
                                let f = force(slots, i + j);
                                d[j] = [
                                    mu * f[0] * dt + amplitude * xi[j][0],
                                    mu * f[1] * dt + amplitude * xi[j][1],
                                ];
                            }
                        };
                    // No second array: a slice of `()` costs no memory.
                    let mut nothing = vec![(); displacement.len()];
                    in_groups(tri, displacement, &mut nothing, limit, images, kernel)
                }
            }
            Motion::Active {
                v0,
                dr,
                temperature,
            } => {
                let amplitude = (2.0 * mu * temperature * dt).sqrt();
                let rotation = (2.0 * dr * dt).sqrt();
                let (angles, turned) = (&self.angles, &mut self.turned_angles);
                turned.resize(angles.len(), 0.0);
                let kernel =
                    |i: usize, d: &mut [[f64; 2]], turned: &mut [f64], slots: FanSlots<'_>| {
                        let xi = if temperature > 0.0 {
                            noise(Stream::Translation, step, i, d.len())
                        } else {
                            [[0.0; 2]; GROUP]
                        };
                        let turn = noise(Stream::Rotation, step, i, d.len());
                        for j in 0..d.len() {
                            let f = force(slots, i + j);
                            // Portable, unlike the C library's (see `rng`).
                            let theta = angles[i + j];
                            let (s, c) = libm::sincos(theta);
                            let mut step_vec =
                                [(mu * f[0] + v0 * c) * dt, (mu * f[1] + v0 * s) * dt];
                            if temperature > 0.0 {
                                step_vec[0] += amplitude * xi[j][0];
                                step_vec[1] += amplitude * xi[j][1];
                            }
                            d[j] = step_vec;
                            turned[j] = theta + rotation * turn[j][0];
                        }
                    };
                in_groups(tri, displacement, turned, limit, images, kernel)
            }
        };
        let refused = matches!(
            moved,
            Err(vmsoft_geometry::GeometryError::BadDisplacement { .. })
        );
        if !refused && matches!(motion, Motion::Active { .. }) {
            std::mem::swap(&mut self.angles, &mut self.turned_angles);
        }
        match moved {
            Err(vmsoft_geometry::GeometryError::BadDisplacement { index, dx, dy }) => {
                if !fresh {
                    // A drift beyond the spacing, or a force that is not
                    // finite, is reported as a step from stored forces
                    // reports it: the refused update left the corner forces
                    // in the fan slots, and the gather finds the first such
                    // cell, if any.
                    self.ensure_forces()?;
                    self.check_drift()?;
                }
                Err(self.too_far(index, [dx, dy]))
            }
            Err(e) => {
                // An update that failed part-way (not a refusal) has left
                // the triangulation, and the corner forces in its fan
                // slots, unusable: the forces read NaN from now on, and a
                // further step is refused, rather than summing what the
                // slots happen to hold.
                self.forces.fill([f64::NAN; 2]);
                self.forces_fresh = true;
                Err(remap_error(e, &self.order))
            }
            Ok(_) => self.after_move(deferred),
        }
    }

    /// The error for cell (internal index) `i` moving by `d`, more than
    /// `max_displacement`.
    fn too_far(&self, i: usize, d: [f64; 2]) -> DynamicsError {
        DynamicsError::BlowUp(format!(
            "step {}: cell {} would move by ({:.3e}, {:.3e}), more than a quarter box; \
             the time step or the temperature is far too large",
            self.step, self.order[i], d[0], d[1]
        ))
    }

    /// Refuse a step whose deterministic drift `mu F dt` exceeds one cell
    /// spacing: the time step is too large or the forces diverged.
    fn check_drift(&self) -> Result<(), DynamicsError> {
        let scale = self.dynamics.mu * self.dynamics.dt;
        let limit = self.max_step_length;
        if let Some(i) = self.drift_beyond_spacing {
            let f = self.forces[i];
            return Err(DynamicsError::BlowUp(format!(
                "step {}: the drift mu*F*dt of cell {} is ({:.3e}, {:.3e}), more than the cell \
                 spacing {:.3}; the time step is too large or the forces diverged (a start \
                 far from balance, such as raw random points, needs relaxing first, e.g. by \
                 minimisation)",
                self.step,
                self.order[i],
                scale * f[0],
                scale * f[1],
                limit
            )));
        }
        Ok(())
    }

    fn apply_displacement(&mut self) -> Result<(), DynamicsError> {
        self.move_cells(true)
    }

    /// Move every cell by its `displacement`, refusing moves beyond
    /// `max_displacement`; `scan` says whether any might be (else the
    /// caller has checked every move already).
    fn move_cells(&mut self, scan: bool) -> Result<(), DynamicsError> {
        let limit = self.max_displacement;
        let beyond = |d: &[f64; 2]| !(d[0].abs() <= limit && d[1].abs() <= limit);
        let first = if scan {
            first_position(&self.displacement, beyond)
        } else {
            None
        };
        if let Some(i) = first {
            return Err(self.too_far(i, self.displacement[i]));
        }
        self.tri
            .displace(&self.displacement, Some(&mut self.images))?;
        self.after_move(false)
    }

    /// Log the update's flips as T1 events, advance the step counter and
    /// compute the new forces (with `deferred`, only the corner forces).
    fn after_move(&mut self, deferred: bool) -> Result<(), DynamicsError> {
        if self.log_t1 {
            let order = &self.order;
            let user = |c: u32| {
                if c == NO_CELL {
                    NO_CELL
                } else {
                    order[c as usize]
                }
            };
            let step = self.step;
            self.t1_events.extend(self.tri.last_flips().iter().map(|f| {
                let lost = [user(f.lost[0]), user(f.lost[1])];
                let gained = [user(f.gained[0]), user(f.gained[1])];
                T1Event {
                    step,
                    lost: [lost[0].min(lost[1]), lost[0].max(lost[1])],
                    gained: [gained[0].min(gained[1]), gained[0].max(gained[1])],
                }
            }));
        }
        self.step += 1;
        if deferred {
            self.update_corner_forces()
        } else {
            self.update_forces()
        }
    }

    /// FIRE energy minimisation (Bitzek et al., PRL 97, 170201, 2006) until the
    /// largest force is below `tolerance`, with the energy never increasing:
    /// a trial move that raises it is undone and the step halved. Each
    /// iteration advances the step counter by one (its T1 events carry it).
    pub fn minimize(
        &mut self,
        tolerance: f64,
        max_iterations: u64,
    ) -> Result<MinimizeReport, DynamicsError> {
        let mut fire = self.start_fire(tolerance)?;
        self.continue_fire(&mut fire, max_iterations, max_iterations)?;
        Ok(self.fire_report(&fire))
    }

    /// A FIRE minimisation to `tolerance` from the present state, to be run
    /// in batches by [`Self::continue_fire`] (so that a caller can report
    /// progress or stop between them); the same moves as [`Self::minimize`].
    pub fn start_fire(&mut self, tolerance: f64) -> Result<Fire, DynamicsError> {
        if !(tolerance.is_finite() && tolerance > 0.0) {
            return Err(DynamicsError::Parameter(format!(
                "minimisation tolerance must be > 0, got {tolerance}"
            )));
        }
        self.ensure_forces()?;
        Ok(Fire {
            tolerance,
            velocity: vec![[0.0; 2]; self.forces.len()],
            dt: self.dynamics.dt,
            alpha: Fire::ALPHA_START,
            since_negative: 0,
            iterations: 0,
            start: self.step,
            finished: false,
        })
    }

    /// Up to `batch` more iterations of `fire`, never more than
    /// `max_iterations` in all. Whether the minimisation has ended: the
    /// largest force is below the tolerance, the step has shrunk to nothing
    /// (a kink of the energy), or the budget is spent.
    pub fn continue_fire(
        &mut self,
        fire: &mut Fire,
        max_iterations: u64,
        batch: u64,
    ) -> Result<bool, DynamicsError> {
        if fire.velocity.len() != self.forces.len() {
            return Err(DynamicsError::Parameter(format!(
                "this minimisation was started for {} cells, the simulation has {}",
                fire.velocity.len(),
                self.forces.len()
            )));
        }
        // On a worker of the pool, as `advance`.
        on_pool_worker(|| self.fire_on_this_thread(fire, max_iterations, batch))
    }

    /// Where `fire` stands: iterations used, the largest force, the energy.
    pub fn fire_report(&self, fire: &Fire) -> MinimizeReport {
        let max_force = largest_force(&self.forces);
        MinimizeReport {
            iterations: fire.iterations,
            max_force,
            energy: self.energy(),
            converged: max_force < fire.tolerance,
        }
    }

    fn fire_on_this_thread(
        &mut self,
        fire: &mut Fire,
        max_iterations: u64,
        batch: u64,
    ) -> Result<bool, DynamicsError> {
        let dt_max = 10.0 * self.dynamics.dt;
        let (f_alpha, f_inc, f_dec, n_min) = (0.99, 1.1, 0.5, 5u32);
        let mut done_here = 0u64;
        // Iteration k is logged as step start + k, whatever moves it makes.
        let start = fire.start;
        while !fire.finished && done_here < batch {
            if fire.iterations >= max_iterations || largest_force(&self.forces) < fire.tolerance {
                fire.finished = true;
                break;
            }
            done_here += 1;
            fire.iterations += 1;
            let iterations = fire.iterations;
            let velocity = &mut fire.velocity;
            let mu = self.dynamics.mu;
            let power: f64 = self
                .forces
                .iter()
                .zip(velocity.iter())
                .map(|(f, v)| f[0] * v[0] + f[1] * v[1])
                .sum();
            if power > 0.0 {
                let vnorm = velocity
                    .iter()
                    .map(|v| v[0] * v[0] + v[1] * v[1])
                    .sum::<f64>()
                    .sqrt();
                let fnorm = self
                    .forces
                    .iter()
                    .map(|f| f[0] * f[0] + f[1] * f[1])
                    .sum::<f64>()
                    .sqrt();
                let alpha = fire.alpha;
                for (v, f) in velocity.iter_mut().zip(&self.forces) {
                    for a in 0..2 {
                        v[a] = (1.0 - alpha) * v[a] + alpha * vnorm * f[a] / fnorm;
                    }
                }
                fire.since_negative += 1;
                if fire.since_negative > n_min {
                    fire.dt = (fire.dt * f_inc).min(dt_max);
                    fire.alpha *= f_alpha;
                }
            } else {
                velocity.iter_mut().for_each(|v| *v = [0.0, 0.0]);
                fire.dt *= f_dec;
                fire.alpha = Fire::ALPHA_START;
                fire.since_negative = 0;
            }
            let dt = fire.dt;
            for ((v, f), d) in velocity
                .iter_mut()
                .zip(&self.forces)
                .zip(self.displacement.iter_mut())
            {
                v[0] += mu * f[0] * dt;
                v[1] += mu * f[1] * dt;
                *d = [v[0] * dt, v[1] * dt];
            }
            // Keep trial moves well inside one cell spacing.
            let largest = self
                .displacement
                .iter()
                .map(|d| d[0].abs().max(d[1].abs()))
                .fold(0.0, f64::max);
            if largest > 0.1 * self.max_step_length {
                let scale = 0.1 * self.max_step_length / largest;
                self.displacement
                    .iter_mut()
                    .for_each(|d| *d = [d[0] * scale, d[1] * scale]);
            }
            let before = self.energy();
            self.step = start + iterations - 1;
            self.apply_displacement()?;
            // Energies closer than rounding cannot be ordered; only a real rise is undone.
            if self.energy() > before + 1e-13 * before.abs() {
                for d in self.displacement.iter_mut() {
                    *d = [-d[0], -d[1]];
                }
                self.step = start + iterations - 1;
                self.apply_displacement()?;
                fire.velocity.iter_mut().for_each(|v| *v = [0.0, 0.0]);
                fire.dt *= f_dec;
                fire.alpha = Fire::ALPHA_START;
                fire.since_negative = 0;
                if fire.dt < 1e-12 * self.dynamics.dt {
                    fire.finished = true;
                }
            }
        }
        if !fire.finished
            && (fire.iterations >= max_iterations || largest_force(&self.forces) < fire.tolerance)
        {
            fire.finished = true;
        }
        self.step = start + fire.iterations;
        Ok(fire.finished)
    }

    /// The drift [`Self::relax`] takes a random start down to, as `vmsoft
    /// simulate` does before any dynamics or FIRE: a tenth of the mean cell
    /// spacing `sqrt(area / n)` per step. From raw random points FIRE can
    /// stall far from a minimum (E/N near 0.7, forces of hundreds, in 2 of
    /// 16 random sets of 256 cells).
    pub fn random_start_target_drift(&self) -> f64 {
        0.1 * (self.periodic_box().area() / self.n_cells() as f64).sqrt()
    }

    /// Relax a stiff start (such as uniform random points) by steepest descent
    /// with a backtracking step, until the largest drift `mu |F| dt` of one
    /// time step is below `target_drift` or `max_iterations` moves were made.
    /// The energy decreases at every accepted move and no cell moves more than
    /// `target_drift` per move. Returns the largest drift left: the Voronoi
    /// energy has kinks where edges vanish (|edge length| terms), where the
    /// one-sided forces stay finite but need not fall below the target.
    pub fn relax(&mut self, target_drift: f64, max_iterations: u64) -> Result<f64, DynamicsError> {
        let mut relaxation = self.start_relaxation(target_drift)?;
        self.continue_relaxation(&mut relaxation, max_iterations, max_iterations)?;
        Ok(self.largest_drift())
    }

    /// A [`Self::relax`] to `target_drift` from the present state, to be run
    /// in batches by [`Self::continue_relaxation`] (so that a caller can
    /// report progress or stop between them); the same moves.
    pub fn start_relaxation(&mut self, target_drift: f64) -> Result<Relaxation, DynamicsError> {
        if !(target_drift.is_finite() && target_drift > 0.0) {
            return Err(DynamicsError::Parameter(format!(
                "relaxation target must be > 0, got {target_drift}"
            )));
        }
        self.ensure_forces()?;
        Ok(Relaxation {
            target_drift,
            alpha: 1.0,
            iterations: 0,
            finished: false,
        })
    }

    /// Up to `batch` more moves of `relaxation`, never more than
    /// `max_iterations` in all. Whether it has ended (the drift is below
    /// the target or the budget is spent).
    pub fn continue_relaxation(
        &mut self,
        relaxation: &mut Relaxation,
        max_iterations: u64,
        batch: u64,
    ) -> Result<bool, DynamicsError> {
        // On a worker of the pool, as `advance`.
        on_pool_worker(|| self.relax_on_this_thread(relaxation, max_iterations, batch))
    }

    /// The largest drift `mu |F| dt` that one time step would give a cell now.
    pub fn largest_drift(&self) -> f64 {
        self.dynamics.mu * self.dynamics.dt * largest_force(&self.forces)
    }

    fn relax_on_this_thread(
        &mut self,
        relaxation: &mut Relaxation,
        max_iterations: u64,
        batch: u64,
    ) -> Result<bool, DynamicsError> {
        let scale = self.dynamics.mu * self.dynamics.dt;
        let target_drift = relaxation.target_drift;
        let ended = |sim: &Self, r: &Relaxation| {
            r.iterations >= max_iterations || scale * largest_force(&sim.forces) < target_drift
        };
        let mut done_here = 0u64;
        while !relaxation.finished && done_here < batch {
            let fmax = largest_force(&self.forces);
            if relaxation.iterations >= max_iterations || scale * fmax < target_drift {
                relaxation.finished = true;
                break;
            }
            done_here += 1;
            relaxation.iterations += 1;
            // Step length as a multiple of mu dt, adapted by backtracking.
            let step = (relaxation.alpha * scale).min(target_drift / fmax);
            for (d, f) in self.displacement.iter_mut().zip(&self.forces) {
                *d = [step * f[0], step * f[1]];
            }
            let before = self.energy();
            self.apply_displacement()?;
            if self.energy() > before {
                for d in self.displacement.iter_mut() {
                    *d = [-d[0], -d[1]];
                }
                self.apply_displacement()?;
                relaxation.alpha = 0.5 * step / scale;
            } else {
                relaxation.alpha = (1.5 * step / scale).min(1e3);
            }
        }
        if !relaxation.finished && ended(self, relaxation) {
            relaxation.finished = true;
        }
        Ok(relaxation.finished)
    }

    /// Start the step counter (and the T1 log) afresh after a preparation
    /// phase such as relaxing a random start: the run proper begins at step 0.
    pub fn restart_clock(&mut self) {
        self.step = 0;
        self.t1_events.clear();
    }

    /// Export the exact state for a checkpoint (without the noise refinement,
    /// see [`Self::resume`]).
    pub fn checkpoint(&self) -> SimulationState {
        SimulationState {
            step: self.step,
            order: self.order.clone(),
            images: self.images.clone(),
            angles: self.angles.clone(),
            triangulation: self.tri.to_parts(),
        }
    }

    /// Steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Simulated time `step * dt`.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dynamics.dt
    }

    /// The integrator settings.
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// Number of cells.
    pub fn n_cells(&self) -> usize {
        self.order.len()
    }

    /// The periodic box.
    pub fn periodic_box(&self) -> PeriodicBox {
        *self.tri.periodic_box()
    }

    /// Energy of the current configuration.
    pub fn energy(&self) -> f64 {
        self.ws.energy()
    }

    /// Cumulative flip / sub-step / rebuild counters of the triangulation.
    pub fn topology_counters(&self) -> vmsoft_geometry::TopologyCounters {
        self.tri.counters()
    }

    /// Take the T1 events logged since the last call.
    pub fn take_t1_events(&mut self) -> Vec<T1Event> {
        std::mem::take(&mut self.t1_events)
    }

    fn to_user<T: Copy + Default>(&self, internal: &[T]) -> Vec<T> {
        let mut out = vec![T::default(); internal.len()];
        for (i, &u) in self.order.iter().enumerate() {
            out[u as usize] = internal[i];
        }
        out
    }

    /// Wrapped positions (caller's order).
    pub fn positions(&self) -> Vec<[f64; 2]> {
        self.to_user(self.tri.positions())
    }

    /// Periodic image counters: unwrapped = wrapped + images * (lx, ly).
    pub fn images(&self) -> Vec<[i32; 2]> {
        self.to_user(&self.images)
    }

    /// Unwrapped positions (exact displacements for MSD and hop indicators).
    pub fn unwrapped_positions(&self) -> Vec<[f64; 2]> {
        let b = self.periodic_box();
        let wrapped = self.tri.positions();
        let unwrapped: Vec<[f64; 2]> = wrapped
            .iter()
            .zip(&self.images)
            .map(|(p, s)| b.shifted(*p, *s))
            .collect();
        self.to_user(&unwrapped)
    }

    /// Polarity angles (caller's order; empty for thermal runs).
    pub fn angles(&self) -> Vec<f64> {
        if self.angles.is_empty() {
            Vec::new()
        } else {
            self.to_user(&self.angles)
        }
    }

    /// Forces at the current configuration (caller's order).
    pub fn forces(&self) -> Vec<[f64; 2]> {
        if self.forces_fresh {
            return self.to_user(&self.forces);
        }
        let slots = self.tri.fan_slots();
        let forces: Vec<[f64; 2]> = (0..self.n_cells()).map(|i| force_on(slots, i)).collect();
        self.to_user(&forces)
    }

    /// Cell areas (caller's order).
    pub fn areas(&self) -> Vec<f64> {
        self.to_user(self.ws.areas())
    }

    /// Shape indices `p_i = P_i / sqrt(<A>)` (caller's order).
    pub fn shape_indices(&self) -> Vec<f64> {
        let scale = 1.0 / (self.periodic_box().area() / self.n_cells() as f64).sqrt();
        let p: Vec<f64> = self.ws.perimeters().iter().map(|x| x * scale).collect();
        self.to_user(&p)
    }
}

/// The largest force norm `max_i |F_i|` (portable `hypot`, see `rng`).
fn largest_force(forces: &[[f64; 2]]) -> f64 {
    forces
        .iter()
        .map(|f| libm::hypot(f[0], f[1]))
        .fold(0.0, f64::max)
}

/// The first index whose item satisfies `predicate`, on rayon's pool when
/// it pays (the same answer either way).
fn first_position<T: Sync, P: Fn(&T) -> bool + Sync + Send>(
    data: &[T],
    predicate: P,
) -> Option<usize> {
    if parallel(data.len()) {
        data.par_iter()
            .with_min_len(PARALLEL_GRAIN)
            .position_first(predicate)
    } else {
        data.iter().position(predicate)
    }
}

/// Cells per group of the integrators, which draw the noise of a group at
/// once ([`crate::rng::normal_pairs8`]).
const GROUP: usize = 8;

/// Move the cells by the integrator `kernel`, run inside the update's
/// candidate pass ([`PeriodicTriangulation::displace_with`]):
/// `kernel(i, &mut d[i..i + k], &mut b[i..i + k])` writes the moves of
/// groups of `k = GROUP` cells (fewer at the end) and updates their entries
/// of `companion`. Each cell's result depends only on its own index, so any
/// grouping and thread count give the same bits.
fn in_groups<B: Send, F: Fn(usize, &mut [[f64; 2]], &mut [B], FanSlots<'_>) + Sync>(
    tri: &mut PeriodicTriangulation,
    displacement: &mut [[f64; 2]],
    companion: &mut [B],
    limit: f64,
    images: &mut [[i32; 2]],
    kernel: F,
) -> Result<vmsoft_geometry::UpdateReport, vmsoft_geometry::GeometryError> {
    let groups = |start: usize, a: &mut [[f64; 2]], b: &mut [B], slots: FanSlots<'_>| {
        for (g, (a, b)) in a.chunks_mut(GROUP).zip(b.chunks_mut(GROUP)).enumerate() {
            kernel(start + GROUP * g, a, b, slots);
        }
    };
    tri.displace_with(displacement, companion, limit, groups, Some(images))
}

/// Translate internal cell indices in a geometry error back to the caller's.
fn remap_error(e: vmsoft_geometry::GeometryError, order: &[u32]) -> DynamicsError {
    use vmsoft_geometry::GeometryError as G;
    match e {
        G::CoincidentPoints {
            first,
            second,
            grid,
        } => {
            let (a, b) = (order[first] as usize, order[second] as usize);
            G::CoincidentPoints {
                first: a.min(b),
                second: a.max(b),
                grid,
            }
            .into()
        }
        other => other.into(),
    }
}
