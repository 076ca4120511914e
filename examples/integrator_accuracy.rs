//! Speed against error of the thermal integrators (docs/benchmarks.md,
//! section 3).
//!
//! For Euler-Maruyama and Leimkuhler-Matthews at several time steps, measures
//! <E>/N, the mean shape index <q> and the MSD at t = 10 against a
//! dt = 0.001 Leimkuhler-Matthews reference, and the wall time per unit of
//! simulated time. Each start is a hexagonal lattice melted into the
//! equilibrium fluid first ([`MELT_TIME`]). Every run of one start shares
//! the reference's Brownian path ([`Simulation::set_noise_refinement`]), so
//! the per-start difference to the reference carries the time-step error
//! with little of the trajectory's own variance; errors are the mean over
//! starts of these paired differences with their standard error. Two controls show where the
//! resolution comes from: the same starts with their own noise (paired by
//! start only), and fully independent runs (the combined standard error of
//! two means). Starts run in parallel, one per thread; the wall times come
//! from separate uncoupled single-threaded runs.
//! Run with
//! `cargo run --release --example integrator_accuracy -- [N] [STARTS] [T_MEASURE]`.

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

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

/// How long each start is melted from the hexagonal lattice, and at what
/// step (Leimkuhler-Matthews). The lattice is slow to forget at this state
/// point. Over 16 starts (LM at dt = 0.01, the 100 tau after each melt time)
/// <E>/N is 0.002924 after 20 tau, 0.003062 after 100, 0.003207 after 300
/// and 0.003234 +- 0.000015 after 1000; from 1000 to 6000 tau it stays at
/// 0.003240 +- 0.000002 with no resolved drift, and starts from FIRE-relaxed
/// random points settle at the same value (0.003236 +- 0.000003): an
/// equilibrium fluid, in which a cell takes some 500 tau to move one cell
/// diameter, so the lattice needs several hundred tau to melt. A 20-tau
/// melt measured an ageing state 10% below it. The deficit, 11% at 50 tau,
/// 3.8% at 200 and 0.9% at 450, extrapolates to below 0.1% after 1000 tau
/// (measured: 0.2% +- 0.5%). The melt's dt = 0.01 is accurate enough, since
/// every run of a start begins from the same melted state, and takes a
/// tenth of the steps of a melt at the reference's dt.
const MELT_TIME: f64 = 1000.0;
const MELT_DT: f64 = 0.01;

/// A hexagonal lattice of `n` unit-area cells, melted for [`MELT_TIME`].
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
    let melt = dynamics(Integrator::LeimkuhlerMatthews, MELT_DT, 1000 + seed);
    let mut sim = Simulation::new(&lattice, periodic_box, model, melt).unwrap();
    sim.set_t1_logging(false);
    sim.advance((MELT_TIME / MELT_DT).round() as u64).unwrap();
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

/// Runs of one start: the reference, every (integrator, dt) on the
/// reference's path, and (the control) every (integrator, dt) with its own
/// noise.
struct StartRuns {
    reference: Observables,
    coupled: Vec<Result<Observables, String>>,
    own_noise: Vec<Result<Observables, String>>,
}

/// Seed offset of the control runs, whose noise is independent of the reference's.
const CONTROL_SEED: u64 = 1 << 32;

fn one_start(n: usize, model: &VoronoiModel, seed: u64, t_measure: f64) -> StartRuns {
    let (start, periodic_box) = melted_start(n, model, seed);
    let run = |integrator, dt: f64, coupled: bool| {
        let steps_per_dt = dt / REFERENCE_DT;
        assert!(
            (steps_per_dt - steps_per_dt.round()).abs() < 1e-9,
            "dt = {dt} is not a multiple of the reference's {REFERENCE_DT}"
        );
        let (run_seed, refinement) = if coupled {
            (seed, steps_per_dt.round() as u32)
        } else {
            (seed + CONTROL_SEED, 1)
        };
        measure(
            &start,
            periodic_box,
            model,
            dynamics(integrator, dt, run_seed),
            refinement,
            t_measure,
        )
    };
    let reference = run(Integrator::LeimkuhlerMatthews, REFERENCE_DT, true).expect("reference run");
    let all = |coupled: bool| {
        INTEGRATORS
            .iter()
            .flat_map(|&(_, integrator)| TIME_STEPS.iter().map(move |&dt| (integrator, dt)))
            .map(|(integrator, dt)| run(integrator, dt, coupled))
            .collect()
    };
    StartRuns {
        reference,
        coupled: all(true),
        own_noise: all(false),
    }
}

fn mean_and_error(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Wall seconds per unit of simulated time of an ordinary (uncoupled) run
/// from `start`, the best of three (the machine is shared).
fn seconds_per_tau(
    start: &[[f64; 2]],
    periodic_box: PeriodicBox,
    model: &VoronoiModel,
    integrator: Integrator,
    dt: f64,
) -> f64 {
    let t_timed = 10.0;
    let best = (0..3)
        .map(|_| {
            let clock = Instant::now();
            let timed = measure(
                start,
                periodic_box,
                model,
                dynamics(integrator, dt, 0),
                1,
                t_timed,
            );
            let seconds = clock.elapsed().as_secs_f64();
            timed.map(|_| seconds / t_timed).unwrap_or(f64::NAN)
        })
        .fold(f64::INFINITY, f64::min);
    // A failed run times as NaN (which `min` skips), so all three failing
    // leaves infinity.
    if best.is_finite() {
        best
    } else {
        f64::NAN
    }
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
    // One melted start serves every timing run (the melt is not timed).
    let (timing_start, timing_box) = melted_start(n, &model, 0);

    let pick = |o: &Observables, k: usize| [o.energy, o.shape, o.msd][k];
    let reference: Vec<[f64; 3]> = per_start
        .iter()
        .map(|runs| [0, 1, 2].map(|k| pick(&runs.reference, k)))
        .collect();
    let reference_mean: [(f64, f64); 3] =
        [0, 1, 2].map(|k| mean_and_error(&reference.iter().map(|r| r[k]).collect::<Vec<_>>()));
    println!(
        "N = {n}, p0 = {P0}, T = {TEMPERATURE}, ka = kp = 1; {starts} starts x {t_measure} tau \
         per point, coupled to the reference path; each start a lattice melted for {MELT_TIME} tau \
         (LM, dt = {MELT_DT}); {study_seconds:.0} s on {} threads",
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
         sigma of <E>/N, MSD: same start, own noise | independent runs | wall s per tau |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut column = 0;
    for (name, integrator) in INTEGRATORS {
        for dt in TIME_STEPS {
            let collect = |runs: fn(&StartRuns) -> &Vec<Result<Observables, String>>| {
                per_start
                    .iter()
                    .map(|start| runs(start)[column].clone())
                    .collect::<Result<Vec<Observables>, String>>()
            };
            let (results, control) = (collect(|r| &r.coupled), collect(|r| &r.own_noise));
            column += 1;
            let wall = seconds_per_tau(&timing_start, timing_box, &model, integrator, dt);
            let (results, control) = match (results, control) {
                (Ok(r), Ok(c)) => (r, c),
                (Err(e), _) | (_, Err(e)) => {
                    println!("| {name} | {dt} | failed: {e} | | | | | {wall:.4} |");
                    continue;
                }
            };
            // Mean and standard error over starts of the difference to the
            // reference of the same start, relative to the reference mean.
            let paired = |runs: &[Observables], k: usize| {
                let differences: Vec<f64> = runs
                    .iter()
                    .zip(&reference)
                    .map(|(o, r)| (pick(o, k) - r[k]) / reference_mean[k].0)
                    .collect();
                mean_and_error(&differences)
            };
            let coupled = |k: usize| {
                let (error, sigma) = paired(&results, k);
                format!("{:+.3}% (+- {:.3}%)", 100.0 * error, 100.0 * sigma)
            };
            let own_noise = |k: usize| 100.0 * paired(&control, k).1;
            // What independent runs (other starts, other noise) would
            // resolve: the combined standard error of two means.
            let uncoupled = |k: usize| {
                let (_, sigma) =
                    mean_and_error(&results.iter().map(|o| pick(o, k)).collect::<Vec<_>>());
                100.0 * sigma.hypot(reference_mean[k].1) / reference_mean[k].0
            };
            println!(
                "| {name} | {dt} | {} | {} | {} | {:.2}%, {:.2}% | {:.2}%, {:.2}% | {wall:.4} |",
                coupled(0),
                coupled(1),
                coupled(2),
                own_noise(0),
                own_noise(2),
                uncoupled(0),
                uncoupled(2)
            );
        }
    }
}
