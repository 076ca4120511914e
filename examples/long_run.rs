//! Hard cases for the report: a long run (default 1e7 steps at N = 64) that
//! tracks the drift of the summed cell area, and a large system (default
//! N = 2^20) built and stepped a few times with its peak memory.
//!
//! `cargo run --release --example long_run -- long [STEPS]`
//! `cargo run --release --example long_run -- large [N] [STEPS]`

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use std::time::Instant;

use vmsoft::dynamics::{Dynamics, Integrator, Motion, Simulation, VoronoiModel};
use vmsoft::geometry::PeriodicBox;

fn peak_memory_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn hexagonal(n_side: usize) -> (Vec<[f64; 2]>, PeriodicBox) {
    let a = (2.0 / 3f64.sqrt()).sqrt();
    let dy = a * 3f64.sqrt() / 2.0;
    let pts = (0..n_side * n_side)
        .map(|k| {
            let (r, c) = (k / n_side, k % n_side);
            [
                (c as f64 + 0.5 * (r % 2) as f64 + 0.25) * a,
                (r as f64 + 0.5) * dy,
            ]
        })
        .collect();
    (
        pts,
        PeriodicBox::new(n_side as f64 * a, n_side as f64 * dy).unwrap(),
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("long");
    let d = |t: f64| Dynamics {
        motion: Motion::Thermal {
            temperature: t,
            integrator: Integrator::EulerMaruyama,
        },
        mu: 1.0,
        dt: 0.01,
        seed: 5,
    };
    if mode == "large" {
        let n: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1 << 20);
        let steps: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(5);
        let side = (n as f64).sqrt() as usize;
        let (pts, b) = hexagonal(side);
        let n = pts.len();
        let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
        let clock = Instant::now();
        let mut sim = Simulation::new(&pts, b, &model, d(0.002)).unwrap();
        let build = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        for _ in 0..steps {
            sim.step().unwrap();
        }
        let per = clock.elapsed().as_secs_f64() / steps as f64;
        println!(
            "N = {n}: build {build:.2} s, {per:.3} s per step ({:.0} ns per cell-step), flips {}, peak memory {:.0} MiB ({:.0} bytes per cell)",
            per / n as f64 * 1e9,
            sim.topology_counters().flips,
            peak_memory_mib(),
            peak_memory_mib() * 1024.0 * 1024.0 / n as f64
        );
        return;
    }
    let steps: u64 = args
        .get(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(10_000_000);
    let (pts, b) = hexagonal(8);
    let model = VoronoiModel::monodisperse(64, 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut sim = Simulation::new(&pts, b, &model, d(0.01)).unwrap();
    sim.set_t1_logging(false);
    let mut worst = 0.0f64;
    let clock = Instant::now();
    for s in 0..steps {
        sim.step().unwrap();
        if s % 10_000 == 0 {
            let total: f64 = sim.areas().iter().sum();
            worst = worst.max((total - b.area()).abs() / b.area());
        }
    }
    let c = sim.topology_counters();
    println!(
        "N = 64, {steps} steps in {:.0} s: worst relative deviation of the summed area {worst:.2e}; flips {}, sub-steps {}, rebuilds {}",
        clock.elapsed().as_secs_f64(),
        c.flips,
        c.substeps,
        c.rebuilds
    );
}
