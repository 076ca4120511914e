//! T1 participation, the flip-back filter and the hop indicator against
//! hand-built logs and trajectories.

use vmsoft_analysis::rearrangements::{
    filter_flip_backs, hop_indicator, mean_rearrangement_rate, unwrap_positions, Participation,
};
use vmsoft_analysis::AnalysisError;

#[test]
fn flip_back_pairs_are_dropped_only_within_the_lifetime() {
    // e0: 0-1 lost, 2-3 gained; e1 undoes it 0.5 later; e2 repeats e0;
    // e3 undoes e2 only 5.0 later; e4 is unrelated.
    let times = [1.0, 1.5, 2.0, 7.0, 7.0];
    let cells = [
        [0, 1, 2, 3],
        [3, 2, 1, 0],
        [1, 0, 2, 3],
        [2, 3, 0, 1],
        [4, 5, 6, 7],
    ];
    let f = filter_flip_backs(&times, &cells, 1.0).unwrap();
    assert_eq!(f.kept, vec![false, false, true, true, true]);
    assert_eq!(f.flip_backs, 1);
    let all = filter_flip_backs(&times, &cells, 10.0).unwrap();
    assert_eq!(all.kept, vec![false, false, false, false, true]);
    assert_eq!(all.flip_backs, 2);
    let none = filter_flip_backs(&times, &cells, 0.0).unwrap();
    assert!(none.kept.iter().all(|&k| k));
    assert!(filter_flip_backs(&times, &cells, -1.0).is_err());
    assert!(filter_flip_backs(&times[..2], &cells, 1.0).is_err());
}

#[test]
fn flip_backs_nest_and_a_destroyed_edge_ends_its_life() {
    // e0 makes 2-3 from 0-1; e1 destroys 2-3 by another flip (gaining 4-5);
    // e2 undoes e1 (4-5 lived 0.1: a flip-back pair), so 2-3 lives on from
    // e0, and e3 turning it back into 0-1 undoes e0: a second pair.
    let times = [1.0, 1.2, 1.3, 1.4];
    let cells = [[0, 1, 2, 3], [2, 3, 4, 5], [4, 5, 2, 3], [2, 3, 0, 1]];
    let f = filter_flip_backs(&times, &cells, 1.0).unwrap();
    assert_eq!(f.kept, vec![false, false, false, false]);
    assert_eq!(f.flip_backs, 2);
    // If e1 is not undone but 2-3 is made again from 6-7, the 2-3 that e3
    // destroys was born at e2, so e3 reverses nothing of e0.
    let cells = [[0, 1, 2, 3], [2, 3, 4, 5], [6, 7, 2, 3], [2, 3, 0, 1]];
    let f = filter_flip_backs(&times, &cells, 1.0).unwrap();
    assert_eq!(f.kept, vec![true, true, true, true]);
    assert_eq!(f.flip_backs, 0);
}

#[test]
fn participation_counts_every_cell_of_an_event_once() {
    let times = [0.5, 2.0, 3.0];
    let cells = [[0, 1, 2, 3], [2, 3, 0, 1], [4, 4, 5, -1]];
    let p = Participation::from_events(6, &times, &cells, None).unwrap();
    assert_eq!(p.times_of(0), &[0.5, 2.0]);
    assert_eq!(p.times_of(4), &[3.0]);
    assert_eq!(p.times_of(5), &[3.0]);
    assert_eq!(p.participations(), 10);
    assert!(p.any_in(0, 0.5, 0.6));
    assert!(!p.any_in(0, 0.0, 0.5), "windows are half-open");
    assert_eq!(p.count_in(2, 0.0, 10.0), 2);
    let kept = [true, false, true];
    let q = Participation::from_events(6, &times, &cells, Some(&kept)).unwrap();
    assert_eq!(q.times_of(0), &[0.5]);
    let err = Participation::from_events(3, &times, &cells, None).unwrap_err();
    assert!(err.to_string().contains("names cell"), "{err}");
}

#[test]
fn mean_rate_counts_cell_origin_pairs_inside_coverage() {
    // Four cells; cell 0 rearranges at t = 5; origins 0..10 every 1.
    let p = Participation::from_events(4, &[5.0], &[[0, -1, -1, -1]], None).unwrap();
    let origins: Vec<f64> = (0..=10).map(f64::from).collect();
    let (rate, used) = mean_rearrangement_rate(&p, &origins, (0.0, 2.0), (0.0, 10.0));
    // Origins 0..=8 fit; cell 0 is hit from origins 4 and 5.
    assert_eq!(used, 9);
    assert!((rate.unwrap() - 2.0 / 36.0).abs() < 1e-15);
    let (none, zero) = mean_rearrangement_rate(&p, &origins, (0.0, 20.0), (0.0, 10.0));
    assert_eq!((none, zero), (None, 0));
}

/// Direct transcription of the definition, with no shifts or shared passes.
fn hop_reference(frames: &[Vec<[f64; 2]>], times: &[f64], w: f64, f: usize, i: usize) -> f64 {
    let t = times[f];
    let a: Vec<[f64; 2]> = (0..frames.len())
        .filter(|&g| times[g] >= t - w - 1e-12 && times[g] <= t + 1e-12)
        .map(|g| frames[g][i])
        .collect();
    let b: Vec<[f64; 2]> = (0..frames.len())
        .filter(|&g| times[g] >= t - 1e-12 && times[g] <= t + w + 1e-12)
        .map(|g| frames[g][i])
        .collect();
    let mean = |s: &[[f64; 2]]| {
        let m = s.len() as f64;
        [
            s.iter().map(|r| r[0]).sum::<f64>() / m,
            s.iter().map(|r| r[1]).sum::<f64>() / m,
        ]
    };
    let spread = |s: &[[f64; 2]], c: [f64; 2]| {
        s.iter()
            .map(|r| (r[0] - c[0]).powi(2) + (r[1] - c[1]).powi(2))
            .sum::<f64>()
            / s.len() as f64
    };
    (spread(&a, mean(&b)) * spread(&b, mean(&a))).sqrt()
}

#[test]
fn hop_indicator_of_one_step_hop_is_exact() {
    // Cell 0 hops by d between frames 10 and 11; cell 1 never moves; frames
    // every 0.5, w = 2.5 -> m = 5 frames on each side besides t itself.
    let d = 0.8;
    let times: Vec<f64> = (0..30).map(|f| 0.5 * f as f64).collect();
    let frames: Vec<Vec<[f64; 2]>> = (0..30)
        .map(|f| {
            vec![
                if f <= 10 { [3.0, 1.0] } else { [3.0 + d, 1.0] },
                [2.0, 2.0],
            ]
        })
        .collect();
    let hop = hop_indicator(&frames, &times, 2.5).unwrap();
    assert_eq!(hop.frames, (5..25).collect::<Vec<_>>());
    let at10 = hop.row(10 - 5);
    let m = 5.0f64;
    assert!(
        (at10[0] - d * d * (m / (m + 1.0)).powf(1.5)).abs() < 1e-14,
        "{}",
        at10[0]
    );
    assert_eq!(at10[1], 0.0);
    // Far from the hop the indicator vanishes.
    assert_eq!(hop.row(0)[0], 0.0);
    assert_eq!(hop.row(19)[0], 0.0);
}

#[test]
fn hop_indicator_matches_direct_definition_on_random_walks() {
    let mut state = 12345u64;
    let mut noise = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let times: Vec<f64> = (0..40).map(|f| 0.25 * f as f64 + 100.0).collect();
    let mut r = vec![[1000.0, -500.0]; 7];
    let frames: Vec<Vec<[f64; 2]>> = (0..40)
        .map(|_| {
            for p in r.iter_mut() {
                p[0] += noise();
                p[1] += noise();
            }
            r.clone()
        })
        .collect();
    let hop = hop_indicator(&frames, &times, 1.5).unwrap();
    for (k, &f) in hop.frames.iter().enumerate() {
        for i in 0..7 {
            let want = hop_reference(&frames, &times, 1.5, f, i);
            assert!(
                (hop.row(k)[i] - want).abs() < 1e-9 * want.max(1e-3),
                "{f} {i}"
            );
        }
    }
}

#[test]
fn hop_indicator_rejects_bad_input() {
    let frames = vec![vec![[0.0, 0.0]]; 4];
    let times = [0.0, 1.0, 2.0, 3.0];
    let short = hop_indicator(&frames, &times, 5.0).unwrap_err();
    assert!(
        short.to_string().contains("shorter than the two windows"),
        "{short}"
    );
    assert!(matches!(
        hop_indicator(&frames, &[0.0, 1.0, 1.0, 3.0], 1.0),
        Err(AnalysisError::InvalidInput(_))
    ));
    assert!(hop_indicator(&frames, &times, 0.0).is_err());
    let coarse = hop_indicator(&frames, &times, 0.5).unwrap_err();
    assert!(
        coarse
            .to_string()
            .contains("shorter than the largest frame interval"),
        "{coarse}"
    );
    assert!(hop_indicator(&frames[..3], &times, 1.0).is_err());
}

#[test]
fn unwrapping_adds_image_shifts() {
    let u = unwrap_positions(&[[0.5, 1.5]], &[[2, -1]], [3.0, 4.0]);
    assert_eq!(u, vec![[6.5, -2.5]]);
}
