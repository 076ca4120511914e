//! Physics of the integrators: exact free-particle limits, minimisation,
//! reproducibility across threads and checkpoints, and hard cases.

use rand::{Rng, SeedableRng};
use vmsoft_dynamics::{Dynamics, DynamicsError, Integrator, Motion, Simulation, VoronoiModel};
use vmsoft_geometry::PeriodicBox;

fn random_points(n: usize, b: &PeriodicBox, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| [rng.random::<f64>() * b.lx(), rng.random::<f64>() * b.ly()])
        .collect()
}

/// Random points relaxed to a tissue-like state (a raw random start is stiff).
fn relaxed_points(n: usize, b: &PeriodicBox, seed: u64) -> Vec<[f64; 2]> {
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut sim = Simulation::new(
        &random_points(n, b, seed),
        *b,
        &model,
        thermal(0.0, 0.01, 0),
    )
    .unwrap();
    sim.minimize(1e-2, 3000).unwrap();
    sim.positions()
}

fn thermal(temperature: f64, dt: f64, seed: u64) -> Dynamics {
    Dynamics {
        motion: Motion::Thermal {
            temperature,
            integrator: Integrator::EulerMaruyama,
        },
        mu: 1.0,
        dt,
        seed,
    }
}

fn msd(start: &[[f64; 2]], now: &[[f64; 2]]) -> f64 {
    start
        .iter()
        .zip(now)
        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
        .sum::<f64>()
        / start.len() as f64
}

#[test]
fn free_brownian_particles_diffuse_with_4_mu_t() {
    let n = 10_000;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let free = VoronoiModel::monodisperse(n, 3.8, 1.0, 0.0, 0.0).unwrap();
    for integrator in [Integrator::EulerMaruyama, Integrator::LeimkuhlerMatthews] {
        let mut d = thermal(0.02, 0.01, 5);
        d.motion = Motion::Thermal {
            temperature: 0.02,
            integrator,
        };
        let mut sim = Simulation::new(&random_points(n, &b, 1), b, &free, d).unwrap();
        let start = sim.unwrapped_positions();
        for _ in 0..100 {
            sim.step().unwrap();
        }
        let expected = 4.0 * 1.0 * 0.02 * sim.time();
        let measured = msd(&start, &sim.unwrapped_positions());
        assert!(
            (measured / expected - 1.0).abs() < 0.03,
            "{integrator:?}: MSD {measured} vs {expected}"
        );
        assert!(sim.topology_counters().flips > 1000);
    }
}

#[test]
fn free_active_particles_follow_the_persistent_random_walk() {
    let n = 10_000;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let free = VoronoiModel::monodisperse(n, 3.8, 1.0, 0.0, 0.0).unwrap();
    let (v0, dr) = (0.2, 1.0);
    let d = Dynamics {
        motion: Motion::Active {
            v0,
            dr,
            temperature: 0.0,
        },
        mu: 1.0,
        dt: 0.005,
        seed: 9,
    };
    assert!((d.effective_temperature() - v0 * v0 / 2.0).abs() < 1e-15);
    let mut sim = Simulation::new(&random_points(n, &b, 2), b, &free, d).unwrap();
    let start = sim.unwrapped_positions();
    for _ in 0..400 {
        sim.step().unwrap();
    }
    let t = sim.time();
    let expected = 2.0 * v0 * v0 / (dr * dr) * (dr * t - 1.0 + (-dr * t).exp());
    let measured = msd(&start, &sim.unwrapped_positions());
    assert!(
        (measured / expected - 1.0).abs() < 0.03,
        "MSD {measured} vs {expected}"
    );
}

#[test]
fn active_particles_with_translational_noise_diffuse_at_their_effective_temperature() {
    // MSD = 4 mu T_eff t - 2 v0^2 / Dr^2 (1 - exp(-Dr t)), T_eff = T + v0^2 / (2 mu Dr):
    // T_eff once left out T, so runs of different T shared one state point.
    let n = 10_000;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let free = VoronoiModel::monodisperse(n, 3.8, 1.0, 0.0, 0.0).unwrap();
    let (v0, dr) = (0.5, 5.0);
    let d = Dynamics {
        motion: Motion::Active {
            v0,
            dr,
            temperature: 0.025,
        },
        mu: 1.0,
        dt: 0.005,
        seed: 4,
    };
    let mut sim = Simulation::new(&random_points(n, &b, 3), b, &free, d).unwrap();
    let start = sim.unwrapped_positions();
    for _ in 0..800 {
        sim.step().unwrap();
    }
    let t = sim.time();
    let persistence = 2.0 * v0 * v0 / (dr * dr) * (1.0 - (-dr * t).exp());
    let expected = 4.0 * d.effective_temperature() * t - persistence;
    let measured = msd(&start, &sim.unwrapped_positions());
    assert!(
        (measured / expected - 1.0).abs() < 0.03,
        "MSD {measured} vs {expected}"
    );
}

#[test]
fn minimisation_reaches_a_true_local_minimum_monotonically() {
    for (n, p0, seed) in [(64usize, 3.7, 1u64), (100, 3.85, 2)] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
        let start = random_points(n, &b, seed);
        let mut sim = Simulation::new(&start, b, &model, thermal(0.0, 0.05, 0)).unwrap();
        let mut last = sim.energy();
        let mut converged = false;
        for _ in 0..400 {
            let report = sim.minimize(1e-10, 50).unwrap();
            assert!(
                report.energy <= last + 1e-12 * last.abs().max(1.0),
                "energy rose"
            );
            last = report.energy;
            if report.converged {
                converged = true;
                break;
            }
        }
        assert!(converged, "N={n}: not converged, E={last}");
        // Small random perturbations raise the energy.
        let minimum = sim.positions();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed + 50);
        for _ in 0..5 {
            let perturbed: Vec<[f64; 2]> = minimum
                .iter()
                .map(|p| {
                    [
                        p[0] + 1e-4 * (rng.random::<f64>() - 0.5),
                        p[1] + 1e-4 * (rng.random::<f64>() - 0.5),
                    ]
                })
                .collect();
            let probe = Simulation::new(&perturbed, b, &model, thermal(0.0, 0.05, 0)).unwrap();
            assert!(
                probe.energy() > last,
                "a perturbation lowered E: {} < {last}",
                probe.energy()
            );
        }
    }
}

fn run_steps(threads: usize, steps: usize) -> (Vec<[f64; 2]>, Vec<vmsoft_dynamics::T1Event>) {
    // Large enough that every pass of a step runs on the pool (from 2048 cells,
    // twice `PARALLEL_GRAIN`) in several chunks, and prefetches (from 8192).
    let n = 9000;
    assert!(vmsoft_geometry::kernel::prefetch_pays(n));
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| {
            let mut sim =
                Simulation::new(&relaxed_points(n, &b, 3), b, &model, thermal(0.01, 0.01, 4))
                    .unwrap();
            for _ in 0..steps {
                sim.step().unwrap();
            }
            (sim.unwrapped_positions(), sim.take_t1_events())
        })
}

#[test]
fn trajectories_are_bit_identical_for_any_thread_count() {
    let (p1, e1) = run_steps(1, 40);
    assert!(!e1.is_empty());
    for threads in [2, 3] {
        let (p2, e2) = run_steps(threads, 40);
        assert_eq!(e1, e2);
        for (a, b) in p1.iter().zip(&p2) {
            assert_eq!(a[0].to_bits(), b[0].to_bits());
            assert_eq!(a[1].to_bits(), b[1].to_bits());
        }
    }
}

#[test]
fn resuming_from_a_checkpoint_is_bit_identical() {
    let n = 500;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.75, 1.0, 1.0, 1.0).unwrap();
    for motion in [
        Motion::Thermal {
            temperature: 0.01,
            integrator: Integrator::LeimkuhlerMatthews,
        },
        Motion::Active {
            v0: 0.3,
            dr: 1.0,
            temperature: 0.0,
        },
    ] {
        let d = Dynamics {
            motion,
            mu: 1.0,
            dt: 0.01,
            seed: 77,
        };
        let mut straight = Simulation::new(&relaxed_points(n, &b, 8), b, &model, d).unwrap();
        let mut first = straight.clone();
        for _ in 0..80 {
            straight.step().unwrap();
        }
        for _ in 0..30 {
            first.step().unwrap();
        }
        let state = first.checkpoint();
        drop(first);
        let mut resumed = Simulation::resume(b, &model, d, state).unwrap();
        for _ in 0..50 {
            resumed.step().unwrap();
        }
        assert_eq!(straight.step_count(), resumed.step_count());
        assert_eq!(straight.energy().to_bits(), resumed.energy().to_bits());
        let (a, c) = (
            straight.unwrapped_positions(),
            resumed.unwrapped_positions(),
        );
        assert!(a.iter().zip(&c).all(|(x, y)| x == y));
        assert_eq!(straight.angles(), resumed.angles());
    }
}

#[test]
fn very_high_temperature_keeps_a_valid_triangulation() {
    let n = 400;
    let b = PeriodicBox::square(20.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut sim = Simulation::new(
        &relaxed_points(n, &b, 12),
        b,
        &model,
        thermal(1.0, 0.0005, 1),
    )
    .unwrap();
    for _ in 0..1000 {
        sim.step().unwrap();
    }
    let c = sim.topology_counters();
    assert!(c.flips > 10_000, "{c:?}");
    assert!(
        c.substeps > 0,
        "expected some inverted-triangle repairs: {c:?}"
    );
    let total: f64 = sim.areas().iter().sum();
    assert!((total - b.area()).abs() < 1e-9 * b.area());
}

#[test]
fn a_move_beyond_a_quarter_box_is_refused_before_anything_moves() {
    // Noise of rms sqrt(2 T dt) = 45 in a box of side 16 (the integrators
    // flag the move; the check names the cell), with every integrator.
    let n = 256;
    let b = PeriodicBox::square(16.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let active = Motion::Active {
        v0: 0.1,
        dr: 1.0,
        temperature: 1e5,
    };
    let lm = Motion::Thermal {
        temperature: 1e5,
        integrator: Integrator::LeimkuhlerMatthews,
    };
    for motion in [thermal(1e5, 0.01, 2).motion, lm, active] {
        let d = Dynamics {
            motion,
            ..thermal(1e5, 0.01, 2)
        };
        let mut sim = Simulation::new(&relaxed_points(n, &b, 13), b, &model, d).unwrap();
        let (before, angles) = (sim.unwrapped_positions(), sim.angles());
        match sim.step() {
            Err(DynamicsError::BlowUp(msg)) => assert!(msg.contains("quarter box"), "{msg}"),
            other => panic!("expected a blow-up error, got {other:?}"),
        }
        assert_eq!(sim.unwrapped_positions(), before);
        assert_eq!(sim.angles(), angles, "a refused step turned the polarities");
        assert_eq!(sim.step_count(), 0);
    }
}

#[test]
fn too_large_a_time_step_is_a_clear_error() {
    let n = 256;
    let b = PeriodicBox::square(16.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut sim = Simulation::new(
        &relaxed_points(n, &b, 13),
        b,
        &model,
        thermal(0.01, 50.0, 1),
    )
    .unwrap();
    let mut outcome = Ok(());
    for _ in 0..10 {
        outcome = sim.step();
        if outcome.is_err() {
            break;
        }
    }
    match outcome {
        Err(DynamicsError::BlowUp(msg)) => assert!(msg.contains("time step"), "{msg}"),
        other => panic!("expected a blow-up error, got {other:?}"),
    }
}

#[test]
fn extreme_target_shape_indices_run() {
    for p0 in [3.0, 5.0] {
        let n = 256;
        let b = PeriodicBox::square(16.0).unwrap();
        let model = VoronoiModel::monodisperse(n, p0, 1.0, 1.0, 1.0).unwrap();
        let mut sim = Simulation::new(
            &relaxed_points(n, &b, 14),
            b,
            &model,
            thermal(0.002, 0.01, 2),
        )
        .unwrap();
        for _ in 0..500 {
            sim.step().unwrap();
        }
        assert!(sim.energy().is_finite());
    }
}

#[test]
fn invalid_parameters_are_named() {
    let b = PeriodicBox::square(4.0).unwrap();
    let model = VoronoiModel::monodisperse(16, 3.8, 1.0, 1.0, 1.0).unwrap();
    let pts = random_points(16, &b, 1);
    for (d, key) in [
        (thermal(-1.0, 0.01, 0), "temperature"),
        (thermal(0.1, 0.0, 0), "dt"),
        (thermal(f64::NAN, 0.01, 0), "temperature"),
    ] {
        let err = Simulation::new(&pts, b, &model, d).unwrap_err().to_string();
        assert!(err.contains(key), "{err}");
    }
}

#[test]
fn random_starts_relax_below_the_drift_target() {
    // Random starts that FIRE failed to relax (reported on N = 64..256, seeds 0-19).
    for (n, seed) in [(64usize, 0u64), (128, 3), (256, 7), (128, 11), (64, 19)] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        for (p0, k) in [(3.75, 1.0), (3.85, 2.0)] {
            let model = VoronoiModel::monodisperse(n, p0, 1.0, k, k).unwrap();
            let mut sim = Simulation::new(
                &random_points(n, &b, seed),
                b,
                &model,
                thermal(0.002, 0.01, 1),
            )
            .unwrap();
            let e0 = sim.energy();
            let drift = sim.relax(0.1, 20_000).unwrap();
            assert!(sim.energy() <= e0);
            let fmax = sim
                .forces()
                .iter()
                .map(|f| libm::hypot(f[0], f[1]))
                .fold(0.0, f64::max);
            assert_eq!(drift, 0.01 * fmax);
            assert!(drift < 0.5, "N={n} seed={seed} p0={p0}: drift {drift}");
            sim.restart_clock();
            for _ in 0..50 {
                sim.step().unwrap();
            }
        }
    }
}

/// Largest distance between two sets of unwrapped positions.
fn max_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

#[test]
fn coupled_noise_follows_the_fine_runs_brownian_path() {
    // Free particles under Euler-Maruyama move by the summed noise alone, so a
    // run at dt coupled to refinement k lands exactly where the run at dt/k
    // does after the same time, up to rounding.
    let n = 400;
    let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
    let free = VoronoiModel::monodisperse(n, 3.8, 1.0, 0.0, 0.0).unwrap();
    let start = random_points(n, &b, 11);
    let (fine_dt, refinement) = (0.002, 5);
    let mut fine = Simulation::new(&start, b, &free, thermal(0.05, fine_dt, 4)).unwrap();
    let mut coarse = Simulation::new(
        &start,
        b,
        &free,
        thermal(0.05, fine_dt * refinement as f64, 4),
    )
    .unwrap();
    coarse.set_noise_refinement(refinement).unwrap();
    for _ in 0..20 {
        coarse.step().unwrap();
        for _ in 0..refinement {
            fine.step().unwrap();
        }
    }
    let travelled = msd(&start, &fine.unwrapped_positions()).sqrt();
    let gap = max_distance(&fine.unwrapped_positions(), &coarse.unwrapped_positions());
    assert!(travelled > 0.1, "the particles barely moved ({travelled})");
    assert!(gap < 1e-10, "coupled runs differ by {gap}");

    // Active polarities diffuse by the summed rotational noise alone.
    let active = |dt: f64| Dynamics {
        motion: Motion::Active {
            v0: 0.1,
            dr: 1.0,
            temperature: 0.0,
        },
        mu: 1.0,
        dt,
        seed: 8,
    };
    let mut fine = Simulation::new(&start, b, &free, active(fine_dt)).unwrap();
    let mut coarse =
        Simulation::new(&start, b, &free, active(fine_dt * refinement as f64)).unwrap();
    coarse.set_noise_refinement(refinement).unwrap();
    for _ in 0..20 {
        coarse.step().unwrap();
        for _ in 0..refinement {
            fine.step().unwrap();
        }
    }
    let turned = fine
        .angles()
        .iter()
        .zip(coarse.angles())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(turned < 1e-12, "coupled polarities differ by {turned}");
    assert!(coarse.set_noise_refinement(0).is_err());
}

#[test]
fn coupled_noise_keeps_interacting_runs_together() {
    // In a tissue the coupled coarse run stays within its strong error of the
    // fine run, far closer than an uncoupled run with another seed: the
    // variance reduction the integrator accuracy study relies on.
    let n = 64;
    let b = PeriodicBox::square(8.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let start = relaxed_points(n, &b, 3);
    let run = |dt: f64, seed: u64, refinement: u32| {
        let mut d = thermal(0.005, dt, seed);
        d.motion = Motion::Thermal {
            temperature: 0.005,
            integrator: Integrator::LeimkuhlerMatthews,
        };
        let mut sim = Simulation::new(&start, b, &model, d).unwrap();
        sim.set_noise_refinement(refinement).unwrap();
        for _ in 0..(0.5 / dt).round() as usize {
            sim.step().unwrap();
        }
        sim.unwrapped_positions()
    };
    let fine = run(0.001, 1, 1);
    let coupled = msd(&fine, &run(0.01, 1, 10)).sqrt();
    let independent = msd(&fine, &run(0.01, 2, 1)).sqrt();
    assert!(
        coupled < 0.1 * independent,
        "coupled rms gap {coupled} vs independent {independent}"
    );
}

/// FNV-1a over the bit patterns of `values`.
fn bit_hash(values: impl IntoIterator<Item = f64>) -> u64 {
    values.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, v| {
        (h ^ v.to_bits()).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn normals_and_active_runs_are_the_same_on_every_machine() {
    // Known answers recorded on the development machine (x86-64 with FMA).
    // The step uses only IEEE-754 basic operations, sqrt and the portable
    // `libm` crate (never the C library, whose exp/log/sin/cos differ in the
    // last bit between its FMA and SSE2 versions for about 1 input in
    // 1,400), so every machine must reproduce these bits. scripts/test.sh
    // runs this test a second time with glibc's FMA versions masked. It
    // fails on any change to the noise stream or the active equations (with
    // the C library's exp/log the normals hash to 0x1d1d48f1f1165143). The
    // active run's answer last changed with the fixed-width polygon kernel
    // (session 7), which sums each polygon's area and perimeter in a fixed
    // tree order; its AVX2 and portable builds give these same bits
    // (scripts/test.sh also runs this test with `VMSOFT_SIMD=baseline`).
    // It changed again in session 9 (0xaee6_ec2b_05ea_0466 before), when
    // full builds began numbering triangles by their highest cell along a
    // Hilbert curve: flips are then made in another order and fans start at
    // other corners, so polygons are summed from another vertex.
    use vmsoft_dynamics::rng::{normal_pair, Stream};
    let normals =
        (0..200_000u64).flat_map(|k| normal_pair(42, Stream::Translation, k / 8, (k % 8) as u32));
    let normal_hash = bit_hash(normals);
    let n = 64;
    let b = PeriodicBox::square(8.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.7, 1.0, 1.0, 1.0).unwrap();
    let d = Dynamics {
        motion: Motion::Active {
            v0: 0.3,
            dr: 1.0,
            temperature: 0.001,
        },
        mu: 1.0,
        dt: 0.01,
        seed: 17,
    };
    let mut sim = Simulation::new(&random_points(n, &b, 4), b, &model, d).unwrap();
    sim.relax(0.05, 20_000).unwrap();
    // `advance`, whose steps sum each force as they use it, gives the bits
    // of `step` (`advancing_gives_the_bits_and_the_errors_of_single_steps`).
    sim.advance(2000).unwrap();
    let active_hash = bit_hash(
        sim.unwrapped_positions()
            .into_iter()
            .flatten()
            .chain(sim.angles()),
    );
    println!("normals {normal_hash:#018x}, active run {active_hash:#018x}");
    assert_eq!(normal_hash, 0xf1d9_53cd_ee08_0728);
    assert_eq!(active_hash, 0xafd7_af5d_a7be_a0e6);
}

/// Everything a caller can read of a simulation, as bits.
fn observed(sim: &Simulation) -> (Vec<u64>, Vec<vmsoft_dynamics::T1Event>, u64) {
    let mut bits: Vec<u64> = sim
        .unwrapped_positions()
        .into_iter()
        .chain(sim.forces())
        .flatten()
        .chain(sim.angles())
        .chain(sim.areas())
        .map(f64::to_bits)
        .collect();
    bits.push(sim.energy().to_bits());
    let mut sim = sim.clone();
    (bits, sim.take_t1_events(), sim.step_count())
}

#[test]
fn advancing_gives_the_bits_and_the_errors_of_single_steps() {
    // `advance` sums each cell's force from its corner forces in the next
    // step's candidate pass; `step` gathers every force after its move.
    // Every integrator, on one thread (300 cells) and on two (9000, every
    // pass on the pool), in advances of several lengths.
    let lm = Motion::Thermal {
        temperature: 0.01,
        integrator: Integrator::LeimkuhlerMatthews,
    };
    let active = Motion::Active {
        v0: 0.3,
        dr: 1.0,
        temperature: 0.001,
    };
    for (n, threads) in [(300, 1), (9000, 2)] {
        let b = PeriodicBox::square((n as f64).sqrt()).unwrap();
        let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
        let start = relaxed_points(n, &b, 21);
        for motion in [thermal(0.01, 0.01, 5).motion, lm, active] {
            let d = Dynamics {
                motion,
                ..thermal(0.01, 0.01, 5)
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut stepped = Simulation::new(&start, b, &model, d).unwrap();
                let mut advanced = stepped.clone();
                for length in [1, 7, 0, 13, 19] {
                    for _ in 0..length {
                        stepped.step().unwrap();
                    }
                    advanced.advance(length).unwrap();
                    assert_eq!(observed(&stepped), observed(&advanced), "{motion:?}, n {n}");
                }
                assert!(!stepped.take_t1_events().is_empty(), "no flip in {n} cells");
            });
        }
    }
    // Time steps or temperatures too large: the same errors, at the same
    // steps, after the same moves and turns. Some must be drifts beyond the
    // cell spacing that only a later step of an advance meets (its forces
    // summed in the candidate pass, after the polarities' turns are drawn),
    // some moves beyond a quarter box.
    let n = 256;
    let b = PeriodicBox::square(16.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let message = |e: Option<DynamicsError>| e.map(|e| e.to_string());
    let (mut later_drifts, mut later_too_far) = (0, 0);
    let random = random_points(n, &b, 30);
    let relaxed = relaxed_points(n, &b, 13);
    // Free particles (no forces) with moves of rms 1 in a box of 16.
    let free = VoronoiModel::monodisperse(n, 3.8, 1.0, 0.0, 0.0).unwrap();
    let active = Dynamics {
        motion: active,
        ..thermal(0.01, 0.5, 2)
    };
    let cases = [(&random, 0.03), (&relaxed, 0.5), (&relaxed, 2.0)]
        .map(|(start, dt)| (start, &model, thermal(0.01, dt, 2)))
        .into_iter()
        .chain([
            (&relaxed, &free, thermal(50.0, 0.01, 3)),
            (&relaxed, &model, active),
        ]);
    for (start, model, d) in cases {
        let mut stepped = Simulation::new(start, b, model, d).unwrap();
        let mut advanced = stepped.clone();
        let error = message((0..100).find_map(|_| stepped.step().err()));
        let advance_error = message(advanced.advance(100).err());
        assert_eq!(error, advance_error, "{d:?}");
        assert!(
            observed(&stepped) == observed(&advanced),
            "{d:?}: the states differ"
        );
        if let Some(e) = error.filter(|_| stepped.step_count() > 1) {
            later_drifts += usize::from(e.contains("cell spacing"));
            later_too_far += usize::from(e.contains("quarter box"));
        }
    }
    assert!(
        later_drifts > 1 && later_too_far > 0,
        "{later_drifts} {later_too_far}"
    );
}

#[test]
fn changing_the_noise_refinement_mid_run_drops_the_cached_draw() {
    // Leimkuhler-Matthews keeps xi_{n+1} for the next step. After the
    // refinement changes, the next step must use the new path's draw: the
    // same as a simulation resumed at that step, which has no cache.
    let n = 64;
    let b = PeriodicBox::square(8.0).unwrap();
    let model = VoronoiModel::monodisperse(n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let mut d = thermal(0.005, 0.01, 6);
    d.motion = Motion::Thermal {
        temperature: 0.005,
        integrator: Integrator::LeimkuhlerMatthews,
    };
    let mut switched = Simulation::new(&relaxed_points(n, &b, 5), b, &model, d).unwrap();
    for _ in 0..10 {
        switched.step().unwrap();
    }
    let mut resumed = Simulation::resume(b, &model, d, switched.checkpoint()).unwrap();
    for sim in [&mut switched, &mut resumed] {
        sim.set_noise_refinement(3).unwrap();
        assert_eq!(sim.noise_refinement(), 3);
        for _ in 0..10 {
            sim.step().unwrap();
        }
    }
    assert_eq!(
        switched.unwrapped_positions(),
        resumed.unwrapped_positions()
    );
}
