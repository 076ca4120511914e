//! The linear SVM on softness-sized training data: 8000 samples x 34
//! features, two overlapping Gaussian classes (about 80% accuracy) with
//! correlated features on different scales. `fit`: standardise + dual
//! coordinate descent at C = 1 (default options); `fit+cv10`: that plus
//! 10-fold stratified cross-validation (folds in parallel).
//!
//! `cargo bench --bench svm_benchmark` (compare with
//! `benches/svm_reference.py`, which times scikit-learn on the same task).

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use criterion::{criterion_group, criterion_main, Criterion};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::time::Duration;
use vmsoft_analysis::svm::{cross_validate, LinearSvm, Standardizer, SvmOptions};

const N: usize = 8000;
const D: usize = 34;

fn normal(rng: &mut StdRng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Balanced classes; features an AR(1) chain (correlation 0.6^|j-k|) plus a
/// common factor, class means shifted along `cos(0.7 j + 0.3)`, each raw
/// feature scaled by `10^u`, `u` in [-2, 2], and offset.
fn softness_like(seed: u64) -> (Vec<f64>, Vec<bool>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let scale: Vec<f64> = (0..D)
        .map(|_| 10f64.powf(rng.random_range(-2.0..2.0)))
        .collect();
    let offset: Vec<f64> = (0..D).map(|_| rng.random_range(-5.0..5.0)).collect();
    let rho: f64 = 0.6;
    let mut x = Vec::with_capacity(N * D);
    let mut y = Vec::with_capacity(N);
    for i in 0..N {
        let label = i % 2 == 0;
        let side = if label { 0.5 } else { -0.5 };
        let common = 0.3f64.sqrt() * normal(&mut rng);
        let mut chain = normal(&mut rng);
        for j in 0..D {
            if j > 0 {
                chain = rho * chain + (1.0 - rho * rho).sqrt() * normal(&mut rng);
            }
            let mean = side * 0.45 * (0.7 * j as f64 + 0.3).cos();
            x.push((chain + common + mean) * scale[j] + offset[j]);
        }
        y.push(label);
    }
    (x, y)
}

fn svm(c: &mut Criterion) {
    let (x, y) = softness_like(1);
    let options = SvmOptions::default();
    let fit = |x: &[f64]| {
        let scaler = Standardizer::fit(x, D).unwrap();
        let z = scaler.transform(x);
        LinearSvm::fit(&z, D, &y, &options).unwrap()
    };
    {
        let model = fit(&x);
        let z = Standardizer::fit(&x, D).unwrap().transform(&x);
        let correct = model
            .predict(&z)
            .iter()
            .zip(&y)
            .filter(|(p, l)| p == l)
            .count();
        eprintln!(
            "svm_benchmark data: training accuracy {:.3}, {} passes, converged {}",
            correct as f64 / N as f64,
            model.iterations,
            model.converged
        );
    }
    let mut group = c.benchmark_group("svm_8000x34");
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(5));
    group.bench_function("fit", |b| b.iter(|| fit(black_box(&x))));
    group.bench_function("fit+cv10", |b| {
        b.iter(|| {
            let model = fit(black_box(&x));
            let cv = cross_validate(&x, D, &y, &options, 10, 0).unwrap();
            (model, cv)
        })
    });
    group.finish();
}

criterion_group!(benches, svm);
criterion_main!(benches);
