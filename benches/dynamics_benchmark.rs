//! One time step's geometry and mechanics at a realistic state: a relaxed
//! random tissue (p0 = 3.75, cells in Hilbert order as `Simulation` stores
//! them) moved by overdamped dynamics at T = 2e-3, dt = 0.01. Each iteration
//! computes energy and forces, forms `F dt + noise` (noise of rms
//! `sqrt(2 T dt)` per coordinate from pre-drawn fields used in turn, so drawing
//! it is not timed) and updates the triangulation. "forces_only" is energy +
//! forces on a fixed triangulation.
//!
//! `cargo bench --bench dynamics_benchmark`

#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use std::time::Duration;
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, PeriodicBox, PeriodicTriangulation};

/// A tissue and the thermal noise that moves it.
struct ThermalState {
    tri: PeriodicTriangulation,
    model: VoronoiModel,
    ws: ForceWorkspace,
    forces: Vec<[f64; 2]>,
    displacement: Vec<[f64; 2]>,
    noise: Vec<Vec<[f64; 2]>>,
    counter: usize,
}

const DT: f64 = 0.01;
const TEMPERATURE: f64 = 2e-3;

impl ThermalState {
    fn new(n: usize) -> Self {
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
        };
        // Settle into the thermal state (fewer steps for the largest systems).
        for _ in 0..(200 * 1024 / n).clamp(5, 200) {
            state.step();
        }
        state
    }

    fn step(&mut self) -> f64 {
        let energy = self
            .model
            .compute(&self.tri, &mut self.ws, &mut self.forces)
            .unwrap();
        let xi = &self.noise[self.counter % self.noise.len()];
        self.counter += 1;
        for ((d, f), x) in self.displacement.iter_mut().zip(&self.forces).zip(xi) {
            *d = [f[0] * DT + x[0], f[1] * DT + x[1]];
        }
        self.tri.displace(&self.displacement, None).unwrap();
        energy
    }
}

fn thermal_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step_geometry_forces");
    group.sample_size(20);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    for &n in &[1024usize, 16_384, 65_536, 1_048_576] {
        let mut state = ThermalState::new(n);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(BenchmarkId::new("thermal_step", n), |bench| {
            bench.iter(|| state.step())
        });
        let ThermalState {
            tri,
            model,
            ws,
            forces,
            ..
        } = &mut state;
        group.bench_function(BenchmarkId::new("forces_only", n), |bench| {
            bench.iter(|| model.compute(tri, ws, forces).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, thermal_step);
criterion_main!(benches);
