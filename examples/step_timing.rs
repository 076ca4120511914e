//! Quick A/B timing of one time step's geometry and mechanics on the
//! dynamics benchmark's thermal state (`benches/support/thermal_state.rs`):
//! best of several repeats, in ns per cell. Not a benchmark (criterion's are
//! under benches/); a profiling and comparison aid.
//!
//! `cargo run --release --example step_timing -- N [iterations] [part]`,
//! part = all (default) | step | forces: run only that part and exit (for
//! profilers).

#![allow(missing_docs)]

use std::time::{Duration, Instant};

#[path = "../benches/support/thermal_state.rs"]
mod thermal_state;
use thermal_state::ThermalState;

fn main() {
    // On a worker of the pool, as `Simulation::advance` steps.
    vmsoft::geometry::on_pool_worker(run);
}

fn run() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse().unwrap()).unwrap_or(1024);
    let iterations: usize = args
        .next()
        .map(|s| s.parse().unwrap())
        .unwrap_or((4_000_000 / n).max(3));
    let part = args.next().unwrap_or_else(|| "all".into());
    let mut state = ThermalState::new(n);
    // Energy and forces at a fixed configuration. The force passes write
    // over the fan slots' Voronoi vertices, which a step's update forms
    // again; here they are formed again before each evaluation, untimed.
    let forces_only = |state: &mut ThermalState| {
        let ThermalState {
            tri,
            model,
            ws,
            forces,
            ..
        } = state;
        tri.restore_fan_vertices();
        let t0 = Instant::now();
        model.compute(tri, ws, forces).unwrap();
        t0.elapsed()
    };
    if part != "all" {
        for _ in 0..iterations {
            if part == "forces" {
                forces_only(&mut state);
            } else {
                state.step();
            }
        }
        return;
    }
    let per_cell = |seconds: f64| seconds / (iterations * n) as f64 * 1e9;
    let best = |f: &mut dyn FnMut() -> Duration| {
        (0..7)
            .map(|_| f().as_secs_f64())
            .fold(f64::INFINITY, f64::min)
    };
    let flips_before = state.flips;
    let whole = best(&mut || {
        let t0 = Instant::now();
        for _ in 0..iterations {
            state.step();
        }
        t0.elapsed()
    });
    let flip_rate = (state.flips - flips_before) as f64 / (7 * iterations) as f64;
    let forces = best(&mut || (0..iterations).map(|_| forces_only(&mut state)).sum());
    println!(
        "N={n} threads={}: update+forces {:.1} ns/cell, forces {:.1}, update {:.1} \
         (best of 7 x {iterations}); flips per step {flip_rate:.2}",
        rayon::current_num_threads(),
        per_cell(whole),
        per_cell(forces),
        per_cell(whole - forces),
    );
}
