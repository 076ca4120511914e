//! Speed against error of the thermal integrators (docs/benchmarks.md,
//! section 3).
//!
//! For Euler-Maruyama and Leimkuhler-Matthews at several time steps, measures
//! <E>/N, the mean shape index <q> and the MSD at t = 10 against a
//! dt = 0.001 Leimkuhler-Matthews reference, and the wall time per unit of
//! simulated time. Every run of one start shares the reference's Brownian
//! path ([`Simulation::set_noise_refinement`]), so the per-start difference
//! to the reference carries the time-step error with little of the
//! trajectory's own variance; errors are the mean over starts of these paired
//! differences with their standard error. Starts run in parallel, one per
//! thread; the wall times come from separate uncoupled single-threaded runs.
//! Run with
//! `cargo run --release --example integrator_accuracy -- [N] [STARTS] [T_MEASURE]`.

#![allow(missing_docs)]

use std::time::Instant;

use rayon::prelude::*;
use vmsoft::dynamics::{Dynamics, Integrator, Motion, Simulation, VoronoiModel};
use vmsoft::geometry::PeriodicBox;

const P0: f64 = 3.8;
const TEMPERATURE: f64 = 0.005;
const REFERENCE_DT: f64 = 0.001;
const LAG: f64 = 10.0;
const TIME_STEPS: [f64; 6] = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2];
const INTEGRATORS: [(&str, Integrator); 2] = [
    ("EM", Integrator::EulerMaruyama),
    ("LM", Integrator::LeimkuhlerMatthews),
];

/// Time averages of one run.
#[derive(Clone, Copy)]
struct Observables {
    energy: f64,
    shape: f64,
    msd: f64,
}

fn dynamics(integrator: Integrator, dt: f64, seed: u64) -> Dynamics {
    Dynamics {
        motion: Motion::Thermal {
            temperature: TEMPERATURE,
            integrator,
        },
        mu: 1.0,
        dt,
        seed,
    }
}

/// A hexagonal lattice of `n` unit-area cells, melted for 20 tau.
fn melted_start(n: usize, model: &VoronoiModel, seed: u64) -> (Vec<[f64; 2]>, PeriodicBox) {
    let cols = (n as f64).sqrt() as usize;
    let a = (2.0 / 3f64.sqrt()).sqrt();
    let row = a * 3f64.sqrt() / 2.0;
    let periodic_box = PeriodicBox::new(cols as f64 * a, (n / cols) as f64 * row).unwrap();
    let lattice: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let (r, c) = (k / cols, k % cols);
            [
                (c as f64 + 0.5 * (r % 2) as f64 + 0.25) * a,
                (r as f64 + 0.5) * row,
            ]
        })
        .collect();
    let melt = dynamics(Integrator::LeimkuhlerMatthews, REFERENCE_DT, 1000 + seed);
    let mut sim = Simulation::new(&lattice, periodic_box, model, melt).unwrap();
    sim.set_t1_logging(false);
    for _ in 0..(20.0 / REFERENCE_DT) as usize {
        sim.step().unwrap();
    }
    (sim.positions(), periodic_box)
}

/// Time averages of E/N and q (sampled every 0.1 tau) and the MSD at lag
/// [`LAG`] (averaged over origins [`LAG`] apart) over `t_measure`.
fn measure(
    start: &[[f64; 2]],
    periodic_box: PeriodicBox,
    model: &VoronoiModel,
    dynamics: Dynamics,
    refinement: u32,
    t_measure: f64,
) -> Result<Observables, String> {
    let n = start.len() as f64;
    let dt = dynamics.dt;
    let mut sim = Simulation::new(start, periodic_box, model, dynamics).unwrap();
    sim.set_t1_logging(false);
    sim.set_noise_refinement(refinement).unwrap();
    let steps = (t_measure / dt).round() as usize;
    let lag = (LAG / dt).round() as usize;
    let sample_every = ((0.1 / dt).round() as usize).max(1);
    let (mut energy, mut shape, mut samples) = (0.0, 0.0, 0usize);
    let (mut msd, mut lags) = (0.0, 0usize);
    let mut origin: Option<Vec<[f64; 2]>> = None;
    for step in 0..=steps {
        if step % sample_every == 0 {
            energy += sim.energy() / n;
            shape += sim.shape_indices().iter().sum::<f64>() / n;
            samples += 1;
        }
        if step % lag == 0 {
            let now = sim.unwrapped_positions();
            if let Some(origin) = &origin {
                msd += origin
                    .iter()
                    .zip(&now)
                    .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
                    .sum::<f64>()
                    / n;
                lags += 1;
            }
            origin = Some(now);
        }
        if step < steps {
            sim.step().map_err(|e| e.to_string())?;
        }
    }
    Ok(Observables {
        energy: energy / samples as f64,
        shape: shape / samples as f64,
        msd: msd / lags.max(1) as f64,
    })
}

/// The reference and every (integrator, dt) of one start, all on its path.
fn one_start(
    n: usize,
    model: &VoronoiModel,
    seed: u64,
    t_measure: f64,
) -> (Observables, Vec<Result<Observables, String>>) {
    let (start, periodic_box) = melted_start(n, model, seed);
    let run = |integrator, dt: f64| {
        let refinement = (dt / REFERENCE_DT).round() as u32;
        measure(
            &start,
            periodic_box,
            model,
            dynamics(integrator, dt, seed),
            refinement,
            t_measure,
        )
    };
    let reference = run(Integrator::LeimkuhlerMatthews, REFERENCE_DT).expect("reference run");
    let coarse = INTEGRATORS
        .iter()
        .flat_map(|&(_, integrator)| TIME_STEPS.iter().map(move |&dt| (integrator, dt)))
        .map(|(integrator, dt)| run(integrator, dt))
        .collect();
    (reference, coarse)
}

fn mean_and_error(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Wall seconds per unit of simulated time of an ordinary (uncoupled) run,
/// the best of three (the machine is shared).
fn seconds_per_tau(n: usize, model: &VoronoiModel, integrator: Integrator, dt: f64) -> f64 {
    let (start, periodic_box) = melted_start(n, model, 0);
    let t_timed = 10.0;
    (0..3)
        .map(|_| {
            let clock = Instant::now();
            let timed = measure(
                &start,
                periodic_box,
                model,
                dynamics(integrator, dt, 0),
                1,
                t_timed,
            );
            let seconds = clock.elapsed().as_secs_f64();
            timed.map(|_| seconds / t_timed).unwrap_or(f64::NAN)
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(256);
    let starts: u64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(16);
    let t_measure: f64 = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(100.0);
    let model = VoronoiModel::monodisperse(n, P0, 1.0, 1.0, 1.0).unwrap();
    let clock = Instant::now();
    let per_start: Vec<_> = (0..starts)
        .into_par_iter()
        .map(|seed| one_start(n, &model, seed, t_measure))
        .collect();
    let study_seconds = clock.elapsed().as_secs_f64();

    let pick = |o: &Observables, k: usize| [o.energy, o.shape, o.msd][k];
    let reference: Vec<[f64; 3]> = per_start
        .iter()
        .map(|(r, _)| [0, 1, 2].map(|k| pick(r, k)))
        .collect();
    let reference_mean: [(f64, f64); 3] =
        [0, 1, 2].map(|k| mean_and_error(&reference.iter().map(|r| r[k]).collect::<Vec<_>>()));
    println!(
        "N = {n}, p0 = {P0}, T = {TEMPERATURE}, ka = kp = 1; {starts} starts x {t_measure} tau \
         per point, coupled to the reference path; {study_seconds:.0} s on {} threads",
        rayon::current_num_threads()
    );
    println!(
        "reference (LM, dt = {REFERENCE_DT}): <E>/N = {:.6} +- {:.6}, <q> = {:.5} +- {:.5}, \
         MSD(10) = {:.5} +- {:.5}",
        reference_mean[0].0,
        reference_mean[0].1,
        reference_mean[1].0,
        reference_mean[1].1,
        reference_mean[2].0,
        reference_mean[2].1
    );
    println!();
    println!(
        "| integrator | dt | <E>/N rel. error | <q> rel. error | MSD(10) rel. error | \
         uncoupled sigma of <E>/N, MSD | wall s per tau |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let mut column = 0;
    for (name, integrator) in INTEGRATORS {
        for dt in TIME_STEPS {
            let results: Result<Vec<Observables>, String> =
                per_start.iter().map(|(_, c)| c[column].clone()).collect();
            column += 1;
            let wall = seconds_per_tau(n, &model, integrator, dt);
            let results = match results {
                Ok(r) => r,
                Err(e) => {
                    println!("| {name} | {dt} | failed: {e} | | | | {wall:.4} |");
                    continue;
                }
            };
            let paired = |k: usize| {
                let differences: Vec<f64> = results
                    .iter()
                    .zip(&reference)
                    .map(|(o, r)| (pick(o, k) - r[k]) / reference_mean[k].0)
                    .collect();
                let (error, sigma) = mean_and_error(&differences);
                format!("{:+.3}% (+- {:.3}%)", 100.0 * error, 100.0 * sigma)
            };
            // What the same runs would resolve without the shared path: the
            // combined standard error of two independent means.
            let uncoupled = |k: usize| {
                let (_, sigma) =
                    mean_and_error(&results.iter().map(|o| pick(o, k)).collect::<Vec<_>>());
                100.0 * sigma.hypot(reference_mean[k].1) / reference_mean[k].0
            };
            println!(
                "| {name} | {dt} | {} | {} | {} | {:.2}%, {:.2}% | {wall:.4} |",
                paired(0),
                paired(1),
                paired(2),
                uncoupled(0),
                uncoupled(2)
            );
        }
    }
}
