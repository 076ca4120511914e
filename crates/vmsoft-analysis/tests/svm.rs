//! Behaviour of the linear SVM (`vmsoft_analysis::svm`): margins, KKT
//! conditions, the optimum against independent solvers, shrinking,
//! stratified folds, determinism and input errors.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vmsoft_analysis::svm::{
    cross_validate, default_c_grid, select_c, stratified_folds, LinearSvm, Standardizer, SvmOptions,
};
use vmsoft_analysis::AnalysisError;

/// A standard normal deviate (Box-Muller).
fn normal(rng: &mut StdRng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Two overlapping Gaussian classes in `d` dimensions with correlated
/// features (a shared factor) and mean difference `shift` along a fixed
/// direction; features on different scales and offsets. Alternating labels.
fn gaussian_classes(n: usize, d: usize, shift: f64, seed: u64) -> (Vec<f64>, Vec<bool>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut x = Vec::with_capacity(n * d);
    let mut y = Vec::with_capacity(n);
    for i in 0..n {
        let label = i % 2 == 0;
        let common = normal(&mut rng);
        for j in 0..d {
            let direction = ((j % 5) as f64 - 2.0) / 2.0;
            let sign = if label { 0.5 } else { -0.5 };
            let v = 0.8 * normal(&mut rng) + 0.6 * common + sign * shift * direction;
            x.push(v * (1.0 + j as f64) + 3.0 * j as f64);
        }
        y.push(label);
    }
    (x, y)
}

fn signed(label: bool) -> f64 {
    if label {
        1.0
    } else {
        -1.0
    }
}

/// Primal objective (P) with the bias regularised (liblinear convention).
fn primal(x: &[f64], d: usize, y: &[bool], w: &[f64], b: f64, c: f64, s: f64) -> f64 {
    let wb = b / s;
    let reg = 0.5 * (w.iter().map(|v| v * v).sum::<f64>() + wb * wb);
    let loss: f64 = x
        .chunks_exact(d)
        .zip(y)
        .map(|(row, &l)| {
            let f: f64 = row.iter().zip(w).map(|(p, q)| p * q).sum::<f64>() + b;
            (1.0 - signed(l) * f).max(0.0)
        })
        .sum();
    reg + c * loss
}

fn tight(c: f64) -> SvmOptions {
    SvmOptions {
        c,
        tolerance: 1e-7,
        max_iterations: 200_000,
        ..SvmOptions::default()
    }
}

fn cosine(a: &[f64], b: &[f64]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(p, q)| p * q).sum();
    let na: f64 = a.iter().map(|v| v * v).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    dot / (na * nb)
}

#[test]
fn separable_data_get_a_unit_margin_at_large_c() {
    let mut rng = StdRng::seed_from_u64(11);
    let d = 2;
    let mut x = Vec::new();
    let mut y = Vec::new();
    for i in 0..60 {
        let label = i % 2 == 0;
        let centre = if label { [2.0, 1.5] } else { [-2.0, -1.0] };
        x.push(centre[0] + 0.5 * normal(&mut rng));
        x.push(centre[1] + 0.5 * normal(&mut rng));
        y.push(label);
    }
    let options = tight(1e4);
    let (model, alpha) = LinearSvm::fit_with_dual(&x, d, &y, &options).unwrap();
    assert!(model.converged, "{} iterations", model.iterations);
    let f = model.decision_function(&x);
    assert_eq!(model.predict(&x), y, "all training points classified");
    let margins: Vec<f64> = f.iter().zip(&y).map(|(v, &l)| signed(l) * v).collect();
    let min_margin = margins.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(min_margin > 1.0 - 1e-4, "min margin {min_margin}");
    let support: Vec<usize> = (0..y.len()).filter(|&i| alpha[i] > 1e-9).collect();
    assert!(support.len() >= 2, "support vectors {support:?}");
    for &i in &support {
        assert!(
            (margins[i] - 1.0).abs() < 1e-4,
            "support vector {i}: y f = {}",
            margins[i]
        );
        assert!(alpha[i] < options.c, "hard margin: no bounded SV");
    }
}

#[test]
fn solution_satisfies_the_kkt_conditions() {
    let d = 5;
    let (x, y) = gaussian_classes(600, d, 1.2, 5);
    let z = Standardizer::fit(&x, d).unwrap().transform(&x);
    let c = 0.3;
    let options = SvmOptions {
        tolerance: 1e-5,
        ..tight(c)
    };
    let (model, alpha) = LinearSvm::fit_with_dual(&z, d, &y, &options).unwrap();
    assert!(model.converged);
    // w = sum_i y_i a_i x_i (bias feature 1).
    let mut w = vec![0.0; d + 1];
    for (i, row) in z.chunks_exact(d).enumerate() {
        let t = signed(y[i]) * alpha[i];
        for j in 0..d {
            w[j] += t * row[j];
        }
        w[d] += t;
    }
    for j in 0..d {
        assert!((w[j] - model.weights[j]).abs() < 1e-9);
    }
    assert!((w[d] - model.bias).abs() < 1e-9);
    let f = model.decision_function(&z);
    let slack = options.tolerance;
    let (mut at_zero, mut at_c, mut free) = (0, 0, 0);
    for i in 0..y.len() {
        let m = signed(y[i]) * f[i];
        assert!((0.0..=c).contains(&alpha[i]), "a_{i} = {}", alpha[i]);
        if alpha[i] == 0.0 {
            at_zero += 1;
            assert!(m >= 1.0 - slack, "a_{i} = 0 but y f = {m}");
        } else if alpha[i] == c {
            at_c += 1;
            assert!(m <= 1.0 + slack, "a_{i} = C but y f = {m}");
        } else {
            free += 1;
            assert!((m - 1.0).abs() <= slack, "0 < a_{i} < C but y f = {m}");
        }
    }
    assert!(
        at_zero > 0 && at_c > 0 && free > 0,
        "{at_zero} {at_c} {free}"
    );
    // Duality gap P(w) - D(a), D(a) = sum a - |w|^2 / 2.
    let p = primal(&z, d, &y, &model.weights, model.bias, c, 1.0);
    let dual = alpha.iter().sum::<f64>() - 0.5 * w.iter().map(|v| v * v).sum::<f64>();
    assert!(p - dual >= -1e-9 && (p - dual) < 1e-4 * p, "P {p} D {dual}");
}

/// Accelerated projected gradient (FISTA) on the dual (D) with the dense
/// matrix Q: an independent solver for small problems. Returns `w_aug`.
fn dense_dual_solver(x: &[f64], d: usize, y: &[bool], c: f64, steps: usize) -> Vec<f64> {
    let n = y.len();
    let aug: Vec<Vec<f64>> = x
        .chunks_exact(d)
        .zip(y)
        .map(|(row, &l)| {
            let mut r: Vec<f64> = row.iter().map(|v| signed(l) * v).collect();
            r.push(signed(l));
            r
        })
        .collect();
    let q: Vec<Vec<f64>> = aug
        .iter()
        .map(|a| {
            aug.iter()
                .map(|b| a.iter().zip(b).map(|(p, q)| p * q).sum())
                .collect()
        })
        .collect();
    // Lipschitz constant: a bound on the largest eigenvalue (row sums).
    let lipschitz = q
        .iter()
        .map(|r| r.iter().map(|v: &f64| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut alpha = vec![0.0; n];
    let mut momentum = alpha.clone();
    let mut t = 1.0f64;
    for _ in 0..steps {
        let next: Vec<f64> = (0..n)
            .map(|i| {
                let grad: f64 = (0..n).map(|j| q[i][j] * momentum[j]).sum::<f64>() - 1.0;
                (momentum[i] - grad / lipschitz).clamp(0.0, c)
            })
            .collect();
        let t_next = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
        for i in 0..n {
            momentum[i] = next[i] + (t - 1.0) / t_next * (next[i] - alpha[i]);
        }
        alpha = next;
        t = t_next;
    }
    let mut w = vec![0.0; d + 1];
    for i in 0..n {
        for j in 0..=d {
            w[j] += alpha[i] * aug[i][j];
        }
    }
    w
}

/// Subgradient descent on (P) with steps 1/t (the objective is 1-strongly
/// convex): a brute-force upper bound of the optimum.
fn subgradient_best(x: &[f64], d: usize, y: &[bool], c: f64, steps: usize) -> f64 {
    let mut w = vec![0.0; d + 1];
    let mut best = f64::INFINITY;
    for t in 1..=steps {
        let mut g = w.clone();
        for (row, &l) in x.chunks_exact(d).zip(y) {
            let s = signed(l);
            let f: f64 = row.iter().zip(&w).map(|(p, q)| p * q).sum::<f64>() + w[d];
            if s * f < 1.0 {
                for j in 0..d {
                    g[j] -= c * s * row[j];
                }
                g[d] -= c * s;
            }
        }
        let eta = 1.0 / t as f64;
        for j in 0..=d {
            w[j] -= eta * g[j];
        }
        best = best.min(primal(x, d, y, &w[..d], w[d], c, 1.0));
    }
    best
}

#[test]
fn optimum_matches_independent_solvers() {
    let d = 3;
    let (x, y) = gaussian_classes(80, d, 1.0, 21);
    let z = Standardizer::fit(&x, d).unwrap().transform(&x);
    let c = 0.5;
    let model = LinearSvm::fit(&z, d, &y, &tight(c)).unwrap();
    let ours = primal(&z, d, &y, &model.weights, model.bias, c, 1.0);

    let w_ref = dense_dual_solver(&z, d, &y, c, 20_000);
    let reference = primal(&z, d, &y, &w_ref[..d], w_ref[d], c, 1.0);
    assert!(
        (ours - reference).abs() < 1e-6 * reference,
        "ours {ours} projected gradient {reference}"
    );
    let mut w_ours = model.weights.clone();
    w_ours.push(model.bias);
    for j in 0..=d {
        assert!(
            (w_ours[j] - w_ref[j]).abs() < 1e-3,
            "{w_ours:?} vs {w_ref:?}"
        );
    }

    let brute = subgradient_best(&z, d, &y, c, 20_000);
    assert!(
        ours <= brute + 1e-9,
        "ours {ours} above subgradient {brute}"
    );
    assert!(
        brute - ours < 1e-2 * ours,
        "subgradient {brute} far from {ours}"
    );
}

#[test]
fn shrinking_does_not_change_the_solution() {
    let d = 8;
    let (x, y) = gaussian_classes(2000, d, 0.8, 8);
    let z = Standardizer::fit(&x, d).unwrap().transform(&x);
    for c in [0.01, 0.3, 3.0] {
        let on = LinearSvm::fit(
            &z,
            d,
            &y,
            &SvmOptions {
                c,
                max_iterations: 1_000_000,
                ..SvmOptions::default()
            },
        )
        .unwrap();
        let off = LinearSvm::fit(
            &z,
            d,
            &y,
            &SvmOptions {
                c,
                max_iterations: 1_000_000,
                shrinking: false,
                ..SvmOptions::default()
            },
        )
        .unwrap();
        assert!(on.converged && off.converged, "C = {c}");
        let mut a = on.weights.clone();
        a.push(on.bias);
        let mut b = off.weights.clone();
        b.push(off.bias);
        let cos = cosine(&a, &b);
        assert!(cos > 0.9999, "C = {c}: cosine {cos}");
    }
}

#[test]
fn no_intercept_gives_zero_bias_and_intercept_scaling_is_used() {
    let d = 4;
    let (x, y) = gaussian_classes(400, d, 1.5, 3);
    let z = Standardizer::fit(&x, d).unwrap().transform(&x);
    let without = LinearSvm::fit(
        &z,
        d,
        &y,
        &SvmOptions {
            fit_intercept: false,
            ..tight(1.0)
        },
    )
    .unwrap();
    assert_eq!(without.bias, 0.0);
    // A shifted problem needs a bias: with a large intercept_scaling the
    // bias is barely regularised and recovers the shift.
    let shifted: Vec<f64> = z
        .chunks_exact(d)
        .flat_map(|r| {
            r.iter()
                .enumerate()
                .map(|(j, v)| v + if j == 0 { 5.0 } else { 0.0 })
        })
        .collect();
    let small = LinearSvm::fit(&shifted, d, &y, &tight(1.0)).unwrap();
    let large = LinearSvm::fit(
        &shifted,
        d,
        &y,
        &SvmOptions {
            intercept_scaling: 100.0,
            ..tight(1.0)
        },
    )
    .unwrap();
    let acc = |m: &LinearSvm| {
        m.predict(&shifted)
            .iter()
            .zip(&y)
            .filter(|(p, l)| p == l)
            .count() as f64
            / y.len() as f64
    };
    assert!(acc(&large) >= acc(&small) - 1e-12);
    assert!(acc(&large) > 0.8, "accuracy {}", acc(&large));
}

#[test]
fn standardizer_gives_zero_mean_unit_population_deviation() {
    let x = [
        1.0, 10.0, 5.0, 3.0, 10.0, 5.0, 5.0, 10.0, 5.0, 7.0, 10.0, 5.0,
    ];
    let s = Standardizer::fit(&x, 3).unwrap();
    assert_eq!(s.mean, vec![4.0, 10.0, 5.0]);
    assert!(
        (s.std[0] - 5f64.sqrt()).abs() < 1e-12,
        "ddof 0: {}",
        s.std[0]
    );
    assert_eq!(s.std[1], 1.0, "constant feature");
    let z = s.transform(&x);
    for j in 0..3 {
        let col: Vec<f64> = z.iter().skip(j).step_by(3).cloned().collect();
        let mean = col.iter().sum::<f64>() / 4.0;
        assert!(mean.abs() < 1e-12);
        if j == 0 {
            let var = col.iter().map(|v| v * v).sum::<f64>() / 4.0;
            assert!((var - 1.0).abs() < 1e-12);
        } else {
            assert!(col.iter().all(|&v| v == 0.0), "constant -> 0: {col:?}");
        }
    }
    let mut y = x.to_vec();
    s.transform_in_place(&mut y);
    assert_eq!(y, z);
    // A constant that is not exactly representable as a mean of sums.
    let c = vec![0.1; 7 * 2];
    let s = Standardizer::fit(&c, 2).unwrap();
    assert!(s.transform(&c).iter().all(|&v| v == 0.0));
}

#[test]
fn stratified_folds_are_balanced_and_seeded() {
    let y: Vec<bool> = (0..310).map(|i| i % 3 == 0).collect(); // 104 true, 206 false
    let folds = 10;
    let f = stratified_folds(&y, folds, 4).unwrap();
    assert_eq!(f.len(), y.len());
    let mut pos = vec![0; folds];
    let mut all = vec![0; folds];
    for (i, &k) in f.iter().enumerate() {
        assert!(k < folds);
        all[k] += 1;
        if y[i] {
            pos[k] += 1;
        }
    }
    for k in 0..folds {
        assert!((10..=11).contains(&pos[k]), "positives {pos:?}");
        let neg = all[k] - pos[k];
        assert!((20..=21).contains(&neg), "negatives in fold {k}: {neg}");
        assert!(all[k] == 31, "fold sizes {all:?}");
    }
    assert_eq!(f, stratified_folds(&y, folds, 4).unwrap());
    assert_ne!(f, stratified_folds(&y, folds, 5).unwrap());
}

#[test]
fn fits_are_deterministic_for_a_seed() {
    let d = 8;
    let (x, y) = gaussian_classes(1000, d, 1.0, 2);
    let z = Standardizer::fit(&x, d).unwrap().transform(&x);
    let o = SvmOptions::default();
    let a = LinearSvm::fit(&z, d, &y, &o).unwrap();
    let b = LinearSvm::fit(&z, d, &y, &o).unwrap();
    assert_eq!(a.weights, b.weights);
    assert_eq!(a.bias, b.bias);
    assert_eq!(a.iterations, b.iterations);
    let other = LinearSvm::fit(&z, d, &y, &SvmOptions { seed: 9, ..o }).unwrap();
    assert_ne!(a.weights, other.weights, "the seed orders the coordinates");
    assert!(cosine(&a.weights, &other.weights) > 0.999);
}

#[test]
fn cross_validation_is_independent_of_the_thread_count() {
    let d = 10;
    let (x, y) = gaussian_classes(2000, d, 1.0, 6);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let cv = cross_validate(&x, d, &y, &SvmOptions::default(), 10, 3).unwrap();
                let sel =
                    select_c(&x, d, &y, &[0.01, 0.1, 1.0], &SvmOptions::default(), 5, 3).unwrap();
                (
                    serde_json::to_string(&cv).unwrap(),
                    serde_json::to_string(&sel).unwrap(),
                )
            })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn cross_validation_scores_are_consistent() {
    let d = 10;
    let (x, y) = gaussian_classes(4000, d, 0.8, 12);
    let cv = cross_validate(&x, d, &y, &SvmOptions::default(), 10, 0).unwrap();
    assert_eq!(cv.folds.len(), 10);
    assert_eq!(cv.folds.iter().map(|f| f.n_test).sum::<usize>(), 4000);
    let mean = cv.folds.iter().map(|f| f.accuracy).sum::<f64>() / 10.0;
    assert!((cv.accuracy - mean).abs() < 1e-12);
    for f in &cv.folds {
        let balanced = 0.5 * (f.recall_rearranging + f.recall_non_rearranging);
        assert!((f.balanced_accuracy - balanced).abs() < 1e-12);
        // Balanced folds: accuracy = balanced accuracy up to one sample.
        assert!((f.accuracy - f.balanced_accuracy).abs() < 2.0 / f.n_test as f64);
    }
    assert!(
        cv.accuracy > 0.7 && cv.accuracy < 0.95,
        "accuracy {}",
        cv.accuracy
    );
    assert!(cv.accuracy_std > 0.0 && cv.accuracy_std < 0.05);

    // Standardisation happens inside the folds: an affine change of the
    // raw features changes nothing but rounding.
    let changed: Vec<f64> = x
        .chunks_exact(d)
        .flat_map(|r| {
            r.iter()
                .enumerate()
                .map(|(j, v)| v * 1e3 * (j + 1) as f64 - 7.0)
        })
        .collect();
    let cv2 = cross_validate(&changed, d, &y, &SvmOptions::default(), 10, 0).unwrap();
    assert!(
        (cv.accuracy - cv2.accuracy).abs() < 2e-3,
        "{} vs {}",
        cv.accuracy,
        cv2.accuracy
    );
}

#[test]
fn select_c_breaks_ties_towards_small_c() {
    // Widely separated classes: every C classifies all test points.
    let d = 2;
    let mut rng = StdRng::seed_from_u64(1);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for i in 0..200 {
        let label = i % 2 == 0;
        let m = if label { 8.0 } else { -8.0 };
        x.push(m + normal(&mut rng));
        x.push(normal(&mut rng));
        y.push(label);
    }
    let grid = [10.0, 1.0, 0.1];
    let sel = select_c(&x, d, &y, &grid, &SvmOptions::default(), 5, 0).unwrap();
    assert!(sel.grid.iter().all(|s| s.accuracy == 1.0));
    assert_eq!(sel.best_c, 0.1);
    assert_eq!(
        sel.grid.iter().map(|s| s.c).collect::<Vec<_>>(),
        grid.to_vec()
    );

    // Overlapping classes: the best C is the grid's arg max.
    let (x, y) = gaussian_classes(1000, 6, 0.9, 4);
    let grid = default_c_grid();
    let sel = select_c(&x, 6, &y, &grid[..5], &SvmOptions::default(), 5, 0).unwrap();
    let best = sel
        .grid
        .iter()
        .map(|s| s.accuracy)
        .fold(f64::NEG_INFINITY, f64::max);
    let chosen = sel.grid.iter().find(|s| s.c == sel.best_c).unwrap();
    assert_eq!(chosen.accuracy, best);
}

fn message(e: AnalysisError) -> String {
    e.to_string()
}

#[test]
fn bad_inputs_are_rejected_with_clear_errors() {
    let x = vec![0.0, 1.0, 1.0, 0.0, 2.0, 2.0];
    let y = vec![true, false, true];
    let o = SvmOptions::default();

    let mut bad = x.clone();
    bad[3] = f64::NAN;
    let e = LinearSvm::fit(&bad, 2, &y, &o).unwrap_err();
    assert!(matches!(e, AnalysisError::InvalidInput(_)));
    assert!(message(e).contains("row 1, column 1"));
    let e = Standardizer::fit(&[1.0, f64::INFINITY], 1).unwrap_err();
    assert!(message(e).contains("row 1, column 0"));

    let e = LinearSvm::fit(&x[..5], 2, &y, &o).unwrap_err();
    assert!(matches!(e, AnalysisError::InvalidInput(_)), "{e}");
    let e = LinearSvm::fit(&x, 2, &y[..2], &o).unwrap_err();
    assert!(message(e).contains("2 labels but x has 3 rows"));
    let e = LinearSvm::fit(&x, 0, &y, &o).unwrap_err();
    assert!(message(e).contains("n_features"));

    let e = LinearSvm::fit(&x, 2, &[true, true, true], &o).unwrap_err();
    assert!(matches!(e, AnalysisError::TooFewSamples(_)));
    assert!(message(e).contains("3 rearranging (true) and 0 non-rearranging"));

    for c in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = LinearSvm::fit(&x, 2, &y, &SvmOptions { c, ..o }).unwrap_err();
        assert!(message(e).contains("C must be positive"));
    }
    let e = LinearSvm::fit(
        &x,
        2,
        &y,
        &SvmOptions {
            tolerance: 0.0,
            ..o
        },
    )
    .unwrap_err();
    assert!(message(e).contains("tolerance"));
    let e = LinearSvm::fit(
        &x,
        2,
        &y,
        &SvmOptions {
            intercept_scaling: -1.0,
            ..o
        },
    )
    .unwrap_err();
    assert!(message(e).contains("intercept_scaling"));

    let e = stratified_folds(&y, 1, 0).unwrap_err();
    assert!(message(e).contains("at least 2 folds"));
    let e = stratified_folds(&y, 2, 0).unwrap_err();
    assert!(matches!(e, AnalysisError::TooFewSamples(_)));
    assert!(message(e).contains("2 rearranging and 1 non-rearranging"));
    let e = cross_validate(&x, 2, &y, &o, 2, 0).unwrap_err();
    assert!(matches!(e, AnalysisError::TooFewSamples(_)));
    let e = select_c(&x, 2, &y, &[], &o, 2, 0).unwrap_err();
    assert!(message(e).contains("empty"));
    let e = select_c(&x, 2, &y, &[1.0, -2.0], &o, 2, 0).unwrap_err();
    assert!(message(e).contains("C must be positive"));
    let e = Standardizer::fit(&[], 3).unwrap_err();
    assert!(matches!(e, AnalysisError::TooFewSamples(_)));
}

#[test]
#[should_panic(expected = "not whole rows")]
fn decision_function_panics_on_partial_rows() {
    let model = LinearSvm {
        weights: vec![1.0, 2.0],
        bias: 0.0,
        iterations: 0,
        converged: true,
    };
    model.decision_function(&[1.0, 2.0, 3.0]);
}
