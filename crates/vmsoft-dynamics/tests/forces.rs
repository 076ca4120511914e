//! Analytic forces against finite differences, symmetry and exact cases.

use rand::{Rng, SeedableRng};
use vmsoft_dynamics::{ForceWorkspace, VoronoiModel, HEXAGON_SHAPE_INDEX};
use vmsoft_geometry::{PeriodicBox, PeriodicTriangulation, Tessellation};

fn energy(model: &VoronoiModel, p: &[[f64; 2]], b: PeriodicBox) -> f64 {
    let t = Tessellation::new(p, b).unwrap();
    model.energy_of(t.areas(), t.perimeters())
}

fn forces(model: &VoronoiModel, p: &[[f64; 2]], b: PeriodicBox) -> (f64, Vec<[f64; 2]>) {
    let mut tri = PeriodicTriangulation::new(p, b).unwrap();
    let mut ws = ForceWorkspace::default();
    let mut f = vec![[0.0; 2]; p.len()];
    let e = model.compute(&mut tri, &mut ws, &mut f).unwrap();
    (e, f)
}

/// `-dE/dr_i` along `axis` by central differences with step 1e-6.
fn numeric_force(
    model: &VoronoiModel,
    p: &[[f64; 2]],
    b: PeriodicBox,
    i: usize,
    axis: usize,
) -> f64 {
    let h = 1e-6;
    let (mut plus, mut minus) = (p.to_vec(), p.to_vec());
    plus[i][axis] += h;
    minus[i][axis] -= h;
    -(energy(model, &plus, b) - energy(model, &minus, b)) / (2.0 * h)
}

fn random_points(n: usize, b: &PeriodicBox, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * b.lx(), rng.random::<f64>() * b.ly()])
        .collect()
}

/// Central differences of E on a sample of coordinates, compared with -F.
fn check_finite_differences(n: usize, p0: f64, seed: u64, samples: usize) {
    let l = (n as f64).sqrt();
    let b = PeriodicBox::square(l).unwrap();
    let p = random_points(n, &b, seed);
    let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
    let (e, f) = forces(&model, &p, b);
    assert!((e - energy(&model, &p, b)).abs() < 1e-9 * e.abs().max(1.0));
    let fmax = f.iter().map(|v| v[0].hypot(v[1])).fold(0.0f64, f64::max);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed + 1000);
    let mut worst = 0.0f64;
    for _ in 0..samples {
        let i = rng.random_range(0..n);
        for axis in 0..2 {
            let numeric = numeric_force(&model, &p, b, i, axis);
            let error = (numeric - f[i][axis]).abs() / fmax.max(1e-3);
            worst = worst.max(error);
        }
    }
    assert!(
        worst < 1e-6,
        "N={n} p0={p0} seed={seed}: worst relative error {worst:e}"
    );
}

#[test]
fn forces_match_finite_differences() {
    for (n, p0, seed) in [
        (16, 3.4, 1),
        (64, 3.75, 2),
        (256, 3.9, 3),
        (1024, 4.2, 4),
        (100, 3.6, 5),
        (500, 3.81, 6),
    ] {
        check_finite_differences(n, p0, seed, 24);
    }
}

#[test]
fn forces_sum_to_zero_and_are_translation_invariant() {
    let n = 400;
    let b = PeriodicBox::square(20.0).unwrap();
    let p = random_points(n, &b, 11);
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let (e, f) = forces(&model, &p, b);
    let sum = f.iter().fold([0.0, 0.0], |s, v| [s[0] + v[0], s[1] + v[1]]);
    assert!(sum[0].abs() < 1e-10 && sum[1].abs() < 1e-10, "{sum:?}");
    let shifted: Vec<[f64; 2]> = p.iter().map(|q| [q[0] + 7.25, q[1] - 3.5]).collect();
    let (e2, f2) = forces(&model, &shifted, b);
    assert!((e - e2).abs() < 1e-9 * e);
    for (a, c) in f.iter().zip(&f2) {
        assert!((a[0] - c[0]).abs() < 1e-9 && (a[1] - c[1]).abs() < 1e-9);
    }
}

#[test]
fn bidisperse_forces_match_finite_differences() {
    let n = 128;
    let b = PeriodicBox::square((n as f64 * 1.2).sqrt()).unwrap();
    let p = random_points(n, &b, 21);
    let a0: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 1.4 }).collect();
    let p0: Vec<f64> = a0.iter().map(|a| 3.8 * a.sqrt()).collect();
    let model = VoronoiModel::new(1.0, 0.7, a0, p0).unwrap();
    let (_, f) = forces(&model, &p, b);
    for i in [0usize, 1, 17, 64] {
        for axis in 0..2 {
            let numeric = numeric_force(&model, &p, b, i, axis);
            assert!((numeric - f[i][axis]).abs() < 1e-6 * (1.0 + numeric.abs()));
        }
    }
}

#[test]
fn square_lattice_forces_vanish_and_are_finite() {
    let m = 8;
    let p: Vec<[f64; 2]> = (0..m * m)
        .map(|k| [(k / m) as f64 + 0.5, (k % m) as f64 + 0.5])
        .collect();
    let b = PeriodicBox::square(m as f64).unwrap();
    let model = VoronoiModel::monodisperse(m * m, 3.7, 1.0, 1.0, 1.0).unwrap();
    let (e, f) = forces(&model, &p, b);
    let expected = (m * m) as f64 * 0.5 * (4.0f64 - 3.7).powi(2);
    assert!((e - expected).abs() < 1e-10 * expected);
    for v in &f {
        assert!(v[0].is_finite() && v[1].is_finite());
        assert!(v[0].abs() < 1e-10 && v[1].abs() < 1e-10, "{v:?}");
    }
}

#[test]
fn hexagonal_tiling_is_force_free_with_exact_energy() {
    // Triangular lattice whose Voronoi cells are regular hexagons of unit area.
    let (cols, rows) = (8usize, 8usize);
    let spacing = (2.0 / 3f64.sqrt()).sqrt();
    let dy = spacing * 3f64.sqrt() / 2.0;
    let mut p = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            p.push([(c as f64 + 0.5 * (r % 2) as f64) * spacing, r as f64 * dy]);
        }
    }
    let b = PeriodicBox::new(cols as f64 * spacing, rows as f64 * dy).unwrap();
    let n = p.len();
    for p0 in [3.5, 3.72, 3.9] {
        let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
        let (e, f) = forces(&model, &p, b);
        let per_cell = 0.5 * (HEXAGON_SHAPE_INDEX - p0).powi(2);
        assert!(
            (e / n as f64 - per_cell).abs() < 1e-10,
            "{} vs {per_cell}",
            e / n as f64
        );
        assert!(f.iter().all(|v| v[0].abs() < 1e-10 && v[1].abs() < 1e-10));
    }
}

#[test]
fn hexagon_shape_index_constant() {
    assert!((HEXAGON_SHAPE_INDEX - (8.0 * 3f64.sqrt()).sqrt()).abs() < 1e-15);
}

#[test]
fn forces_are_bit_identical_for_any_thread_count() {
    let n = 6000;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let p = random_points(n, &b, 31);
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| forces(&model, &p, b))
    };
    let (e1, f1) = run(1);
    let (e2, f2) = run(2);
    let (e3, f3) = run(3);
    assert_eq!(e1.to_bits(), e2.to_bits());
    assert_eq!(e1.to_bits(), e3.to_bits());
    for i in 0..n {
        for a in 0..2 {
            assert_eq!(f1[i][a].to_bits(), f2[i][a].to_bits());
            assert_eq!(f1[i][a].to_bits(), f3[i][a].to_bits());
        }
    }
}

#[test]
fn evaluating_again_without_a_move_gives_the_same_bits() {
    // The force passes write over the fan slots' Voronoi vertices; a second
    // evaluation at the same positions must form them again first.
    let b = PeriodicBox::new(20.0, 15.0).unwrap();
    let p = random_points(300, &b, 41);
    let model = VoronoiModel::monodisperse(p.len(), 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut tri = PeriodicTriangulation::new(&p, b).unwrap();
    let mut ws = ForceWorkspace::default();
    let bits = |f: &[[f64; 2]]| f.iter().map(|v| v.map(f64::to_bits)).collect::<Vec<_>>();
    let mut first = vec![[0.0; 2]; p.len()];
    let e1 = model.compute(&mut tri, &mut ws, &mut first).unwrap();
    assert!(tri.fan_vertices().is_none());
    let mut second = vec![[0.0; 2]; p.len()];
    let e2 = model.compute(&mut tri, &mut ws, &mut second).unwrap();
    assert_eq!(e1.to_bits(), e2.to_bits());
    assert_eq!(bits(&first), bits(&second));
    let (e_fresh, fresh) = forces(&model, &p, b);
    assert_eq!(e1.to_bits(), e_fresh.to_bits());
    assert_eq!(bits(&first), bits(&fresh));
}
