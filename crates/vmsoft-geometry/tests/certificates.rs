//! The Lawson sweep's edge certificates: skipping certified edges must change
//! nothing. Each scenario moves two copies of a triangulation by the same
//! displacements, one with certificates and one testing every edge, and
//! requires identical flips, positions and triangles after every step, a valid
//! Delaunay triangulation under the exact predicate, and (where the motion
//! leaves margin) far fewer in-circle tests.

use rand::{Rng, SeedableRng};
use vmsoft_geometry::{PeriodicBox, PeriodicTriangulation};

/// Run `steps` updates of noise with per-coordinate amplitude `noise` plus a
/// slow drift field, on both copies; return (tests with, tests without).
fn compare(points: &[[f64; 2]], b: PeriodicBox, steps: usize, noise: f64, seed: u64) -> (u64, u64) {
    let mut certified = PeriodicTriangulation::new(points, b).unwrap();
    let mut plain = certified.clone();
    plain.set_edge_certificates(false);
    let n = points.len();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let drift: Vec<[f64; 2]> = (0..n)
        .map(|_| [rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5])
        .collect();
    let mut shifts_a = vec![[0i32; 2]; n];
    let mut shifts_b = vec![[0i32; 2]; n];
    for step in 0..steps {
        let d: Vec<[f64; 2]> = (0..n)
            .map(|i| {
                [
                    noise * (2.0 * rng.random::<f64>() - 1.0) + 0.2 * noise * drift[i][0],
                    noise * (2.0 * rng.random::<f64>() - 1.0) + 0.2 * noise * drift[i][1],
                ]
            })
            .collect();
        let ra = certified.displace(&d, Some(&mut shifts_a)).unwrap();
        let rb = plain.displace(&d, Some(&mut shifts_b)).unwrap();
        assert_eq!(ra, rb, "step {step}: update reports differ");
        assert_eq!(
            certified.last_flips(),
            plain.last_flips(),
            "step {step}: flips differ"
        );
        assert_eq!(certified.positions(), plain.positions(), "step {step}");
        assert_eq!(certified.triangles(), plain.triangles(), "step {step}");
        assert_eq!(shifts_a, shifts_b, "step {step}");
        certified
            .validate()
            .unwrap_or_else(|e| panic!("step {step}: {e}"));
    }
    (certified.incircle_tests(), plain.incircle_tests())
}

fn random_points(n: usize, b: &PeriodicBox, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * b.lx(), rng.random::<f64>() * b.ly()])
        .collect()
}

#[test]
fn random_tissue_with_thermal_sized_moves() {
    let b = PeriodicBox::square(20.0).unwrap();
    let pts = random_points(400, &b, 3);
    let (with, without) = compare(&pts, b, 400, 0.008, 11);
    assert!(
        (with as f64) < 0.6 * without as f64,
        "certificates saved too little: {with} tests against {without}"
    );
}

#[test]
fn random_points_with_large_moves_and_many_flips() {
    let b = PeriodicBox::new(12.0, 9.0).unwrap();
    let pts = random_points(108, &b, 5);
    compare(&pts, b, 300, 0.15, 12);
}

#[test]
fn hexagonal_lattice_keeps_its_margin() {
    // A triangular point lattice: every edge has margin pi/3.
    let (cols, rows) = (16, 16);
    let a = 1.0;
    let h = a * 3f64.sqrt() / 2.0;
    let b = PeriodicBox::new(cols as f64 * a, rows as f64 * h).unwrap();
    let mut pts = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let x = c as f64 * a + if r % 2 == 1 { 0.5 * a } else { 0.0 };
            pts.push([x, r as f64 * h]);
        }
    }
    let (with, without) = compare(&pts, b, 200, 0.003, 13);
    assert!(
        (with as f64) < 0.2 * without as f64,
        "certificates saved too little: {with} tests against {without}"
    );
}

#[test]
fn degenerate_square_lattice_is_always_tested() {
    // Every quad is cocircular: no margin, so nothing may be skipped at first.
    let m = 12;
    let b = PeriodicBox::square(m as f64).unwrap();
    let pts: Vec<[f64; 2]> = (0..m * m)
        .map(|i| [(i % m) as f64 + 0.5, (i / m) as f64 + 0.5])
        .collect();
    compare(&pts, b, 100, 1e-3, 14);
    let jittered: Vec<[f64; 2]> = {
        let mut rng = rand::rngs::StdRng::seed_from_u64(15);
        pts.iter()
            .map(|p| {
                [
                    p[0] + 1e-9 * rng.random::<f64>(),
                    p[1] + 1e-9 * rng.random::<f64>(),
                ]
            })
            .collect()
    };
    compare(&jittered, b, 100, 1e-7, 16);
}
