//! One time step's geometry and mechanics: incremental Delaunay update after a
//! typical displacement (rms 0.005 per coordinate), then energy and forces.
//!
//! `cargo bench --bench dynamics_benchmark`

#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use std::time::Duration;
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, PeriodicBox, PeriodicTriangulation};

fn update_and_forces(c: &mut Criterion) {
    let mut group = c.benchmark_group("step_geometry_forces");
    group.sample_size(20);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    for &n in &[1024usize, 16_384, 65_536, 1_048_576] {
        let l = (n as f64).sqrt();
        let b = PeriodicBox::square(l).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let random: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
            .collect();
        // Cells in Hilbert-curve memory order, as `Simulation` stores them.
        let pts: Vec<[f64; 2]> = hilbert_order(&random)
            .iter()
            .map(|&i| random[i as usize])
            .collect();
        let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
        let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
        let mut ws = ForceWorkspace::default();
        let mut forces = vec![[0.0; 2]; n];
        // Relax the random start a little so the bench sees a tissue-like state.
        for _ in 0..50 {
            model.compute(&tri, &mut ws, &mut forces).unwrap();
            let d: Vec<[f64; 2]> = forces.iter().map(|f| [0.05 * f[0], 0.05 * f[1]]).collect();
            tri.displace(&d, None).unwrap();
        }
        // Zero-mean displacements with rms 0.005 per coordinate (uniform on
        // [-a, a] with a = 0.005 sqrt 3), alternating sign so the state stays put.
        let a = 0.005 * 3f64.sqrt();
        let disp: Vec<[f64; 2]> = (0..n)
            .map(|_| {
                [
                    a * (2.0 * rng.random::<f64>() - 1.0),
                    a * (2.0 * rng.random::<f64>() - 1.0),
                ]
            })
            .collect();
        let back: Vec<[f64; 2]> = disp.iter().map(|d| [-d[0], -d[1]]).collect();
        group.throughput(Throughput::Elements(n as u64));
        let mut forward = true;
        group.bench_function(BenchmarkId::new("displace+forces", n), |bench| {
            bench.iter(|| {
                tri.displace(if forward { &disp } else { &back }, None)
                    .unwrap();
                forward = !forward;
                model.compute(&tri, &mut ws, &mut forces).unwrap()
            })
        });
        group.bench_function(BenchmarkId::new("forces_only", n), |bench| {
            bench.iter(|| model.compute(&tri, &mut ws, &mut forces).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, update_and_forces);
criterion_main!(benches);
