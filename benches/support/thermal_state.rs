//! The thermal state that `dynamics_benchmark` and `examples/step_timing.rs`
//! time: a relaxed random tissue (p0 = 3.75, cells in Hilbert order as
//! `Simulation` stores them) moved by overdamped dynamics at T = 2e-3,
//! dt = 0.01 with noise from pre-drawn fields, so drawing it is not timed.
//!
//! Every size sees the same local state: a system of 1024 cells is relaxed
//! and stepped 5000 times, and a larger one (1024 k^2 cells) is that patch
//! tiled k x k, then stepped 20 times so the copies part. Until session 12
//! each size grew from its own random start, stepped 200 times at 1024 but
//! only 5 at 2^20 (for the cost of building), with fields that repeated
//! (see `step`): at N = 262144 its cells flipped 26 times as often as at
//! 1024, and the timings measured that young, driven state rather than a
//! typical step. Now the flips per cell per step are within about 3x of
//! each other from 1024 to 262144 (1024 has only 0.02-0.13 per step).

#![allow(missing_docs, dead_code)]

use rand::{Rng, SeedableRng};
use vmsoft::dynamics::{force_on, ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, FanSlots, PeriodicBox, PeriodicTriangulation};

/// A tissue and the thermal noise that moves it.
pub struct ThermalState {
    pub tri: PeriodicTriangulation,
    pub model: VoronoiModel,
    pub ws: ForceWorkspace,
    pub forces: Vec<[f64; 2]>,
    displacement: Vec<[f64; 2]>,
    noise: Vec<Vec<[f64; 2]>>,
    counter: usize,
    /// Edge flips made by the steps so far.
    pub flips: usize,
}

const DT: f64 = 0.01;
const TEMPERATURE: f64 = 2e-3;

/// Cells of the patch that larger states are tiled from.
const PATCH: usize = 1024;
/// Thermal steps of the patch, and of a tiled state after tiling.
const PATCH_STEPS: usize = 5000;
const TILED_STEPS: usize = 20;
/// A prime step, in cells, between the shifts of a noise field's uses.
const NOISE_SHIFT: usize = 104_729;

impl ThermalState {
    /// The state of `n` cells: tiled from the patch if `n` is 1024 k^2
    /// (k > 1), else grown from a random start of its own.
    pub fn new(n: usize) -> Self {
        let k = ((n / PATCH) as f64).sqrt().round() as usize;
        if k > 1 && k * k * PATCH == n {
            Self::tiled(k)
        } else {
            Self::grown(n, PATCH_STEPS)
        }
    }

    /// The patch tiled `k` x `k`, in Hilbert order, stepped [`TILED_STEPS`] times.
    fn tiled(k: usize) -> Self {
        let patch = Self::grown(PATCH, PATCH_STEPS);
        let side = patch.tri.periodic_box().lx();
        let tiles: Vec<[f64; 2]> = (0..k * k)
            .flat_map(|t| {
                let shift = [(t % k) as f64 * side, (t / k) as f64 * side];
                let cells = patch.tri.positions().iter();
                cells.map(move |p| [p[0] + shift[0], p[1] + shift[1]])
            })
            .collect();
        let b = PeriodicBox::square(k as f64 * side).unwrap();
        let tri = PeriodicTriangulation::new(&in_hilbert_order(&tiles), b).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        Self::with_noise(tri, &mut rng, TILED_STEPS)
    }

    /// A random start of `n` cells, relaxed, then `steps` thermal steps.
    fn grown(n: usize, steps: usize) -> Self {
        let l = (n as f64).sqrt();
        let b = PeriodicBox::square(l).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let random: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
            .collect();
        let mut tri = PeriodicTriangulation::new(&in_hilbert_order(&random), b).unwrap();
        let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
        let mut ws = ForceWorkspace::default();
        let mut forces = vec![[0.0; 2]; n];
        // Relax the random start so the bench sees a tissue-like state.
        for _ in 0..50 {
            model.compute(&mut tri, &mut ws, &mut forces).unwrap();
            // Capped: a random start can hold a sliver cell with a huge force.
            let d: Vec<[f64; 2]> = forces
                .iter()
                .map(|f| {
                    [
                        (0.05 * f[0]).clamp(-0.1, 0.1),
                        (0.05 * f[1]).clamp(-0.1, 0.1),
                    ]
                })
                .collect();
            tri.displace(&d, None).unwrap();
        }
        Self::with_noise(tri, &mut rng, steps)
    }

    /// The tissue `tri` with noise fields drawn from `rng`, after `steps`
    /// thermal steps.
    fn with_noise(tri: PeriodicTriangulation, rng: &mut impl Rng, steps: usize) -> Self {
        let n = tri.n_cells();
        let amplitude = (2.0 * TEMPERATURE * DT).sqrt();
        let fields = (4_194_304 / n).clamp(4, 64);
        let noise = (0..fields)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random());
                        let r = amplitude * (-2.0 * u1.ln()).sqrt();
                        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
                        [r * c, r * s]
                    })
                    .collect()
            })
            .collect();
        let mut state = Self {
            tri,
            model: VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap(),
            ws: ForceWorkspace::default(),
            forces: vec![[0.0; 2]; n],
            displacement: vec![[0.0; 2]; n],
            noise,
            counter: 0,
            flips: 0,
        };
        for _ in 0..steps {
            state.step();
        }
        state
    }

    /// One step as `Simulation::advance` takes it: the cells' energies and
    /// corner forces, then the move, each cell's force summed from its
    /// corner forces as its move is formed in the update's candidate pass
    /// (the total energy is not summed: a step that records none does not).
    /// Returns the flips made.
    pub fn step(&mut self) -> usize {
        self.model
            .corner_forces(&mut self.tri, &mut self.ws)
            .unwrap();
        // Each field shifted along the cells by a different amount each time
        // it is used: noise that repeats with the fields' period would sum to
        // a constant random force on each cell, which drives flips (most at
        // large N, which has the fewest fields).
        let field = &self.noise[self.counter % self.noise.len()];
        let n = field.len();
        let shift = self.counter.wrapping_mul(NOISE_SHIFT) % n;
        self.counter += 1;
        let moves = |start: usize, d: &mut [[f64; 2]], _: &mut [()], slots: FanSlots<'_>| {
            for (k, d) in d.iter_mut().enumerate() {
                let i = start + k;
                let f = force_on(slots, i);
                let j = i + shift;
                let x = field[if j < n { j } else { j - n }];
                *d = [f[0] * DT + x[0], f[1] * DT + x[1]];
            }
        };
        let (limit, nothing) = (f64::INFINITY, &mut vec![(); n]);
        let displacement = &mut self.displacement;
        let report = self
            .tri
            .displace_with(displacement, nothing, limit, moves, None);
        let flips = report.unwrap().flips;
        self.flips += flips;
        flips
    }
}

/// `points` along the Hilbert curve.
fn in_hilbert_order(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let order = hilbert_order(points);
    order.iter().map(|&i| points[i as usize]).collect()
}
