"""vmsoft.simulate: scenes in every form, the documented file layout, errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import vmsoft

h5py = pytest.importorskip("h5py")

# A small fluid-ish thermal scene; frames at steps 100, 150, ..., 400.
SCENE = {
    "system": {"n": 128, "p0": 3.85, "ka": 2.0, "kp": 2.0},
    "dynamics": {"kind": "thermal", "temperature": 0.004, "dt": 0.01},
    "run": {"steps": 300, "equilibrate": 100, "seed": 1},
    "output": {"every": 50},
}
SCENE_TOML = """
# the same scene as SCENE, as a scene file
[system]
n = 128
p0 = 3.85
ka = 2
kp = 2.0

[dynamics]
kind = "thermal"
temperature = 0.004
dt = 0.01

[run]
steps = 300
equilibrate = 100
seed = 1

[output]
every = 50
"""
FRAME_STEPS = np.arange(100, 401, 50)


def read_file(path: os.PathLike) -> dict[str, object]:
    """Every root attribute and dataset of an HDF5 file, by name."""
    out: dict[str, object] = {}
    with h5py.File(path, "r") as f:
        for name, value in f.attrs.items():
            out["@" + name] = value

        def visit(name: str, obj: object) -> None:
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]

        f.visititems(visit)
    return out


def assert_identical(a: dict[str, object], b: dict[str, object]) -> None:
    assert a.keys() == b.keys()
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.dtype == y.dtype, name
        assert x.shape == y.shape, name
        if x.dtype.kind == "f":
            # Bit-identical, not merely close.
            assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), name
        else:
            assert np.array_equal(x, y), name


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, vmsoft.RunSummary]:
    out = tmp_path_factory.mktemp("run") / "run.h5"
    summary = vmsoft.simulate(SCENE, out)
    return out, summary


def test_summary(run) -> None:
    out, summary = run
    assert isinstance(summary, vmsoft.RunSummary)
    assert summary.output == str(out)
    assert summary.steps_taken == 400
    assert summary.frames == len(FRAME_STEPS)
    assert summary.t1_events > 0
    assert summary.effective_temperature == 0.004
    assert summary.minimize is None
    assert summary.topology["flips"] >= summary.t1_events
    assert summary.seconds > 0 and summary.cell_steps_per_second > 0
    d = summary.as_dict()
    assert d["frames"] == summary.frames and d["topology"] == summary.topology
    assert "frames=7" in repr(summary)
    assert Path(str(out) + ".ckpt").exists()


def test_layout_with_h5py(run) -> None:
    out, _ = run
    n = 128
    with h5py.File(out, "r") as f:
        assert f.attrs["vmsoft_version"] == vmsoft.__version__
        assert f.attrs["scene"] == vmsoft.resolve_scene(SCENE)
        assert f.attrs["n"] == n
        box = f.attrs["box"]
        assert box.shape == (2,) and box.dtype == np.float64
        np.testing.assert_allclose(box, [np.sqrt(n)] * 2, rtol=1e-13)
        assert f.attrs["dt"] == 0.01
        assert f.attrs["effective_temperature"] == 0.004

        frames = f["frames"]
        assert set(frames) == {"step", "time", "positions", "images", "energy"}
        step = frames["step"][()]
        assert step.dtype == np.int64
        np.testing.assert_array_equal(step, FRAME_STEPS)
        np.testing.assert_allclose(frames["time"][()], FRAME_STEPS * 0.01, rtol=1e-15)
        pos = frames["positions"][()]
        assert pos.shape == (len(FRAME_STEPS), n, 2) and pos.dtype == np.float64
        assert np.all(pos >= 0.0) and np.all(pos < box)
        images = frames["images"][()]
        assert images.shape == pos.shape and images.dtype == np.int32
        energy = frames["energy"][()]
        assert energy.shape == (len(FRAME_STEPS),) and np.all(np.isfinite(energy))

        t1 = f["t1"]
        t1_step, t1_time, cells = t1["step"][()], t1["time"][()], t1["cells"][()]
        e = len(t1_step)
        assert e > 0
        assert t1_step.dtype == np.int64 and t1_time.dtype == np.float64
        assert cells.shape == (e, 4) and cells.dtype == np.int32
        # Only events after equilibration, in order, at (step + 1) dt.
        assert np.all(t1_step >= 100) and np.all(t1_step < 400)
        assert np.all(np.diff(t1_step) >= 0)
        np.testing.assert_allclose(t1_time, (t1_step + 1) * 0.01, rtol=1e-15)
        paired = np.all(cells >= 0, axis=1)
        assert np.all((cells[~paired] == -1) | (cells[~paired] < n))
        c = cells[paired]
        assert np.all(c < n)
        assert np.all(c[:, 0] < c[:, 1]) and np.all(c[:, 2] < c[:, 3])
        # A flip swaps the diagonal of a quadrilateral: four distinct cells.
        assert all(len(set(row)) == 4 for row in c.tolist())


def test_trajectory_matches_h5py(run) -> None:
    out, summary = run
    raw = read_file(out)
    t = vmsoft.Trajectory(out)
    assert len(t) == t.n_frames == summary.frames
    assert t.n == 128 and t.dt == 0.01
    assert t.box == tuple(raw["@box"])
    assert t.scene == raw["@scene"] == vmsoft.resolve_scene(SCENE)
    assert t.vmsoft_version == vmsoft.__version__
    assert t.effective_temperature == 0.004
    assert t.record == {"positions", "images", "energy", "t1"}
    np.testing.assert_array_equal(t.steps, raw["frames/step"])
    assert t.steps.dtype == np.int64
    np.testing.assert_array_equal(t.times, raw["frames/time"])
    np.testing.assert_array_equal(t.energy, raw["frames/energy"])
    frames = t.frames
    assert frames.shape == (len(FRAME_STEPS), 128, 2)
    np.testing.assert_array_equal(frames, raw["frames/positions"])
    box = np.array(t.box)
    for k in (0, 3, -1):
        np.testing.assert_array_equal(t.positions(k), raw["frames/positions"][k])
        images = t.images(k)
        assert images.dtype == np.int32
        np.testing.assert_array_equal(images, raw["frames/images"][k])
        np.testing.assert_array_equal(t.unwrapped(k), t.positions(k) + images * box)
    log = t.t1
    assert set(log) == {"step", "time", "cells"}
    assert t.n_t1 == len(log["step"]) == summary.t1_events
    np.testing.assert_array_equal(log["step"], raw["t1/step"])
    np.testing.assert_array_equal(log["time"], raw["t1/time"])
    assert log["cells"].dtype == np.int32
    np.testing.assert_array_equal(log["cells"], raw["t1/cells"])
    # Cells move continuously: unwrapped displacements between frames are small.
    hops = np.abs(np.diff([t.unwrapped(k) for k in range(len(t))], axis=0))
    assert hops.max() < 0.5


def test_scene_forms_are_identical(run, tmp_path: Path) -> None:
    reference = read_file(run[0])
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SCENE_TOML)
    variants = {
        "toml": lambda out: vmsoft.simulate(SCENE_TOML, out),
        "pathlike": lambda out: vmsoft.simulate(scene_file, out),
        "str-path": lambda out: vmsoft.simulate(str(scene_file), out),
        "set": lambda out: vmsoft.simulate(
            {"system": {"n": 128}},
            out,
            set=[
                "system.p0=3.85",
                "system.ka=2.0",
                "system.kp=2",
                "dynamics.temperature=4e-3",
                "run.steps=300",
                "run.equilibrate=100",
                "run.seed=1",
                "output.every=50",
            ],
        ),
        "sections": lambda out: vmsoft.simulate(
            {"system": {"n": 128, "p0": 3.7}, "run": {"steps": 5}},
            out,
            system={"p0": 3.85, "ka": 2.0, "kp": 2.0},
            dynamics={"temperature": 0.004},
            run={"steps": 300, "equilibrate": 100, "seed": 1},
            output={"every": 50},
        ),
        "numpy-values": lambda out: vmsoft.simulate(
            {
                "system": {"n": np.int64(128), "p0": np.float32(3.85).item(), "ka": 2, "kp": 2},
                "dynamics": {"temperature": np.float64(0.004)},
                "run": {"steps": 300, "equilibrate": 100, "seed": np.uint8(1)},
                "output": {"every": 50},
            },
            out,
            # set wins over sections, which win over the scene.
            system={"p0": 3.0},
            set="system.p0=3.85",
        ),
    }
    for name, simulate in variants.items():
        out = tmp_path / f"{name}.h5"
        simulate(out)
        assert_identical(read_file(out), reference)


def test_threads_do_not_change_results(tmp_path: Path) -> None:
    # Geometry passes go parallel only above 2 * 4096 items: 8192 cells
    # (16384 triangles) make the two-thread run really use both threads.
    scene = {
        "system": {"n": 8192, "init": "hexagonal", "jitter": 0.2, "p0": 3.9},
        "dynamics": {"temperature": 0.02},
        "run": {"steps": 40, "seed": 11},
        "output": {"every": 10},
    }
    files = []
    for threads in (1, 2):
        out = tmp_path / f"threads{threads}.h5"
        summary = vmsoft.simulate(scene, out, threads=threads)
        assert summary.t1_events > 100
        files.append(read_file(out))
    assert_identical(*files)


def test_existing_output(run, tmp_path: Path) -> None:
    out = tmp_path / "again.h5"
    small = {"system": {"n": 64}, "run": {"steps": 20}, "output": {"every": 10}}
    vmsoft.simulate(small, out)
    first = read_file(out)
    with pytest.raises(FileExistsError, match=r"again\.h5 exists: pass force=True"):
        vmsoft.simulate(small, out)
    assert_identical(read_file(out), first)
    summary = vmsoft.simulate(small, out, force=True)
    assert summary.frames == 3
    assert_identical(read_file(out), first)
    # Overwriting with another scene replaces the file.
    vmsoft.simulate(small, out, force=True, run={"steps": 30})
    assert vmsoft.Trajectory(out).n_frames == 4


def test_resume_finished_run(tmp_path: Path) -> None:
    out = tmp_path / "done.h5"
    scene = {"system": {"n": 64}, "run": {"steps": 40}, "output": {"every": 10}}
    vmsoft.simulate(scene, out)
    before = read_file(out)
    summary = vmsoft.simulate(scene, out, resume=True)
    assert summary.steps_taken == 0 and summary.frames == 5
    assert_identical(read_file(out), before)
    with pytest.raises(RuntimeError, match="another scene"):
        vmsoft.simulate(scene, out, resume=True, run={"seed": 2})
    with pytest.raises(RuntimeError, match="does not exist"):
        vmsoft.simulate(scene, tmp_path / "missing.h5", resume=True)
    with pytest.raises(ValueError, match="exclude each other"):
        vmsoft.simulate(scene, out, resume=True, force=True)


def test_open_trajectory_blocks_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "open.h5"
    scene = {"system": {"n": 64}, "run": {"steps": 10}}
    vmsoft.simulate(scene, out)
    with vmsoft.Trajectory(out) as t:
        with pytest.raises(OSError, match=r"close the vmsoft\.Trajectory"):
            vmsoft.simulate(scene, out, force=True)
    assert t.closed
    vmsoft.simulate(scene, out, force=True)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"scene": {"system": {"n": 64, "nn": 3}}}, "system.nn"),
        ({"scene": {"dynamics": {"dt": 0.0}}}, "dynamics.dt"),
        ({"scene": {}, "set": ["dynamics.dt=-0.01"]}, "dynamics.dt"),
        ({"scene": {}, "dynamics": {"dt": -1}}, "dynamics.dt"),
        ({"scene": {}, "run": {"steps": "many"}}, "run.steps"),
        ({"scene": {}, "run": {"steps": -5}}, "run.steps"),
        ({"scene": {}, "foo": {"x": 1}}, "foo"),
        ({"scene": {"system": {"n": 2}}}, "system.n"),
        ({"scene": {"dynamics": {"kind": "quantum"}}}, "dynamics.kind"),
        ({"scene": {"system": {"n": 64, "species": 3}}}, "system.species"),
        ({"scene": {}, "set": "system.species.fraction=2"}, "system.species.fraction"),
        ({"scene": {}, "set": ["dynamics.dt"]}, "expected key=value"),
        ({"scene": {}, "threads": 0}, "threads"),
        ({"scene": {"system": {"n": 63, "init": "square"}}}, "square number"),
        ({"scene": {"system": {"n": 64, "init": "nowhere.npy"}}}, "nowhere.npy"),
    ],
)
def test_bad_scene(tmp_path: Path, kwargs: dict, key: str) -> None:
    out = tmp_path / "bad.h5"
    kwargs = dict(kwargs)
    scene = kwargs.pop("scene")
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        vmsoft.simulate(scene, out, **kwargs)
    assert not out.exists()
    assert not Path(str(out) + ".ckpt").exists()
    # resolve_scene validates the scene only, not the initial state it makes.
    if "threads" not in kwargs and "init" not in scene.get("system", {}):
        with pytest.raises(ValueError, match=key.replace(".", r"\.")):
            vmsoft.resolve_scene(scene, **kwargs)


def test_malformed_toml(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="malformed TOML"):
        vmsoft.simulate("[system\nn = 64\n", tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_bad_scene_file_names_the_file(tmp_path: Path) -> None:
    scene_file = tmp_path / "broken.toml"
    scene_file.write_text("[dynamics]\ndt = 0\n")
    with pytest.raises(ValueError, match=r"broken\.toml.*dynamics\.dt"):
        vmsoft.simulate(scene_file, tmp_path / "x.h5")
    with pytest.raises(FileNotFoundError, match=r"missing\.toml"):
        vmsoft.simulate(tmp_path / "missing.toml", tmp_path / "x.h5")
    with pytest.raises(FileNotFoundError):
        vmsoft.resolve_scene("no_such_scene.toml")
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize(
    ("scene", "sections"),
    [
        ({"system": {"n": None}}, {}),
        ({}, {"system": 5}),
        ({"system": {"n": object()}}, {}),
        ({"system": {1: 2}}, {}),
        (42, {}),
    ],
    ids=["none-in-scene-ok", "section-not-dict", "object", "int-key", "int-scene"],
)
def test_scene_types(scene, sections) -> None:
    if scene == {"system": {"n": None}}:
        # None drops a key: the default applies.
        assert "n = 1024" in vmsoft.resolve_scene(scene)
        return
    with pytest.raises(TypeError):
        vmsoft.resolve_scene(scene, **sections)


def test_resolve_scene_round_trip() -> None:
    text = vmsoft.resolve_scene(SCENE)
    assert vmsoft.resolve_scene(text) == text
    assert vmsoft.resolve_scene(SCENE_TOML) == text
    # Defaults are written out: every section, every key.
    for section in ("[system]", "[dynamics]", "[run]", "[output]", "[checkpoint]"):
        assert section in text
    assert 'integrator = "euler"' in text
    # Sections merge into the scene's tables; None restores a default.
    merged = vmsoft.resolve_scene(SCENE, system={"p0": None}, run={"seed": 9})
    assert "p0 = 3.75" in merged and "seed = 9" in merged and "n = 128" in merged
    # Nested tables (system.species) and Path values.
    bi = vmsoft.resolve_scene(
        {"system": {"n": 64, "species": {"fraction": 0.5, "a0": 1.4}}},
        system={"species": {"p0": 3.9}},
    )
    assert "[system.species]" in bi and "a0 = 1.4" in bi and "p0 = 3.9" in bi
    # A start file's path is made absolute, so the scene names it from anywhere.
    resolved = vmsoft.resolve_scene({"system": {"init": Path("pos.npy")}})
    assert f'init = "{Path("pos.npy").absolute()}"' in resolved
    assert vmsoft.resolve_scene(None) == vmsoft.resolve_scene({}) == vmsoft.resolve_scene("")


@pytest.mark.parametrize("kind", ["thermal", "active", "minimize"])
def test_example_scenes(kind: str) -> None:
    text = vmsoft.example_scene(kind)
    assert text.startswith("# vmsoft scene")
    resolved = vmsoft.resolve_scene(text)
    assert f'kind = "{kind}"' in resolved
    assert vmsoft.resolve_scene(resolved) == resolved


def test_unknown_example() -> None:
    with pytest.raises(ValueError, match="thermal, active or minimize"):
        vmsoft.example_scene("glass")


def test_active_example_run(tmp_path: Path) -> None:
    out = tmp_path / "active.h5"
    summary = vmsoft.simulate(
        vmsoft.example_scene("active"),
        out,
        system={"n": 64},
        run={"steps": 100, "equilibrate": 0},
        output={"every": 50},
    )
    assert summary.effective_temperature == pytest.approx(0.1**2 / 2)
    t = vmsoft.Trajectory(out)
    assert "polarization" in t.record
    angles = [t.polarization(k) for k in range(len(t))]
    assert all(a.shape == (64,) for a in angles)
    # Rotational diffusion changes every angle.
    assert np.all(angles[0] != angles[-1])


def test_minimize_example_run(tmp_path: Path) -> None:
    out = tmp_path / "minimize.h5"
    summary = vmsoft.simulate(vmsoft.example_scene("minimize"), out, system={"n": 64})
    report = summary.minimize
    assert report is not None and report["converged"]
    assert report["max_force"] < 1e-10
    assert summary.steps_taken == report["iterations"] > 0
    t = vmsoft.Trajectory(out)
    assert len(t) == 2 and t.record == {"positions", "images", "energy", "shape_index"}
    assert t.minimization == {
        "converged": True,
        "max_force": report["max_force"],
        "iterations": report["iterations"],
    }
    assert t.energy[1] < t.energy[0]
    assert t.energy[1] == pytest.approx(report["energy"], rel=1e-12)
    # Shape indices of the minimum agree with a fresh tessellation of its positions.
    box = vmsoft.Box(*t.box)
    expected = vmsoft.Tessellation(t.positions(-1), box).shape_indices
    np.testing.assert_allclose(t.shape_index(-1), expected, rtol=1e-12)
    assert t.shape_index(0).shape == (64,)
    with pytest.raises(IndexError):  # as positions(2) does
        t.shape_index(2)
    with pytest.raises(ValueError, match="does not record t1"):
        _ = t.t1
    t.close()
    # Resumed when finished: nothing changes (the last frame was appended again).
    again = vmsoft.simulate(vmsoft.example_scene("minimize"), out, system={"n": 64}, resume=True)
    assert again.already_complete and again.steps_taken == 0
    assert again.minimize == report
    with vmsoft.Trajectory(out) as t:
        assert len(t) == 2 and t.minimization["iterations"] == report["iterations"]


def test_a_minimisation_out_of_budget_warns_and_the_file_says_so(tmp_path: Path) -> None:
    out = tmp_path / "short.h5"
    scene = vmsoft.example_scene("minimize")
    with pytest.warns(RuntimeWarning, match="did not converge: after 5 iterations"):
        summary = vmsoft.simulate(scene, out, system={"n": 64}, run={"steps": 5})
    assert summary.minimize is not None and not summary.minimize["converged"]
    with vmsoft.Trajectory(out) as t:
        assert t.minimization is not None
        assert t.minimization["converged"] is False and t.minimization["iterations"] == 5
    # Other runs record none.
    thermal = tmp_path / "thermal.h5"
    vmsoft.simulate({"system": {"n": 64}, "run": {"steps": 10}}, thermal)
    with vmsoft.Trajectory(thermal) as t:
        assert t.minimization is None


def test_init_path_in_scene_file_is_relative_to_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # scenes/scene.toml names "start.npy", which sits beside it; the run is
    # started from tmp_path. A path passed as an override stays relative to
    # the working directory.
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    side = 8
    start = np.array([[i % side + 0.5, i // side + 0.25] for i in range(side * side)])
    np.save(scenes / "start.npy", start)
    text = SCENE_TOML.replace("n = 128", 'n = 64\ninit = "start.npy"')
    text = text.replace("steps = 300", "steps = 20").replace("equilibrate = 100", "equilibrate = 0")
    (scenes / "scene.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    vmsoft.simulate(Path("scenes/scene.toml"), "a.h5")
    frame = vmsoft.Trajectory("a.h5").positions(0)
    assert frame[9].tolist() == [1.5, 1.25]
    with pytest.raises(Exception, match=r"start\.npy"):
        vmsoft.simulate(Path("scenes/scene.toml"), "b.h5", set=["system.init=start.npy"])


def test_bidisperse_cell_targets_are_stored_and_give_the_stored_energy(tmp_path: Path) -> None:
    import h5py

    out = tmp_path / "bi.h5"
    scene = {
        "system": {"n": 64, "p0": 3.8, "species": {"fraction": 0.25, "a0": 1.4, "p0": 3.9}},
        "run": {"steps": 50, "seed": 5},
        "output": {"every": 50, "record": ["positions", "energy"]},
    }
    vmsoft.simulate(scene, out)
    with vmsoft.Trajectory(out) as t:
        area, perimeter = t.target_area, t.target_perimeter
        box, positions, energy = vmsoft.Box(*t.box), t.positions(-1), t.energy[-1]
    second = area == 1.4
    assert second.sum() == 16 and np.all(area[~second] == 1.0)
    np.testing.assert_allclose(perimeter / np.sqrt(area), np.where(second, 3.9, 3.8), rtol=1e-15)
    # The stored energy, from the stored targets (default ka = kp = 1).
    model = vmsoft.VoronoiModel(box, a0=area, p0=perimeter / np.sqrt(area))
    assert model.energy(positions) == pytest.approx(energy, rel=1e-12)
    # A file of an earlier build has no /cells: the same targets, drawn again
    # from its scene and seed.
    old = tmp_path / "old.h5"
    with h5py.File(out) as src, h5py.File(old, "w") as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        src.copy("frames", dst)
    with vmsoft.Trajectory(old) as t:
        np.testing.assert_array_equal(t.target_area, area)
        np.testing.assert_array_equal(t.target_perimeter, perimeter)


@pytest.mark.parametrize(
    ("init", "lattice"),
    [
        ("square", lambda: vmsoft.lattice.square(8, 8)),
        ("hexagonal", lambda: vmsoft.lattice.hexagonal(8, 8)),
    ],
)
def test_scene_lattices_number_their_cells_as_the_python_ones(
    init, lattice, tmp_path: Path
) -> None:
    out = tmp_path / f"{init}.h5"
    scene = {"system": {"n": 64, "init": init}, "run": {"steps": 1}, "output": {"every": 1}}
    vmsoft.simulate(scene, out)
    points, box = lattice()
    with vmsoft.Trajectory(out) as t:
        np.testing.assert_allclose(t.box, [box.lx, box.ly], rtol=1e-12)
        np.testing.assert_allclose(t.positions(0), points, rtol=0, atol=1e-12)


@pytest.mark.parametrize("threads", [-1, 0, 10**6])
def test_a_thread_count_out_of_range_is_named_with_its_range(threads: int, tmp_path: Path) -> None:
    with pytest.raises(
        ValueError, match=rf"threads must be an integer from 1 to \d+, got {threads}"
    ):
        vmsoft.simulate(
            {"system": {"n": 16}, "run": {"steps": 1}}, tmp_path / "t.h5", threads=threads
        )
