//! Weighted straight-line fits and the Arrhenius decomposition
//! `ln P_R(S) = Sigma(S) - DeltaE(S)/T` with its onset temperature
//! (paper Sec. III D).

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vmsoft_analysis::arrhenius::{arrhenius, onset_of_lines, weighted_linear_fit, LinearFit};
use vmsoft_analysis::information::{BinnedRate, Binning};
use vmsoft_analysis::AnalysisError;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn unweighted_fit_by_hand() {
    // x = 0..3, y = [1, 3, 4, 7]: Sxx = 5, Sxy = 9.5, slope 1.9, intercept
    // 0.9, residuals [0.1, 0.2, -0.7, 0.4], RSS = 0.7, s^2 = 0.35.
    let fit = weighted_linear_fit(&[0.0, 1.0, 2.0, 3.0], &[1.0, 3.0, 4.0, 7.0], None).unwrap();
    assert!(close(fit.slope, 1.9, 1e-14));
    assert!(close(fit.intercept, 0.9, 1e-14));
    assert!(close(fit.chi_squared, 0.7, 1e-14));
    assert_eq!(fit.degrees_of_freedom, 2);
    assert_eq!(fit.points, 4);
    assert!(!fit.weighted);
    assert!(close(fit.slope_error, 0.07f64.sqrt(), 1e-14));
    assert!(close(fit.intercept_error, 0.245f64.sqrt(), 1e-14));
    assert!(close(fit.covariance, -0.105, 1e-14));
    assert!(close(fit.predict(2.0), 4.7, 1e-14));
    // var(a + b x) = 0.245 - 2 x 0.105 + 0.07 x^2, at x = 1.5: 0.0875.
    assert!(close(fit.prediction_error(1.5), 0.0875f64.sqrt(), 1e-14));
}

#[test]
fn weighted_fit_equals_duplicated_points() {
    // Weight 1/sigma^2 = 3 on a point is the same estimate as three copies.
    let x = [0.0, 1.0, 2.0, 4.0];
    let y = [0.5, 1.1, 2.9, 4.2];
    let sigma = [1.0, 1.0 / 3f64.sqrt(), 1.0, 1.0];
    let weighted = weighted_linear_fit(&x, &y, Some(&sigma)).unwrap();
    let xd = [0.0, 1.0, 1.0, 1.0, 2.0, 4.0];
    let yd = [0.5, 1.1, 1.1, 1.1, 2.9, 4.2];
    let unit = [1.0; 6];
    let copies = weighted_linear_fit(&xd, &yd, Some(&unit)).unwrap();
    assert!(close(weighted.slope, copies.slope, 1e-13));
    assert!(close(weighted.intercept, copies.intercept, 1e-13));
    assert!(close(weighted.slope_error, copies.slope_error, 1e-13));
    assert!(close(weighted.chi_squared, copies.chi_squared, 1e-13));
    assert!(weighted.weighted);
    // Known sigma: var(slope) = 1 / sum w (x - x_w)^2, not rescaled.
    let x_w = (0.0 + 3.0 + 2.0 + 4.0) / 6.0;
    let sxx: f64 = [(0.0, 1.0), (1.0, 3.0), (2.0, 1.0), (4.0, 1.0)]
        .iter()
        .map(|(x, w)| w * (x - x_w) * (x - x_w))
        .sum();
    assert!(close(weighted.slope_error, (1.0 / sxx).sqrt(), 1e-14));
    // Exact data: exact parameters whatever the weights.
    let y_line: Vec<f64> = x.iter().map(|v| 2.5 - 0.75 * v).collect();
    let exact = weighted_linear_fit(&x, &y_line, Some(&sigma)).unwrap();
    assert!(close(exact.slope, -0.75, 1e-14) && close(exact.intercept, 2.5, 1e-14));
    assert!(exact.chi_squared < 1e-25);
}

#[test]
fn linear_fit_rejects_bad_input() {
    let x = [0.0, 1.0, 2.0];
    let y = [0.0, 1.0, 2.0];
    assert!(weighted_linear_fit(&x, &y[..2], None).is_err());
    assert!(weighted_linear_fit(&x, &y, Some(&[1.0, 1.0])).is_err());
    assert!(weighted_linear_fit(&x, &y, Some(&[1.0, 0.0, 1.0])).is_err());
    assert!(weighted_linear_fit(&[1.0, 1.0, 1.0], &y, None).is_err());
    assert!(weighted_linear_fit(&[0.0, f64::NAN, 1.0], &y, None).is_err());
    // Two points: fine with sigma, not without (no residual variance).
    assert!(weighted_linear_fit(&x[..2], &y[..2], Some(&[1.0, 1.0])).is_ok());
    assert!(matches!(
        weighted_linear_fit(&x[..2], &y[..2], None),
        Err(AnalysisError::TooFewSamples(_))
    ));
}

/// A binned rate with exactly `P` on each bin up to rounding `events =
/// round(n P)` of `n` cells per bin.
fn rate_of(binning: &Binning, p: &[f64], n: u64) -> BinnedRate {
    let events = p.iter().map(|&v| (n as f64 * v).round() as u64).collect();
    BinnedRate::from_counts(binning, vec![n; p.len()], events).unwrap()
}

const TEMPERATURES: [f64; 5] = [0.005, 0.004, 1.0 / 300.0, 0.0025, 0.002];

/// Lines `ln P = c - DeltaE_b (1/T - 1/T0)` that cross at `T0`, i.e.
/// `Sigma_b = c + DeltaE_b / T0`.
fn crossing_model(t0: f64, c: f64, delta_e: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let sigma: Vec<f64> = delta_e.iter().map(|de| c + de / t0).collect();
    let rates = TEMPERATURES
        .iter()
        .map(|t| {
            sigma
                .iter()
                .zip(delta_e)
                .map(|(s, de)| (s - de / t).exp())
                .collect()
        })
        .collect();
    (sigma, rates)
}

#[test]
fn exact_rates_recover_sigma_delta_e_and_onset() {
    let binning = Binning::linear(-2.5, 2.5, 5).unwrap();
    // Softer cells, lower barriers.
    let delta_e = [0.028, 0.024, 0.02, 0.016, 0.012];
    let (t0, c) = (0.01, 0.2f64.ln());
    let (sigma, p) = crossing_model(t0, c, &delta_e);
    let rates: Vec<BinnedRate> = p
        .iter()
        .map(|row| rate_of(&binning, row, 10u64.pow(18)))
        .collect();
    let fit = arrhenius(&TEMPERATURES, &rates).unwrap();
    assert_eq!(fit.bins.len(), 5);
    assert_eq!(fit.lines_used, 5);
    for (b, bin) in fit.bins.iter().enumerate() {
        assert!(close(bin.softness, -2.0 + b as f64, 1e-12));
        assert_eq!(bin.temperatures_used, 5);
        let (s, de) = (bin.sigma.unwrap(), bin.delta_e.unwrap());
        assert!(close(s, sigma[b], 1e-9), "Sigma {s} vs {}", sigma[b]);
        assert!(close(de, delta_e[b], 1e-9 * delta_e[b]), "DeltaE {de}");
        assert!(bin.sigma_error.unwrap() < 1e-6);
        assert!(bin.delta_e_error.unwrap() < 1e-9);
        let line = bin.fit.as_ref().unwrap();
        assert!(close(line.intercept, s, 0.0) && close(line.slope, -de, 0.0));
    }
    let onset = fit.onset_temperature.unwrap();
    assert!(close(onset, t0, 1e-9 * t0), "onset {onset}");
    assert!(fit.onset_temperature_error.unwrap() < 1e-6 * t0);
    assert!(fit.onset_temperature_jackknife_error.unwrap() < 1e-8 * t0);
    assert!(close(fit.onset_log_rate.unwrap(), c, 1e-8));
    assert!(fit.onset_spread.unwrap() < 1e-8);
    // The report is valid JSON.
    let json = serde_json::to_string(&fit).unwrap();
    assert!(json.contains("\"onset_temperature\""));
}

#[test]
fn binomial_noise_gives_unit_pulls() {
    let binning = Binning::linear(-2.5, 2.5, 5).unwrap();
    let delta_e = [0.0095, 0.008, 0.006, 0.004, 0.002];
    let (t0, c) = (0.01, 0.3f64.ln());
    let (sigma, p) = crossing_model(t0, c, &delta_e);
    let n = 10_000u64;
    let mut rng = StdRng::seed_from_u64(2024);
    let (mut pulls_sigma, mut pulls_de, mut pulls_t0) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..100 {
        let rates: Vec<BinnedRate> = p
            .iter()
            .map(|row| {
                let events = row
                    .iter()
                    .map(|&pb| (0..n).filter(|_| rng.random::<f64>() < pb).count() as u64)
                    .collect();
                BinnedRate::from_counts(&binning, vec![n; row.len()], events).unwrap()
            })
            .collect();
        let fit = arrhenius(&TEMPERATURES, &rates).unwrap();
        for (b, bin) in fit.bins.iter().enumerate() {
            pulls_sigma.push((bin.sigma.unwrap() - sigma[b]) / bin.sigma_error.unwrap());
            pulls_de.push((bin.delta_e.unwrap() - delta_e[b]) / bin.delta_e_error.unwrap());
        }
        pulls_t0.push((fit.onset_temperature.unwrap() - t0) / fit.onset_temperature_error.unwrap());
    }
    let stats = |v: &[f64]| {
        let m = v.len() as f64;
        let mean = v.iter().sum::<f64>() / m;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1.0)).sqrt();
        (mean, sd)
    };
    let (m_s, sd_s) = stats(&pulls_sigma);
    let (m_e, sd_e) = stats(&pulls_de);
    let (m_t, sd_t) = stats(&pulls_t0);
    eprintln!("pulls: Sigma {m_s:.3} +- {sd_s:.3}, DeltaE {m_e:.3} +- {sd_e:.3}, T0 {m_t:.3} +- {sd_t:.3}");
    for (mean, sd) in [(m_s, sd_s), (m_e, sd_e)] {
        assert!(mean.abs() < 0.2, "pull mean {mean}");
        assert!((0.85..1.15).contains(&sd), "pull width {sd}");
    }
    // The onset error (propagated with fixed weights) is about right.
    assert!(m_t.abs() < 0.4, "onset pull mean {m_t}");
    assert!((0.7..1.4).contains(&sd_t), "onset pull width {sd_t}");
}

#[test]
fn bins_without_enough_events_are_not_fitted() {
    let binning = Binning::linear(0.0, 3.0, 3).unwrap();
    let temperatures = [0.01, 0.02, 0.04];
    let counts = vec![1000, 1000, 0];
    let rates: Vec<BinnedRate> = [[10, 0, 0], [20, 0, 0], [40, 5, 0]]
        .iter()
        .map(|ev| BinnedRate::from_counts(&binning, counts.clone(), ev.to_vec()).unwrap())
        .collect();
    let fit = arrhenius(&temperatures, &rates).unwrap();
    assert_eq!(fit.bins[0].temperatures_used, 3);
    assert!(fit.bins[0].sigma.is_some());
    // One temperature with events: no line.
    assert_eq!(fit.bins[1].temperatures_used, 1);
    assert!(fit.bins[1].fit.is_none() && fit.bins[1].delta_e.is_none());
    // Empty bin.
    assert_eq!(fit.bins[2].temperatures_used, 0);
    assert!(fit.bins[2].sigma.is_none());
    // A single line has no onset.
    assert_eq!(fit.lines_used, 1);
    assert!(fit.onset_temperature.is_none());
    let json = serde_json::to_string(&fit).unwrap();
    assert!(json.contains("\"sigma\":null"));
}

#[test]
fn mismatched_inputs_are_errors() {
    let a = Binning::linear(0.0, 1.0, 2).unwrap();
    let b = Binning::linear(0.0, 1.1, 2).unwrap();
    let ra = BinnedRate::from_counts(&a, vec![10, 10], vec![1, 2]).unwrap();
    let rb = BinnedRate::from_counts(&b, vec![10, 10], vec![1, 2]).unwrap();
    assert!(matches!(
        arrhenius(&[0.1, 0.2], &[ra.clone(), rb]),
        Err(AnalysisError::InvalidInput(_))
    ));
    assert!(arrhenius(&[0.1], std::slice::from_ref(&ra)).is_err());
    assert!(arrhenius(&[0.1, 0.2, 0.3], &[ra.clone(), ra.clone()]).is_err());
    assert!(arrhenius(&[0.1, -0.2], &[ra.clone(), ra.clone()]).is_err());
    let mut broken = ra.clone();
    broken.counts.pop();
    assert!(arrhenius(&[0.1, 0.2], &[ra, broken]).is_err());
}

fn line(intercept: f64, slope: f64) -> LinearFit {
    LinearFit {
        slope,
        intercept,
        slope_error: 0.1,
        intercept_error: 0.1,
        covariance: 0.0,
        chi_squared: 0.0,
        degrees_of_freedom: 1,
        points: 3,
        weighted: true,
    }
}

#[test]
fn onset_of_lines_through_one_point_and_the_least_spread() {
    // Lines through (u0, y0) = (3, 2).
    let lines: Vec<LinearFit> = [1.0, 2.0, -1.0, 0.5]
        .iter()
        .map(|&s| line(2.0 - 3.0 * s, s))
        .collect();
    let onset = onset_of_lines(&lines).unwrap();
    assert!(close(onset.position, 3.0, 1e-12));
    assert!(close(onset.value, 2.0, 1e-12));
    assert!(onset.spread < 1e-12);
    assert!(onset.position_jackknife_error.unwrap() < 1e-12);
    assert_eq!(onset.lines, 4);

    // Lines without a common point: the closed form is the minimum of the
    // spread, checked against a scan.
    let lines = vec![line(0.0, 1.0), line(1.0, -0.5), line(-2.0, 0.3)];
    let onset = onset_of_lines(&lines).unwrap();
    let spread = |u: f64| {
        let y: Vec<f64> = lines.iter().map(|l| l.predict(u)).collect();
        let m = y.iter().sum::<f64>() / 3.0;
        y.iter().map(|v| (v - m).powi(2)).sum::<f64>() / 3.0
    };
    let best = (0..200_001)
        .map(|i| -10.0 + 20.0 * i as f64 / 200_000.0)
        .min_by(|a, b| spread(*a).total_cmp(&spread(*b)))
        .unwrap();
    assert!(close(onset.position, best, 1e-4));
    assert!(close(onset.spread, spread(onset.position).sqrt(), 1e-12));
    assert!(onset.position_jackknife_error.unwrap() > 0.0);

    // Parallel lines never cross; a single line has no onset.
    assert!(onset_of_lines(&[line(0.0, 1.0), line(1.0, 1.0)]).is_none());
    assert!(onset_of_lines(&[line(0.0, 1.0)]).is_none());
}
