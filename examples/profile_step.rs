//! Profiling driver: repeated displace + forces at a given N (not a benchmark).

#![allow(missing_docs)]

use rand::{Rng, SeedableRng};
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{PeriodicBox, PeriodicTriangulation};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1024);
    let steps: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2000);
    let l = (n as f64).sqrt();
    let b = PeriodicBox::square(l).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random::<f64>() * l, rng.random::<f64>() * l])
        .collect();
    let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
    let mut ws = ForceWorkspace::default();
    let mut forces = vec![[0.0; 2]; n];
    let mut d = vec![[0.0; 2]; n];
    let t0 = std::time::Instant::now();
    let mut flips = 0;
    for _ in 0..steps {
        model.compute(&tri, &mut ws, &mut forces).unwrap();
        for i in 0..n {
            d[i] = [
                0.01 * forces[i][0] + 0.005 * (rng.random::<f64>() - 0.5) * 3.46,
                0.01 * forces[i][1] + 0.005 * (rng.random::<f64>() - 0.5) * 3.46,
            ];
        }
        flips += tri.displace(&d, None).unwrap().flips;
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "N={n} steps={steps}: {:.1} ns per cell-step, flips/step {:.2}, counters {:?}",
        dt / (n * steps) as f64 * 1e9,
        flips as f64 / steps as f64,
        tri.counters()
    );
}
