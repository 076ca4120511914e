//! Speed against error of the thermal integrators (docs/benchmarks.md).
//!
//! For Euler-Maruyama and Leimkuhler-Matthews at several time steps, measures
//! <E>/N, the mean shape index <q> and the MSD at t = 10 against a
//! dt = 0.001 Leimkuhler-Matthews reference, and the wall time per unit of
//! simulated time. Run with
//! `cargo run --release --example integrator_accuracy -- [N] [SEEDS] [T_MEASURE]`.

#![allow(missing_docs)]

use std::time::Instant;

use vmsoft::dynamics::{Dynamics, Integrator, Motion, Simulation, VoronoiModel};
use vmsoft::geometry::PeriodicBox;

struct Measurement {
    energy: (f64, f64),
    shape: (f64, f64),
    msd: (f64, f64),
    seconds_per_tau: f64,
}

fn mean_and_error(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

fn run(
    n: usize,
    integrator: Integrator,
    dt: f64,
    seeds: u64,
    t_measure: f64,
) -> Result<Measurement, String> {
    let (p0, temperature) = (3.8, 0.005);
    let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
    let (mut energies, mut shapes, mut msds) = (Vec::new(), Vec::new(), Vec::new());
    let mut seconds = 0.0;
    let mut tau = 0.0;
    for seed in 0..seeds {
        // Common relaxed start per seed: a hexagonal lattice melted at dt = 0.001.
        let cols = (n as f64).sqrt() as usize;
        let a = (2.0 / 3f64.sqrt()).sqrt();
        let bb =
            PeriodicBox::new(cols as f64 * a, (n / cols) as f64 * a * 3f64.sqrt() / 2.0).unwrap();
        let lattice: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let (r, c) = (k / cols, k % cols);
                [
                    (c as f64 + 0.5 * (r % 2) as f64 + 0.25) * a,
                    (r as f64 + 0.5) * a * 3f64.sqrt() / 2.0,
                ]
            })
            .collect();
        let melt = Dynamics {
            motion: Motion::Thermal {
                temperature,
                integrator: Integrator::LeimkuhlerMatthews,
            },
            mu: 1.0,
            dt: 0.001,
            seed: 1000 + seed,
        };
        let mut sim = Simulation::new(&lattice, bb, &model, melt).unwrap();
        sim.set_t1_logging(false);
        for _ in 0..(20.0 / 0.001) as usize {
            sim.step().unwrap();
        }
        let start = sim.positions();
        let dynamics = Dynamics {
            motion: Motion::Thermal {
                temperature,
                integrator,
            },
            mu: 1.0,
            dt,
            seed,
        };
        let mut sim = Simulation::new(&start, bb, &model, dynamics).unwrap();
        sim.set_t1_logging(false);
        let steps = (t_measure / dt).round() as usize;
        let lag = (10.0 / dt).round() as usize;
        let sample_every = ((0.1 / dt).round() as usize).max(1);
        let (mut e_sum, mut q_sum, mut count) = (0.0, 0.0, 0usize);
        let mut origins: Vec<Vec<[f64; 2]>> = Vec::new();
        let mut msd_sum = 0.0;
        let mut msd_count = 0usize;
        let clock = Instant::now();
        for step in 0..=steps {
            if step % sample_every == 0 {
                e_sum += sim.energy() / n as f64;
                q_sum += sim.shape_indices().iter().sum::<f64>() / n as f64;
                count += 1;
            }
            if step % lag == 0 {
                let now = sim.unwrapped_positions();
                if let Some(origin) = origins.last() {
                    msd_sum += origin
                        .iter()
                        .zip(&now)
                        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
                        .sum::<f64>()
                        / n as f64;
                    msd_count += 1;
                }
                origins.push(now);
            }
            if step < steps {
                sim.step().map_err(|e| e.to_string())?;
            }
        }
        seconds += clock.elapsed().as_secs_f64();
        tau += t_measure;
        energies.push(e_sum / count as f64);
        shapes.push(q_sum / count as f64);
        msds.push(msd_sum / msd_count.max(1) as f64);
    }
    Ok(Measurement {
        energy: mean_and_error(&energies),
        shape: mean_and_error(&shapes),
        msd: mean_and_error(&msds),
        seconds_per_tau: seconds / tau,
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(256);
    let seeds: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(4);
    let t_measure: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(100.0);
    let reference =
        run(n, Integrator::LeimkuhlerMatthews, 0.001, seeds, t_measure).expect("reference run");
    println!(
        "N = {n}, p0 = 3.8, T = 0.005, ka = kp = 1, {seeds} seeds x {t_measure} tau per point"
    );
    println!(
        "reference (LM, dt = 0.001): <E>/N = {:.6} +- {:.6}, <q> = {:.5} +- {:.5}, MSD(10) = {:.5} +- {:.5}",
        reference.energy.0, reference.energy.1, reference.shape.0, reference.shape.1, reference.msd.0, reference.msd.1
    );
    println!();
    println!("| integrator | dt | <E>/N rel. error | <q> rel. error | MSD(10) rel. error | wall s per tau |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, integrator) in [
        ("EM", Integrator::EulerMaruyama),
        ("LM", Integrator::LeimkuhlerMatthews),
    ] {
        for dt in [0.005, 0.01, 0.02, 0.05, 0.1, 0.2] {
            let m = match run(n, integrator, dt, seeds, t_measure) {
                Ok(m) => m,
                Err(e) => {
                    println!("| {name} | {dt} | failed: {e} | | | |");
                    continue;
                }
            };
            let rel = |x: (f64, f64), r: (f64, f64)| {
                let err = (x.0 - r.0) / r.0;
                let sigma = (x.1.powi(2) + r.1.powi(2)).sqrt() / r.0.abs();
                format!("{:+.2}% (+- {:.2}%)", 100.0 * err, 100.0 * sigma)
            };
            println!(
                "| {name} | {dt} | {} | {} | {} | {:.4} |",
                rel(m.energy, reference.energy),
                rel(m.shape, reference.shape),
                rel(m.msd, reference.msd),
                m.seconds_per_tau
            );
        }
    }
}
