//! One time step's geometry and mechanics at a realistic state: a relaxed
//! random tissue (p0 = 3.75, cells in Hilbert order as `Simulation` stores
//! them) moved by overdamped dynamics at T = 2e-3, dt = 0.01. Each iteration
//! computes energy and forces, forms `F dt + noise` (noise of rms
//! `sqrt(2 T dt)` per coordinate from pre-drawn fields used in turn, so drawing
//! it is not timed) and updates the triangulation. "forces_only" is energy +
//! forces on a fixed triangulation (the force passes write over the fan
//! slots' Voronoi vertices, which are formed again before each evaluation,
//! untimed, as a step's update forms them). Each batch of iterations runs on a worker
//! of rayon's pool, as `Simulation::advance` steps.
//!
//! `cargo bench --bench dynamics_benchmark`

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::time::{Duration, Instant};
use vmsoft::geometry::kernel::on_pool_worker;

#[path = "support/thermal_state.rs"]
mod thermal_state;
use thermal_state::ThermalState;

fn thermal_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step_geometry_forces");
    group.sample_size(20);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    for &n in &[1024usize, 16_384, 65_536, 1_048_576] {
        let mut state = ThermalState::new(n);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(BenchmarkId::new("thermal_step", n), |bench| {
            bench.iter_custom(|iterations| {
                on_pool_worker(|| {
                    let started = Instant::now();
                    for _ in 0..iterations {
                        std::hint::black_box(state.step());
                    }
                    started.elapsed()
                })
            })
        });
        let ThermalState {
            tri,
            model,
            ws,
            forces,
            ..
        } = &mut state;
        group.bench_function(BenchmarkId::new("forces_only", n), |bench| {
            bench.iter_custom(|iterations| {
                on_pool_worker(|| {
                    let mut spent = Duration::ZERO;
                    for _ in 0..iterations {
                        tri.restore_fan_vertices();
                        let started = Instant::now();
                        std::hint::black_box(model.compute(tri, ws, forces).unwrap());
                        spent += started.elapsed();
                    }
                    spent
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, thermal_step);
criterion_main!(benches);
