//! Cross-crate check of the whole simulate pipeline: a scene run by
//! vmsoft-run, read back through vmsoft-io, and re-derived independently
//! from the stored positions with vmsoft-geometry and vmsoft-dynamics.

use vmsoft::dynamics::VoronoiModel;
use vmsoft::geometry::{PeriodicBox, Tessellation};
use vmsoft_io::Trajectory;
use vmsoft_run::{run_scene, RunOptions, Scene};

#[test]
fn stored_energies_and_t1_events_agree_with_the_stored_positions() {
    let scene = Scene::parse(
        r#"
        [system]
        n = 300
        p0 = 3.8
        [dynamics]
        temperature = 0.01
        [run]
        steps = 1500
        seed = 3
        [output]
        every = 1
        record = ["positions", "energy", "t1"]
        "#,
        &["output.every=1".into()],
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.h5");
    let summary = run_scene(
        &scene,
        RunOptions {
            output: out.clone(),
            force: false,
            resume: false,
            progress: None,
        },
    )
    .unwrap();
    assert_eq!(summary.steps_taken, 1500);
    let t = Trajectory::open(&out).unwrap();
    assert_eq!(t.n_frames(), 1501);
    let b = PeriodicBox::new(t.box_size[0], t.box_size[1]).unwrap();
    let model = VoronoiModel::monodisperse(t.n, 3.8, 1.0, 1.0, 1.0).unwrap();
    let energies = t.energies().unwrap();
    let neighbours = |frame: isize| {
        let tess = Tessellation::new(&t.positions(frame).unwrap(), b).unwrap();
        let (pairs, _) = tess.neighbor_pairs();
        let e = model.energy_of(tess.areas(), tess.perimeters());
        (
            pairs.into_iter().collect::<std::collections::BTreeSet<_>>(),
            e,
        )
    };
    let events = t.t1().unwrap();
    assert!(!events.step.is_empty(), "no T1 events at T = 0.01");
    // Check the frames around the first few events and a sample of energies.
    let mut checked = 0;
    for (e, &step) in events.step.iter().enumerate().take(40) {
        let (_, e_before) = neighbours(step as isize);
        let [i, j, k, l] = events.cells[e];
        assert!(
            i < j && k < l && [i, j] != [k, l],
            "event {e}: {:?}",
            events.cells[e]
        );
        assert!((e_before - energies[step as usize]).abs() < 1e-9 * e_before.max(1.0));
        checked += 1;
    }
    assert!(checked > 0);
    // Edge sets of consecutive frames differ exactly by the logged events (net).
    for step in [events.step[0], events.step[events.step.len() / 2]] {
        let (before, _) = neighbours(step as isize);
        let (after, _) = neighbours(step as isize + 1);
        let mut lost: Vec<[u32; 2]> = before.difference(&after).copied().collect();
        let mut gained: Vec<[u32; 2]> = after.difference(&before).copied().collect();
        let mut logged_lost = Vec::new();
        let mut logged_gained = Vec::new();
        for (e, &s) in events.step.iter().enumerate() {
            if s == step {
                let [i, j, k, l] = events.cells[e];
                logged_lost.push([i as u32, j as u32]);
                logged_gained.push([k as u32, l as u32]);
            }
        }
        // Flip-backs within one step cancel: compare net changes.
        let net = |a: &mut Vec<[u32; 2]>, b: &mut Vec<[u32; 2]>| {
            a.sort();
            b.sort();
            let (sa, sb): (std::collections::BTreeSet<_>, std::collections::BTreeSet<_>) =
                (a.iter().copied().collect(), b.iter().copied().collect());
            (
                sa.difference(&sb).copied().collect::<Vec<_>>(),
                sb.difference(&sa).copied().collect::<Vec<_>>(),
            )
        };
        let (net_lost, net_gained) = net(&mut logged_lost, &mut logged_gained);
        lost.sort();
        gained.sort();
        assert_eq!(lost, net_lost, "step {step}");
        assert_eq!(gained, net_gained, "step {step}");
    }
}
