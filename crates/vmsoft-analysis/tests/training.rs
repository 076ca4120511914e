//! Labelling (cell, frame) pairs and drawing balanced training sets.

use vmsoft_analysis::rearrangements::{hop_indicator, Participation};
use vmsoft_analysis::training::{sample_balanced, FrameLabels, HopThreshold, LabelRule};
use vmsoft_analysis::AnalysisError;

#[test]
fn t1_labels_follow_the_windows() {
    // Cell 0 rearranges at t = 100; frames every 1 over [0, 300].
    let p = Participation::from_events(3, &[100.0], &[[0, -1, -1, -1]], None).unwrap();
    let times: Vec<f64> = (0..=300).map(f64::from).collect();
    let labels = FrameLabels::from_t1(&p, &times, (0.0, 300.0), (4.0, 8.0), 160.0);
    // Positive frames: t in (92, 96] -> frames 93..=96.
    let pos: Vec<usize> = (0..=300).filter(|&f| labels.is_positive(f, 0)).collect();
    assert_eq!(pos, vec![93, 94, 95, 96]);
    assert_eq!(labels.positives, 4);
    // Quiet windows [t - 80, t + 80) must fit in [0, 300]: t in [80, 220].
    assert!(labels.is_negative(80, 1) && labels.is_negative(220, 2));
    assert!(!labels.is_negative(79, 1) && !labels.is_negative(221, 1));
    // Cell 0 is not quiet when its window holds t = 100: t - 80 <= 100 < t + 80.
    assert!(!labels.is_negative(100, 0) && !labels.is_negative(179, 0));
    assert!(!labels.is_negative(180, 0) && labels.is_negative(181, 0));
    assert_eq!(labels.negatives, 141 * 2 + 40);
}

#[test]
fn balanced_sampling_is_reproducible_and_complete() {
    let n = 50;
    let times: Vec<f64> = (0..=400).map(|f| f as f64 * 0.5).collect();
    let events: Vec<f64> = (0..n).map(|i| 20.0 + 3.0 * i as f64).collect();
    let cells: Vec<[i32; 4]> = (0..n).map(|i| [i as i32, -1, -1, -1]).collect();
    let p = Participation::from_events(n, &events, &cells, None).unwrap();
    let labels = FrameLabels::from_t1(&p, &times, (0.0, 200.0), (4.0, 8.0), 160.0);
    let runs = vec![labels.clone(), labels];
    let a = sample_balanced(&runs, 150, 9).unwrap();
    let b = sample_balanced(&runs, 150, 9).unwrap();
    let c = sample_balanced(&runs, 150, 10).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a.iter().filter(|s| s.rearranging).count(), 150);
    assert_eq!(a.len(), 300);
    for s in &a {
        let l = &runs[s.run as usize];
        if s.rearranging {
            assert!(l.is_positive(s.frame as usize, s.cell as usize));
        } else {
            assert!(l.is_negative(s.frame as usize, s.cell as usize));
        }
    }
    let mut d = a.clone();
    d.dedup();
    assert_eq!(d.len(), a.len(), "no sample drawn twice");
    assert!(a.iter().any(|s| s.run == 1) && a.iter().any(|s| s.run == 0));
    // Asking for every negative returns all of them.
    let total = (runs[0].negatives * 2) as usize;
    assert!(total < (runs[0].positives * 2) as usize);
    let all = sample_balanced(&runs, total, 1).unwrap();
    let quiet = all.iter().filter(|s| !s.rearranging);
    assert_eq!(quiet.clone().count(), total);
    assert!(quiet
        .clone()
        .all(|s| runs[s.run as usize].is_negative(s.frame as usize, s.cell as usize)));
}

#[test]
fn too_few_samples_reports_the_counts() {
    let p = Participation::from_events(2, &[10.0], &[[0, -1, -1, -1]], None).unwrap();
    let times: Vec<f64> = (0..=200).map(f64::from).collect();
    let labels = FrameLabels::from_t1(&p, &times, (0.0, 200.0), (4.0, 8.0), 160.0);
    let err = sample_balanced(std::slice::from_ref(&labels), 4000, 0).unwrap_err();
    assert!(matches!(err, AnalysisError::TooFewSamples(_)));
    let text = err.to_string();
    assert!(text.contains("found 4 rearranging"), "{text}");
    assert!(text.contains("4000 of each"), "{text}");
    // Both classes short: no window helps both.
    assert!(!text.contains("window"), "{text}");
    // Only the quiet class short: the quiet window is the one to shorten.
    let quiet_too_long = FrameLabels::from_t1(&p, &times, (0.0, 200.0), (4.0, 8.0), 400.0);
    let err = sample_balanced(&[quiet_too_long], 3, 0)
        .unwrap_err()
        .to_string();
    assert!(err.contains("found 4 rearranging and 0 non"), "{err}");
    assert!(err.contains("shorten the quiet window"), "{err}");
    assert!(!err.contains("widen"), "{err}");
    // Only the rearranging class short: widen its window.
    let err = sample_balanced(&[labels], 5, 0).unwrap_err().to_string();
    assert!(err.contains("widen the positive window"), "{err}");
    assert!(!err.contains("shorten"), "{err}");
}

#[test]
fn hop_labels_mark_the_hop_active_and_still_cells_quiet() {
    let times: Vec<f64> = (0..200).map(|f| f as f64).collect();
    let frames: Vec<Vec<[f64; 2]>> = (0..200)
        .map(|f| {
            let jitter = 1e-3 * ((f * 7919) % 13) as f64;
            vec![
                [if f <= 100 { 0.0 } else { 1.0 }, 0.0],
                [5.0 + jitter, 5.0],
                [2.0, 2.0 - jitter],
            ]
        })
        .collect();
    let hop = hop_indicator(&frames, &times, 5.0).unwrap();
    let rule = LabelRule::Hop {
        window: 5.0,
        active: HopThreshold::Value(0.1),
        inactive: HopThreshold::Value(0.01),
        inactive_duration: 50.0,
        scale_by_temperature: false,
    };
    rule.validate().unwrap();
    let labels = FrameLabels::from_hop(&hop, 200, &times, &rule, 1.0).unwrap();
    let active: Vec<usize> = (0..200).filter(|&f| labels.is_positive(f, 0)).collect();
    assert!(
        active.contains(&100) && active.iter().all(|&f| (96..=105).contains(&f)),
        "{active:?}"
    );
    assert!(labels.is_negative(100, 1) && labels.is_negative(60, 2));
    assert!(!labels.is_negative(100, 0), "the hopping cell is not quiet");
    // Windows are complete only from frame 5 + 25 = 30 to 194 - 25 = 169.
    assert!(!labels.is_negative(29, 1) && labels.is_negative(30, 1));
    // Scaling by temperature: thresholds x T.
    let scaled = LabelRule::Hop {
        window: 5.0,
        active: HopThreshold::Value(0.1),
        inactive: HopThreshold::Value(0.01),
        inactive_duration: 50.0,
        scale_by_temperature: true,
    };
    let hot = FrameLabels::from_hop(&hop, 200, &times, &scaled, 100.0).unwrap();
    assert_eq!(hot.positives, 0, "threshold 0.1 x 100 exceeds every P_h");
}

#[test]
fn label_rules_are_validated() {
    LabelRule::paper_t1().validate().unwrap();
    LabelRule::paper_hop().validate().unwrap();
    let bad = LabelRule::T1 {
        positive_window: (8.0, 4.0),
        quiet_window: 160.0,
        min_lifetime: 0.0,
    };
    assert!(bad
        .validate()
        .unwrap_err()
        .to_string()
        .contains("positive window"));
    let bad_q = LabelRule::Hop {
        window: 5.0,
        active: HopThreshold::Quantile(1.5),
        inactive: HopThreshold::Quantile(0.1),
        inactive_duration: 10.0,
        scale_by_temperature: false,
    };
    assert!(bad_q.validate().is_err());
    // Scaling by T scales threshold values: with two quantiles it would do
    // nothing, so it is refused; with one value it applies.
    let scaled = |active| LabelRule::Hop {
        window: 5.0,
        active,
        inactive: HopThreshold::Quantile(0.25),
        inactive_duration: 10.0,
        scale_by_temperature: true,
    };
    let message = scaled(HopThreshold::Quantile(0.95))
        .validate()
        .unwrap_err()
        .to_string();
    assert!(message.contains("scale_by_temperature"), "{message}");
    scaled(HopThreshold::Value(0.1)).validate().unwrap();
}
