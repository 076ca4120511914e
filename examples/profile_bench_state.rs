//! Counters of the dynamics benchmark's update (flips, repairs, rebuilds per call).

#![allow(missing_docs)]

use rand::{Rng, SeedableRng};
use vmsoft::dynamics::{ForceWorkspace, VoronoiModel};
use vmsoft::geometry::{hilbert_order, PeriodicBox, PeriodicTriangulation};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(65536);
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
        let d: Vec<[f64; 2]> = forces.iter().map(|f| [0.05 * f[0], 0.05 * f[1]]).collect();
        tri.displace(&d, None).unwrap();
    }
    println!("after relaxation: {:?}", tri.counters());
    let a = 0.005 * 3f64.sqrt();
    let disp: Vec<[f64; 2]> = (0..n)
        .map(|_| {
            [
                a * (2.0 * rng.random::<f64>() - 1.0),
                a * (2.0 * rng.random::<f64>() - 1.0),
            ]
        })
        .collect();
    let back: Vec<[f64; 2]> = disp.iter().map(|d| [-d[0], -d[1]]).collect();
    for i in 0..4 {
        let r = tri
            .displace(if i % 2 == 0 { &disp } else { &back }, None)
            .unwrap();
        println!("{r:?}");
    }
    let t0 = std::time::Instant::now();
    for i in 0..100 {
        tri.displace(if i % 2 == 0 { &disp } else { &back }, None)
            .unwrap();
    }
    let t1 = t0.elapsed().as_secs_f64() / 100.0;
    let t0 = std::time::Instant::now();
    for _ in 0..100 {
        model.compute(&tri, &mut ws, &mut forces).unwrap();
    }
    let t2 = t0.elapsed().as_secs_f64() / 100.0;
    println!(
        "displace {:.1} ns/cell, forces {:.1} ns/cell",
        t1 / n as f64 * 1e9,
        t2 / n as f64 * 1e9
    );
}
