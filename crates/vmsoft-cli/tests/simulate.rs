//! `vmsoft simulate` as a user runs it: reproducibility across thread counts,
//! kill-and-resume bit identity, refusal to overwrite, clear errors.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{PoisonError, RwLock};
use std::time::Duration;

use vmsoft_io::Trajectory;

fn vmsoft() -> Command {
    Command::new(env!("CARGO_BIN_EXE_vmsoft"))
}

/// A child inherits the file descriptors open when it starts (the HDF5
/// library's are not closed on exec), and with them HDF5's lock on those
/// files, until it exits: a run started by one test while another test of
/// this process had a file open kept that file locked against a later run
/// ("unable to lock file, errno = 11" on a resume, seen once). So this
/// process opens files only while no child is starting: children start
/// under the read side of this lock, files are opened and closed under
/// the write side.
static STARTING_CHILDREN: RwLock<()> = RwLock::new(());

/// Start `command` ([`STARTING_CHILDREN`]).
fn start(command: &mut Command) -> Child {
    let _starting = STARTING_CHILDREN
        .read()
        .unwrap_or_else(PoisonError::into_inner);
    command.spawn().unwrap()
}

/// `f`, which opens (and closes) files in this process, while no child
/// starts ([`STARTING_CHILDREN`]).
fn with_files<T>(f: impl FnOnce() -> T) -> T {
    let _open = STARTING_CHILDREN
        .write()
        .unwrap_or_else(PoisonError::into_inner);
    f()
}

/// Run `command` to the end, its output captured.
fn output(command: &mut Command) -> std::process::Output {
    let command = command.stdout(Stdio::piped()).stderr(Stdio::piped());
    start(command).wait_with_output().unwrap()
}

const SCENE: &str = r#"
[system]
n = 400
p0 = 3.75
ka = 2.0
kp = 2.0
[dynamics]
kind = "thermal"
temperature = 0.004
dt = 0.01
[run]
steps = 3000
equilibrate = 100
seed = 7
[output]
every = 100
record = ["positions", "energy", "shape_index", "t1"]
[checkpoint]
every = 250
"#;

/// `MemAvailable` of /proc/meminfo in bytes, where there is one.
fn available_bytes() -> Option<u64> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

fn setup(dir: &Path, scene: &str) -> PathBuf {
    let p = dir.join("scene.toml");
    std::fs::write(&p, scene).unwrap();
    p
}

/// Every dataset of a trajectory, as comparable numbers.
fn contents(path: &Path) -> Vec<(String, Vec<f64>)> {
    with_files(|| contents_now(path))
}

fn contents_now(path: &Path) -> Vec<(String, Vec<f64>)> {
    let t = Trajectory::open(path).unwrap();
    let mut out = vec![
        (
            "steps".into(),
            t.steps().unwrap().iter().map(|&x| x as f64).collect(),
        ),
        ("times".into(), t.times().unwrap()),
    ];
    for k in 0..t.n_frames() as isize {
        out.push((
            format!("positions {k}"),
            t.positions(k).unwrap().iter().flatten().copied().collect(),
        ));
        out.push((
            format!("images {k}"),
            t.images(k)
                .unwrap()
                .iter()
                .flatten()
                .map(|&x| x as f64)
                .collect(),
        ));
    }
    if t.record.energy {
        out.push(("energy".into(), t.energies().unwrap()));
    }
    if t.record.t1 {
        let e = t.t1().unwrap();
        out.push(("t1 step".into(), e.step.iter().map(|&x| x as f64).collect()));
        out.push((
            "t1 cells".into(),
            e.cells.iter().flatten().map(|&x| x as f64).collect(),
        ));
    }
    out.push(("scene".into(), t.scene.bytes().map(f64::from).collect()));
    out
}

fn assert_same(a: &Path, b: &Path) {
    let (ca, cb) = (contents(a), contents(b));
    assert_eq!(ca.len(), cb.len(), "different dataset counts");
    for ((na, va), (nb, vb)) in ca.iter().zip(&cb) {
        assert_eq!(na, nb);
        assert_eq!(va.len(), vb.len(), "{na}: lengths differ");
        for (x, y) in va.iter().zip(vb) {
            assert_eq!(x.to_bits(), y.to_bits(), "{na} differs");
        }
    }
}

fn run(args: &[&str]) -> std::process::Output {
    output(vmsoft().args(args))
}

#[test]
fn thread_counts_give_identical_files_and_overwrite_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(dir.path(), SCENE);
    let s = scene.to_str().unwrap();
    let one = dir.path().join("one.h5");
    let two = dir.path().join("two.h5");
    let o = run(&[
        "simulate",
        s,
        "-o",
        one.to_str().unwrap(),
        "--threads",
        "1",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&[
        "simulate",
        s,
        "-o",
        two.to_str().unwrap(),
        "--threads",
        "2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(&one, &two);
    with_files(|| {
        let t = Trajectory::open(&one).unwrap();
        assert_eq!(t.n_frames(), 31);
        assert!(t.t1_len() > 10);
    });
    // A second run into the same file is refused without --force, and the file survives.
    let o = run(&["simulate", s, "-o", one.to_str().unwrap(), "--quiet"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert_same(&one, &two);
    let o = run(&[
        "simulate",
        s,
        "-o",
        one.to_str().unwrap(),
        "--quiet",
        "--force",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(&one, &two);
}

#[test]
fn killed_runs_resume_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(dir.path(), &SCENE.replace("steps = 3000", "steps = 12000"));
    let s = scene.to_str().unwrap();
    let reference = dir.path().join("reference.h5");
    let o = run(&["simulate", s, "-o", reference.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let killed = dir.path().join("killed.h5");
    let k = killed.to_str().unwrap();
    let mut child = start(
        vmsoft()
            .args(["simulate", s, "-o", k, "--quiet"])
            .stderr(Stdio::null()),
    );
    std::thread::sleep(Duration::from_millis(700));
    child.kill().unwrap();
    child.wait().unwrap();
    // Kill the resumed runs too, at different moments, then finish.
    for delay in [400u64, 900, 250] {
        let mut child = start(
            vmsoft()
                .args(["simulate", s, "-o", k, "--quiet", "--resume"])
                .stderr(Stdio::null()),
        );
        std::thread::sleep(Duration::from_millis(delay));
        child.kill().unwrap();
        child.wait().unwrap();
    }
    let o = run(&["simulate", s, "-o", k, "--quiet", "--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_same(&reference, &killed);
}

#[test]
fn a_resume_refuses_a_trajectory_of_another_run_than_its_checkpoint() {
    // The trajectory of a seed-4 run beside the checkpoint of a seed-3 run
    // was resumed into a hybrid file.
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(dir.path(), SCENE);
    let s = scene.to_str().unwrap();
    let (a, b) = (dir.path().join("a.h5"), dir.path().join("b.h5"));
    for (out, seed) in [(&a, "run.seed=3"), (&b, "run.seed=4")] {
        let x = out.to_str().unwrap();
        let o = run(&["simulate", s, "-o", x, "--quiet", "--set", seed]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    std::fs::copy(dir.path().join("a.h5.ckpt"), dir.path().join("b.h5.ckpt")).unwrap();
    let x = b.to_str().unwrap();
    let o = run(&[
        "simulate",
        s,
        "-o",
        x,
        "--quiet",
        "--resume",
        "--set",
        "run.seed=3",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("belong to different runs"),
        "{err}"
    );
}

/// Wait up to 10 s for `path` to appear (a background run's first
/// checkpoint, after which its trajectory holds frames).
fn wait_for(path: &Path) {
    for _ in 0..200 {
        if path.exists() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn force_leaves_alone_a_file_that_another_run_is_writing() {
    // Also when the writer runs without HDF5's own file lock, as clusters
    // often set: it then holds a lock of its own.
    for hdf5_locking in ["TRUE", "FALSE"] {
        let dir = tempfile::tempdir().unwrap();
        let scene = setup(
            dir.path(),
            &SCENE.replace("steps = 3000", "steps = 2000000"),
        );
        let s = scene.to_str().unwrap();
        let out = dir.path().join("busy.h5");
        let x = out.to_str().unwrap();
        let mut child = start(
            vmsoft()
                .env("HDF5_USE_FILE_LOCKING", hdf5_locking)
                .args(["simulate", s, "-o", x, "--quiet"])
                .stderr(Stdio::null()),
        );
        // Until the first checkpoint: the file then holds frames.
        let ckpt = dir.path().join("busy.h5.ckpt");
        wait_for(&ckpt);
        assert!(ckpt.exists(), "the background run wrote no checkpoint");
        let o = run(&["simulate", s, "-o", x, "--quiet", "--force"]);
        // A second resume of the running run, too, without HDF5's lock.
        let resumed = start(
            vmsoft()
                .env("HDF5_USE_FILE_LOCKING", "FALSE")
                .args(["simulate", s, "-o", x, "--quiet", "--resume"])
                .stderr(Stdio::piped()),
        )
        .wait_with_output()
        .unwrap();
        child.kill().unwrap();
        child.wait().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success(),
            "locking {hdf5_locking}: a --force over a running run's file was accepted"
        );
        assert_eq!(err.matches("open in another program").count(), 1, "{err}");
        let err = String::from_utf8_lossy(&resumed.stderr);
        assert!(
            !resumed.status.success() && err.contains("open in another program"),
            "locking {hdf5_locking}: {err}"
        );
        // HDF5 would have truncated it before finding the lock.
        let frames = with_files(|| Trajectory::open(&out).map(|t| t.n_frames()));
        assert!(frames.unwrap() > 0, "locking {hdf5_locking}");
    }
}

#[test]
fn ctrl_c_checkpoints_and_stops_and_force_excludes_resume() {
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(
        dir.path(),
        &SCENE.replace("steps = 3000", "steps = 2000000"),
    );
    let s = scene.to_str().unwrap();
    let out = dir.path().join("int.h5");
    let x = out.to_str().unwrap();
    let o = run(&["simulate", s, "-o", x, "--resume", "--force"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("cannot be used with"),
        "{err}"
    );
    // SIGTERM, as batch schedulers stop a job, the same way (it killed the
    // run without a checkpoint).
    for (signal, status) in [("-INT", 130), ("-TERM", 143)] {
        let ckpt = dir.path().join("int.h5.ckpt");
        let _ = std::fs::remove_file(&ckpt);
        let child = start(
            vmsoft()
                .args(["simulate", s, "-o", x, "--quiet", "--force"])
                .stderr(Stdio::piped()),
        );
        wait_for(&ckpt);
        let kill = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(status), "{signal}: {err}");
        assert!(err.contains("interrupted at step"), "{err}");
        // The checkpoint of the step it names, which a resume continues from.
        let step: u64 = err
            .split("interrupted at step ")
            .nth(1)
            .and_then(|rest| rest.split(';').next())
            .and_then(|n| n.trim().parse().ok())
            .unwrap_or_else(|| panic!("no step in {err}"));
        let stored = with_files(|| vmsoft_io::read_checkpoint(&ckpt).unwrap().state.step);
        assert_eq!(stored, step);
    }
}

#[test]
fn a_file_start_resumes_however_the_scene_path_is_spelt() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("sub");
    std::fs::create_dir(&sub).unwrap();
    // A jittered 20 x 20 square lattice, next to the scene that names it.
    let mut text = String::new();
    for k in 0..400 {
        let (i, j) = ((k % 20) as f64, (k / 20) as f64);
        let jitter = 0.01 * ((k * 37 % 11) as f64 - 5.0);
        text += &format!("{} {}\n", i + 0.5 + jitter, j + 0.5 - jitter);
    }
    std::fs::write(sub.join("start.txt"), text).unwrap();
    let scene = SCENE
        .replace("p0 = 3.75", "p0 = 3.75\ninit = \"start.txt\"\nbox = 20.0")
        .replace("steps = 3000", "steps = 40000");
    std::fs::write(sub.join("f.toml"), scene).unwrap();
    let in_dir = |args: &[&str]| {
        let mut c = vmsoft();
        c.current_dir(dir.path()).args(args);
        c
    };
    let mut child =
        start(in_dir(&["simulate", "sub/f.toml", "-o", "r.h5", "--quiet"]).stderr(Stdio::null()));
    let ckpt = dir.path().join("r.h5.ckpt");
    wait_for(&ckpt);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ckpt.exists(), "the run wrote no checkpoint");
    // Spelt another way: the same scene, resumed to the end. From another
    // directory: the same scene again (a finished run, so nothing to do).
    let o = output(&mut in_dir(&[
        "simulate",
        "./sub/../sub/f.toml",
        "-o",
        "r.h5",
        "--quiet",
        "--resume",
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = output(
        vmsoft()
            .current_dir(&sub)
            .args(["simulate", "f.toml", "-o", "../r.h5", "--quiet", "--resume"]),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn bad_scenes_and_resumes_fail_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(dir.path(), SCENE);
    let s = scene.to_str().unwrap();
    let out = dir.path().join("x.h5");
    let x = out.to_str().unwrap();
    for (set, needle) in [
        ("system.colour=3", "system.colour: unknown key"),
        ("dynamics.dt=0", "dynamics.dt"),
        ("dynamics.temperature=-1", "dynamics.temperature"),
        ("system.n=1", "system.n"),
        ("dynamics.kind=quantum", "dynamics.kind"),
        ("output.record=[\"velocity\"]", "output.record"),
        ("run.steps=-5", "run.steps"),
        ("system.n=1000000000000", "system.n"),
        ("system.box=1e200", "system.box"),
        ("run.steps=1000000000000000", "output.every"),
    ] {
        let o = run(&["simulate", s, "-o", x, "--set", set]);
        assert!(!o.status.success(), "{set} was accepted");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{set}: {err}");
        assert!(!out.exists(), "{set}: an output file was created");
    }
    let o = run(&["simulate", s, "-o", x, "--threads", "100000"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--threads must be between 1 and"), "{err}");
    // More cells than this machine has memory for (about 1 KiB each): a
    // clear refusal before anything is allocated, not an abort or the
    // kernel's kill part-way. Skipped on a machine with 256 GiB free.
    let cells = 1usize << 28;
    if available_bytes().is_some_and(|free| free < cells as u64 * 1024) {
        let o = run(&[
            "simulate",
            s,
            "-o",
            x,
            "--set",
            &format!("system.n={cells}"),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("GiB of memory"), "{err}");
        assert!(!out.exists());
    }
    let o = run(&["simulate", s, "-o", x, "--resume"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot resume"));
    std::fs::write(dir.path().join("bad.toml"), "[system\nn = 4").unwrap();
    let o = run(&[
        "simulate",
        dir.path().join("bad.toml").to_str().unwrap(),
        "-o",
        x,
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("malformed TOML"));
    // A truncated trajectory as initial state.
    let good = dir.path().join("good.h5");
    assert!(run(&[
        "simulate",
        s,
        "-o",
        good.to_str().unwrap(),
        "--quiet",
        "--set",
        "run.steps=200"
    ])
    .status
    .success());
    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("cut.h5");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let o = run(&[
        "simulate",
        s,
        "-o",
        x,
        "--set",
        &format!("system.init={:?}", cut.to_str().unwrap()),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cut.h5"), "{err}");
}

#[test]
fn examples_parse_and_lattice_starts_run() {
    for kind in ["thermal", "active", "minimize"] {
        let o = run(&["simulate", "--example", kind]);
        assert!(o.status.success());
        let dir = tempfile::tempdir().unwrap();
        let scene = setup(dir.path(), &String::from_utf8(o.stdout).unwrap());
        let out = dir.path().join("e.h5");
        let o = run(&[
            "simulate",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "system.n=64",
            "--set",
            "run.steps=300",
            "--set",
            // A minimisation refuses an equilibration.
            if kind == "minimize" {
                "run.equilibrate=0"
            } else {
                "run.equilibrate=10"
            },
            "--set",
            "system.init=hexagonal",
        ]);
        assert!(
            o.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        with_files(|| {
            let t = Trajectory::open(&out).unwrap();
            assert!(t.n_frames() >= 2);
            if kind == "active" {
                assert_eq!(t.polarization(-1).unwrap().len(), 64);
            }
            // The lattice is a minimum already: converged, and recorded so.
            let m = t.minimization.map(|m| m.converged);
            assert_eq!(m, (kind == "minimize").then_some(true), "{kind}");
        });
    }
}

/// The example minimisation with `--set` values, into `dir/m.h5`.
fn example_minimisation(dir: &Path, sets: &[&str]) -> (std::process::Output, PathBuf) {
    let o = run(&["simulate", "--example", "minimize"]);
    let scene = setup(dir, &String::from_utf8(o.stdout).unwrap());
    let out = dir.join("m.h5");
    let (s, x) = (scene.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["simulate", s, "-o", x, "--quiet"];
    for set in sets {
        args.extend(["--set", set]);
    }
    (run(&args), out)
}

#[test]
fn a_minimisation_from_random_points_is_relaxed_first_and_gets_near_the_minimum() {
    // At p0 = 4.1 FIRE from the raw random points stalled at E/N = 0.66,
    // on kinks where the near-coincident points' tiny edges vanish.
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = example_minimisation(
        dir.path(),
        &["system.n=256", "system.p0=4.1", "run.steps=20000"],
    );
    // Above the rigidity transition the force tolerance is out of reach.
    assert_eq!(o.status.code(), Some(1));
    with_files(|| {
        let t = Trajectory::open(&out).unwrap();
        let energy = t.energies().unwrap();
        assert_eq!(energy.len(), 2);
        assert!(energy[1] / 256.0 < 1e-4, "E/N = {}", energy[1] / 256.0);
    });
}

#[test]
fn a_minimisation_out_of_budget_exits_nonzero_and_the_file_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = example_minimisation(dir.path(), &["system.n=64", "run.steps=5"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("did not converge: after 5 iterations"),
        "{err}"
    );
    with_files(|| {
        let t = Trajectory::open(&out).unwrap();
        assert_eq!(t.n_frames(), 2, "the start and the state reached");
        let m = t.minimization.unwrap();
        assert!(
            !m.converged && m.iterations == 5 && m.max_force > 1e-10,
            "{m:?}"
        );
    });
}

#[test]
fn a_stopped_minimisation_resumes_to_the_same_end_and_a_finished_one_is_left_alone() {
    // Resuming a finished minimisation appended its last frame again and
    // recorded 0 iterations; Ctrl-C during FIRE killed the process.
    let dir = tempfile::tempdir().unwrap();
    let sets = ["system.n=4096", "run.steps=100000"];
    let (o, reference) = example_minimisation(dir.path(), &sets);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scene = dir.path().join("scene.toml");
    let stopped = dir.path().join("stopped.h5");
    let (s, x) = (scene.to_str().unwrap(), stopped.to_str().unwrap());
    let args = ["simulate", s, "-o", x, "--set", sets[0], "--set", sets[1]];
    let child = start(vmsoft().args(args).stderr(Stdio::piped()));
    // Written with the first frame, before FIRE starts.
    wait_for(&dir.path().join("stopped.h5.ckpt"));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("FIRE iterations"), "{err}");
    for (pass, expected) in [(0, "minimised in"), (1, "already complete")] {
        let o = run(&[&args[..], &["--resume"]].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.success() && err.contains(expected),
            "{pass}: {err}"
        );
        assert_same(&reference, &stopped);
        with_files(|| {
            let (a, b) = (Trajectory::open(&reference), Trajectory::open(&stopped));
            let (a, b) = (a.unwrap().minimization, b.unwrap().minimization);
            assert!(a.is_some() && a == b, "{pass}: {a:?} against {b:?}");
        });
    }
}

#[test]
fn ctrl_c_while_a_random_start_relaxes_stops_it_and_writes_nothing() {
    // The relaxation ran to its end (seconds at N = 65536) without progress
    // or a way to stop it.
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let scene = setup(dir.path(), SCENE);
    let out = dir.path().join("relaxing.h5");
    let (s, x) = (scene.to_str().unwrap(), out.to_str().unwrap());
    let mut child = start(
        vmsoft()
            .args(["simulate", s, "-o", x, "--set", "system.n=65536"])
            .args(["--set", "system.init=\"random\""])
            .stderr(Stdio::piped()),
    );
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.starts_with("relax: step 0/"), "{first}");
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let rest: Vec<String> = lines.map(Result::unwrap).collect();
    let status = child.wait().unwrap();
    let rest = rest.join("\n");
    assert_eq!(status.code(), Some(130), "{rest}");
    assert!(rest.contains("while relaxing the random start"), "{rest}");
    assert!(!out.exists() && !dir.path().join("relaxing.h5.ckpt").exists());
}

#[test]
fn init_paths_in_a_scene_file_are_relative_to_that_file() {
    // scenes/scene.toml names "start.txt", which sits beside it; the run is
    // started from the parent directory. A --set path stays relative to the
    // working directory.
    let dir = tempfile::tempdir().unwrap();
    let scenes = dir.path().join("scenes");
    std::fs::create_dir(&scenes).unwrap();
    let side = 8;
    let text: String = (0..side * side)
        .map(|i| format!("{} {}\n", (i % side) as f64 + 0.5, (i / side) as f64 + 0.25))
        .collect();
    std::fs::write(scenes.join("start.txt"), &text).unwrap();
    std::fs::write(dir.path().join("here.txt"), &text).unwrap();
    let scene = SCENE
        .replace("n = 400", "n = 64\ninit = \"start.txt\"")
        .replace("steps = 3000", "steps = 20")
        .replace("equilibrate = 100", "equilibrate = 0");
    std::fs::write(scenes.join("scene.toml"), scene).unwrap();
    let status = |extra: &[&str], out: &str| {
        output(
            vmsoft()
                .current_dir(dir.path())
                .args(["simulate", "scenes/scene.toml", "-o", out, "--quiet"])
                .args(extra),
        )
    };
    let o = status(&[], "a.h5");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    with_files(|| {
        let t = Trajectory::open(&dir.path().join("a.h5")).unwrap();
        assert_eq!(t.positions(0).unwrap()[9], [1.5, 1.25]);
    });
    let o = status(&["--set", "system.init=here.txt"], "b.h5");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = status(&["--set", "system.init=start.txt"], "c.h5");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("start.txt"));
}

/// A finished 300-step run in `dir`: its scene file, trajectory and
/// checkpoint, for tests that edit the checkpoint and resume.
fn finished_short_run(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let scene = setup(
        dir,
        &SCENE
            .replace("steps = 3000", "steps = 300")
            .replace("every = 250", "every = 100"),
    );
    let out = dir.join("r.h5");
    let o = run(&[
        "simulate",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (scene, out, dir.join("r.h5.ckpt"))
}

#[test]
fn a_checkpoint_from_another_noise_stream_is_not_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, out, ckpt) = finished_short_run(dir.path());
    let s = scene.to_str().unwrap();
    with_files(|| {
        let mut c = vmsoft_io::read_checkpoint(&ckpt).unwrap();
        assert_eq!(c.noise_stream, vmsoft_dynamics::rng::NOISE_STREAM);
        // As if written by a version that drew Box-Muller normals.
        c.noise_stream = vmsoft_dynamics::rng::LEGACY_NOISE_STREAM.into();
        vmsoft_io::write_checkpoint(&ckpt, &c).unwrap();
    });
    let before = std::fs::read(&out).unwrap();
    let o = run(&["simulate", s, "-o", out.to_str().unwrap(), "--resume"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("noise stream") && err.contains("box-muller"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        before,
        "the trajectory was touched"
    );
}

#[test]
fn a_checkpoint_whose_scene_spells_out_an_ignored_value_is_resumed() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, out, ckpt) = finished_short_run(dir.path());
    let s = scene.to_str().unwrap();
    let edit = |from: &str, to: &str| {
        with_files(|| {
            let mut c = vmsoft_io::read_checkpoint(&ckpt).unwrap();
            assert!(c.scene.contains(from), "{}", c.scene);
            c.scene = c.scene.replacen(from, to, 1);
            vmsoft_io::write_checkpoint(&ckpt, &c).unwrap();
        })
    };
    let resume = || run(&["simulate", s, "-o", out.to_str().unwrap(), "--resume"]);
    // As an earlier build stored a thermal scene given a self-propulsion
    // speed, which it ignored: the run as it ran is this scene's.
    edit("v0 = 0.0", "v0 = 0.1");
    let o = resume();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A value the run used is another scene.
    edit("temperature = ", "temperature = 1");
    let o = resume();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another scene"), "{err}");
}
