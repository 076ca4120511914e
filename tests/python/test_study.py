"""The softness study end to end on a small simulated run: vmsoft.train,
build_training_set, Softness, analyze and isoconf, checked against
independent NumPy computations from the trajectory, a refit of the SVM, and
their error cases."""

from __future__ import annotations

import json
import math
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import vmsoft

# 64 cells at p0 = 3.8, T = 0.006 (kA = kP = 2, the paper's convention):
# fluid enough for thousands of T1s in 400 time units; one frame per unit.
SCENE = {
    "system": {"n": 64, "p0": 3.8, "ka": 2.0, "kp": 2.0},
    "dynamics": {"kind": "thermal", "temperature": 0.006, "dt": 0.02},
    "run": {"steps": 20000, "equilibrate": 2000, "seed": 3},
    "output": {"every": 50, "record": ["positions", "t1"]},
}
# A short quiet window so that enough non-rearranging samples exist.
TRAIN = {"per_class": 300, "quiet_window": 20.0, "seed": 1}
FOLDS = 5


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("study")


@pytest.fixture(scope="module")
def run(workdir: Path) -> Path:
    path = workdir / "run.h5"
    vmsoft.simulate(SCENE, path)
    return path


@pytest.fixture(scope="module")
def trained(run: Path, workdir: Path) -> tuple[vmsoft.Softness, Path]:
    path = workdir / "model.json"
    model = vmsoft.train(run, path, folds=FOLDS, **TRAIN)
    return model, path


@pytest.fixture(scope="module")
def training_set(run: Path) -> vmsoft.TrainingSet:
    return vmsoft.build_training_set([run], **TRAIN)


def t1_log(run: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
    """Frame steps, event steps, event cells, N and dt of a run."""
    with vmsoft.Trajectory(run) as t:
        log = t.t1
        dt = (t.times[1] - t.times[0]) / (t.steps[1] - t.steps[0])
        return t.steps, log["step"], log["cells"], t.n, float(dt)


def takes_part(event_steps, event_cells, n, begin, end) -> np.ndarray:
    """(n,) bool: which cells take part in a flip of a step begin <= s < end."""
    inside = event_cells[(event_steps >= begin) & (event_steps < end)].ravel()
    flags = np.zeros(n, dtype=bool)
    flags[inside[inside >= 0]] = True
    return flags


# ---------------------------------------------------------------------------
# Training and the model
# ---------------------------------------------------------------------------


def test_model_file_round_trips(trained) -> None:
    model, path = trained
    assert isinstance(model, vmsoft.Softness)
    assert model.n_features == 34 and model.feature_set == "vmsoft-paper-34-v1"
    assert model.weights.shape == model.mean.shape == model.std.shape == (34,)
    assert np.all(model.std > 0) and np.isfinite(model.bias)
    assert model.per_class == TRAIN["per_class"] and model.seed == TRAIN["seed"]
    assert model.labels == {
        "kind": "t1",
        "positive_window": [4.0, 8.0],
        "quiet_window": 20.0,
        "min_lifetime": 0.0,
    }
    cv = model.cross_validation
    assert len(cv["folds"]) == FOLDS and 0.5 < cv["accuracy"] <= 1.0
    # C: the smallest grid value within one standard error of the best.
    grid = model.c_selection["grid"]
    best = max(grid, key=lambda g: g["accuracy"])
    assert model.c_selection["best_c"] == best["c"] and model.C <= best["c"]
    chosen = next(g for g in grid if g["c"] == model.C)
    assert chosen["accuracy"] >= best["accuracy"] - best["accuracy_std"] / np.sqrt(FOLDS)
    (info,) = model.training_runs
    assert info["positives"] == info["negatives"] == TRAIN["per_class"]
    assert info["n_cells"] == 64 and info["effective_temperature"] == 0.006
    # The file holds the model exactly.
    loaded = vmsoft.Softness.load(path)
    assert loaded.to_json() == model.to_json() == path.read_text()
    assert vmsoft.Softness.from_json(path.read_text()).to_json() == model.to_json()
    assert pickle.loads(pickle.dumps(model)).to_json() == model.to_json()
    np.testing.assert_array_equal(loaded.weights, model.weights)
    # An existing output is refused before any work; force overwrites.
    with pytest.raises(FileExistsError, match="force=True"):
        vmsoft.train(path.parent / "run.h5", path, **TRAIN)
    copy = path.parent / "copy.json"
    loaded.save(copy)
    with pytest.raises(FileExistsError):
        loaded.save(copy)
    loaded.save(copy, force=True)
    assert copy.read_text() == model.to_json()


def test_training_set_labels(run: Path, training_set: vmsoft.TrainingSet) -> None:
    ts = training_set
    n = 2 * TRAIN["per_class"]
    assert ts.X.shape == (n, 34) and ts.y.shape == (n,) and ts.samples.shape == (n, 3)
    assert len(ts.feature_names) == 34 and ts.feature_names[24] == "edge_count"
    assert np.sum(ts.y == 1) == np.sum(ts.y == -1) == TRAIN["per_class"]
    assert ts.positives_available >= TRAIN["per_class"]
    assert ts.negatives_available >= TRAIN["per_class"]
    # Every label checked against the T1 log, in steps: positives take part
    # in a flip of the steps s_f + 4/dt ... s_f + 8/dt - 1 after their frame,
    # negatives in none of the steps s_f - 10/dt ... s_f + 10/dt - 1.
    steps, event_steps, event_cells, n_cells, dt = t1_log(run)
    k = round(1 / dt)
    assert np.all(ts.samples[:, 0] == 0)
    for (_, frame, cell), label in zip(ts.samples, ts.y):
        s = steps[frame]
        if label == 1:
            assert s + 8 * k <= steps[-1]
            assert takes_part(event_steps, event_cells, n_cells, s + 4 * k, s + 8 * k)[cell]
        else:
            assert steps[0] <= s - 10 * k and s + 10 * k <= steps[-1]
            assert not takes_part(event_steps, event_cells, n_cells, s - 10 * k, s + 10 * k)[cell]
    # Edge counts of Voronoi cells: integers, mean 6.
    assert np.all(ts.X[:, 24] == np.round(ts.X[:, 24]))
    assert abs(ts.X[:, 24].mean() - 6.0) < 0.2
    # Same seed, same set.
    again = vmsoft.build_training_set(run, **TRAIN)
    np.testing.assert_array_equal(again.samples, ts.samples)
    np.testing.assert_array_equal(again.X, ts.X)


def test_hop_labels(run: Path) -> None:
    ts = vmsoft.build_training_set(
        run, labels="hop", per_class=100, inactive_quantile=0.5, inactive_duration=10.0
    )
    assert ts.labels["kind"] == "hop" and len(ts) == 200
    with vmsoft.Trajectory(run) as t:
        unwrapped = np.array([t.unwrapped(f) for f in range(t.n_frames)])
        frames, values = vmsoft.hop_indicator(unwrapped, t.times, 5.0)
    ordered = np.sort(values.ravel())
    active = ordered[round((ordered.size - 1) * 0.95)]
    inactive = ordered[round((ordered.size - 1) * 0.5)]
    row_of = {f: k for k, f in enumerate(frames)}
    for (_, frame, cell), label in zip(ts.samples, ts.y):
        value = values[row_of[frame], cell]
        assert value > active if label == 1 else value < inactive


def test_softness_reproduces_a_refit_svm(trained, training_set) -> None:
    model, _ = trained
    ts = training_set
    mean = ts.X.mean(axis=0)
    std = ts.X.std(axis=0)
    std[std == 0] = 1.0
    np.testing.assert_allclose(model.mean, mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.std, std, rtol=1e-10)
    # Refit on the model's own standardisation (equal to NumPy's to rounding).
    z = (ts.X - model.mean) / model.std
    svm = vmsoft.LinearSVM(C=model.C, random_state=TRAIN["seed"]).fit(z, ts.y)
    s = model(ts.X)
    np.testing.assert_allclose(s, svm.decision_function(z), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(model.decision_function(ts.X), s)
    np.testing.assert_allclose(model.weights, svm.coef_[0], rtol=1e-9, atol=1e-12)
    # The same problem solved by scikit-learn: the same classifier, to its tolerance.
    svm_module = pytest.importorskip("sklearn.svm")
    ref = svm_module.LinearSVC(loss="hinge", C=model.C, dual=True, tol=1e-6, max_iter=10**6)
    ref.fit(z, ts.y)
    s_ref = ref.decision_function(z)
    assert np.corrcoef(s, s_ref)[0, 1] > 0.999
    assert np.mean(np.sign(s) == np.sign(s_ref)) > 0.98
    # Rearranging samples are softer on average.
    assert s[ts.y == 1].mean() > s[ts.y == -1].mean()


def test_softness_of_configurations(run: Path, trained, training_set) -> None:
    model, _ = trained
    ts = training_set
    s = model(ts.X)
    with vmsoft.Trajectory(run) as t:
        box = vmsoft.Box(*t.box)
        for row in (0, len(ts) // 2, len(ts) - 1):
            _, frame, cell = ts.samples[row]
            of_frame = model.of_configuration(t.positions(int(frame)), box)
            assert of_frame.shape == (64,)
            assert of_frame[cell] == pytest.approx(s[row], rel=1e-12, abs=1e-12)
    with pytest.raises(vmsoft.FeatureMismatchError, match=r"33 columns.*34 features"):
        model(np.zeros((3, 33)))
    with pytest.raises(ValueError, match=r"shape \(n, 34\)"):
        model(np.zeros(34))
    assert model(np.zeros((0, 34))).shape == (0,)


# ---------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------


def test_analyze_matches_numpy(run: Path, trained, workdir: Path) -> None:
    model, model_path = trained
    out = workdir / "report.json"
    report = vmsoft.analyze(run, model_path, out, window=(0.0, 4.0), bootstrap=20)
    assert isinstance(report, vmsoft.Report)
    assert report.format == "vmsoft-analysis-report"
    assert vmsoft.load_report(out) == report
    with pytest.raises(ValueError, match="not a report"):
        vmsoft.load_report(run)  # an HDF5 file: a bare UnicodeDecodeError before
    assert json.loads(out.read_text()) == report.to_dict()
    with pytest.raises(FileExistsError):
        vmsoft.analyze(run, model, out)
    group = report.group()
    assert group.effective_temperature == 0.006
    # <P_R> from the T1 log: every frame whose window of 4 tau of steps after
    # it lies in the recorded span is an origin, every cell a sample.
    steps, event_steps, event_cells, n_cells, dt = t1_log(run)
    k = round(4 / dt)
    origins = np.flatnonzero(steps + k <= steps[-1])
    flags = np.array(
        [takes_part(event_steps, event_cells, n_cells, steps[f], steps[f] + k) for f in origins]
    )
    assert group.samples == flags.size == len(origins) * 64
    assert group.runs[0].origins == len(origins)
    assert group.mean_rate == pytest.approx(flags.mean(), rel=1e-14)
    assert group.h_max == pytest.approx(vmsoft.binary_entropy(flags.mean()), rel=1e-14)
    # Softness of every sample, and its information, from the building blocks.
    with vmsoft.Trajectory(run) as t:
        box = vmsoft.Box(*t.box)
        s = np.array([model.of_configuration(t.positions(int(f)), box) for f in origins])
    assert group.mean_softness == pytest.approx(s.mean(), rel=1e-9)
    rate = group.rate_by_softness
    np.testing.assert_array_equal(rate.edges, report.softness_edges)
    np.testing.assert_array_equal(rate.counts, np.histogram(s, rate.edges)[0])
    np.testing.assert_array_equal(rate.events, np.histogram(s[flags], rate.edges)[0])
    density = group.softness_distribution.density
    assert np.sum(density * np.diff(rate.edges)) == pytest.approx(1.0)
    quantities = {q.name: q for q in group.quantities}
    info = vmsoft.information(s.ravel(), flags.ravel(), bins=50)
    assert quantities["softness"].information == info
    assert info.information > 0
    # Relaxation functions on the equally spaced frames.
    assert group.relaxation.frame_interval == pytest.approx(1.0)
    q = group.relaxation.overlap
    # log10(P_h / T) of every cell at every frame with both 5-tau windows.
    with vmsoft.Trajectory(run) as t:
        unwrapped = np.array([t.unwrapped(f) for f in range(t.n_frames)])
        _, hop = vmsoft.hop_indicator(unwrapped, t.times, 5.0)
    assert group.hop_distribution.total + group.hop_zero == hop.size
    positive = hop[hop > 0] / group.effective_temperature
    # The edges span the data's range, so every value is inside; clipping
    # only absorbs an ulp of difference between NumPy's log10 and Rust's at
    # the two extreme values.
    edges = group.hop_distribution.edges
    values = np.clip(np.log10(positive), edges[0], edges[-1])
    np.testing.assert_array_equal(group.hop_distribution.counts, np.histogram(values, edges)[0])
    assert 1.0 >= q.values[0] > q.values[-1] >= 0.0
    (arrhenius,) = report.arrhenius
    assert arrhenius.family == group.family and arrhenius.fit is None
    assert "two or more temperatures" in arrhenius.note
    assert report.group(0.006, family=group.family) is group
    with pytest.raises(KeyError):
        report.group(0.007)
    assert report.model.weights.tolist() == model.weights.tolist()


# ---------------------------------------------------------------------------
# Isoconfigurational ensembles
# ---------------------------------------------------------------------------


def test_the_stride_thins_the_relaxation_origins_too(run: Path, trained) -> None:
    whole = vmsoft.analyze(run, trained[0], bootstrap=0).group().relaxation
    thin = vmsoft.analyze(run, trained[0], bootstrap=0, stride=3).group().relaxation
    with vmsoft.Trajectory(run) as t:
        unwrapped = np.array([t.unwrapped(f) for f in range(t.n_frames)])
        interval = float(t.times[1] - t.times[0])
    for stride, relaxation in ((1, whole), (3, thin)):
        lags = relaxation.msd.lag_frames
        msd = vmsoft.mean_squared_displacement(unwrapped, interval, lags, origin_stride=stride)
        np.testing.assert_array_equal(relaxation.msd.origins, msd.origins)
        np.testing.assert_allclose(relaxation.msd.values, msd.values, rtol=1e-12)
    np.testing.assert_array_equal(thin.msd.origins, (whole.msd.origins + 2) // 3)


def test_relaxation_functions_with_cages_are_the_reports(run: Path, trained) -> None:
    relaxation = vmsoft.analyze(run, trained[0], bootstrap=0, stride=4).group().relaxation
    with vmsoft.Trajectory(run) as t:
        box = vmsoft.Box(*t.box)
        unwrapped = np.array([t.unwrapped(f) for f in range(t.n_frames)])
        pairs = [
            vmsoft.Tessellation(t.positions(f), box).neighbor_pairs for f in range(0, t.n_frames, 4)
        ]
        scale = math.sqrt(box.lx * box.ly / unwrapped.shape[1])
    lags = relaxation.msd.lag_frames
    args = (unwrapped, relaxation.frame_interval, 0.5 * scale, 2 * math.pi / scale, lags, 4)
    mine = vmsoft.relaxation_functions(*args, cage_pairs=pairs)
    for name in ("overlap", "scattering", "msd", "overlap_cage", "scattering_cage", "msd_cage"):
        # The report pools runs as sums weighted by their origins: one ulp.
        np.testing.assert_allclose(
            mine[name].values, relaxation[name].values, rtol=1e-15, err_msg=name
        )
        np.testing.assert_array_equal(mine[name].origins, relaxation[name].origins)
        np.testing.assert_array_equal(relaxation[name].lag_frames, lags)
        np.testing.assert_allclose(relaxation[name].lag_times, lags * relaxation.frame_interval)
    assert mine.msd_cage.cage_relative and not mine.msd.cage_relative
    # The cage-relative MSD is smaller: it takes out the neighbours' common motion.
    assert np.all(mine.msd_cage.values[-3:] < mine.msd.values[-3:])
    plain = vmsoft.relaxation_functions(*args)
    assert plain.overlap_cage is None
    bad = pairs[1].copy()
    bad[0, 1] = 64
    np.testing.assert_array_equal(plain.overlap.values, mine.overlap.values)
    with pytest.raises(
        ValueError, match=r"cage_pairs\[1\]: cell index 64 out of range for 64 cells"
    ):
        vmsoft.relaxation_functions(*args, cage_pairs=[pairs[0], bad, *pairs[2:]])
    with pytest.raises(ValueError, match="origin frames"):
        vmsoft.relaxation_functions(*args, cage_pairs=pairs[:-1])
    with pytest.raises(ValueError, match=r"cage_pairs\[0\] must be an \(M, 2\) array"):
        vmsoft.relaxation_functions(*args, cage_pairs=[p[:, :1] for p in pairs])
    with pytest.raises(ValueError, match=r"cage_pairs\[0\] must be an \(M, 2\) array"):
        vmsoft.relaxation_functions(*args, cage_pairs=[np.empty((0, 3), int), *pairs[1:]])
    with pytest.raises(ValueError, match=r"cage_pairs\[0\] must hold integer cell indices"):
        vmsoft.relaxation_functions(*args, cage_pairs=[pairs[0] + 0.5, *pairs[1:]])
    huge = pairs[0].astype(np.uint64)
    huge[0, 0] = 2**63
    with pytest.raises(ValueError, match=r"cage_pairs\[0\]: cell index 9223372036854775808"):
        vmsoft.relaxation_functions(*args, cage_pairs=[huge, *pairs[1:]])
    # An origin without pairs (every cell keeps its own displacement) is allowed.
    lonely = vmsoft.relaxation_functions(*args, cage_pairs=[[], *pairs[1:]])
    assert lonely.msd_cage.values[0] != mine.msd_cage.values[0]
    # No frames: named, not a panic.
    with pytest.raises(ValueError, match="no frames"):
        vmsoft.relaxation_functions(np.zeros((0, 3, 2)), 1.0, cage_pairs=[])


def test_isoconf_reproducible_and_resumable(run: Path, trained, workdir: Path) -> None:
    h5py = pytest.importorskip("h5py")
    settings = {"frames": [5, -10], "replicas": 3, "window": 4.0, "seed": 7}
    a = vmsoft.isoconf(run, workdir / "iso_a.h5", **settings)
    assert isinstance(a, vmsoft.Isoconf) and a.complete
    assert a.rearranged.shape == (2, 64) and a.positions.shape == (2, 64, 2)
    np.testing.assert_array_equal(a.frames, [5, 391])
    np.testing.assert_allclose(a.propensity, a.rearranged / 3)
    assert a.rearranged.max() <= 3 and a.rearranged.sum() > 0
    with vmsoft.Trajectory(run) as t:
        np.testing.assert_array_equal(a.positions[1], t.positions(391))
        np.testing.assert_array_equal(a.times, t.times[[5, 391]])
    # Reproducible from the seed; another seed gives other noise.
    b = vmsoft.isoconf(run, workdir / "iso_b.h5", **settings)
    np.testing.assert_array_equal(b.rearranged, a.rearranged)
    np.testing.assert_array_equal(b.events, a.events)
    other = vmsoft.isoconf(run, workdir / "iso_c.h5", **{**settings, "seed": 8})
    assert not np.array_equal(other.rearranged, a.rearranged)
    # An existing file needs resume or force.
    with pytest.raises(FileExistsError, match="resume=True"):
        vmsoft.isoconf(run, workdir / "iso_b.h5", **settings)
    with pytest.raises(ValueError, match="cannot resume"):
        vmsoft.isoconf(run, workdir / "iso_b.h5", **{**settings, "seed": 9}, resume=True)
    # A mistyped path is not a new ensemble; resume and force exclude each other.
    with pytest.raises(ValueError, match=r"cannot resume .*iso_typo\.h5: it does not exist"):
        vmsoft.isoconf(run, workdir / "iso_typo.h5", **settings, resume=True)
    assert not (workdir / "iso_typo.h5").exists()
    with pytest.raises(ValueError, match="force=True and resume=True exclude each other"):
        vmsoft.isoconf(run, workdir / "iso_b.h5", **settings, resume=True, force=True)
    # Cut the file back to its first frame, as an interruption leaves it, and resume.
    with h5py.File(workdir / "iso_b.h5", "r+") as f:
        for name in ("frames", "times", "positions", "rearranged", "events"):
            first = f[name][:1]
            del f[name]
            f[name] = first
    # An edited file no longer matches its digest; without one (a file of an
    # earlier build) it is read unchecked.
    with pytest.raises(ValueError, match="damaged"):
        vmsoft.load_isoconf(workdir / "iso_b.h5")
    with h5py.File(workdir / "iso_b.h5", "r+") as f:
        del f.attrs["digest"]
    partial = vmsoft.load_isoconf(workdir / "iso_b.h5")
    assert not partial.complete and partial.frames.tolist() == [5]
    resumed = vmsoft.isoconf(run, workdir / "iso_b.h5", **settings, resume=True)
    assert resumed.complete
    np.testing.assert_array_equal(resumed.rearranged, a.rearranged)
    np.testing.assert_array_equal(vmsoft.load_isoconf(workdir / "iso_b.h5").events, a.events)
    # The report's I_iso is that of the counts.
    model, _ = trained
    report = vmsoft.analyze(run, model, iso=workdir / "iso_a.h5", stride=20, bootstrap=10)
    (iso_report,) = report.isoconf
    assert iso_report.information == vmsoft.isoconf_information(a.rearranged, 3)
    assert iso_report.information == a.information()
    assert set(iso_report.table.over_iso) == {q.name for q in report.group().quantities}


ISOCONF_SCRIPT = """
import signal, sys, vmsoft
# A child of a non-interactive shell may start with SIGINT ignored.
signal.signal(signal.SIGINT, signal.default_int_handler)
try:
    vmsoft.isoconf(sys.argv[1], sys.argv[2], **{settings!r})
except KeyboardInterrupt as e:
    print("interrupted:", e)
    sys.exit(3)
"""


def _start_isoconf(run: Path, out: Path, settings: dict) -> subprocess.Popen:
    """`ISOCONF_SCRIPT` in a child Python, its output captured as text."""
    return subprocess.Popen(
        [sys.executable, "-c", ISOCONF_SCRIPT.format(settings=settings), str(run), str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_isoconf_ctrl_c_stops_within_a_frame_of_short_replicas(run: Path, workdir: Path) -> None:
    # Replicas shorter than the 4096 steps between checks inside one: the
    # stop was only seen once the frame's whole ensemble had run.
    settings = {"frames": [1], "replicas": 200_000, "window": 1.0, "seed": 5}
    out = workdir / "iso_short_replicas.h5"
    proc = _start_isoconf(run, out, settings)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 3, (stdout, stderr)
    assert "stopped before the first frame was done" in stdout
    assert "without resume" in stdout
    assert not out.exists()


def test_isoconf_ctrl_c_stops_after_a_frame_and_resumes(run: Path, workdir: Path) -> None:
    settings = {"frames": list(range(12)), "replicas": 2, "window": 20.0, "seed": 5}
    out = workdir / "iso_interrupted.h5"
    proc = _start_isoconf(run, out, settings)
    # The file appears when the first frame is done: interrupt then.
    deadline = time.time() + 60
    while not out.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 3, (stdout, stderr)
    assert "resume=True" in stdout
    partial = vmsoft.load_isoconf(out)
    assert 1 <= len(partial.frames) < 12 and not partial.complete
    resumed = vmsoft.isoconf(run, out, **settings, resume=True)
    reference = vmsoft.isoconf(run, workdir / "iso_reference.h5", **settings)
    assert resumed.complete
    np.testing.assert_array_equal(resumed.frames, reference.frames)
    np.testing.assert_array_equal(resumed.rearranged, reference.rearranged)
    np.testing.assert_array_equal(resumed.events, reference.events)


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------


def test_trajectory_without_t1_log(workdir: Path, trained) -> None:
    path = workdir / "no_t1.h5"
    scene = {
        **SCENE,
        "run": {"steps": 500, "equilibrate": 0, "seed": 1},
        "output": {"every": 50, "record": ["positions"]},
    }
    vmsoft.simulate(scene, path)
    with pytest.raises(ValueError, match="no T1 log"):
        vmsoft.train(path, **TRAIN)
    with pytest.raises(ValueError, match="no T1 log"):
        vmsoft.analyze(path, trained[0])
    with pytest.raises(FileNotFoundError, match=r"missing\.h5: no such file"):
        vmsoft.train(workdir / "missing.h5")


def test_model_of_another_feature_set(trained, run: Path, workdir: Path) -> None:
    _, path = trained
    raw = json.loads(path.read_text())
    raw["feature_set"] = "someone-elses-40-v2"
    edited = workdir / "edited.json"
    edited.write_text(json.dumps(raw))
    with pytest.raises(vmsoft.FeatureMismatchError, match="someone-elses-40-v2"):
        vmsoft.Softness.from_json(edited.read_text())
    with pytest.raises(ValueError, match=r"edited\.json.*someone-elses-40-v2.*vmsoft-paper-34-v1"):
        vmsoft.Softness.load(edited)
    with pytest.raises(ValueError, match="someone-elses-40-v2"):
        vmsoft.analyze(run, edited)
    raw["format"] = "not-a-model"
    with pytest.raises(ValueError, match="not-a-model"):
        vmsoft.Softness.from_json(json.dumps(raw))


def test_too_few_positives(run: Path, training_set) -> None:
    with pytest.raises(ValueError, match="requested") as error:
        vmsoft.train(run, per_class=10**6, quiet_window=20.0)
    counts = [int(c) for c in re.findall(r"\d+", str(error.value))]
    assert training_set.positives_available in counts
    assert training_set.negatives_available in counts
    assert 10**6 in counts


def test_windows_longer_than_the_run(run: Path, trained) -> None:
    with pytest.raises(ValueError, match=r"no \(cell, origin\) samples"):
        vmsoft.analyze(run, trained[0], window=(0.0, 1000.0))
    with pytest.raises(ValueError, match="found 0 rearranging"):
        vmsoft.train(run, positive_window=(4.0, 1000.0), **{**TRAIN, "quiet_window": 2000.0})
    with pytest.raises(ValueError, match="inside the quiet window"):
        vmsoft.train(run, positive_window=(4.0, 30.0), **TRAIN)
    with pytest.raises(ValueError, match="labels must be"):
        vmsoft.train(run, labels="t2")


def test_options_of_the_other_labelling_rule_are_refused(run: Path) -> None:
    # Refused before any trajectory is read, naming the option and its rule.
    with pytest.raises(ValueError, match="positive_window applies to labels='t1'"):
        vmsoft.train(run, labels="hop", positive_window=(1.0, 2.0))
    with pytest.raises(ValueError, match="hop_window applies to labels='hop'"):
        vmsoft.build_training_set(run, hop_window=3.0)
    with pytest.raises(ValueError, match="scale_by_temperature applies to labels='hop'"):
        vmsoft.train(run, scale_by_temperature=True)
    # A zero is given too (as on the command line), and an array is fine.
    with pytest.raises(ValueError, match="min_lifetime applies to labels='t1'"):
        vmsoft.train(run, labels="hop", min_lifetime=0.0)
    with pytest.raises(ValueError, match="active_threshold applies to labels='hop'"):
        vmsoft.train(run, active_threshold=0)
    with pytest.raises(ValueError, match="positive_window applies to labels='t1'"):
        vmsoft.train(run, labels="hop", positive_window=np.array([4.0, 8.0]))
    with pytest.raises(ValueError, match="active_quantile or active_threshold, not both"):
        vmsoft.train(run, labels="hop", active_quantile=0.9, active_threshold=1.0)


@pytest.mark.parametrize("labels", ["t1", "hop"])
def test_python_defaults_are_the_papers_rules_of_the_rust_side(labels: str) -> None:
    # The keyword defaults of train/build_training_set are restated in
    # Python; they must give exactly LabelRule::paper_t1 / paper_hop.
    from vmsoft import _vmsoft
    from vmsoft.analysis import _HOP_DEFAULTS, _T1_DEFAULTS, _label_rule

    unset = dict.fromkeys({**_T1_DEFAULTS, **_HOP_DEFAULTS})
    unset["scale_by_temperature"] = False
    given = json.loads(_label_rule(labels, **unset))
    assert given == json.loads(_vmsoft._paper_label_rule(labels))


def test_an_output_that_is_an_input_or_a_run_given_twice_is_refused(
    run: Path, tmp_path: Path
) -> None:
    with pytest.raises(ValueError, match="is also an input"):
        vmsoft.train(run, run, force=True)
    with pytest.raises(ValueError, match="is the same run as"):
        vmsoft.train([run, run.parent / "." / run.name], tmp_path / "m.json")
    with pytest.raises(ValueError, match="does not exist"):
        vmsoft.train(run, tmp_path / "nowhere" / "m.json")
    assert vmsoft.Trajectory(run).n == 64


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ({"wave_number": float("nan")}, "wave_number must be finite"),
        ({"window": (0.0, float("inf"))}, "window must be finite"),
        ({"overlap_cutoff": float("-inf")}, "overlap_cutoff must be finite"),
        ({"wave_number": -1.0}, "wave_number must be a finite number > 0"),
        ({"hop_window": 0.0}, "hop_window must be a finite number > 0"),
        ({"min_lifetime": -1.0}, "min_lifetime must be a finite number >= 0"),
        # These hung: lags counted one by one with a counter that wrapped.
        ({"lags_per_decade": 10**9}, "lags_per_decade must be an integer between 1 and 1000"),
        ({"bins": float("nan")}, "bins must be an integer >= 2, got nan"),
        ({"bins": None}, "bins must be an integer >= 2, got None"),
        ({"window": 5}, r"window must be a pair of numbers \(a, b\), got 5"),
    ],
)
def test_analysis_options_out_of_range_are_named(run: Path, trained, option, message) -> None:
    model, _ = trained
    with pytest.raises(ValueError, match=message):
        vmsoft.analyze(run, model, **option)


def test_an_analysis_never_replaces_its_model_file(run: Path, trained, tmp_path: Path) -> None:
    # Given as a path, the model is an input: with force=True the report
    # replaced it (the CLI refused the same command).
    _, model_file = trained
    copy = tmp_path / "m.json"
    copy.write_text(model_file.read_text())
    with pytest.raises(ValueError, match="is also an input"):
        vmsoft.analyze(run, copy, output=copy, force=True)
    assert vmsoft.Softness.load(copy).feature_names == trained[0].feature_names


def test_a_report_is_saved_through_a_symbolic_link(run: Path, trained, tmp_path: Path) -> None:
    report = vmsoft.analyze(run, trained[0])
    target = tmp_path / "target.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    report.save(link, force=True)
    assert link.is_symlink()
    assert vmsoft.load_report(target).json == report.json
    with pytest.raises(FileExistsError):
        report.save(target)


def test_an_analysis_beyond_its_memory_budget_names_a_stride_that_fits(run: Path, trained) -> None:
    model, _ = trained
    with pytest.raises(ValueError, match="max_memory must be a positive number of GiB"):
        vmsoft.analyze(run, model, max_memory=0)
    with pytest.raises(ValueError, match="no stride fits") as tiny:
        vmsoft.analyze(run, model, max_memory=1e-6)
    need = float(re.search(r"would need about ([0-9.]+) MiB", str(tiny.value)).group(1))
    floor = float(re.search(r"alone need about ([0-9.]+) MiB", str(tiny.value)).group(1))
    assert floor < need
    # Between what one origin per run needs and what every origin does.
    budget = (floor + need) / 2 / 1024
    with pytest.raises(ValueError, match=r"--stride (\d+) \(a time origin every") as tight:
        vmsoft.analyze(run, model, max_memory=budget, bootstrap=0)
    stride = int(re.search(r"--stride (\d+)", str(tight.value)).group(1))
    assert stride > 1
    report = vmsoft.analyze(run, model, max_memory=budget, stride=stride, bootstrap=0)
    assert report.to_dict()["settings"]["stride"] == stride
    assert "memory_budget" not in report.to_dict()["settings"]


def test_an_isoconf_window_beyond_any_run_is_refused(run: Path, tmp_path: Path) -> None:
    # 1e300 saturated the step count, which then wrapped: 49 steps were run
    # and the file said 3.7e17.
    with pytest.raises(ValueError, match="at most 1000000000 are run per replica"):
        vmsoft.isoconf(run, tmp_path / "iso.h5", frames=[1], replicas=2, window=1e300)


def test_python_keyword_defaults_are_the_librarys() -> None:
    # Each shell spells the defaults out; this keeps Python's equal to the
    # library's (the CLI's are tied to them by its own tests).
    import inspect

    from vmsoft import _vmsoft

    defaults = json.loads(_vmsoft._library_defaults())
    analyze = inspect.signature(vmsoft.analyze).parameters
    for name, value in defaults["analyze"].items():
        given = analyze[name].default
        if name == "window":
            given, value = list(given), list(value)
        assert given == pytest.approx(value), name
    train = inspect.signature(vmsoft.train).parameters
    for name, value in defaults["train"].items():
        assert train[name].default == value, name


def test_edited_frames_are_refused_with_the_frame_named(run: Path, trained, tmp_path: Path) -> None:
    # Both were accepted: the analysis then used wrong windows or paths.
    import h5py

    model, _ = trained
    backwards, outside = tmp_path / "backwards.h5", tmp_path / "outside.h5"
    shutil.copy(run, backwards)
    shutil.copy(run, outside)
    with h5py.File(backwards, "r+") as f:
        f["frames/step"][3] = 0
        f["frames/time"][3] = 0.0
    with h5py.File(outside, "r+") as f:
        p = f["frames/positions"][5]
        p[7, 0] = 1e6
        f["frames/positions"][5] = p
    with pytest.raises(ValueError, match="frame 3 at time 0 does not come after frame 2"):
        vmsoft.analyze(backwards, model)
    with pytest.raises(ValueError, match=r"cell 7 of frame 5 is at \(1000000, .*outside the box"):
        vmsoft.analyze(outside, model)


def test_a_scene_that_does_not_parse_is_refused_by_train_as_by_analyze(
    run: Path, trained, tmp_path: Path
) -> None:
    # train accepted it and recorded it in the model; analyze refused it.
    import h5py

    model, _ = trained
    edited = tmp_path / "edited.h5"
    shutil.copy(run, edited)
    with h5py.File(edited, "r+") as f:
        f.attrs["scene"] = "not = [a scene"
    refusal = r"edited\.h5: the scene stored in the file does not parse"
    for call in (lambda: vmsoft.train([edited]), lambda: vmsoft.analyze(edited, model)):
        with pytest.raises(ValueError, match=refusal):
            call()


def test_a_scene_edited_against_its_frames_is_refused(run: Path, trained, tmp_path: Path) -> None:
    # Both were accepted: the report then gave the run the edited temperature.
    import re

    import h5py

    model, _ = trained
    for key, value in (("n", "512"), ("temperature", "0.005")):
        edited = tmp_path / f"edited_{key}.h5"
        shutil.copy(run, edited)
        with h5py.File(edited, "r+") as f:
            scene = f.attrs["scene"]
            changed = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", scene, count=1)
            assert changed != scene
            f.attrs["scene"] = changed
        refusal = rf"edited_{key}\.h5: the stored scene says {key} = {value} but the file"
        with pytest.raises(ValueError, match=refusal):
            vmsoft.train([edited])
        with pytest.raises(ValueError, match=refusal):
            vmsoft.analyze(edited, model)
