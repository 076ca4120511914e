//! The 34 structure features of random configurations at unit density:
//! radial functions alone, Voronoi features alone, all features of a given
//! tessellation, and all features including the tessellation.
//!
//! `cargo bench --bench features_benchmark` (all cores; below 4096 cells the
//! features run on one thread anyway), or
//! `RAYON_NUM_THREADS=1 cargo bench --bench features_benchmark` for one core.

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use std::time::Duration;
use vmsoft_analysis::features::{features, features_of_points, radial_features, voronoi_features};
use vmsoft_geometry::{PeriodicBox, Tessellation};

fn random_points(n: usize, l: f64, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
        .collect()
}

fn bench_features(c: &mut Criterion) {
    let mut group = c.benchmark_group("features");
    group.sample_size(20);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
    for &n in &[1024usize, 16_384] {
        let l = (n as f64).sqrt();
        let b = PeriodicBox::square(l).unwrap();
        let points = random_points(n, l, 1);
        let t = Tessellation::new(&points, b).unwrap();
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("radial", n), &n, |bench, _| {
            bench.iter(|| radial_features(&points, &b).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("voronoi", n), &n, |bench, _| {
            bench.iter(|| voronoi_features(&t))
        });
        group.bench_with_input(BenchmarkId::new("all", n), &n, |bench, _| {
            bench.iter(|| features(&t))
        });
        group.bench_with_input(
            BenchmarkId::new("all_with_tessellation", n),
            &n,
            |bench, _| bench.iter(|| features_of_points(&points, &b).unwrap()),
        );
    }
    group.finish();
}

criterion_group!(benches, bench_features);
criterion_main!(benches);
