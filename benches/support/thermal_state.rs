//! The thermal state that `dynamics_benchmark` and `examples/step_timing.rs`
//! time: a relaxed random tissue (p0 = 3.75, cells in Hilbert order as
//! `Simulation` stores them) moved by overdamped dynamics at T = 2e-3,
//! dt = 0.01 with noise from pre-drawn fields, so drawing it is not timed.

#![allow(missing_docs, dead_code)]

use rand::{Rng, SeedableRng};
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, PeriodicBox, PeriodicTriangulation};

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

impl ThermalState {
    pub fn new(n: usize) -> Self {
        let l = (n as f64).sqrt();
        let b = PeriodicBox::square(l).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let random: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
            .collect();
        let pts: Vec<[f64; 2]> = hilbert_order(&random)
            .iter()
            .map(|&i| random[i as usize])
            .collect();
        let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
        let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
        let mut ws = ForceWorkspace::default();
        let mut forces = vec![[0.0; 2]; n];
        // Relax the random start so the bench sees a tissue-like state.
        for _ in 0..50 {
            model.compute(&tri, &mut ws, &mut forces).unwrap();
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
            model,
            ws,
            forces,
            displacement: vec![[0.0; 2]; n],
            noise,
            counter: 0,
            flips: 0,
        };
        // Settle into the thermal state (fewer steps for the largest systems).
        for _ in 0..(200 * 1024 / n).clamp(5, 200) {
            state.step();
        }
        state
    }

    /// One step: energy and forces, then the move; returns the energy.
    pub fn step(&mut self) -> f64 {
        let energy = self
            .model
            .compute(&self.tri, &mut self.ws, &mut self.forces)
            .unwrap();
        let xi = &self.noise[self.counter % self.noise.len()];
        self.counter += 1;
        for ((d, f), x) in self.displacement.iter_mut().zip(&self.forces).zip(xi) {
            *d = [f[0] * DT + x[0], f[1] * DT + x[1]];
        }
        self.flips += self.tri.displace(&self.displacement, None).unwrap().flips;
        energy
    }
}
