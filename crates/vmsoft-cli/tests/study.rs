//! `vmsoft train`, `vmsoft isoconf` and `vmsoft analyze` as a user runs them:
//! a small study end to end, identical results for any thread count, and
//! clear errors for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vmsoft() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vmsoft"))
}

const SCENE: &str = r#"
[system]
n = 64
p0 = 3.8
ka = 2.0
kp = 2.0
[dynamics]
kind = "thermal"
temperature = 0.006
dt = 0.02
[run]
steps = 12000
equilibrate = 500
seed = 9
[output]
every = 50
record = ["positions", "t1"]
"#;

fn run(args: &[&str]) -> Output {
    vmsoft().args(args).output().unwrap()
}

fn ok(args: &[&str]) -> Output {
    let out = run(args);
    assert!(
        out.status.success(),
        "vmsoft {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn fails_with(args: &[&str], message: &str) {
    let out = run(args);
    assert!(!out.status.success(), "vmsoft {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(message), "vmsoft {args:?}: {err}");
}

fn simulate(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, SCENE).unwrap();
    let out = dir.join(name);
    let mut args = vec![
        "simulate",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    for e in extra {
        args.push("--set");
        args.push(e);
    }
    ok(&args);
    out
}

#[test]
fn a_small_study_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let run_a = simulate(dir.path(), "a.h5", &[]);
    let run_b = simulate(dir.path(), "b.h5", &["dynamics.temperature=0.008"]);
    let (a, b) = (run_a.to_str().unwrap(), run_b.to_str().unwrap());
    let model = dir.path().join("m.json");
    let m = model.to_str().unwrap();
    let train = |threads: &str, out: &str| {
        ok(&[
            "train",
            a,
            "-o",
            out,
            "--per-class",
            "150",
            "--folds",
            "5",
            "--quiet-window",
            "20",
            "--seed",
            "3",
            "--threads",
            threads,
            "--force",
            "-q",
        ])
    };
    train("1", m);
    // A window narrower than the time step (0.02) would read every rate as 0.
    let r = dir.path().join("narrow.json");
    fails_with(
        &[
            "analyze",
            a,
            "--model",
            m,
            "-o",
            r.to_str().unwrap(),
            "--window",
            "0,0.01",
        ],
        "shorter than the time step",
    );
    let model2 = dir.path().join("m2.json");
    train("2", model2.to_str().unwrap());
    assert_eq!(
        std::fs::read(&model).unwrap(),
        std::fs::read(&model2).unwrap(),
        "the model must not depend on the thread count"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(json["feature_names"].as_array().unwrap().len(), 34);
    assert_eq!(json["per_class"], 150);

    let iso = dir.path().join("iso.h5");
    let i = iso.to_str().unwrap();
    ok(&[
        "isoconf",
        a,
        "--frames",
        "20,-1",
        "--replicas",
        "3",
        "--window",
        "2",
        "-o",
        i,
        "-q",
    ]);
    fails_with(
        &[
            "isoconf",
            a,
            "--frames",
            "20,-1",
            "--replicas",
            "3",
            "--window",
            "2",
            "-o",
            i,
        ],
        "--resume",
    );

    let report = dir.path().join("r.json");
    let r = report.to_str().unwrap();
    let out = ok(&[
        "analyze",
        a,
        b,
        "--model",
        m,
        "-o",
        r,
        "--iso",
        i,
        "--window",
        "0,2",
        "--stride",
        "4",
        "--bootstrap",
        "20",
    ]);
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(text.contains("report written"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(report["format"], "vmsoft-analysis-report");
    assert_eq!(report["groups"].as_array().unwrap().len(), 2);
    assert!(report["arrhenius"][0]["fit"].is_object());
    assert_eq!(report["isoconf"][0]["replicas"], 3);
    fails_with(&["analyze", a, "--model", m, "-o", r], "--force");
    // A window that starts before the frame is typed as it reads, not as
    // `--window=-1,2` only (clap took `-1,2` for an option).
    let before = dir.path().join("before.json");
    ok(&[
        "analyze",
        a,
        "--model",
        m,
        "-o",
        before.to_str().unwrap(),
        "--window",
        "-1,2",
        "--stride",
        "8",
        "--bootstrap",
        "0",
        "--hop-window",
        "3",
        "--wave-number",
        "3.5",
    ]);
    let before: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&before).unwrap()).unwrap();
    assert_eq!(before["settings"]["window"][0], -1.0);
    assert_eq!(before["settings"]["hop_window"], 3.0);
    assert_eq!(before["settings"]["wave_number"], 3.5);
    assert_eq!(before["settings"]["lags_per_decade"], 10);
    let other = dir.path().join("other.json");
    let o = other.to_str().unwrap();
    for (option, value, message) in [
        ("--stride", "0", "stride must be at least 1"),
        ("--bins", "100000000", "bins must be between 2 and"),
        (
            "--information-bins",
            "1",
            "information bins must be between 2 and",
        ),
        (
            "--wave-number",
            "0",
            "wave_number must be a finite number > 0",
        ),
        ("--hop-bins", "1", "hop bins must be between 2 and"),
        (
            "--max-memory",
            "0",
            "--max-memory must be a positive number of GiB",
        ),
        (
            "--max-memory",
            "nan",
            "--max-memory must be a positive number of GiB",
        ),
        ("--max-memory", "0.001", "no stride fits"),
    ] {
        fails_with(
            &["analyze", a, "--model", m, "-o", o, option, value],
            message,
        );
    }
    assert!(!other.exists(), "no report is written on failure");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let no_t1 = simulate(
        dir.path(),
        "no_t1.h5",
        &["output.record=[\"positions\"]", "run.steps=500"],
    );
    let out = dir.path().join("m.json");
    let o = out.to_str().unwrap();
    fails_with(&["train", no_t1.to_str().unwrap(), "-o", o], "no T1 log");
    let run_a = simulate(dir.path(), "a.h5", &["run.steps=2000"]);
    let a = run_a.to_str().unwrap();
    fails_with(&["train", a, "-o", o], "4000 of each were requested");
    fails_with(
        &["train", a, "-o", o, "--labels", "magic"],
        "choose t1 or hop",
    );
    fails_with(&["train", a, "-o", o, "--c=-1"], "--c must be > 0");
    fails_with(
        &["train", a, "-o", o, "--positive-window", "4"],
        "expected A,B",
    );
    // An option of the other labelling rule is refused, not ignored.
    fails_with(
        &[
            "train",
            a,
            "-o",
            o,
            "--labels",
            "hop",
            "--positive-window",
            "1,2",
        ],
        "--positive-window applies to --labels t1",
    );
    fails_with(
        &["train", a, "-o", o, "--hop-window", "3"],
        "--hop-window applies to --labels hop",
    );
    fails_with(
        &["train", a, "-o", o, "--scale-by-temperature"],
        "--scale-by-temperature applies to --labels hop",
    );
    fails_with(
        &[
            "train",
            a,
            "-o",
            o,
            "--labels",
            "hop",
            "--active-quantile",
            "0.9",
            "--active-threshold",
            "1",
        ],
        "cannot be used with",
    );
    fails_with(&["train", "missing.h5", "-o", o], "missing.h5");
    assert!(!out.exists(), "no model is written on failure");

    let bad_model = dir.path().join("bad.json");
    std::fs::write(&bad_model, "{\"format\": \"vmsoft-softness-model\"}").unwrap();
    let b = bad_model.to_str().unwrap();
    let r = dir.path().join("r.json");
    fails_with(
        &["analyze", a, "--model", b, "-o", r.to_str().unwrap()],
        "format_version",
    );
    fails_with(
        &["isoconf", a, "--frames", "x", "-o", r.to_str().unwrap()],
        "not a frame index",
    );
    fails_with(
        &["train", a, "-o", o, "--threads", "0"],
        "--threads must be between",
    );
    // An output that is an input is refused, --force or not, and the input
    // survives.
    let dot_a = format!("{}/./a.h5", dir.path().display());
    for args in [
        &["train", a, "-o", &dot_a, "--force"][..],
        &["analyze", a, "--model", b, "-o", b, "--force"],
        &["isoconf", a, "--frames", "0", "-o", a, "--force"],
        &[
            "simulate",
            "--set",
            &format!("system.init={a}"),
            "-o",
            a,
            "--force",
        ],
    ] {
        if args[0] == "simulate" {
            let scene = dir.path().join("scene.toml");
            let mut full = vec!["simulate", scene.to_str().unwrap()];
            full.extend(&args[1..]);
            fails_with(&full, "is also the output");
        } else {
            fails_with(args, "is also an input");
        }
    }
    assert!(vmsoft_io::Trajectory::open(&run_a).is_ok());
    assert!(std::fs::read_to_string(&bad_model)
        .unwrap()
        .contains("vmsoft-softness-model"));
    // A run given twice, by another spelling, is refused.
    fails_with(&["train", a, &dot_a, "-o", o], "is the same run as");
    fails_with(
        &["analyze", &dot_a, a, "--model", b, "-o", o],
        "is the same run as",
    );
    // An output in a missing directory is refused before any work, and a
    // failed write leaves no temporary file.
    let nowhere = dir.path().join("nodir").join("r.json");
    fails_with(
        &["analyze", a, "--model", b, "-o", nowhere.to_str().unwrap()],
        "does not exist",
    );
    let a_dir = dir.path().join("adir");
    std::fs::create_dir(&a_dir).unwrap();
    fails_with(
        &[
            "analyze",
            a,
            "--model",
            b,
            "-o",
            a_dir.to_str().unwrap(),
            "--force",
        ],
        "is a directory",
    );
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp-write"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");

    // A copy of a run counted twice; a hard link to an input replaced with
    // --force; /dev/zero read forever; a device replaced by an output.
    let copy = dir.path().join("copy.h5");
    std::fs::copy(&run_a, &copy).unwrap();
    fails_with(
        &["train", a, copy.to_str().unwrap(), "-o", o],
        "hold the same run",
    );
    let link = dir.path().join("link.h5");
    std::fs::hard_link(&run_a, &link).unwrap();
    let l = link.to_str().unwrap();
    fails_with(&["train", a, "-o", l, "--force"], "is also an input");
    let scene = dir.path().join("scene.toml");
    let s = scene.to_str().unwrap();
    let init = format!("system.init={a}");
    fails_with(
        &["simulate", s, "--set", &init, "-o", l, "--force"],
        "is also the output",
    );
    fails_with(&["simulate", s, "-o", s, "--force"], "is also the scene");
    fails_with(&["simulate", "/dev/zero", "-o", o], "not a regular file");
    fails_with(
        &["analyze", a, "--model", "/dev/zero", "-o", o],
        "not a regular file",
    );
    fails_with(
        &["train", a, "-o", "/dev/null", "--force"],
        "not a regular file",
    );
    fails_with(
        &["simulate", s, "-o", "/dev/null", "--force"],
        "not a regular file",
    );
    assert!(vmsoft_io::Trajectory::open(&run_a).is_ok());
}

#[cfg(unix)]
#[test]
fn an_output_given_as_a_symbolic_link_is_written_through_it() {
    // The link was replaced by a regular file, leaving its target stale.
    let dir = tempfile::tempdir().unwrap();
    let run_a = simulate(dir.path(), "a.h5", &["run.steps=2000"]);
    let target = dir.path().join("report-target.json");
    std::fs::write(&target, "old").unwrap();
    let link = dir.path().join("report.json");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let model = dir.path().join("m.json");
    let (a, m) = (run_a.to_str().unwrap(), model.to_str().unwrap());
    ok(&[
        "train",
        a,
        "-o",
        m,
        "--per-class",
        "20",
        "--c",
        "0.1",
        "--quiet-window",
        "16",
    ]);
    ok(&[
        "analyze",
        a,
        "--model",
        m,
        "-o",
        link.to_str().unwrap(),
        "--force",
    ]);
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read_to_string(&target).unwrap().contains("groups"));
}
