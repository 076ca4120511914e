//! Full periodic triangulation + Voronoi cells from scratch, random and lattice inputs.
//!
//! `cargo bench --bench geometry_benchmark`

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use std::time::Duration;
use vmsoft::geometry::{PeriodicBox, Tessellation};

fn random_points(n: usize, l: f64, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
        .collect()
}

fn square_lattice(m: usize) -> Vec<[f64; 2]> {
    (0..m * m)
        .map(|k| [(k / m) as f64 + 0.5, (k % m) as f64 + 0.5])
        .collect()
}

fn build(c: &mut Criterion) {
    let mut group = c.benchmark_group("tessellate");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    for &n in &[1_000usize, 10_000, 100_000, 1_000_000] {
        let l = (n as f64).sqrt();
        let b = PeriodicBox::square(l).unwrap();
        let pts = random_points(n, l, 1);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("random", n), &pts, |bench, pts| {
            bench.iter(|| Tessellation::new(pts, b).unwrap())
        });
        let m = l.round() as usize;
        let lattice = square_lattice(m);
        let bl = PeriodicBox::square(m as f64).unwrap();
        group.throughput(Throughput::Elements((m * m) as u64));
        group.bench_with_input(
            BenchmarkId::new("square_lattice", m * m),
            &lattice,
            |bench, pts| bench.iter(|| Tessellation::new(pts, bl).unwrap()),
        );
    }
    group.finish();
}

criterion_group!(benches, build);
criterion_main!(benches);
