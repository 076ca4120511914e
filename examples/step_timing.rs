//! Quick A/B timing of one time step's geometry and mechanics on the
//! dynamics benchmark's thermal state (`benches/support/thermal_state.rs`):
//! best of several repeats, in ns per cell. Not a benchmark (criterion's are
//! under benches/); a profiling and comparison aid.
//!
//! `cargo run --release --example step_timing -- N [iterations] [part]`,
//! part = all (default) | step | forces: run only that part and exit (for
//! profilers); part = threads: whole steps on one thread and on two,
//! alternated round by round on the same state (`ROUNDS`, default 20), so
//! that the host's slow and fast spells fall on both alike (`POOLS=1,1`
//! compares a pool with itself, as a control); part = growth: whole steps
//! of N cells and of 1024, alternated round by round, for the growth of the
//! cost per cell with N; part = latency: the round trip of a cache line
//! between two threads (on a VM, how far apart the host placed its two
//! CPUs just then); part = pages: whole steps of two states of N cells,
//! one built with the allocator's huge-page advice off and one with it on
//! (`vmsoft_alloc`), alternated round by round. With `PAIR=1`, the threads mode adds rounds in
//! which two copies of the state step at once, each on its own thread: what
//! the host's two CPUs give to independent work in the same spells, the
//! ceiling of any two-thread speed-up there.

#![allow(missing_docs)]

#[global_allocator]
static ALLOCATOR: vmsoft_alloc::HugePageAllocator = vmsoft_alloc::HugePageAllocator;

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[path = "../benches/support/thermal_state.rs"]
mod thermal_state;
use thermal_state::ThermalState;

fn main() {
    if std::env::args().nth(3).as_deref() == Some("threads") {
        // From the main thread, which sleeps while a pool steps: a waiting
        // worker of the global pool would spin against the pools compared.
        run();
    } else {
        // On a worker of the pool, as `Simulation::advance` steps.
        vmsoft::geometry::kernel::on_pool_worker(run);
    }
}

fn run() {
    if std::env::args().nth(3).as_deref() == Some("latency") {
        return cache_line_round_trips();
    }
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse().unwrap()).unwrap_or(1024);
    let iterations: usize = args
        .next()
        .map(|s| s.parse().unwrap())
        .unwrap_or((4_000_000 / n).max(3));
    let part = args.next().unwrap_or_else(|| "all".into());
    if part == "pages" {
        let rounds = std::env::var("ROUNDS").map_or(20, |r| r.parse().unwrap());
        let huge_pages = || {
            let rollup = std::fs::read_to_string("/proc/self/smaps_rollup").unwrap_or_default();
            let line = rollup.lines().find(|l| l.starts_with("AnonHugePages:"));
            line.and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
                .unwrap_or(0)
        };
        // Built first, before any state of this process has used (and
        // freed) advised memory that it could reuse. The steps allocate
        // nothing once the states are built, so the advice, global, does
        // not reach the first state's buffers later.
        vmsoft_alloc::HugePageAllocator::set_advice(false);
        let mut small_pages = ThermalState::new(n);
        let before = huge_pages();
        vmsoft_alloc::HugePageAllocator::set_advice(true);
        let mut advised = ThermalState::new(n);
        println!(
            "huge pages in the process: {} MiB after building the first state (no advice), {} MiB more after the second (advised)",
            before / 1024,
            huge_pages().saturating_sub(before) / 1024
        );
        println!("first line: without advice; second: advised; ratio advised over not");
        compare_sizes([&mut small_pages, &mut advised], [iterations; 2], rounds);
        return;
    }
    let mut state = ThermalState::new(n);
    // Energy and forces at a fixed configuration. The force passes write
    // over the fan slots' Voronoi vertices, which a step's update forms
    // again; here they are formed again before each evaluation, untimed.
    let forces_only = |state: &mut ThermalState| {
        let ThermalState {
            tri,
            model,
            ws,
            forces,
            ..
        } = state;
        tri.restore_fan_vertices();
        let t0 = Instant::now();
        model.compute(tri, ws, forces).unwrap();
        t0.elapsed()
    };
    if part == "growth" {
        let rounds = std::env::var("ROUNDS").map_or(20, |r| r.parse().unwrap());
        let mut small = ThermalState::new(1024);
        compare_sizes(
            [&mut small, &mut state],
            [4_000_000 / 1024, iterations],
            rounds,
        );
        return;
    }
    if part == "threads" {
        let rounds = std::env::var("ROUNDS").map_or(20, |r| r.parse().unwrap());
        let mut copy = (std::env::var("PAIR").as_deref() == Ok("1")).then(|| ThermalState::new(n));
        compare_thread_counts(&mut state, copy.as_mut(), iterations, rounds);
        return;
    }
    if part != "all" {
        for _ in 0..iterations {
            if part == "forces" {
                forces_only(&mut state);
            } else {
                state.step();
            }
        }
        return;
    }
    let per_cell = |seconds: f64| seconds / (iterations * n) as f64 * 1e9;
    let best = |f: &mut dyn FnMut() -> Duration| {
        (0..7)
            .map(|_| f().as_secs_f64())
            .fold(f64::INFINITY, f64::min)
    };
    let flips_before = state.flips;
    let whole = best(&mut || {
        let t0 = Instant::now();
        for _ in 0..iterations {
            state.step();
        }
        t0.elapsed()
    });
    let flip_rate = (state.flips - flips_before) as f64 / (7 * iterations) as f64;
    let forces = best(&mut || (0..iterations).map(|_| forces_only(&mut state)).sum());
    println!(
        "N={n} threads={}: update+forces {:.1} ns/cell, forces {:.1}, update {:.1} \
         (best of 7 x {iterations}); flips per step {flip_rate:.2}",
        rayon::current_num_threads(),
        per_cell(whole),
        per_cell(forces),
        per_cell(whole - forces),
    );
}

/// Whole steps of `state` on two pools (of one thread and two, or the sizes
/// in `POOLS`), `iterations` steps per pool per round, the order swapped
/// every round. Prints each pool's minimum and quartiles in ns per cell and
/// the spread of the rounds' speed-ups (the first pool's time over the
/// second's). With `copy` (a second state), rounds of the two states
/// stepped at once on two threads of their own as well: their throughput
/// over the first pool's is what the host gives independent work, and the
/// second pool's throughput over theirs is the efficiency of its threads.
fn compare_thread_counts(
    state: &mut ThermalState,
    mut copy: Option<&mut ThermalState>,
    iterations: usize,
    rounds: usize,
) {
    let n = state.tri.n_cells();
    let sizes: [usize; 2] = std::env::var("POOLS").map_or([1, 2], |p| {
        let sizes: Vec<usize> = p.split(',').map(|x| x.parse().unwrap()).collect();
        sizes
            .try_into()
            .expect("POOLS takes two thread counts, e.g. POOLS=1,1")
    });
    let pools: Vec<rayon::ThreadPool> = sizes
        .map(|threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
        })
        .into();
    let pair_pools: Vec<rayon::ThreadPool> = (0..2)
        .map(|_| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap()
        })
        .collect();
    let kinds = if copy.is_some() { 3 } else { 2 };
    let mut per_cell = [Vec::new(), Vec::new(), Vec::new()];
    for round in 0..rounds {
        for k in 0..kinds {
            // Each kind of round first, last and between, in turn.
            let p = (k + round) % kinds;
            // Let the other pools' workers stop spinning and fall asleep.
            std::thread::sleep(Duration::from_millis(2));
            let seconds = if p < 2 {
                pools[p].install(|| timed_steps(state, iterations))
            } else {
                let copy = copy.as_deref_mut().unwrap();
                let t0 = Instant::now();
                std::thread::scope(|s| {
                    let pairs = pair_pools.iter().zip([&mut *state, copy]);
                    for (pool, state) in pairs {
                        s.spawn(|| pool.install(|| timed_steps(state, iterations)));
                    }
                });
                // Two states' steps in the wall time of both: per cell-step.
                t0.elapsed().as_secs_f64() / 2.0
            };
            per_cell[p].push(seconds / (iterations * n) as f64 * 1e9);
        }
    }
    let speedups: Vec<f64> = per_cell[0]
        .iter()
        .zip(&per_cell[1])
        .map(|(one, two)| one / two)
        .collect();
    let labels = sizes.map(|threads| format!("threads={threads}"));
    let labels = labels
        .iter()
        .map(String::as_str)
        .chain(["two copies at once"]);
    for (label, times) in labels.zip(&per_cell[..kinds]) {
        println!(
            "N={n} {label}: whole step min {:.1} quartiles {:.1} / {:.1} / {:.1} ns/cell \
             ({rounds} rounds of {iterations} steps)",
            quantile(times, 0.0),
            quantile(times, 0.25),
            median(times),
            quantile(times, 0.75),
        );
    }
    print_spread(&format!("N={n}: speed-up"), &speedups);
    if copy.is_some() {
        let ratios =
            |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().zip(b).map(|(a, b)| a / b).collect() };
        print_spread(
            &format!("N={n}: two copies at once over one thread (the host's ceiling)"),
            &ratios(&per_cell[0], &per_cell[2]),
        );
        print_spread(
            &format!(
                "N={n}: {} threads' throughput over the two copies'",
                sizes[1]
            ),
            &ratios(&per_cell[2], &per_cell[1]),
        );
    }
}

/// `iterations` steps of `state` on the current pool's worker, after one
/// untimed step (which warms the caches and the clock again after a pause);
/// the seconds they took.
fn timed_steps(state: &mut ThermalState, iterations: usize) -> f64 {
    vmsoft::geometry::kernel::on_pool_worker(|| {
        state.step();
        let t0 = Instant::now();
        for _ in 0..iterations {
            state.step();
        }
        t0.elapsed().as_secs_f64()
    })
}

/// A cache line passed back and forth between two threads, which the
/// scheduler keeps on different CPUs while both spin: the round trip in ns,
/// five times. About 60 ns when the host's two CPUs share a last-level
/// cache; several hundred when they do not.
fn cache_line_round_trips() {
    #[repr(align(128))]
    struct Line(AtomicU64);
    const TRIPS: u64 = 200_000;
    let line = Line(AtomicU64::new(0));
    let wait_for = |value: u64| {
        while line.0.load(Ordering::Acquire) != value {
            std::hint::spin_loop();
        }
    };
    for _ in 0..5 {
        line.0.store(0, Ordering::SeqCst);
        let t0 = Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| {
                for trip in 0..TRIPS {
                    wait_for(2 * trip + 1);
                    line.0.store(2 * trip + 2, Ordering::Release);
                }
            });
            for trip in 0..TRIPS {
                line.0.store(2 * trip + 1, Ordering::Release);
                wait_for(2 * trip + 2);
            }
        });
        let round_trip = t0.elapsed().as_secs_f64() / TRIPS as f64 * 1e9;
        println!("cache line round trip between two threads: {round_trip:.0} ns");
    }
}

/// `label`, then the minimum, quartiles and maximum of per-round `values`.
fn print_spread(label: &str, values: &[f64]) {
    println!(
        "{label}, per round: min {:.2} quartiles {:.2} / {:.2} / {:.2} max {:.2}",
        quantile(values, 0.0),
        quantile(values, 0.25),
        median(values),
        quantile(values, 0.75),
        quantile(values, 1.0),
    );
}

/// Whole steps of two states, `iterations[k]` steps of state `k` per round,
/// the order swapped every round (on the calling worker's pool). Prints
/// each state's minimum and quartiles in ns per cell and the spread of the
/// rounds' ratios (the second state's cost per cell over the first's).
fn compare_sizes(states: [&mut ThermalState; 2], iterations: [usize; 2], rounds: usize) {
    let n = states.each_ref().map(|s| s.tri.n_cells());
    let mut per_cell = [Vec::new(), Vec::new()];
    for round in 0..rounds {
        let order = if round % 2 == 0 { [0, 1] } else { [1, 0] };
        for k in order {
            let state = &mut *states[k];
            // Untimed: the first step brings this state's data back into
            // the caches the other state's steps took.
            state.step();
            let t0 = Instant::now();
            for _ in 0..iterations[k] {
                state.step();
            }
            let seconds = t0.elapsed().as_secs_f64();
            per_cell[k].push(seconds / (iterations[k] * n[k]) as f64 * 1e9);
        }
    }
    let ratios: Vec<f64> = per_cell[1]
        .iter()
        .zip(&per_cell[0])
        .map(|(large, small)| large / small)
        .collect();
    for (k, times) in per_cell.iter().enumerate() {
        println!(
            "N={} threads={}: whole step min {:.1} quartiles {:.1} / {:.1} / {:.1} ns/cell \
             ({rounds} rounds of {} steps)",
            n[k],
            rayon::current_num_threads(),
            quantile(times, 0.0),
            quantile(times, 0.25),
            median(times),
            quantile(times, 0.75),
            iterations[k],
        );
    }
    println!(
        "N={} against N={}: cost per cell, per round: min {:.2} quartiles {:.2} / {:.2} / {:.2} max {:.2}",
        n[1],
        n[0],
        quantile(&ratios, 0.0),
        quantile(&ratios, 0.25),
        median(&ratios),
        quantile(&ratios, 0.75),
        quantile(&ratios, 1.0),
    );
}

/// The `q`-quantile of `values` (the nearest rank).
fn quantile(values: &[f64], q: f64) -> f64 {
    assert!(
        !values.is_empty(),
        "no rounds were timed (ROUNDS must be at least 1)"
    );
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn median(values: &[f64]) -> f64 {
    quantile(values, 0.5)
}
