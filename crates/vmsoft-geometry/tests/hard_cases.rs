//! Geometric invariants on random inputs and on the degenerate lattices that
//! break other periodic triangulators.

use rand::{Rng, SeedableRng};
use vmsoft_geometry::{
    hilbert_order, FanSlots, GeometryError, PeriodicBox, PeriodicTriangulation, Tessellation,
};

fn check_invariants(points: &[[f64; 2]], b: PeriodicBox) -> Tessellation {
    let t = Tessellation::new(points, b).unwrap_or_else(|e| panic!("build failed: {e}"));
    let tri = t.triangulation();
    if let Err(e) = tri.validate() {
        panic!("invalid triangulation for {} points: {e}", points.len());
    }
    let n = points.len();
    assert_eq!(t.triangles().len(), 2 * n);
    let (pairs, lengths) = t.neighbor_pairs();
    assert_eq!(pairs.len(), 3 * n);
    assert_eq!(lengths.len(), 3 * n);
    let total: f64 = t.areas().iter().sum();
    assert!(
        (total - b.area()).abs() <= 1e-12 * b.area(),
        "areas sum to {total}, box {}",
        b.area()
    );
    assert!(t.areas().iter().all(|&a| a > 0.0));
    // Each cell's neighbour count is its fan length; they sum to 6N.
    let fans = tri.fans();
    assert_eq!(fans.len.iter().sum::<u32>() as usize, 6 * n);
    // Every polygon is closed and counter-clockwise: positive signed area
    // from the shoelace sum equals the stored area.
    for i in 0..n {
        let poly = t.polygon(i);
        let mut s = 0.0;
        for k in 0..poly.len() {
            let (p, q) = (poly[k], poly[(k + 1) % poly.len()]);
            s += p[0] * q[1] - p[1] * q[0];
        }
        assert!((0.5 * s - t.areas()[i]).abs() < 1e-9 * (1.0 + t.areas()[i]));
    }
    // Perimeter sum equals twice the sum of Voronoi edge lengths.
    let perimeter: f64 = t.perimeters().iter().sum();
    let edges: f64 = lengths.iter().sum();
    assert!((perimeter - 2.0 * edges).abs() < 1e-9 * perimeter.max(1.0));
    t
}

fn square_lattice(m: usize, shift: f64) -> Vec<[f64; 2]> {
    let mut p = Vec::new();
    for i in 0..m {
        for j in 0..m {
            p.push([i as f64 + shift, j as f64 + shift]);
        }
    }
    p
}

/// Triangular lattice of `cols x rows` (rows even) in its own rectangular box:
/// the Voronoi cells are regular hexagons.
fn triangular_lattice(cols: usize, rows: usize, spacing: f64) -> (Vec<[f64; 2]>, PeriodicBox) {
    let dy = spacing * 3f64.sqrt() / 2.0;
    let mut p = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let x = (c as f64 + 0.5 * (r % 2) as f64) * spacing;
            p.push([x, r as f64 * dy]);
        }
    }
    (
        p,
        PeriodicBox::new(cols as f64 * spacing, rows as f64 * dy).unwrap(),
    )
}

/// Honeycomb: the vertices of a hexagonal tiling (6 cocircular points around
/// every hexagon centre).
fn honeycomb(cols: usize, rows: usize) -> (Vec<[f64; 2]>, PeriodicBox) {
    let a = 1.0;
    let w = 3f64.sqrt() * a;
    let mut p = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let x0 = c as f64 * w + if r % 2 == 1 { 0.5 * w } else { 0.0 };
            let y0 = r as f64 * 1.5 * a;
            p.push([x0, y0]);
            p.push([x0, y0 + a]);
        }
    }
    (
        p,
        PeriodicBox::new(cols as f64 * w, rows as f64 * 1.5 * a).unwrap(),
    )
}

fn random_points(n: usize, b: &PeriodicBox, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * b.lx(), rng.random::<f64>() * b.ly()])
        .collect()
}

#[test]
fn random_points_in_square_and_rectangular_boxes() {
    for (n, lx, ly, seed) in [
        (64, 8.0, 8.0, 1),
        (500, 25.0, 20.0, 2),
        (1000, 1000f64.sqrt(), 1000f64.sqrt(), 3),
        (4096, 128.0, 32.0, 4),
    ] {
        let b = PeriodicBox::new(lx, ly).unwrap();
        check_invariants(&random_points(n, &b, seed), b);
    }
}

#[test]
fn exact_square_lattice() {
    let t = check_invariants(&square_lattice(8, 0.0), PeriodicBox::square(8.0).unwrap());
    for &a in t.areas() {
        assert!((a - 1.0).abs() < 1e-12);
    }
    for &p in t.perimeters() {
        assert!((p - 4.0).abs() < 1e-12);
    }
    // Each cell has 4 real edges and 2 degenerate (zero-length) ones.
    let counts = t.edge_counts(1e-9);
    assert!(counts.iter().all(|&c| c == 4), "{counts:?}");
    let (_, lengths) = t.neighbor_pairs();
    assert_eq!(lengths.iter().filter(|&&l| l < 1e-12).count(), 64);
}

#[test]
fn square_lattice_shifted_by_half_spacing() {
    let t = check_invariants(&square_lattice(10, 0.5), PeriodicBox::square(10.0).unwrap());
    assert!(t.areas().iter().all(|&a| (a - 1.0).abs() < 1e-12));
}

#[test]
fn honeycomb_with_six_cocircular_points() {
    let (p, b) = honeycomb(6, 6);
    let t = check_invariants(&p, b);
    let mean = b.area() / p.len() as f64;
    assert!(t.areas().iter().all(|&a| (a - mean).abs() < 1e-9));
}

#[test]
fn triangular_lattice_gives_regular_hexagons() {
    let (p, b) = triangular_lattice(12, 8, 1.0);
    let t = check_invariants(&p, b);
    let hex_area = 3f64.sqrt() / 2.0;
    let hex_perimeter = 6.0 / 3f64.sqrt();
    for i in 0..p.len() {
        assert!((t.areas()[i] - hex_area).abs() < 1e-9);
        assert!((t.perimeters()[i] - hex_perimeter).abs() < 1e-9);
    }
    assert!(t.edge_counts(1e-9).iter().all(|&c| c == 6));
}

#[test]
fn jittered_lattices() {
    for (jitter, seed) in [(1e-12, 5u64), (1e-7, 6)] {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut p = square_lattice(12, 0.0);
        for q in p.iter_mut() {
            q[0] += jitter * (rng.random::<f64>() - 0.5);
            q[1] += jitter * (rng.random::<f64>() - 0.5);
        }
        check_invariants(&p, PeriodicBox::square(12.0).unwrap());
        let (mut h, b) = honeycomb(5, 6);
        for q in h.iter_mut() {
            q[0] += jitter * (rng.random::<f64>() - 0.5);
            q[1] += jitter * (rng.random::<f64>() - 0.5);
        }
        check_invariants(&h, b);
    }
}

#[test]
fn points_on_and_outside_the_boundary_are_wrapped() {
    let b = PeriodicBox::square(4.0).unwrap();
    let mut p = square_lattice(4, 0.0);
    p[0] = [4.0, 4.0]; // exactly on the far corner: the same as (0, 0)
    p[5] = [1.0 - 8.0, 1.0 + 12.0];
    p[6] = [1.0 + 4.0, 2.0 - 8.0];
    p[1] = [-0.0, 1.0 + 4.0];
    let t = check_invariants(&p, b);
    assert!(t.areas().iter().all(|&a| (a - 1.0).abs() < 1e-12));
    assert_eq!(t.triangulation().positions()[0], [0.0, 0.0]);
}

#[test]
fn small_point_counts() {
    for n in [1usize, 2, 3, 4, 9, 16] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        for seed in 0..5 {
            check_invariants(&random_points(n, &b, 100 + seed), b);
        }
        let m = (n as f64).sqrt().round() as usize;
        if m * m == n {
            check_invariants(
                &square_lattice(m, 0.0),
                PeriodicBox::square(m as f64).unwrap(),
            );
        }
    }
}

#[test]
fn bad_inputs_give_clear_errors() {
    let b = PeriodicBox::square(4.0).unwrap();
    let err = Tessellation::new(&[], b).unwrap_err();
    assert_eq!(err, GeometryError::Empty);
    let err = Tessellation::new(&[[0.0, 0.0], [f64::NAN, 1.0]], b).unwrap_err();
    assert!(
        matches!(err, GeometryError::NonFinite { index: 1, .. }),
        "{err}"
    );
    let err = Tessellation::new(&[[0.0, 0.0], [1.0, f64::INFINITY]], b).unwrap_err();
    assert!(matches!(err, GeometryError::NonFinite { index: 1, .. }));
    let mut p = square_lattice(4, 0.5);
    p[9] = p[3];
    let err = Tessellation::new(&p, b).unwrap_err();
    assert!(
        matches!(
            err,
            GeometryError::CoincidentPoints {
                first: 3,
                second: 9,
                ..
            }
        ),
        "{err}"
    );
    // Coincident through periodicity.
    p[9] = [p[3][0] + 4.0, p[3][1] - 8.0];
    assert!(matches!(
        Tessellation::new(&p, b).unwrap_err(),
        GeometryError::CoincidentPoints { .. }
    ));
    assert!(PeriodicBox::new(0.0, 3.0).is_err());
    assert!(PeriodicBox::new(3.0, -1.0).is_err());
    let msg = Tessellation::new(&[[0.0, 0.0], [0.0, 0.0]], b)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("coincide"), "{msg}");
}

/// Boxes at the ends of the allowed range tessellate exactly (random points
/// scaled to them); beyond it the box is refused, where the exact
/// predicates would have underflowed or overflowed (a hang at 1e200, a
/// panic at 1e-80 before the range existed).
#[test]
fn boxes_at_the_ends_of_the_range_tessellate_and_beyond_are_refused() {
    let (min, max) = (PeriodicBox::MIN_SIDE, PeriodicBox::MAX_SIDE);
    for (lx, ly) in [
        (min, 1.25 * min),
        (1e-30, 0.75e-30),
        (1e30, 0.75e30),
        (0.8 * max, max),
    ] {
        let b = PeriodicBox::new(lx, ly).unwrap();
        let points = random_points(64, &b, 5);
        check_invariants(&points, b);
    }
    for (lx, ly) in [(1e-80, 1e-80), (1e200, 1e200), (1.0, 1e-60), (1e60, 1e40)] {
        let err = PeriodicBox::new(lx, ly).unwrap_err();
        assert!(
            matches!(err, GeometryError::BoxOutOfRange { .. }),
            "{lx} x {ly}: {err}"
        );
        assert!(err.to_string().contains("out of range"), "{err}");
    }
}

#[test]
fn moving_points_keeps_a_valid_delaunay_triangulation() {
    let b = PeriodicBox::square(16.0).unwrap();
    let p = random_points(256, &b, 9);
    let mut tri = PeriodicTriangulation::new(&p, b).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(10);
    let mut images = vec![[0i32; 2]; p.len()];
    let mut unwrapped = tri.positions().to_vec();
    let mut total_flips = 0;
    for step in 0..400 {
        let scale = if step % 50 == 49 { 0.6 } else { 0.05 };
        let d: Vec<[f64; 2]> = (0..p.len())
            .map(|_| {
                [
                    scale * (rng.random::<f64>() - 0.5),
                    scale * (rng.random::<f64>() - 0.5),
                ]
            })
            .collect();
        let report = tri.displace(&d, Some(&mut images)).unwrap();
        total_flips += report.flips;
        for i in 0..p.len() {
            unwrapped[i][0] += d[i][0];
            unwrapped[i][1] += d[i][1];
        }
        tri.validate()
            .unwrap_or_else(|e| panic!("step {step}: {e}"));
        // Wrapped position plus image count reproduces the unwrapped path.
        for i in 0..p.len() {
            let q = tri.positions()[i];
            let x = q[0] + images[i][0] as f64 * b.lx();
            let y = q[1] + images[i][1] as f64 * b.ly();
            assert!((x - unwrapped[i][0]).abs() < 1e-9 && (y - unwrapped[i][1]).abs() < 1e-9);
        }
    }
    assert!(total_flips > 100, "only {total_flips} flips");
    // The maintained triangulation equals a fresh build on the same points.
    let fresh = PeriodicTriangulation::new(tri.positions(), b).unwrap();
    let edges = |t: &PeriodicTriangulation| {
        let mut e: Vec<[u32; 2]> = Tessellation::from_triangulation(t.clone())
            .neighbor_pairs()
            .0;
        e.sort();
        e
    };
    assert_eq!(edges(&tri), edges(&fresh));
    println!("counters: {:?}", tri.counters());
}

#[test]
fn fans_kept_up_by_flips_match_fans_built_from_scratch() {
    // Large random moves flip many edges and change degrees by more than a
    // row's spare capacity, so both the incremental path and its fallback run.
    let b = PeriodicBox::new(14.0, 10.0).unwrap();
    let pts = random_points(140, &b, 21);
    let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(22);
    let mut flips = 0;
    for step in 0..150 {
        let amplitude = if step % 10 == 0 { 0.4 } else { 0.08 };
        let d = uniform_moves(pts.len(), amplitude, &mut rng);
        flips += tri.displace(&d, None).unwrap().flips;
        assert_fans_as_built(&tri, step);
    }
    assert!(flips > 1000, "only {flips} flips");
}

#[test]
fn fan_slots_written_over_hold_the_vertices_again_after_an_update() {
    // Two copies moved alike; the caller writes NaN over one copy's fan
    // slots after every update, as the force passes write their values.
    let b = PeriodicBox::new(14.0, 10.0).unwrap();
    let pts = random_points(140, &b, 31);
    let mut plain = PeriodicTriangulation::new(&pts, b).unwrap();
    let mut written = plain.clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(32);
    let used_bits = |tri: &PeriodicTriangulation, values: &[[f64; 2]]| -> Vec<[u64; 2]> {
        let fans = tri.fans();
        (0..tri.n_cells())
            .flat_map(|i| values[fans.row(i)].iter().map(|v| v.map(f64::to_bits)))
            .collect()
    };
    let (mut flips, mut rebuilds) = (0, 0);
    for step in 0..120 {
        let expected = used_bits(&plain, plain.fan_vertices().unwrap());
        {
            let slots = written.fan_vertices_to_overwrite();
            assert_eq!(used_bits(&plain, slots.values), expected, "step {step}");
            slots.values.fill([f64::NAN; 2]);
        }
        assert!(written.fan_vertices().is_none());
        written
            .validate()
            .unwrap_or_else(|e| panic!("step {step}: {e}"));
        // The polygons of a triangulation whose slots were written over.
        let from = |tri: &PeriodicTriangulation| {
            let t = Tessellation::from_triangulation(tri.clone());
            (t.areas().to_vec(), t.perimeters().to_vec())
        };
        assert_eq!(from(&written), from(&plain), "step {step}");
        // A refused update leaves the caller's values alone.
        let mut refused = vec![[0.0; 2]; pts.len()];
        refused[7] = [f64::NAN, 0.0];
        assert!(written.displace(&refused, None).is_err());
        assert!(written.fan_slots().values().iter().all(|v| v[0].is_nan()));
        if step % 7 == 3 {
            written.restore_fan_vertices();
            assert_eq!(
                used_bits(&written, written.fan_vertices().unwrap()),
                expected
            );
        }
        let amplitude = [0.02, 0.08, 0.4][step % 3];
        let d = uniform_moves(pts.len(), amplitude, &mut rng);
        let report = plain.displace(&d, None).unwrap();
        assert_eq!(written.displace(&d, None).unwrap(), report, "step {step}");
        (flips, rebuilds) = (flips + report.flips, rebuilds + usize::from(report.rebuilt));
        assert_eq!(
            used_bits(&written, written.fan_vertices().unwrap()),
            used_bits(&plain, plain.fan_vertices().unwrap()),
            "step {step}"
        );
    }
    assert!(flips > 500, "only {flips} flips");
    eprintln!("{flips} flips, {rebuilds} rebuilds");
}

/// Moves uniform in `[-amplitude, amplitude)` per coordinate.
fn uniform_moves(n: usize, amplitude: f64, rng: &mut impl Rng) -> Vec<[f64; 2]> {
    (0..n)
        .map(|_| {
            [
                amplitude * (2.0 * rng.random::<f64>() - 1.0),
                amplitude * (2.0 * rng.random::<f64>() - 1.0),
            ]
        })
        .collect()
}

/// `tri` is valid, and its fans, kept up by flips, hold the corners that
/// fans built from scratch hold, each with its slot recorded. Returns the
/// triangulation with the fans built from scratch.
fn assert_fans_as_built(tri: &PeriodicTriangulation, step: usize) -> PeriodicTriangulation {
    tri.validate()
        .unwrap_or_else(|e| panic!("step {step}: {e}"));
    let fresh = PeriodicTriangulation::from_parts(*tri.periodic_box(), tri.to_parts()).unwrap();
    let (kept, built) = (tri.fans(), fresh.fans());
    for i in 0..tri.n_cells() {
        assert_eq!(
            &kept.corners[kept.row(i)],
            &built.corners[built.row(i)],
            "step {step}: fan of cell {i}"
        );
        for slot in kept.row(i) {
            let (t, k) = PeriodicTriangulation::unpack_corner(kept.corners[slot]);
            assert_eq!(kept.slot_of_corner[t][k] as usize, slot);
        }
    }
    fresh
}

#[test]
fn fan_rows_that_outgrow_their_capacity_move_and_stay_exact() {
    // Small moves in a large tissue: a few cells per step gain more edges
    // than their row's spare slots, too few for a full rebuild, so their
    // rows move to the end of the fans (a layout longer than a fresh one).
    let b = PeriodicBox::new(50.0, 40.0).unwrap();
    let pts = random_points(2000, &b, 23);
    let mut tri = PeriodicTriangulation::new(&pts, b).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(24);
    let mut steps_with_moved_rows = 0;
    for step in 0..120 {
        let d = uniform_moves(pts.len(), 0.02, &mut rng);
        tri.displace(&d, None).unwrap();
        let fresh = assert_fans_as_built(&tri, step);
        steps_with_moved_rows += usize::from(tri.fans().corners.len() > fresh.fans().corners.len());
    }
    assert!(
        steps_with_moved_rows > 20,
        "rows had moved in only {steps_with_moved_rows} of 120 steps"
    );
}

#[test]
fn bad_displacements_are_refused_without_moving_anything() {
    // 9000 points, so the parallel candidate pass (on a pool of two or more
    // threads) checks the moves too.
    for n in [300, 9000] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        let p = random_points(n, &b, 21);
        let mut tri = PeriodicTriangulation::new(&p, b).unwrap();
        let before = tri.positions().to_vec();
        let half_box = 0.5 * b.lx();
        for (index, bad) in [
            (n / 3, [f64::NAN, 0.0]),
            (n / 2, [0.0, f64::INFINITY]),
            (7, [0.0, -half_box]),
        ] {
            let mut d = vec![[0.01, -0.01]; n];
            d[index] = bad;
            // A second bad move later on: the first one is named.
            d[n - 1] = [f64::NEG_INFINITY, 0.0];
            match tri.displace(&d, None) {
                Err(GeometryError::BadDisplacement { index: got, .. }) => {
                    assert_eq!(got, index, "n = {n}")
                }
                other => panic!("n = {n}: move {bad:?} of point {index} gave {other:?}"),
            }
            assert_eq!(tri.positions(), &before[..], "n = {n}: points moved");
            tri.validate().unwrap();
        }
        // A good move still works after the refusals.
        tri.displace(&vec![[0.01, -0.01]; n], None).unwrap();
        tri.validate().unwrap();
    }
}

#[test]
fn a_build_numbers_triangles_by_their_highest_cell_along_the_curve() {
    // So that passes over cells and triangles in index order read nearby
    // memory: with cells along the curve (as simulations keep them), both
    // arrays then follow the same path through space. (Snapping to the grid
    // may move a point across a cell of the curve's grid, so a few places
    // are allowed to differ; numbered as built, 46% do.)
    let b = PeriodicBox::new(60.0, 45.0).unwrap();
    let random = random_points(2700, &b, 25);
    let pts: Vec<[f64; 2]> = hilbert_order(&random)
        .iter()
        .map(|&i| random[i as usize])
        .collect();
    let tri = PeriodicTriangulation::new(&pts, b).unwrap();
    let highest: Vec<u32> = tri
        .triangles()
        .iter()
        .map(|v| *v.iter().max().unwrap())
        .collect();
    let descents = highest.windows(2).filter(|w| w[0] > w[1]).count();
    assert!(
        descents * 100 < highest.len(),
        "{descents} of {} triangles come before one of a lower highest cell",
        highest.len()
    );
    tri.validate().unwrap();
}

#[test]
fn moves_written_in_the_candidate_pass_equal_moves_given() {
    // 9000 points so that the parallel pass, in chunks, runs too.
    for n in [300, 9000] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        let p = random_points(n, &b, 31);
        let (mut given, mut written) = (
            PeriodicTriangulation::new(&p, b).unwrap(),
            PeriodicTriangulation::new(&p, b).unwrap(),
        );
        let mut rng = rand::rngs::StdRng::seed_from_u64(32);
        let (mut images_given, mut images_written) = (vec![[0; 2]; n], vec![[0; 2]; n]);
        for step in 0..40 {
            let d: Vec<[f64; 2]> = (0..n)
                .map(|_| {
                    [
                        0.3 * (rng.random::<f64>() - 0.5),
                        0.3 * (rng.random::<f64>() - 0.5),
                    ]
                })
                .collect();
            let report = given.displace(&d, Some(&mut images_given)).unwrap();
            let (mut moves, mut calls) = (vec![[f64::NAN; 2]; n], vec![0u32; n]);
            let write =
                |start: usize, chunk: &mut [[f64; 2]], seen: &mut [u32], _: FanSlots<'_>| {
                    assert_eq!(start % 8, 0, "a chunk starts at {start}");
                    chunk.copy_from_slice(&d[start..start + chunk.len()]);
                    seen.iter_mut().for_each(|c| *c += 1);
                };
            let limit = f64::INFINITY;
            let again = written
                .displace_with(
                    &mut moves,
                    &mut calls,
                    limit,
                    write,
                    Some(&mut images_written),
                )
                .unwrap();
            assert!(
                calls.iter().all(|&c| c == 1),
                "a point's move was written twice"
            );
            assert_eq!(moves, d);
            assert_eq!((report.flips, report.rebuilt), (again.flips, again.rebuilt));
            assert_eq!(
                given.positions(),
                written.positions(),
                "n = {n}, step {step}"
            );
            assert_eq!(images_given, images_written);
            assert_eq!(given.triangles(), written.triangles());
            written.validate().unwrap();
        }
        // A move at the caller's limit is refused before anything moves.
        let before = written.positions().to_vec();
        let mut moves = vec![[0.0; 2]; n];
        let write = |start: usize, chunk: &mut [[f64; 2]], _: &mut [()], _: FanSlots<'_>| {
            for (k, m) in chunk.iter_mut().enumerate() {
                *m = if start + k == n / 2 {
                    [0.0, -0.25]
                } else {
                    [0.01, 0.0]
                };
            }
        };
        match written.displace_with(&mut moves, &mut vec![(); n], 0.25, write, None) {
            Err(GeometryError::BadDisplacement { index, dx, dy }) => {
                assert_eq!((index, dx, dy), (n / 2, 0.0, -0.25));
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        assert_eq!(written.positions(), &before[..]);
        written.validate().unwrap();
    }
}

#[test]
fn later_rounds_of_an_update_work_locally_with_the_results_of_full_passes() {
    // Moves large enough that some triangles would invert (the update then
    // cuts those cells' moves and finishes them in later rounds), across
    // the box boundary too; 9000 points for the parallel full passes.
    let mut local_rounds = 0;
    let cases = [
        (300, 1.0, 0.05, 51),
        (300, 1.0, 0.25, 52),
        (3000, 1.0, 0.1, 53),
        (9000, 1.0, 0.06, 54),
        // Few cells (a cell may neighbour itself) and a long thin box.
        (16, 1.0, 0.3, 55),
        (40, 1.0, 0.2, 56),
        (1200, 6.0, 0.1, 57),
    ];
    for (n, aspect, amplitude, seed) in cases {
        let side = (n as f64 / aspect).sqrt();
        let b = PeriodicBox::new(aspect * side, side).unwrap();
        let p = random_points(n, &b, seed);
        let mut local = PeriodicTriangulation::new(&p, b).unwrap();
        let mut full = local.clone();
        full.set_local_rounds(false);
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed + 100);
        let (mut images_local, mut images_full) = (vec![[0; 2]; n], vec![[0; 2]; n]);
        let bits =
            |v: &[[f64; 2]]| -> Vec<[u64; 2]> { v.iter().map(|p| p.map(f64::to_bits)).collect() };
        for step in 0..30 {
            // Every third step, large moves in one patch (radius 4) and small
            // ones elsewhere: many cut moves in few cells.
            let centre = [rng.random::<f64>() * b.lx(), rng.random::<f64>() * b.ly()];
            let patch = step % 3 == 2;
            let d: Vec<[f64; 2]> = local
                .positions()
                .iter()
                .map(|q| {
                    let r = b.minimum_image([q[0] - centre[0], q[1] - centre[1]]);
                    let scale = match (patch, r[0].hypot(r[1]) < 4.0) {
                        (false, _) => amplitude,
                        (true, true) => 0.45,
                        (true, false) => 0.01,
                    };
                    [
                        scale * (rng.random::<f64>() - 0.5),
                        scale * (rng.random::<f64>() - 0.5),
                    ]
                })
                .collect();
            let a = local.displace(&d, Some(&mut images_local)).unwrap();
            let f = full.displace(&d, Some(&mut images_full)).unwrap();
            let case = format!("n = {n}, amplitude {amplitude}, step {step}");
            assert_eq!(
                (a.flips, a.substeps, a.rebuilt),
                (f.flips, f.substeps, f.rebuilt),
                "{case}"
            );
            assert_eq!(bits(local.positions()), bits(full.positions()), "{case}");
            assert_eq!(images_local, images_full, "{case}");
            assert_eq!(local.last_flips(), full.last_flips(), "{case}");
            assert_eq!(local.to_parts(), full.to_parts(), "{case}");
            // The Voronoi vertices of the slots in use (padding slots are
            // never read).
            let used = |t: &PeriodicTriangulation| -> Vec<[u64; 2]> {
                let (fans, vertices) = (t.fans(), t.fan_vertices().unwrap());
                (0..n).flat_map(|i| bits(&vertices[fans.row(i)])).collect()
            };
            assert_eq!(used(&local), used(&full), "{case}");
            local.validate().unwrap_or_else(|e| panic!("{case}: {e}"));
        }
        assert_eq!(full.local_rounds_taken(), 0);
        local_rounds += local.local_rounds_taken();
    }
    eprintln!("{local_rounds} later rounds worked locally");
    assert!(
        local_rounds > 10,
        "only {local_rounds} local rounds were taken"
    );
}
