//! Relaxation functions on synthetic trajectories with known answers:
//! `F_s(k, t)`, `Q(t)`, the MSD, cage-relative displacements and
//! `tau_alpha` (paper Fig. "StrDyn"(c); `docs/physics.md` sec. 8).

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use vmsoft_analysis::relaxation::{
    bessel_j0, log_spaced_lags, mean_squared_displacement, relaxation_functions, relaxation_time,
    self_intermediate_scattering, self_overlap, CageNeighbours, Correlator, MAX_LAGS_PER_DECADE,
};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn normal(rng: &mut StdRng) -> f64 {
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
}

/// Independent 2D Gaussian random walks: per frame each component moves by
/// `N(0, 2 D dt)`, plus an optional drift common to all cells with
/// coefficient `d_common`.
fn random_walks(
    cells: usize,
    frames: usize,
    d: f64,
    d_common: f64,
    dt: f64,
    seed: u64,
) -> Vec<Vec<[f64; 2]>> {
    let mut rng = StdRng::seed_from_u64(seed);
    let step = (2.0 * d * dt).sqrt();
    let step_common = (2.0 * d_common * dt).sqrt();
    let mut positions: Vec<[f64; 2]> = (0..cells)
        .map(|_| [rng.random::<f64>() * 30.0, rng.random::<f64>() * 30.0])
        .collect();
    let mut out = Vec::with_capacity(frames);
    out.push(positions.clone());
    for _ in 1..frames {
        let drift = [
            step_common * normal(&mut rng),
            step_common * normal(&mut rng),
        ];
        for p in positions.iter_mut() {
            p[0] += drift[0] + step * normal(&mut rng);
            p[1] += drift[1] + step * normal(&mut rng);
        }
        out.push(positions.clone());
    }
    out
}

/// Ring neighbours `i - 2, i - 1, i + 1, i + 2` (a stand-in for Voronoi
/// neighbours), the same at every frame.
fn ring_cages(cells: usize, frames: usize) -> Vec<CageNeighbours> {
    let lists: Vec<Vec<u32>> = (0..cells)
        .map(|i| {
            [cells - 2, cells - 1, 1, 2]
                .iter()
                .map(|&o| ((i + o) % cells) as u32)
                .collect()
        })
        .collect();
    vec![CageNeighbours::from_lists(&lists); frames]
}

/// `(1/pi) int_0^pi cos(x sin theta) d theta` by the trapezoid rule, which
/// converges exponentially for this periodic integrand.
fn j0_by_quadrature(x: f64) -> f64 {
    // Converged once 2m well exceeds x (error ~ J_2m(x)).
    let m = 400usize.max(x.abs() as usize + 100);
    let h = std::f64::consts::PI / m as f64;
    (0..m)
        .map(|j| (x * (j as f64 * h).sin()).cos())
        .sum::<f64>()
        / m as f64
}

#[test]
fn bessel_j0_values() {
    assert_eq!(bessel_j0(0.0), 1.0);
    assert!(close(bessel_j0(1.0), 0.765_197_686_557_966_6, 1e-15));
    assert!(bessel_j0(2.404_825_557_695_773).abs() < 1e-15);
    assert!(close(bessel_j0(10.0), -0.245_935_764_451_348_3, 1e-15));
    assert!(close(bessel_j0(-10.0), bessel_j0(10.0), 0.0));
    // Across the switches between series, recurrence and asymptotics.
    for i in 0..=1200 {
        let x = 0.05 * i as f64;
        let (a, b) = (bessel_j0(x), j0_by_quadrature(x));
        assert!(close(a, b, 5e-15), "J0({x}) = {a}, quadrature {b}");
    }
    for x in [1.999_999, 2.000_001, 24.999_99, 25.000_01, 80.3, 1234.5] {
        assert!(close(bessel_j0(x), j0_by_quadrature(x), 5e-15), "x = {x}");
    }
    // Inside and at both ends of every unit interval of the Chebyshev table
    // (2 to 25), and at random points over it.
    let mut rng = StdRng::seed_from_u64(5);
    let ends = (2..=25).flat_map(|a| {
        let a = a as f64;
        [a - 1e-12, a, a + 1e-12, a + 0.5]
    });
    for x in ends.chain((0..4000).map(|_| rng.random_range(2.0..25.0))) {
        let (a, b) = (bessel_j0(x), j0_by_quadrature(x));
        assert!(close(a, b, 5e-15), "J0({x}) = {a}, quadrature {b}");
    }
    assert_eq!(bessel_j0(f64::INFINITY), 0.0);
}

#[test]
fn log_spaced_lags_are_unique_and_cover_the_range() {
    assert_eq!(
        log_spaced_lags(100, 10),
        vec![1, 2, 3, 4, 5, 6, 8, 10, 13, 16, 20, 25, 32, 40, 50, 63, 79, 100]
    );
    assert_eq!(log_spaced_lags(7, 3), vec![1, 2, 5, 7]);
    assert_eq!(log_spaced_lags(1, 5), vec![1]);
    assert!(log_spaced_lags(0, 5).is_empty());
    let lags = log_spaced_lags(123_456, 7);
    assert!(lags.windows(2).all(|w| w[0] < w[1]));
    assert_eq!((lags[0], *lags.last().unwrap()), (1, 123_456));
}

#[test]
fn log_spaced_lags_skip_runs_of_one_lag_and_stay_bounded() {
    // Against every j in turn (the definition), where that is affordable.
    let one_by_one = |max_lag: usize, per_decade: usize| {
        let mut lags: Vec<usize> = Vec::new();
        for j in 0u64.. {
            let lag = 10f64.powf(j as f64 / per_decade as f64).round() as usize;
            if lag > max_lag {
                break;
            }
            if lags.last() != Some(&lag) {
                lags.push(lag);
            }
        }
        if lags.last() != Some(&max_lag) {
            lags.push(max_lag);
        }
        lags
    };
    for (max_lag, per_decade) in [
        (100, 10),
        (5000, 1),
        (5000, 37),
        (99_999, 200),
        (3000, 1000),
    ] {
        assert_eq!(
            log_spaced_lags(max_lag, per_decade),
            one_by_one(max_lag, per_decade),
            "max_lag {max_lag}, per_decade {per_decade}"
        );
    }
    // These ran for ever (an i32 counter that wrapped) or for seconds.
    let dense = log_spaced_lags(1000, 1_000_000_000);
    assert_eq!(dense, one_by_one(1000, MAX_LAGS_PER_DECADE));
    assert_eq!(dense[..430], (1..=430).collect::<Vec<_>>());
    let whole = log_spaced_lags(usize::MAX, usize::MAX);
    assert!(whole.len() < 20_000 && whole.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(*whole.last().unwrap(), usize::MAX);
}

#[test]
fn random_walks_match_the_gaussian_forms() {
    let (d, dt) = (0.01, 0.5);
    let frames = random_walks(1000, 400, d, 0.0, dt, 1);
    let mut lags = vec![0];
    lags.extend(log_spaced_lags(200, 8));
    let k = std::f64::consts::PI;
    let fs = self_intermediate_scattering(&frames, dt, k, &lags, 1, None).unwrap();
    let q = self_overlap(&frames, dt, 0.5, &lags, 1, None).unwrap();
    let msd = mean_squared_displacement(&frames, dt, &lags, 1, None).unwrap();
    assert_eq!(fs.lag_frames, lags);
    assert!(!fs.cage_relative);
    for (j, &lag) in lags.iter().enumerate() {
        let t = lag as f64 * dt;
        assert!(close(fs.lag_times[j], t, 1e-15));
        assert_eq!(fs.origins[j], 400 - lag);
        // 2D: <J0(k r)> = exp(-k^2 D t) for components of variance 2 D t.
        let expected_fs = (-k * k * d * t).exp();
        assert!(
            close(fs.values[j], expected_fs, 0.03),
            "F_s at t = {t}: {} vs {expected_fs}",
            fs.values[j]
        );
        // Q = P(|dr| < a) = 1 - exp(-a^2 / (4 D t)).
        let expected_q = if lag == 0 {
            1.0
        } else {
            1.0 - (-0.25 / (4.0 * d * t)).exp()
        };
        assert!(
            close(q.values[j], expected_q, 0.03),
            "Q at t = {t}: {} vs {expected_q}",
            q.values[j]
        );
        // MSD = 4 D t.
        let expected_msd = 4.0 * d * t;
        assert!(
            close(msd.values[j], expected_msd, 0.08 * expected_msd),
            "MSD at t = {t}: {} vs {expected_msd}",
            msd.values[j]
        );
    }
    assert_eq!(fs.values[0], 1.0);
    assert_eq!(q.values[0], 1.0);
    assert_eq!(msd.values[0], 0.0);

    // tau_alpha of F_s: exp(-k^2 D tau) = 1/e, tau = 1 / (k^2 D).
    let tau = relaxation_time(&fs, (-1.0f64).exp()).unwrap();
    let expected = 1.0 / (k * k * d);
    assert!(
        close(tau, expected, 0.1 * expected),
        "tau {tau} vs {expected}"
    );
}

#[test]
fn cage_relative_displacements_remove_a_common_drift() {
    let (cells, n_frames, dt) = (200, 120, 1.0);
    let frames = random_walks(cells, n_frames, 1e-4, 0.1, dt, 3);
    let cages = ring_cages(cells, n_frames);
    let k = std::f64::consts::PI;
    let lags = [5, 20, 60];
    let plain = self_intermediate_scattering(&frames, dt, k, &lags, 1, None).unwrap();
    let caged = self_intermediate_scattering(&frames, dt, k, &lags, 1, Some(&cages)).unwrap();
    assert!(caged.cage_relative);
    // Only the independent noise remains: relative displacements of
    // variance (1 + 1/4) 2 D t per component.
    for (j, &lag) in lags.iter().enumerate() {
        let expected = (-1.25 * k * k * 1e-4 * lag as f64 * dt).exp();
        assert!(
            close(caged.values[j], expected, 0.02),
            "cage-relative F_s {} vs {expected}",
            caged.values[j]
        );
    }
    assert!(
        plain.values[1].abs() < 0.3 && plain.values[2].abs() < 0.3,
        "plain F_s {:?}",
        plain.values
    );
    let q = self_overlap(&frames, dt, 0.5, &lags, 1, Some(&cages)).unwrap();
    assert!(q.values.iter().all(|&v| v > 0.99));

    // Without drift: dr_i minus the mean of 4 independent neighbours has
    // variance (1 + 1/4) times that of dr_i.
    let d = 0.01;
    let frames = random_walks(cells, n_frames, d, 0.0, dt, 4);
    let msd = mean_squared_displacement(&frames, dt, &[10, 30], 1, Some(&cages)).unwrap();
    for (j, t) in [10.0, 30.0].iter().enumerate() {
        let expected = 1.25 * 4.0 * d * t;
        assert!(
            close(msd.values[j], expected, 0.1 * expected),
            "cage MSD {} vs {expected}",
            msd.values[j]
        );
    }
    // Cells without neighbours keep their own displacement.
    let empty = vec![CageNeighbours::from_lists(&vec![Vec::new(); cells]); n_frames];
    let own = mean_squared_displacement(&frames, dt, &[10], 1, None).unwrap();
    let lonely = mean_squared_displacement(&frames, dt, &[10], 1, Some(&empty)).unwrap();
    assert_eq!(own.values, lonely.values);
}

#[test]
fn correlators_do_not_depend_on_the_thread_count() {
    let frames = random_walks(300, 60, 0.02, 0.0, 1.0, 5);
    let lags = log_spaced_lags(50, 5);
    let cages = ring_cages(300, 60);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                self_intermediate_scattering(&frames, 1.0, 2.0, &lags, 1, Some(&cages)).unwrap()
            })
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.values.iter().zip(&two.values) {
        assert_eq!(a.to_bits(), b.to_bits());
    }
}

#[test]
fn relaxation_time_of_an_exponential() {
    let tau = 137.0;
    let lags = log_spaced_lags(10_000, 10);
    let make = |lags: &[usize], f: &dyn Fn(f64) -> f64| {
        let lag_times: Vec<f64> = lags.iter().map(|&l| l as f64 * 0.5).collect();
        Correlator {
            lag_frames: lags.to_vec(),
            values: lag_times.iter().map(|&t| f(t)).collect(),
            origins: vec![1; lags.len()],
            lag_times,
            cage_relative: false,
        }
    };
    let c = make(&lags, &|t| (-t / tau).exp());
    let found = relaxation_time(&c, (-1.0f64).exp()).unwrap();
    assert!(close(found, tau, 0.01 * tau), "tau {found}");
    // A lag that hits the threshold exactly returns that lag's time.
    let exact = make(&[1, 2, 4], &|t| 1.0 - 0.25 * t);
    assert!(close(relaxation_time(&exact, 0.5).unwrap(), 2.0, 1e-12));
    // Linear interpolation from t = 0.
    let from_zero = make(&[0, 4], &|t| 1.0 - 0.25 * t);
    assert!(close(
        relaxation_time(&from_zero, 0.75).unwrap(),
        1.0,
        1e-12
    ));
    // Never below the threshold, or below it already at the first lag.
    assert_eq!(relaxation_time(&make(&lags, &|_| 0.9), 0.5), None);
    assert_eq!(relaxation_time(&make(&lags, &|_| 0.1), 0.5), None);
}

#[test]
fn invalid_trajectories_are_errors() {
    let frames = random_walks(10, 5, 0.01, 0.0, 1.0, 6);
    assert!(self_overlap(&frames, 1.0, 0.5, &[5], 1, None).is_err());
    assert!(self_overlap(&frames, 0.0, 0.5, &[1], 1, None).is_err());
    assert!(self_overlap(&frames, 1.0, 0.0, &[1], 1, None).is_err());
    assert!(self_overlap(&[], 1.0, 0.5, &[], 1, None).is_err());
    let mut ragged = frames.clone();
    ragged[3].pop();
    assert!(mean_squared_displacement(&ragged, 1.0, &[1], 1, None).is_err());
    let cages = ring_cages(10, 4);
    assert!(mean_squared_displacement(&frames, 1.0, &[1], 1, Some(&cages)).is_err());
    let mut bad = ring_cages(10, 5);
    bad[2].cells[0] = 10;
    assert!(mean_squared_displacement(&frames, 1.0, &[1], 1, Some(&bad)).is_err());
    let wrong_rows = vec![ring_cages(9, 1).remove(0); 5];
    assert!(mean_squared_displacement(&frames, 1.0, &[1], 1, Some(&wrong_rows)).is_err());
    assert!(self_intermediate_scattering(&frames, 1.0, f64::NAN, &[1], 1, None).is_err());
}

/// Cage lists that differ from frame to frame: cell `i`'s neighbours at
/// frame `t` are `i + 1 + (t mod 3)` and `i + 2 + (t mod 3)` (mod `cells`).
fn shifting_cages(cells: usize, frames: impl Iterator<Item = usize>) -> Vec<CageNeighbours> {
    frames
        .map(|t| {
            let lists: Vec<Vec<u32>> = (0..cells)
                .map(|i| (1..=2).map(|o| ((i + o + t % 3) % cells) as u32).collect())
                .collect();
            CageNeighbours::from_lists(&lists)
        })
        .collect()
}

#[test]
fn strided_origins_average_over_every_stride_th_frame() {
    let (cells, n_frames, dt) = (40, 23, 0.5);
    let frames = random_walks(cells, n_frames, 0.02, 0.01, dt, 9);
    let lags = [1, 4, 10, 22];
    for stride in [1, 2, 5, 22, 40] {
        let origins: Vec<usize> = (0..n_frames).step_by(stride).collect();
        let cages = shifting_cages(cells, origins.iter().copied());
        let plain = mean_squared_displacement(&frames, dt, &lags, stride, None).unwrap();
        let caged = mean_squared_displacement(&frames, dt, &lags, stride, Some(&cages)).unwrap();
        for (j, &lag) in lags.iter().enumerate() {
            // By hand: the origins t0 = 0, s, 2s, ... with t0 + lag < F.
            let used: Vec<usize> = origins
                .iter()
                .copied()
                .filter(|&t0| t0 + lag < n_frames)
                .collect();
            assert!(!used.is_empty());
            assert_eq!(plain.origins[j], used.len(), "stride {stride}, lag {lag}");
            assert_eq!(caged.origins[j], used.len());
            let (mut own, mut relative) = (0.0, 0.0);
            for &t0 in &used {
                let dr = |i: usize| {
                    let (a, b) = (frames[t0][i], frames[t0 + lag][i]);
                    [b[0] - a[0], b[1] - a[1]]
                };
                for i in 0..cells {
                    let d = dr(i);
                    own += d[0] * d[0] + d[1] * d[1];
                    let nb: Vec<usize> = (1..=2).map(|o| (i + o + t0 % 3) % cells).collect();
                    let mx = nb.iter().map(|&k| dr(k)[0]).sum::<f64>() / 2.0;
                    let my = nb.iter().map(|&k| dr(k)[1]).sum::<f64>() / 2.0;
                    relative += (d[0] - mx).powi(2) + (d[1] - my).powi(2);
                }
            }
            let norm = (used.len() * cells) as f64;
            assert!(close(plain.values[j], own / norm, 1e-12 * own / norm));
            assert!(close(
                caged.values[j],
                relative / norm,
                1e-12 * relative / norm
            ));
        }
    }
    // A stride of 0, and cage lists for every frame where every other one
    // is an origin, are refused, naming the problem.
    let err = self_overlap(&frames, dt, 0.5, &[1], 0, None).unwrap_err();
    assert!(err.to_string().contains("origin stride"), "{err}");
    let every_frame = shifting_cages(cells, 0..n_frames);
    let err = self_overlap(&frames, dt, 0.5, &[1], 2, Some(&every_frame)).unwrap_err();
    assert!(err.to_string().contains("12 origin frames"), "{err}");
    // A bad list is named by its frame, not by its place among the origins.
    let mut bad = shifting_cages(cells, (0..n_frames).step_by(5));
    bad[2].cells[0] = cells as u32;
    let err = self_overlap(&frames, dt, 0.5, &[1], 5, Some(&bad)).unwrap_err();
    assert!(err.to_string().contains("frame 10:"), "{err}");
}

#[test]
fn one_pass_gives_the_separate_functions_bit_for_bit() {
    let (cells, n_frames, dt) = (50, 40, 0.25);
    // Large moves too, so that J0 is evaluated on all its branches.
    let frames = random_walks(cells, n_frames, 0.5, 0.2, dt, 4);
    let lags = log_spaced_lags(n_frames - 1, 7);
    let (a, k) = (0.4, 5.0);
    for stride in [1, 3] {
        let mut cages = shifting_cages(cells, (0..n_frames).step_by(stride));
        // Cell 0 without neighbours at the first origin: it keeps its own
        // displacement there.
        let mut lists: Vec<Vec<u32>> = (0..cells)
            .map(|i| cages[0].neighbours(i).to_vec())
            .collect();
        lists[0].clear();
        cages[0] = CageNeighbours::from_lists(&lists);
        let bits = |c: &Correlator| c.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for cage in [None, Some(&cages[..])] {
            let all = relaxation_functions(&frames, dt, a, k, &lags, stride, cage).unwrap();
            let overlap = self_overlap(&frames, dt, a, &lags, stride, cage).unwrap();
            let scattering =
                self_intermediate_scattering(&frames, dt, k, &lags, stride, cage).unwrap();
            let msd = mean_squared_displacement(&frames, dt, &lags, stride, cage).unwrap();
            let [o, s, m] = match (&all.cage_relative, cage) {
                (Some(c), Some(_)) => [&c[0], &c[1], &c[2]],
                (None, None) => [&all.overlap, &all.scattering, &all.msd],
                _ => panic!("cage-relative functions exactly when cages are given"),
            };
            for (fused, separate) in [(o, &overlap), (s, &scattering), (m, &msd)] {
                assert_eq!(bits(fused), bits(separate), "stride {stride}");
                assert_eq!(fused.origins, separate.origins);
                assert_eq!(fused.lag_frames, separate.lag_frames);
                assert_eq!(fused.cage_relative, separate.cage_relative);
            }
            if cage.is_some() {
                // The plain ones come out of the same pass unchanged.
                let plain = self_overlap(&frames, dt, a, &lags, stride, None).unwrap();
                assert_eq!(bits(&all.overlap), bits(&plain));
                let plain = mean_squared_displacement(&frames, dt, &lags, stride, None).unwrap();
                assert_eq!(bits(&all.msd), bits(&plain));
            }
        }
    }
    assert!(relaxation_functions(&frames, dt, 0.0, k, &lags, 1, None).is_err());
    assert!(relaxation_functions(&frames, dt, a, f64::INFINITY, &lags, 1, None).is_err());
    assert!(relaxation_functions(&frames, dt, a, k, &lags, 0, None).is_err());
}
