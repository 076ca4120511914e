//! Entropies, binned rates, information measures, correlations and the
//! isoconfigurational finite-M corrections (paper Sec. III B).

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vmsoft_analysis::information::{
    bayesian_binary_entropy, binary_entropy, binned_rate, bootstrap_correlation, digamma,
    histogram, information, information_of_rates, isoconf_information, pearson, percentile_ranks,
    rate_by_percentile, spearman, wilson_interval, BinnedRate, Binning, CorrelationKind,
    IsoconfEstimator,
};
use vmsoft_analysis::AnalysisError;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn normal(rng: &mut StdRng) -> f64 {
    // Box-Muller; 1 - u avoids ln(0).
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

fn binomial(rng: &mut StdRng, n: u32, p: f64) -> u32 {
    (0..n).filter(|_| rng.random::<f64>() < p).count() as u32
}

#[test]
fn binary_entropy_values() {
    assert_eq!(binary_entropy(0.0), 0.0);
    assert_eq!(binary_entropy(1.0), 0.0);
    assert!(close(binary_entropy(0.5), 1.0, 1e-15));
    // H(1/4) = 2 - (3/4) log2 3.
    assert!(close(binary_entropy(0.25), 2.0 - 0.75 * 3f64.log2(), 1e-15));
    for p in [1e-6, 0.01, 0.3, 0.45] {
        assert!(close(binary_entropy(p), binary_entropy(1.0 - p), 1e-12));
    }
    // Small p: H ~ p (log2(1/p) + 1/ln 2) - p^2 / (2 ln 2) ...
    let p: f64 = 1e-10;
    let expected = p * (-p.log2() + 1.0 / std::f64::consts::LN_2);
    assert!((binary_entropy(p) - expected).abs() < 1e-9 * expected);
    assert_eq!(binary_entropy(-0.1), 0.0);
    assert!(binary_entropy(f64::NAN).is_nan());
}

#[test]
fn binning_edges_and_lookup() {
    let b = Binning::linear(0.0, 1.0, 4).unwrap();
    assert_eq!(b.edges, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
    assert_eq!(b.bins(), 4);
    assert_eq!(b.centres(), vec![0.125, 0.375, 0.625, 0.875]);
    assert_eq!(b.bin_of(0.0), Some(0));
    assert_eq!(b.bin_of(0.25), Some(1));
    assert_eq!(b.bin_of(0.2499), Some(0));
    assert_eq!(b.bin_of(1.0), Some(3));
    assert_eq!(b.bin_of(1.0 + 1e-12), None);
    assert_eq!(b.bin_of(-1e-12), None);
    assert_eq!(b.bin_of(f64::NAN), None);

    assert!(Binning::from_edges(vec![0.0, 1.0, 1.0]).is_err());
    assert!(Binning::from_edges(vec![0.0, 2.0, 1.0]).is_err());
    assert!(Binning::from_edges(vec![0.0]).is_err());
    assert!(Binning::from_edges(vec![0.0, f64::INFINITY]).is_err());
    assert!(Binning::linear(1.0, 1.0, 3).is_err());
    assert!(Binning::linear(0.0, 1.0, 0).is_err());

    // Equal-count edges: 0..100 in 4 bins of 25.
    let x: Vec<f64> = (0..100).rev().map(f64::from).collect();
    let q = Binning::quantile(&x, 4).unwrap();
    assert_eq!(q.edges, vec![0.0, 24.75, 49.5, 74.25, 99.0]);
    let labels = vec![false; x.len()];
    let rate = binned_rate(&x, &labels, &q).unwrap();
    assert_eq!(rate.counts, vec![25, 25, 25, 25]);
    assert_eq!(rate.out_of_range, 0);

    // Ties merge edges instead of producing empty bins.
    let tied = [1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 3.0];
    let q = Binning::quantile(&tied, 4).unwrap();
    assert!(q.edges.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(q.edges[0], 1.0);
    assert_eq!(*q.edges.last().unwrap(), 3.0);
    assert!(q.bins() < 4);
    assert!(matches!(
        Binning::quantile(&[2.0, 2.0], 3),
        Err(AnalysisError::TooFewSamples(_))
    ));

    // A tied maximum that is also a lower quantile gets a bin of its own:
    // the closed last bin merged it with the values below, so a binary x
    // that predicts the labels perfectly carried no information.
    let binary: Vec<f64> = (0..1000).map(|i| f64::from(i % 2)).collect();
    let labels: Vec<bool> = binary.iter().map(|&v| v == 1.0).collect();
    let q = Binning::quantile(&binary, 10).unwrap();
    let info = information(&binary, &labels, &q).unwrap();
    assert!((info.information - info.h_max).abs() < 1e-12, "{info:?}");
    let dice: Vec<f64> = (0..600).map(|i| f64::from(4 + i % 6)).collect();
    let q = Binning::quantile(&dice, 10).unwrap();
    let counts = binned_rate(&dice, &vec![false; 600], &q).unwrap().counts;
    let occupied: Vec<u64> = counts.into_iter().filter(|&c| c > 0).collect();
    assert_eq!(occupied, vec![100; 6], "{:?}", q.edges);
}

#[test]
fn binned_rate_and_wilson_intervals_by_hand() {
    let binning = Binning::from_edges(vec![0.0, 1.0, 2.0, 3.0, 4.0]).unwrap();
    // Bin 0: 10 cells, 3 events; bin 1: 4 cells, 0 events; bin 2: 4 cells,
    // all rearranging; bin 3: empty. One value out of range.
    let mut x = Vec::new();
    let mut r = Vec::new();
    for i in 0..10 {
        x.push(0.5);
        r.push(i < 3);
    }
    for _ in 0..4 {
        x.push(1.5);
        r.push(false);
    }
    for _ in 0..4 {
        x.push(2.5);
        r.push(true);
    }
    x.push(7.0);
    r.push(true);
    let rate = binned_rate(&x, &r, &binning).unwrap();
    assert_eq!(rate.counts, vec![10, 4, 4, 0]);
    assert_eq!(rate.events, vec![3, 0, 4, 0]);
    assert_eq!(rate.out_of_range, 1);
    assert_eq!(rate.centres, vec![0.5, 1.5, 2.5, 3.5]);

    // Bin 0: p = 0.3, binomial error sqrt(0.3 * 0.7 / 10); Wilson (z = 1):
    // centre (0.3 + 1/20) / (1 + 1/10), half sqrt(0.021 + 1/400) / 1.1.
    assert!(close(rate.rate[0].unwrap(), 0.3, 1e-15));
    assert!(close(rate.error[0].unwrap(), 0.021f64.sqrt(), 1e-15));
    let centre = 0.35 / 1.1;
    let half = 0.0235f64.sqrt() / 1.1;
    assert!(close(rate.lower[0].unwrap(), centre - half, 1e-15));
    assert!(close(rate.upper[0].unwrap(), centre + half, 1e-15));

    // Bin 1: no events: lower 0, upper 1/(n + 1) = 0.2, error = upper.
    assert_eq!(rate.rate[1], Some(0.0));
    assert_eq!(rate.lower[1], Some(0.0));
    assert!(close(rate.upper[1].unwrap(), 0.2, 1e-15));
    assert!(close(rate.error[1].unwrap(), 0.2, 1e-15));

    // Bin 2: all rearranged: upper 1, lower n/(n + 1) = 0.8.
    assert_eq!(rate.rate[2], Some(1.0));
    assert_eq!(rate.upper[2], Some(1.0));
    assert!(close(rate.lower[2].unwrap(), 0.8, 1e-15));
    assert!(close(rate.error[2].unwrap(), 0.2, 1e-15));

    // Empty bin: everything undefined (null in JSON, not NaN).
    assert_eq!(rate.rate[3], None);
    assert_eq!(rate.error[3], None);
    assert_eq!(rate.lower[3], None);
    assert_eq!(rate.upper[3], None);
    let json = serde_json::to_string(&rate).unwrap();
    assert!(json.contains("null"));
    let back: BinnedRate = serde_json::from_str(&json).unwrap();
    assert_eq!(back.counts, rate.counts);

    // Wilson interval of a large sample approaches p -/+ sqrt(p(1-p)/n).
    let (lo, hi) = wilson_interval(30_000, 100_000, 1.0);
    let se = (0.3f64 * 0.7 / 1e5).sqrt();
    assert!(close(lo, 0.3 - se, 1e-5) && close(hi, 0.3 + se, 1e-5));

    // Merging pools the counts.
    let merged = rate.merge(&rate).unwrap();
    assert_eq!(merged.counts, vec![20, 8, 8, 0]);
    assert_eq!(merged.events, vec![6, 0, 8, 0]);
    assert_eq!(merged.out_of_range, 2);
    assert!(close(merged.upper[1].unwrap(), 1.0 / 9.0, 1e-15));

    assert!(binned_rate(&x, &r[..3], &binning).is_err());
    assert!(BinnedRate::from_counts(&binning, vec![1, 1, 1, 1], vec![2, 0, 0, 0]).is_err());
    assert!(BinnedRate::from_counts(&binning, vec![1, 1], vec![0, 0]).is_err());
}

#[test]
fn histogram_is_normalised_with_poisson_errors() {
    let binning = Binning::from_edges(vec![0.0, 1.0, 3.0]).unwrap();
    let x = [0.2, 0.4, 0.6, 2.0, 9.0];
    let h = histogram(&x, &binning).unwrap();
    assert_eq!(h.counts, vec![3, 1]);
    assert_eq!(h.total, 4);
    assert_eq!(h.out_of_range, 1);
    assert!(close(h.density[0], 0.75, 1e-15));
    assert!(close(h.density[1], 0.125, 1e-15));
    assert!(close(h.density[0] * 1.0 + h.density[1] * 2.0, 1.0, 1e-15));
    assert!(close(h.error[0], 3f64.sqrt() / 4.0, 1e-15));
    assert!(close(h.error[1], 1.0 / 8.0, 1e-15));
    assert!(histogram(&[5.0], &binning).is_err());
}

#[test]
fn information_vanishes_exactly_for_a_flat_rate() {
    // Five bins of 20 cells, each with exactly 2 events: P_R(X) = <P_R>.
    let mut x = Vec::new();
    let mut r = Vec::new();
    for b in 0..5 {
        for i in 0..20 {
            x.push(b as f64 + 0.5);
            r.push(i % 10 == 3);
        }
    }
    let binning = Binning::linear(0.0, 5.0, 5).unwrap();
    let info = information(&x, &r, &binning).unwrap();
    assert_eq!(info.information, 0.0);
    assert_eq!(info.information_fraction, Some(0.0));
    assert!(close(info.mean_rate, 0.1, 1e-15));
    assert!(close(info.h_max, binary_entropy(0.1), 1e-15));
    assert_eq!(info.n, 100);
    assert_eq!(info.excluded, 0);
}

#[test]
fn information_of_an_unrelated_variable_is_sampling_noise() {
    let mut rng = StdRng::seed_from_u64(11);
    let n = 20_000;
    let x: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
    let r: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < 0.1).collect();
    let bins = 10;
    let binning = Binning::quantile(&x, bins).unwrap();
    let info = information(&x, &r, &binning).unwrap();
    // Expected plug-in bias ~ (bins - 1) / (2 N ln 2) bits.
    let bias = (bins - 1) as f64 / (2.0 * n as f64 * std::f64::consts::LN_2);
    assert!(info.information >= 0.0);
    assert!(
        info.information < 5.0 * bias,
        "I = {} for an unrelated variable (bias scale {bias})",
        info.information
    );
    // A variable that does decide the rate carries much more.
    let informative: Vec<f64> = r.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
    let binning = Binning::from_edges(vec![-0.5, 0.5, 1.5]).unwrap();
    let perfect = information(&informative, &r, &binning).unwrap();
    assert!(close(perfect.information, perfect.h_max, 1e-12));
    assert!(close(perfect.information_fraction.unwrap(), 1.0, 1e-12));
}

#[test]
fn information_of_a_two_level_toy_is_exact() {
    // Half the cells rearrange with probability a = 0.1, half with b = 0.4,
    // with counts chosen so that the binned rates are exactly a and b.
    let (a, b) = (0.1, 0.4);
    let mut x = Vec::new();
    let mut r = Vec::new();
    for i in 0..100 {
        x.push(0.0);
        r.push(i < 10);
        x.push(1.0);
        r.push(i < 40);
    }
    let binning = Binning::from_edges(vec![-0.5, 0.5, 1.5]).unwrap();
    let rate = binned_rate(&x, &r, &binning).unwrap();
    assert_eq!(rate.rate, vec![Some(a), Some(b)]);
    let info = information(&x, &r, &binning).unwrap();
    let mean = 0.5 * (a + b);
    let exact = binary_entropy(mean) - 0.5 * (binary_entropy(a) + binary_entropy(b));
    assert!(close(info.mean_rate, mean, 1e-15));
    assert!(close(info.information, exact, 1e-14));
    assert!(close(
        info.information_fraction.unwrap(),
        exact / binary_entropy(mean),
        1e-14
    ));
    // Per-cell rates give the same value.
    let rates: Vec<f64> = (0..200).map(|i| if i % 2 == 0 { a } else { b }).collect();
    assert!(close(
        information_of_rates(&rates, mean).unwrap(),
        exact,
        1e-14
    ));
    assert!(information_of_rates(&[0.5, 1.2], 0.5).is_err());
    assert!(information_of_rates(&[], 0.5).is_err());
    // No cell in range: an error, not NaN.
    let far = Binning::linear(5.0, 6.0, 2).unwrap();
    assert!(information(&x, &r, &far).is_err());
}

#[test]
fn percentile_ranks_average_ties() {
    let ranks = percentile_ranks(&[3.0, 1.0, 4.0, 1.0, 5.0]);
    assert_eq!(ranks, vec![0.5, 0.125, 0.75, 0.125, 1.0]);
    assert_eq!(percentile_ranks(&[2.0]), vec![0.5]);
    assert!(percentile_ranks(&[]).is_empty());
    assert_eq!(percentile_ranks(&[7.0, 7.0, 7.0]), vec![0.5, 0.5, 0.5]);
    // Signed zeros are equal values, so they tie.
    assert_eq!(percentile_ranks(&[-0.0, 0.0, 1.0]), vec![0.25, 0.25, 1.0]);

    // P_R against percentile: cells above the median all rearrange.
    let x: Vec<f64> = (0..100).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut sorted = x.clone();
    sorted.sort_by(f64::total_cmp);
    let median = 0.5 * (sorted[49] + sorted[50]);
    let r: Vec<bool> = x.iter().map(|&v| v > median).collect();
    let rate = rate_by_percentile(&x, &r, 2).unwrap();
    assert_eq!(rate.edges, vec![0.0, 0.5, 1.0]);
    assert_eq!(rate.counts, vec![50, 50]);
    assert_eq!(rate.events, vec![0, 50]);
}

#[test]
fn pearson_and_spearman_by_hand() {
    let x = [1.0, 2.0, 3.0, 4.0, 5.0];
    let y = [2.0, 4.0, 5.0, 4.0, 5.0];
    // sxy = 6, sxx = 10, syy = 6.
    assert!(close(pearson(&x, &y).unwrap(), 6.0 / 60f64.sqrt(), 1e-15));
    // Ranks of y: [0, 1.5, 3.5, 1.5, 3.5]: sxy = 7, sxx = 10, syy = 9.
    assert!(close(spearman(&x, &y).unwrap(), 7.0 / 90f64.sqrt(), 1e-15));
    // Monotone but non-linear: Spearman 1, Pearson below 1.
    let z: Vec<f64> = x.iter().map(|v: &f64| v.powi(4)).collect();
    assert!(close(spearman(&x, &z).unwrap(), 1.0, 1e-15));
    assert!(pearson(&x, &z).unwrap() < 0.99);
    let neg: Vec<f64> = x.iter().map(|v| -2.0 * v + 1.0).collect();
    assert!(close(pearson(&x, &neg).unwrap(), -1.0, 1e-15));
    assert_eq!(pearson(&x, &[1.0; 5]), None);
    assert_eq!(pearson(&x, &y[..4]), None);
    assert_eq!(pearson(&[1.0], &[2.0]), None);
    assert_eq!(spearman(&x, &[1.0, 2.0, f64::NAN, 4.0, 5.0]), None);
    // Scale-free: the sums of squares overflowed near 1e77 (r came out 0)
    // and underflowed near 1e-90 (r came out 1).
    for scale in [1e150, 1e77, 1e-90, 1e-150, 1e-300] {
        let (xs, ys): (Vec<f64>, Vec<f64>) = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a * scale, b * scale))
            .unzip();
        let r = pearson(&xs, &ys).unwrap();
        assert!(close(r, 6.0 / 60f64.sqrt(), 1e-14), "scale {scale}: {r}");
    }
}

fn bivariate_normal(n: usize, r: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut x = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for _ in 0..n {
        let (a, b) = (normal(&mut rng), normal(&mut rng));
        x.push(a);
        y.push(r * a + (1.0 - r * r).sqrt() * b);
    }
    (x, y)
}

#[test]
fn bootstrap_error_matches_the_normal_theory() {
    let (n, r) = (2000, 0.6);
    let (x, y) = bivariate_normal(n, r, 5);
    let c = bootstrap_correlation(&x, &y, CorrelationKind::Pearson, 400, 42).unwrap();
    let value = c.value.unwrap();
    let expected = (1.0 - r * r) / (n as f64).sqrt();
    assert!((value - r).abs() < 4.0 * expected, "r = {value}");
    let err = c.bootstrap_error.unwrap();
    assert!(
        (err / expected - 1.0).abs() < 0.15,
        "bootstrap error {err}, normal theory {expected}"
    );
    assert_eq!(c.resamples, 400);
    assert_eq!(c.valid_resamples, 400);
    // Spearman of bivariate normal data: rho_s = (6/pi) asin(r/2).
    let s = bootstrap_correlation(&x, &y, CorrelationKind::Spearman, 100, 1).unwrap();
    let rho = 6.0 / std::f64::consts::PI * (r / 2.0).asin();
    assert!((s.value.unwrap() - rho).abs() < 0.05);
    assert!(s.bootstrap_error.unwrap() > 0.3 * expected);
    assert!(bootstrap_correlation(&x, &y[..10], CorrelationKind::Pearson, 10, 1).is_err());
}

#[test]
fn bootstrap_refuses_non_finite_values_and_gives_no_error_bar_without_a_value() {
    let (x, y) = ([1.0, 2.0, f64::NAN, 4.0], [1.0, 2.0, 3.0, 5.0]);
    for kind in [CorrelationKind::Pearson, CorrelationKind::Spearman] {
        let err = bootstrap_correlation(&x, &y, kind, 100, 1).unwrap_err();
        assert!(err.to_string().contains("x[2] is NaN"), "{err}");
        let err =
            bootstrap_correlation(&y, &[0.0, f64::INFINITY, 1.0, 2.0], kind, 100, 1).unwrap_err();
        assert!(err.to_string().contains("y[1] is inf"), "{err}");
        // A constant variable: no coefficient, so no error bar either
        // (resamples are not drawn).
        let c = bootstrap_correlation(&[3.0; 4], &y, kind, 100, 1).unwrap();
        assert_eq!(
            (c.value, c.bootstrap_error, c.valid_resamples),
            (None, None, 0)
        );
    }
}

#[test]
fn bootstrap_is_independent_of_the_thread_count() {
    let (x, y) = bivariate_normal(500, 0.3, 9);
    let run = |threads: usize, seed: u64| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| bootstrap_correlation(&x, &y, CorrelationKind::Spearman, 64, seed).unwrap())
    };
    let one = run(1, 7);
    let two = run(2, 7);
    let three = run(3, 7);
    assert_eq!(
        one.bootstrap_error.unwrap().to_bits(),
        two.bootstrap_error.unwrap().to_bits()
    );
    assert_eq!(
        one.bootstrap_error.unwrap().to_bits(),
        three.bootstrap_error.unwrap().to_bits()
    );
    assert_ne!(
        one.bootstrap_error.unwrap().to_bits(),
        run(1, 8).bootstrap_error.unwrap().to_bits()
    );
}

#[test]
fn digamma_known_values() {
    let gamma = 0.577_215_664_901_532_9;
    assert!(close(digamma(1.0), -gamma, 1e-13));
    assert!(close(digamma(0.5), -1.963_510_026_021_423_5, 1e-13));
    assert!(close(digamma(10.0), 2.251_752_589_066_721, 1e-13));
    // psi(n) = -gamma + H_{n-1}.
    let h4 = 1.0 + 0.5 + 1.0 / 3.0;
    assert!(close(digamma(4.0), -gamma + h4, 1e-13));
    // psi(3/2) = 2 - gamma - 2 ln 2, and the reflection to psi(-1/2).
    let psi_3_2 = 2.0 - gamma - 2.0 * std::f64::consts::LN_2;
    assert!(close(digamma(1.5), psi_3_2, 1e-13));
    assert!(close(digamma(-0.5), psi_3_2, 1e-12));
    // Recurrence across the switch to the asymptotic series.
    for x in [0.01, 0.3, 2.7, 9.5, 9.999, 10.5, 123.4] {
        assert!(
            close(digamma(x + 1.0), digamma(x) + 1.0 / x, 1e-12),
            "x = {x}"
        );
    }
    assert!(digamma(0.0).is_nan());
    assert!(digamma(-2.0).is_nan());
}

#[test]
fn bayesian_entropy_is_the_posterior_mean() {
    // Uniform prior, no data: E[H] = psi(3) - psi(2) = 1/2 nat.
    assert!(close(
        bayesian_binary_entropy(0, 0, 1.0, 1.0),
        0.5 / std::f64::consts::LN_2,
        1e-13
    ));
    // Against numerical integration of H(p) p^(A-1) (1-p)^(B-1).
    for &(k, m, a, b) in &[(2u32, 9u32, 0.5, 0.5), (0, 30, 0.5, 0.5), (5, 12, 2.0, 3.0)] {
        let (pa, pb) = (a + k as f64, b + (m - k) as f64);
        let steps = 400_000;
        let (mut num, mut den) = (0.0, 0.0);
        // p = t^2 removes the p^(-1/2) singularity of the Jeffreys prior.
        for s in 0..steps {
            let t = (s as f64 + 0.5) / steps as f64;
            let p = t * t;
            let w = 2.0 * t * p.powf(pa - 1.0) * (1.0 - p).powf(pb - 1.0);
            num += w * binary_entropy(p);
            den += w;
        }
        let numeric = num / den;
        let analytic = bayesian_binary_entropy(k, m, a, b);
        assert!(
            close(analytic, numeric, 2e-5),
            "k = {k}, m = {m}: {analytic} vs {numeric}"
        );
    }
}

/// Synthetic isoconfigurational data: log-normal rates `median *
/// exp(width * g)`, `g ~ N(0, 1)`, `k_i ~ Binomial(M, p_i)`. Returns the
/// true I (from the p_i) and the estimates.
fn isoconf_trial(
    median: f64,
    width: f64,
    m: u32,
    seed: u64,
) -> (f64, vmsoft_analysis::information::IsoconfInformation) {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = 4000;
    let p: Vec<f64> = (0..n)
        .map(|_| (median * (width * normal(&mut rng)).exp()).min(0.9))
        .collect();
    let mean = p.iter().sum::<f64>() / n as f64;
    let truth = information_of_rates(&p, mean).unwrap();
    let k: Vec<u32> = p.iter().map(|&pi| binomial(&mut rng, m, pi)).collect();
    (truth, isoconf_information(&k, m, 0.5).unwrap())
}

#[test]
fn isoconf_corrections_reduce_the_finite_m_bias() {
    // Rates around 0.05, and rare events around 0.002 as in the paper's
    // Table 1 (H_max ~ 0.02 to 0.05).
    for (median, width) in [(0.05, 0.8), (0.002, 1.5)] {
        let mut previous: Option<[f64; 5]> = None;
        let mut first: Option<[f64; 5]> = None;
        for m in [10u32, 30, 100] {
            // Average the bias over a few independent configurations.
            let trials = 3;
            let mut bias = [0.0f64; 5];
            let mut truth_mean = 0.0;
            for t in 0..trials {
                let (truth, est) = isoconf_trial(median, width, m, 100 + t);
                let values = [
                    est.plug_in,
                    est.miller_madow,
                    est.bayesian,
                    est.beta_empirical_bayes.unwrap(),
                    est.nonparametric_empirical_bayes.unwrap(),
                ];
                for (b, v) in bias.iter_mut().zip(values) {
                    *b += (v - truth) / trials as f64;
                }
                truth_mean += truth / trials as f64;
                assert_eq!(
                    est.recommended,
                    IsoconfEstimator::NonparametricEmpiricalBayes
                );
                assert_eq!(
                    est.recommended_information,
                    est.nonparametric_empirical_bayes.unwrap()
                );
                assert!(close(
                    est.plug_in_bias_estimate,
                    est.plug_in - est.recommended_information,
                    1e-15
                ));
                assert!(est.beta_prior_alpha.unwrap() > 0.0);
                assert!(est.nonparametric_iterations > 0);
            }
            eprintln!(
                "median {median}, M = {m}: true I = {truth_mean:.5}, bias plug-in, MM, Bayes, \
                 Beta EB, NPMLE EB = {bias:.5?}"
            );
            // The plug-in estimate is biased high, the fixed Jeffreys prior
            // low (it pulls rare events towards p = 1/2).
            assert!(bias[0] > 0.0);
            assert!(bias[2] < 0.0);
            // Corrections that learn from the data beat the plug-in value
            // at small M.
            if m <= 30 {
                for e in [1, 3, 4] {
                    assert!(
                        bias[e].abs() < bias[0].abs(),
                        "M = {m}: estimator {e} bias {} not below plug-in {}",
                        bias[e],
                        bias[0]
                    );
                }
            }
            // The recommended estimate is far better than plug-in.
            assert!(
                bias[4].abs() < 0.2 * bias[0],
                "M = {m}: nonparametric bias {} vs plug-in {}",
                bias[4],
                bias[0]
            );
            assert!(bias[4].abs() < 0.3 * truth_mean);
            // Everything converges as M grows, except that the Beta prior's
            // shape mismatch leaves a bias that decays only once
            // M <P_R> >> 1 (not yet at M = 100 for rates around 0.002).
            if let Some(prev) = previous {
                for e in [0, 1, 2, 4] {
                    assert!(
                        bias[e].abs() < prev[e].abs() || bias[e].abs() < 1e-3,
                        "M = {m}: estimator {e} does not converge ({} after {})",
                        bias[e],
                        prev[e]
                    );
                }
            }
            if m == 10 {
                first = Some(bias);
            }
            if let (100, Some(first)) = (m, first) {
                for e in [0, 1, 2, 4] {
                    assert!(bias[e].abs() < first[e].abs(), "estimator {e}");
                }
            }
            previous = Some(bias);
        }
    }
}

#[test]
fn isoconf_edge_cases() {
    // Plug-in equals the per-cell information of k/M.
    let k = [0u32, 1, 3, 10, 2, 0];
    let est = isoconf_information(&k, 10, 0.5).unwrap();
    let rates: Vec<f64> = k.iter().map(|&v| v as f64 / 10.0).collect();
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    assert!(close(
        est.plug_in,
        information_of_rates(&rates, mean).unwrap(),
        1e-14
    ));
    assert!(close(est.mean_rate, 16.0 / 60.0, 1e-15));
    assert_eq!(est.n_cells, 6);
    assert_eq!(est.replicas, 10);
    // Miller-Madow subtracts 1/(2 M ln 2) for each cell with 0 < k < M.
    let mm = est.plug_in - 3.0 / 6.0 / (20.0 * std::f64::consts::LN_2);
    assert!(close(est.miller_madow, mm, 1e-14));

    // No events at all: nothing to learn.
    let none = isoconf_information(&[0, 0, 0], 5, 0.5).unwrap();
    assert_eq!(none.plug_in, 0.0);
    assert_eq!(none.beta_empirical_bayes, Some(0.0));
    assert_eq!(none.nonparametric_empirical_bayes, Some(0.0));
    assert_eq!(none.recommended_information, 0.0);
    // One replica: the spread over cells is not identifiable.
    let one = isoconf_information(&[0, 1, 0, 0], 1, 0.5).unwrap();
    assert_eq!(one.beta_empirical_bayes, None);
    assert_eq!(one.nonparametric_empirical_bayes, None);
    assert_eq!(one.recommended, IsoconfEstimator::Bayesian);
    // Identical cells (underdispersed counts): empirical Bayes gives 0.
    let same = isoconf_information(&[5; 50], 10, 0.5).unwrap();
    assert_eq!(same.beta_empirical_bayes, Some(0.0));
    // ... and the nonparametric estimate nearly so.
    assert!(same.nonparametric_empirical_bayes.unwrap().abs() < 0.02);

    assert!(isoconf_information(&[], 10, 0.5).is_err());
    assert!(isoconf_information(&[11], 10, 0.5).is_err());
    assert!(isoconf_information(&[1], 0, 0.5).is_err());
    assert!(isoconf_information(&[1], 10, 0.0).is_err());
    let json = serde_json::to_string(&est).unwrap();
    assert!(json.contains("\"recommended\":\"nonparametric_empirical_bayes\""));
}
