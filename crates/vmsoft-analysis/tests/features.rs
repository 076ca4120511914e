//! The 34 structure features and the descriptors against independent
//! computations: a direct O(N^2) radial sum, hand-computed lattice shells,
//! and the Voronoi cells read from `polygon(i)` and `neighbor_pairs()`.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use vmsoft_analysis::features::{
    descriptors, features, features_of_points, radial_features, voronoi_features, Descriptors,
    DESCRIPTOR_NAMES, FEATURE_NAMES, FEATURE_SET, N_FEATURES, N_RADIAL, N_VORONOI, RADIAL_CENTRES,
    RADIAL_SIGMA,
};
use vmsoft_analysis::AnalysisError;
use vmsoft_geometry::{GeometryError, PeriodicBox, Tessellation};

/// `n` uniform points in an `lx` x `ly` box.
fn random_points(n: usize, lx: f64, ly: f64, seed: u64) -> (Vec<[f64; 2]>, PeriodicBox) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let b = PeriodicBox::new(lx, ly).unwrap();
    let points = (0..n)
        .map(|_| [rng.random::<f64>() * lx, rng.random::<f64>() * ly])
        .collect();
    (points, b)
}

/// Direct O(N^2) radial sums, no cut-off, minimum image by rounding.
fn radial_reference(points: &[[f64; 2]], b: &PeriodicBox) -> Vec<[f64; N_RADIAL]> {
    let scale = (points.len() as f64 / b.area()).sqrt();
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut r = [0.0; N_RADIAL];
            for (j, q) in points.iter().enumerate() {
                if i == j {
                    continue;
                }
                let d = b.minimum_image([q[0] - p[0], q[1] - p[1]]);
                let d = (d[0] * d[0] + d[1] * d[1]).sqrt() * scale;
                for (a, mu) in RADIAL_CENTRES.iter().enumerate() {
                    r[a] += (-(d - mu).powi(2) / (2.0 * RADIAL_SIGMA * RADIAL_SIGMA)).exp();
                }
            }
            r
        })
        .collect()
}

/// Largest absolute difference, and the largest magnitude of `expected`.
fn max_diff<const K: usize>(got: &[[f64; K]], expected: &[[f64; K]]) -> (f64, f64) {
    assert_eq!(got.len(), expected.len());
    let mut diff: f64 = 0.0;
    let mut magnitude: f64 = 0.0;
    for (g, e) in got.iter().zip(expected) {
        for k in 0..K {
            diff = diff.max((g[k] - e[k]).abs());
            magnitude = magnitude.max(e[k].abs());
        }
    }
    (diff, magnitude)
}

#[test]
fn layout_constants() {
    assert_eq!(N_FEATURES, 34);
    assert_eq!(N_RADIAL + N_VORONOI, N_FEATURES);
    assert_eq!(FEATURE_NAMES.len(), N_FEATURES);
    assert_eq!(FEATURE_NAMES[0], "radial_0.70");
    assert_eq!(FEATURE_NAMES[23], "radial_3.00");
    assert_eq!(FEATURE_NAMES[24], "edge_count");
    assert_eq!(FEATURE_NAMES[25], "shape_index");
    assert_eq!(FEATURE_NAMES[26], "neighbour_shape_index_1");
    assert_eq!(FEATURE_NAMES[33], "neighbour_shape_index_8");
    assert_eq!(RADIAL_CENTRES[0], 0.7);
    assert_eq!(RADIAL_CENTRES[3], 1.0);
    assert_eq!(RADIAL_CENTRES[23], 3.0);
    assert_eq!(FEATURE_SET, "vmsoft-paper-34-v1");
    assert_eq!(DESCRIPTOR_NAMES[3], "min_edge_length");
    let unique: std::collections::HashSet<_> = FEATURE_NAMES.iter().collect();
    assert_eq!(unique.len(), N_FEATURES);
}

#[test]
fn radial_features_match_direct_sum() {
    // (n, lx, ly): single-bin (direct) boxes, exactly 3 bins, many bins,
    // rectangular, and a thin strip with one bin row.
    let cases = [
        (64, 8.0, 8.0),
        (150, 150f64.sqrt(), 150f64.sqrt()),
        (500, 500f64.sqrt(), 500f64.sqrt()),
        (2000, 2000f64.sqrt(), 2000f64.sqrt()),
        (700, 41.0, 700.0 / 41.0),
        (300, 100.0, 3.0),
        (400, 10.0, 40.0),
        // Another density: distances are in units of sqrt(<A>).
        (500, 7.0, 9.0),
    ];
    for (seed, &(n, lx, ly)) in cases.iter().enumerate() {
        let (points, b) = random_points(n, lx, ly, seed as u64 + 1);
        let got = radial_features(&points, &b).unwrap();
        let expected = radial_reference(&points, &b);
        let (diff, magnitude) = max_diff(&got, &expected);
        assert!(
            diff <= 1e-12 * magnitude.max(1.0),
            "n = {n}, box {lx} x {ly}: max |diff| = {diff:e} (magnitude {magnitude})"
        );
        assert!(magnitude > 1.0, "the test must see nonzero sums");
    }
}

#[test]
fn radial_features_of_unwrapped_points() {
    // Coordinates outside the box (any real numbers) are wrapped.
    let (points, b) = random_points(300, 17.0, 17.0, 11);
    let shifted: Vec<[f64; 2]> = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = (i % 7) as f64 - 3.0;
            [p[0] + k * b.lx(), p[1] - 2.0 * k * b.ly()]
        })
        .collect();
    let got = radial_features(&shifted, &b).unwrap();
    let expected = radial_reference(&points, &b);
    let (diff, magnitude) = max_diff(&got, &expected);
    assert!(diff <= 1e-11 * magnitude, "{diff:e}");
}

#[test]
fn features_are_density_independent() {
    let (points, b) = random_points(400, 20.0, 20.0, 5);
    let scaled: Vec<[f64; 2]> = points.iter().map(|p| [p[0] * 3.0, p[1] * 3.0]).collect();
    let b3 = PeriodicBox::new(60.0, 60.0).unwrap();
    let f1 = features_of_points(&points, &b).unwrap();
    let f3 = features_of_points(&scaled, &b3).unwrap();
    let (diff, magnitude) = max_diff(&f1, &f3);
    assert!(diff <= 1e-10 * magnitude, "{diff:e}");
    let (d1, d3) = (
        descriptors(&Tessellation::new(&points, b).unwrap()),
        descriptors(&Tessellation::new(&scaled, b3).unwrap()),
    );
    // The tessellations round positions to grids of 2^-41 and 2^-40.
    for i in 0..points.len() {
        assert!((d1.shape_index[i] - d3.shape_index[i]).abs() < 1e-10);
        // l_min is absolute: it scales with the configuration.
        assert!((3.0 * d1.min_edge_length[i] - d3.min_edge_length[i]).abs() < 1e-10);
    }
}

#[test]
fn features_combine_radial_and_voronoi() {
    let (points, b) = random_points(1000, 31.0, 33.0, 3);
    let t = Tessellation::new(&points, b).unwrap();
    let all = features(&t);
    let radial = radial_features(t.triangulation().positions(), &b).unwrap();
    let voronoi = voronoi_features(&t);
    assert_eq!(all.len(), 1000);
    for i in 0..1000 {
        assert_eq!(all[i][..N_RADIAL], radial[i][..]);
        assert_eq!(all[i][N_RADIAL..], voronoi[i][..]);
    }
    assert_eq!(features_of_points(&points, &b).unwrap(), all);
}

/// A perfect triangular lattice of `nx` x `ny` cells (`ny` even) with mean
/// cell area 1, i.e. lattice constant `a = sqrt(2 / sqrt(3))`.
fn triangular_lattice(nx: usize, ny: usize) -> (Vec<[f64; 2]>, PeriodicBox, f64) {
    let a = (2.0 / 3f64.sqrt()).sqrt();
    let h = a * 3f64.sqrt() / 2.0;
    let b = PeriodicBox::new(nx as f64 * a, ny as f64 * h).unwrap();
    let mut points = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let x = (i as f64 + 0.5 * (j % 2) as f64 + 0.25) * a;
            let y = (j as f64 + 0.5) * h;
            points.push([x, y]);
        }
    }
    (points, b, a)
}

#[test]
fn triangular_lattice_by_hand() {
    let (points, b, a) = triangular_lattice(12, 14);
    // Shells of the triangular lattice: |m a1 + n a2|^2 = (m^2 + mn + n^2) a^2,
    // with their multiplicities. Shells past sqrt(13) a = 3.87 lie beyond the
    // cut-off and contribute < 1e-15; all of these fit inside the
    // minimum-image rectangle (half-sides 6.4 and 6.1).
    let shells = [
        (1.0, 6.0),
        (3.0, 6.0),
        (4.0, 6.0),
        (7.0, 12.0),
        (9.0, 6.0),
        (12.0, 6.0),
        (13.0, 12.0),
        (16.0, 6.0),
        (19.0, 12.0),
        (21.0, 12.0),
    ];
    let expected: Vec<f64> = RADIAL_CENTRES
        .iter()
        .map(|mu| {
            shells
                .iter()
                .map(|&(k, m)| {
                    let d = a * f64::sqrt(k);
                    m * (-(d - mu).powi(2) / (2.0 * RADIAL_SIGMA * RADIAL_SIGMA)).exp()
                })
                .sum()
        })
        .collect();
    // The first shell at a = 1.0746 dominates R(1.1) with 6 exp(-0.032).
    assert!((expected[4] - 6.0 * (-(a - 1.1f64).powi(2) / 0.02).exp()).abs() < 1e-3);
    let t = Tessellation::new(&points, b).unwrap();
    let f = features(&t);
    let hexagon = (8.0 * 3f64.sqrt()).sqrt();
    assert!((hexagon - 3.7224).abs() < 1e-4);
    for (i, row) in f.iter().enumerate() {
        for (k, e) in expected.iter().enumerate() {
            assert!(
                (row[k] - e).abs() < 1e-10 * e.max(1.0),
                "cell {i}, {}: {} vs {e}",
                FEATURE_NAMES[k],
                row[k]
            );
        }
        assert_eq!(row[24], 6.0, "cell {i}");
        for k in 25..32 {
            assert!((row[k] - hexagon).abs() < 1e-10, "cell {i} feature {k}");
        }
        assert_eq!(row[32..], [0.0, 0.0], "cell {i}");
    }
    let d = descriptors(&t);
    let side = a / 3f64.sqrt();
    for i in 0..points.len() {
        assert!((d.shape_index[i] - hexagon).abs() < 1e-10);
        assert!((d.max_neighbour_shape_index[i] - hexagon).abs() < 1e-10);
        assert!((d.mean_neighbour_shape_index[i] - hexagon).abs() < 1e-10);
        assert!((d.min_edge_length[i] - side).abs() < 1e-10);
    }
}

#[test]
fn square_lattice_degenerate_edges() {
    // Every Voronoi vertex of a square lattice is 4-fold: each cell has 4
    // sides and, depending on the tie-break, zero-length edges, which are not
    // counted as sides but make l_min = 0.
    let m = 10;
    let b = PeriodicBox::square(m as f64).unwrap();
    let points: Vec<[f64; 2]> = (0..m * m)
        .map(|k| [(k % m) as f64 + 0.5, (k / m) as f64 + 0.5])
        .collect();
    let t = Tessellation::new(&points, b).unwrap();
    let f = features(&t);
    let d = descriptors(&t);
    for i in 0..m * m {
        assert_eq!(f[i][24], 4.0);
        assert!((f[i][25] - 4.0).abs() < 1e-12);
        for k in 26..30 {
            assert!((f[i][k] - 4.0).abs() < 1e-12);
        }
        assert_eq!(f[i][30..], [0.0; 4]);
        assert!((d.mean_neighbour_shape_index[i] - 4.0).abs() < 1e-12);
        assert_eq!(d.min_edge_length[i], 0.0, "cell {i}");
    }
}

/// Voronoi features and descriptors computed from the polygons and the
/// neighbour pairs only.
fn voronoi_reference(t: &Tessellation) -> (Vec<[f64; N_VORONOI]>, Descriptors) {
    let n = t.areas().len();
    let b = t.triangulation().periodic_box();
    let unit = (b.area() / n as f64).sqrt();
    let p: Vec<f64> = (0..n)
        .map(|i| {
            let poly = t.polygon(i);
            let m = poly.len();
            (0..m)
                .map(|s| {
                    let (u, v) = (poly[s], poly[(s + 1) % m]);
                    ((v[0] - u[0]).powi(2) + (v[1] - u[1]).powi(2)).sqrt()
                })
                .sum::<f64>()
                / unit
        })
        .collect();
    let (pairs, lengths) = t.neighbor_pairs();
    let mut neighbours: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut length_of = HashMap::new();
    for (pair, &l) in pairs.iter().zip(&lengths) {
        let (i, j) = (pair[0] as usize, pair[1] as usize);
        assert!(
            length_of.insert((i, j), l).is_none(),
            "repeated pair: use more points"
        );
        if l > 0.0 {
            neighbours[i].push(p[j]);
            neighbours[j].push(p[i]);
        }
    }
    let mut l_min = vec![f64::INFINITY; n];
    for tri in t.triangles() {
        let edge = |x: u32, y: u32| length_of[&(x.min(y) as usize, x.max(y) as usize)];
        let shortest = edge(tri[0], tri[1])
            .min(edge(tri[1], tri[2]))
            .min(edge(tri[2], tri[0]));
        for &c in tri {
            l_min[c as usize] = l_min[c as usize].min(shortest);
        }
    }
    let mut rows = Vec::new();
    let mut d = Descriptors::default();
    for i in 0..n {
        let mut nb = neighbours[i].clone();
        nb.sort_by(f64::total_cmp);
        let mut row = [0.0; N_VORONOI];
        row[0] = nb.len() as f64;
        row[1] = p[i];
        for (k, v) in nb.iter().take(8).enumerate() {
            row[2 + k] = *v;
        }
        rows.push(row);
        d.shape_index.push(p[i]);
        d.max_neighbour_shape_index.push(*nb.last().unwrap());
        d.mean_neighbour_shape_index
            .push(nb.iter().sum::<f64>() / nb.len() as f64);
        d.min_edge_length.push(l_min[i]);
    }
    (rows, d)
}

/// Descriptors equal to 1e-12 (sums in another order).
fn assert_close(d: &Descriptors, expected: &Descriptors) {
    assert_eq!(d.len(), expected.len());
    for (k, (col, ref_col)) in d.columns().iter().zip(expected.columns()).enumerate() {
        for i in 0..d.len() {
            assert!(
                (col[i] - ref_col[i]).abs() < 1e-12,
                "cell {i}, {}: {} vs {}",
                DESCRIPTOR_NAMES[k],
                col[i],
                ref_col[i]
            );
        }
    }
}

#[test]
fn voronoi_features_and_descriptors_match_polygons() {
    for (seed, &(n, lx, ly)) in [(64, 8.0, 8.0), (500, 25.0, 20.0), (3000, 30.0, 100.0)]
        .iter()
        .enumerate()
    {
        let (points, b) = random_points(n, lx, ly, 100 + seed as u64);
        let t = Tessellation::new(&points, b).unwrap();
        let got = voronoi_features(&t);
        let (expected, expected_d) = voronoi_reference(&t);
        let counts = t.edge_counts(0.0);
        for i in 0..n {
            assert_eq!(got[i][0], f64::from(counts[i]), "cell {i}");
            assert_eq!(got[i][0], expected[i][0], "cell {i}");
            for k in 1..N_VORONOI {
                assert!(
                    (got[i][k] - expected[i][k]).abs() < 1e-12,
                    "n = {n}, cell {i}, feature {k}: {} vs {}",
                    got[i][k],
                    expected[i][k]
                );
            }
        }
        // Random configurations have cells with fewer and more than 8 sides.
        assert!(got.iter().any(|r| r[0] < 8.0) && got.iter().any(|r| r[0] > 8.0) || n < 500);
        let d = descriptors(&t);
        assert_eq!(d.len(), n);
        assert_close(&d, &expected_d);
        // l_min lies below the cell's own shortest side.
        for i in 0..n {
            let poly = t.polygon(i);
            let m = poly.len();
            let own = (0..m)
                .map(|s| {
                    let (u, v) = (poly[s], poly[(s + 1) % m]);
                    ((v[0] - u[0]).powi(2) + (v[1] - u[1]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(d.min_edge_length[i] <= own + 1e-12);
        }
    }
}

#[test]
fn degenerate_edges_pick_the_right_neighbours() {
    // A square lattice with a vacancy: 4-fold vertices everywhere, and near
    // the vacancy the cells across zero-length edges (diagonal neighbours)
    // have other shape indices than those across the sides.
    let m = 10;
    let b = PeriodicBox::square(m as f64).unwrap();
    let points: Vec<[f64; 2]> = (0..m * m)
        .filter(|&k| k != 44)
        .map(|k| [(k % m) as f64 + 0.5, (k / m) as f64 + 0.5])
        .collect();
    let t = Tessellation::new(&points, b).unwrap();
    let (pairs, lengths) = t.neighbor_pairs();
    assert!(lengths.contains(&0.0), "no degenerate edges");
    let p = t.shape_indices();
    assert!(
        pairs
            .iter()
            .zip(&lengths)
            .any(|(e, &l)| l == 0.0 && (p[e[0] as usize] - p[e[1] as usize]).abs() > 0.1),
        "no degenerate edge between cells of different shape"
    );
    let got = voronoi_features(&t);
    let (expected, expected_d) = voronoi_reference(&t);
    let d = descriptors(&t);
    for i in 0..points.len() {
        assert_eq!(got[i][0], expected[i][0], "cell {i}");
        for k in 1..N_VORONOI {
            assert!(
                (got[i][k] - expected[i][k]).abs() < 1e-12,
                "cell {i}, feature {k}: {:?} vs {:?}",
                got[i],
                expected[i]
            );
        }
    }
    assert_close(&d, &expected_d);
}

#[test]
fn thread_count_does_not_change_results() {
    let (points, b) = random_points(20_000, 150.0, 140.0, 42);
    let t = Tessellation::new(&points, b).unwrap();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            (
                features(&t),
                descriptors(&t),
                radial_features(&points, &b).unwrap(),
            )
        })
    };
    let (f1, d1, r1) = run(1);
    let (f2, d2, r2) = run(2);
    let bits = |rows: &[[f64; N_FEATURES]]| -> Vec<u64> {
        rows.iter().flatten().map(|x| x.to_bits()).collect()
    };
    assert_eq!(bits(&f1), bits(&f2));
    assert_eq!(d1, d2);
    let rbits = |rows: &[[f64; N_RADIAL]]| -> Vec<u64> {
        rows.iter().flatten().map(|x| x.to_bits()).collect()
    };
    assert_eq!(rbits(&r1), rbits(&r2));
}

#[test]
fn invalid_inputs_are_rejected() {
    let b = PeriodicBox::square(4.0).unwrap();
    let mut points = vec![[0.5, 0.5], [1.5, 2.5], [3.0, 1.0], [2.0, 3.5]];
    points[2][1] = f64::NAN;
    for result in [
        radial_features(&points, &b).map(|_| ()),
        features_of_points(&points, &b).map(|_| ()),
    ] {
        match result {
            Err(AnalysisError::Geometry(GeometryError::NonFinite { index, .. })) => {
                assert_eq!(index, 2)
            }
            other => panic!("expected a non-finite error, got {other:?}"),
        }
    }
    points[2] = [f64::INFINITY, 1.0];
    let e = radial_features(&points, &b).unwrap_err();
    assert!(e.to_string().contains("point 2"), "{e}");
    for few in [vec![], vec![[1.0, 1.0]]] {
        for e in [
            radial_features(&few, &b).map(|_| ()).unwrap_err(),
            features_of_points(&few, &b).map(|_| ()).unwrap_err(),
        ] {
            assert!(matches!(e, AnalysisError::InvalidInput(_)), "{e:?}");
            assert!(e.to_string().contains("at least 2 points"), "{e}");
        }
    }
    // Coinciding points have no tessellation.
    let twins = vec![[1.0, 1.0], [1.0, 1.0], [2.0, 3.0]];
    assert!(matches!(
        features_of_points(&twins, &b),
        Err(AnalysisError::Geometry(
            GeometryError::CoincidentPoints { .. }
        ))
    ));
}

#[test]
fn tiny_systems() {
    // Two points: each sees the other once (minimum image), whatever the box.
    let b = PeriodicBox::new(1.0, 2.0).unwrap();
    let points = [[0.1, 0.2], [0.6, 1.7]];
    let r = radial_features(&points, &b).unwrap();
    let expected = radial_reference(&points, &b);
    let (diff, _) = max_diff(&r, &expected);
    assert!(diff < 1e-14);
    assert_eq!(r[0], r[1]);
    // A single cell: no pairs, but a valid tessellation.
    let t = Tessellation::new(&[[0.5, 0.5]], b).unwrap();
    let f = features(&t);
    assert_eq!(f.len(), 1);
    assert_eq!(f[0][..N_RADIAL], [0.0; N_RADIAL]);
}
