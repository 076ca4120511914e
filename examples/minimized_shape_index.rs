//! Mean shape index of FIRE-minimised (zero-temperature) states against the
//! target shape index p0, from random starts (docs/benchmarks.md).
//!
//! `cargo run --release --example minimized_shape_index -- [N] [SEEDS]`

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use vmsoft::dynamics::rng::{uniform_pair, Stream};
use vmsoft::dynamics::{Dynamics, Integrator, Motion, Simulation, VoronoiModel};
use vmsoft::geometry::PeriodicBox;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(256);
    let seeds: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(4);
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    println!(
        "N = {n}, {seeds} random starts per p0, FIRE to max|F| < 1e-10 (at most 2e5 iterations)"
    );
    println!();
    println!("| p0 | <q> (mean shape index) | spread over starts | E/N | converged |");
    println!("| --- | --- | --- | --- | --- |");
    for k in 0..=8 {
        let p0 = 3.6 + 0.05 * k as f64;
        let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
        let (mut qs, mut es, mut ok) = (Vec::new(), Vec::new(), 0);
        for seed in 0..seeds {
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let u = uniform_pair(seed, Stream::InitialPosition, 0, i as u32);
                    [u[0] * b.lx(), u[1] * b.ly()]
                })
                .collect();
            let d = Dynamics {
                motion: Motion::Thermal {
                    temperature: 0.0,
                    integrator: Integrator::EulerMaruyama,
                },
                mu: 1.0,
                dt: 0.02,
                seed,
            };
            let mut sim = Simulation::new(&pts, b, &model, d).unwrap();
            sim.set_t1_logging(false);
            let report = sim.minimize(1e-10, 200_000).unwrap();
            ok += usize::from(report.converged);
            qs.push(sim.shape_indices().iter().sum::<f64>() / n as f64);
            es.push(report.energy / n as f64);
        }
        let mean = qs.iter().sum::<f64>() / qs.len() as f64;
        let spread = qs.iter().map(|q| (q - mean).abs()).fold(0.0, f64::max);
        let e = es.iter().sum::<f64>() / es.len() as f64;
        println!("| {p0:.2} | {mean:.4} | {spread:.4} | {e:.3e} | {ok}/{seeds} |");
    }
}
