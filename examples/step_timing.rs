//! Quick A/B timing of one time step's geometry and mechanics on a realistic
//! state: a relaxed random tissue (p0 = 3.75, Hilbert order) moved by
//! overdamped dynamics at T = 2e-3, dt = 0.01 (displacement `F dt` plus
//! Gaussian noise of rms `sqrt(2 T dt)` per coordinate, from pre-drawn fields
//! used in turn so drawing them is not timed). Best of several repeats, in ns
//! per cell. Not a benchmark (criterion's are under benches/); a profiling and
//! comparison aid.
//!
//! `cargo run --release --example step_timing -- N [iterations] [part]`,
//! part = all (default) | step | forces: run only that part and exit (for
//! profilers).

#![allow(missing_docs)]

use rand::{Rng, SeedableRng};
use std::time::Instant;
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, PeriodicBox, PeriodicTriangulation};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse().unwrap()).unwrap_or(1024);
    let iterations: usize = args
        .next()
        .map(|s| s.parse().unwrap())
        .unwrap_or((4_000_000 / n).max(3));
    let part = args.next().unwrap_or_else(|| "all".into());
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
    let (temperature, dt): (f64, f64) = (2e-3, 0.01);
    let amplitude = (2.0 * temperature * dt).sqrt();
    let fields = (4_194_304 / n).clamp(4, 64);
    let noise: Vec<Vec<[f64; 2]>> = (0..fields)
        .map(|_| {
            (0..n)
                .map(|_| {
                    // Box-Muller from the rand generator: only drawn once.
                    let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random());
                    let r = amplitude * (-2.0 * u1.ln()).sqrt();
                    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
                    [r * c, r * s]
                })
                .collect()
        })
        .collect();
    let mut displacement = vec![[0.0; 2]; n];
    let counter = std::cell::Cell::new(0usize);
    let flips = std::cell::Cell::new(0usize);
    let mut step = |tri: &mut PeriodicTriangulation, ws: &mut ForceWorkspace| {
        model.compute(tri, ws, &mut forces).unwrap();
        let xi = &noise[counter.get() % fields];
        counter.set(counter.get() + 1);
        for ((d, f), x) in displacement.iter_mut().zip(&forces).zip(xi) {
            *d = [f[0] * dt + x[0], f[1] * dt + x[1]];
        }
        flips.set(flips.get() + tri.displace(&displacement, None).unwrap().flips);
    };
    // Settle into the thermal state before timing.
    for _ in 0..200 {
        step(&mut tri, &mut ws);
    }
    if part != "all" {
        for _ in 0..iterations {
            if part == "forces" {
                model
                    .compute(&tri, &mut ws, &mut vec![[0.0; 2]; n])
                    .unwrap();
            } else {
                step(&mut tri, &mut ws);
            }
        }
        return;
    }
    let per_cell = |seconds: f64| seconds / (iterations * n) as f64 * 1e9;
    let best = |f: &mut dyn FnMut()| {
        (0..7)
            .map(|_| {
                let t0 = Instant::now();
                f();
                t0.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let (flips_before, steps_before) = (flips.get(), counter.get());
    let whole = best(&mut || {
        for _ in 0..iterations {
            step(&mut tri, &mut ws);
        }
    });
    let steps = (counter.get() - steps_before) as f64;
    let flip_rate = (flips.get() - flips_before) as f64 / steps;
    let mut out = vec![[0.0; 2]; n];
    let forces_only = best(&mut || {
        for _ in 0..iterations {
            model.compute(&tri, &mut ws, &mut out).unwrap();
        }
    });
    println!(
        "N={n} threads={}: update+forces {:.1} ns/cell, forces {:.1}, update {:.1} \
         (best of 7 x {iterations}); flips per step {flip_rate:.2}",
        rayon::current_num_threads(),
        per_cell(whole),
        per_cell(forces_only),
        per_cell(whole - forces_only),
    );
}
