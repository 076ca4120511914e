"""vmsoft.Simulation: free diffusion, T1 events, FIRE, agreement with vmsoft.simulate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import vmsoft
from conftest import random_configuration


def free_system(n: int, start: int, **kwargs) -> vmsoft.Simulation:
    """``n`` random cells (start ``start``) without mechanics (``ka = kp = 0``: zero forces)."""
    points, box = random_configuration(n, seed=start)
    model = vmsoft.VoronoiModel(box, ka=0.0, kp=0.0)
    return vmsoft.Simulation(points, box, model, **kwargs)


@pytest.mark.parametrize("integrator", ["euler", "lm"])
def test_free_diffusion(integrator: str) -> None:
    mu, temperature, dt, steps = 1.0, 0.01, 0.01, 100
    sim = free_system(
        2000, start=1, temperature=temperature, mu=mu, dt=dt, integrator=integrator, seed=4
    )
    assert sim.integrator == integrator and sim.kind == "thermal"
    assert np.all(sim.forces == 0.0) and sim.energy == 0.0
    start = sim.unwrapped_positions
    sim.step(steps)
    assert sim.step_count == steps
    assert sim.time == pytest.approx(steps * dt, rel=1e-14)
    msd = np.mean(np.sum((sim.unwrapped_positions - start) ** 2, axis=1))
    expected = 4 * mu * temperature * sim.time
    assert msd == pytest.approx(expected, rel=0.05)
    # Wrapped and unwrapped positions agree through the image counters.
    box = np.array([sim.box.lx, sim.box.ly])
    np.testing.assert_array_equal(sim.positions + sim.images * box, sim.unwrapped_positions)
    assert sim.images.dtype == np.int32
    assert np.all(sim.positions >= 0) and np.all(sim.positions < box)

    events = sim.take_t1_events()
    assert events.ndim == 2 and events.shape[1] == 5 and len(events) > 0
    assert events.dtype == np.int64
    assert np.all((events[:, 0] >= 0) & (events[:, 0] < steps))
    cells = events[:, 1:]
    assert np.all((cells == -1) | ((cells >= 0) & (cells < 2000)))
    paired = cells[np.all(cells >= 0, axis=1)]
    assert len(paired) > 0
    assert all(len(set(row)) == 4 for row in paired.tolist())
    # Events are handed out once.
    assert sim.take_t1_events().shape == (0, 5)
    assert sim.topology["flips"] >= len(paired)


def test_active_effective_temperature_counts_the_translational_noise() -> None:
    # T_eff = T + v0^2 / (2 mu Dr): the free cells' long-time diffusion over mu.
    sim = free_system(64, start=3, kind="active", v0=0.1, dr=2.0, mu=0.5, temperature=0.01)
    assert sim.effective_temperature == pytest.approx(0.01 + 0.1**2 / (2 * 0.5 * 2.0))


def test_free_active_motion() -> None:
    # Active Brownian particles: MSD = 2 v0^2/Dr^2 (Dr t - 1 + exp(-Dr t)).
    v0, dr, dt, steps = 0.1, 1.0, 0.01, 100
    sim = free_system(2000, start=2, kind="active", v0=v0, dr=dr, dt=dt, seed=5)
    assert sim.kind == "active" and sim.v0 == v0 and sim.dr == dr
    assert sim.effective_temperature == pytest.approx(v0**2 / (2 * dr))
    theta0 = sim.angles
    assert theta0.shape == (2000,)
    start = sim.unwrapped_positions
    sim.step(steps)
    t = sim.time
    msd = np.mean(np.sum((sim.unwrapped_positions - start) ** 2, axis=1))
    expected = 2 * v0**2 / dr**2 * (dr * t - 1 + np.exp(-dr * t))
    assert msd == pytest.approx(expected, rel=0.05)
    # Angles diffuse: <(th(t) - th(0))^2> = 2 Dr t.
    assert np.mean((sim.angles - theta0) ** 2) == pytest.approx(2 * dr * t, rel=0.1)


def test_minimize_random_start() -> None:
    points, box = random_configuration(64, seed=7)
    model = vmsoft.VoronoiModel(box)
    sim = vmsoft.Simulation(points, box, model)
    e0 = sim.energy
    report = sim.minimize()
    assert set(report) == {"iterations", "max_force", "energy", "converged"}
    assert report["converged"] and report["iterations"] > 0
    forces = sim.forces
    assert np.max(np.hypot(forces[:, 0], forces[:, 1])) < 1e-8
    assert report["max_force"] == pytest.approx(np.max(np.hypot(*forces.T)))
    assert sim.energy == report["energy"] < e0
    # Every FIRE move (accepted or undone) counts as a step.
    assert sim.step_count >= report["iterations"]
    sim.restart_clock()
    assert sim.step_count == 0 and sim.take_t1_events().shape == (0, 5)
    # Consistent with the stateless model on the same positions.
    energy, model_forces = model.energy_and_forces(sim.positions)
    assert energy == pytest.approx(sim.energy, rel=1e-12, abs=1e-14)
    np.testing.assert_allclose(model_forces, forces, atol=1e-10)
    np.testing.assert_allclose(sim.areas.sum(), box.area, rtol=1e-12)
    expected_p = vmsoft.Tessellation(sim.positions, box).shape_indices
    np.testing.assert_allclose(sim.shape_indices, expected_p, rtol=1e-12)


def test_matches_simulate(tmp_path: Path) -> None:
    """A Simulation stepped from Python reproduces vmsoft.simulate bit for bit."""
    lattice, box = vmsoft.lattice.hexagonal(16, 8)
    rng = np.random.default_rng(3)
    points = lattice + rng.uniform(-0.2, 0.2, size=lattice.shape)
    npy = tmp_path / "start.npy"
    np.save(npy, points)
    out = tmp_path / "run.h5"
    vmsoft.simulate(
        {
            "system": {
                "n": len(points),
                "init": str(npy),
                "box": [box.lx, box.ly],
                "p0": 3.85,
                "ka": 2.0,
                "kp": 2.0,
            },
            "dynamics": {"temperature": 0.01, "integrator": "lm"},
            "run": {"steps": 100, "seed": 5},
            "output": {"every": 25},
        },
        out,
    )
    t = vmsoft.Trajectory(out)
    model = vmsoft.VoronoiModel(box, p0=3.85, ka=2.0, kp=2.0)
    sim = vmsoft.Simulation(points, box, model, temperature=0.01, integrator="lm", seed=5)
    events = []
    for k in range(len(t)):
        if k:
            sim.step(25)
        assert sim.step_count == t.steps[k]
        np.testing.assert_array_equal(sim.positions, t.positions(k))
        np.testing.assert_array_equal(sim.images, t.images(k))
        np.testing.assert_array_equal(sim.unwrapped_positions, t.unwrapped(k))
        assert sim.energy == t.energy[k]
        events.append(sim.take_t1_events())
    events = np.concatenate(events)
    log = t.t1
    assert len(events) == len(log["step"]) > 0
    np.testing.assert_array_equal(events[:, 0], log["step"])
    np.testing.assert_array_equal(events[:, 1:], log["cells"])


def test_seed_determines_run() -> None:
    runs = []
    for seed in (1, 1, 2):
        sim = free_system(100, start=0, temperature=0.01, seed=seed)
        sim.step(10)
        runs.append(sim.unwrapped_positions)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_properties_and_defaults() -> None:
    points, box = random_configuration(64, seed=3)
    sim = vmsoft.Simulation(points, box)
    assert len(sim) == sim.n_cells == 64
    assert sim.box == box and sim.model.p0 == 3.75 and sim.model.box == box
    assert sim.kind == "thermal" and sim.temperature == 0.002
    assert sim.v0 is None and sim.dr is None and sim.integrator == "euler"
    assert (sim.mu, sim.dt, sim.seed) == (1.0, 0.01, 0)
    assert sim.effective_temperature == 0.002
    assert set(sim.topology) == {"flips", "substeps", "rebuilds"}
    assert "64 cells" in repr(sim)
    sim.step(0)
    assert sim.step_count == 0
    sim.step()
    sim.step(3)
    assert sim.step_count == 4
    sim.restart_clock()
    assert sim.step_count == 0 and sim.time == 0.0
    assert sim.take_t1_events().shape == (0, 5)
    sim.log_t1 = False
    assert not sim.log_t1
    with pytest.raises(ValueError, match="active"):
        _ = sim.angles


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "minimize"}, "kind must be"),
        ({"v0": 0.1}, "v0 does not apply"),
        ({"dr": 1.0}, "dr does not apply"),
        ({"kind": "active", "integrator": "lm"}, "integrator does not apply"),
        ({"integrator": "rk4"}, "integrator must be"),
        ({"dt": 0.0}, r"dynamics\.dt"),
        ({"mu": -1.0}, r"dynamics\.mu"),
        ({"temperature": -0.1}, r"dynamics\.temperature"),
        ({"kind": "active", "dr": 0.0}, r"dynamics\.dr"),
    ],
)
def test_bad_parameters(kwargs: dict, message: str) -> None:
    points, box = random_configuration(16, seed=1)
    with pytest.raises(ValueError, match=message):
        vmsoft.Simulation(points, box, **kwargs)


def test_bad_model_and_points() -> None:
    points, box = random_configuration(16, seed=1)
    with pytest.raises(ValueError, match="box"):
        vmsoft.Simulation(points, box, vmsoft.VoronoiModel(vmsoft.Box.square(3.0)))
    with pytest.raises(ValueError, match="17 cells"):
        vmsoft.Simulation(points, box, vmsoft.VoronoiModel(box, a0=np.ones(17)))
    twins = points.copy()
    twins[5] = twins[2] + [box.lx, 0.0]
    with pytest.raises(vmsoft.GeometryError, match="coincide"):
        vmsoft.Simulation(twins, box)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        vmsoft.Simulation(points[:, :1], box)
    with pytest.raises(TypeError, match="a pair"):
        vmsoft.Simulation(points, (4.0,))


def test_noise_refinement_couples_runs_to_a_finer_path() -> None:
    # Free particles under Euler-Maruyama move by their noise alone: a run at
    # dt coupled to refinement 4 ends where the run at dt / 4 does.
    points, box = random_configuration(100, seed=8)
    free = vmsoft.VoronoiModel(box, ka=0.0, kp=0.0)
    fine = vmsoft.Simulation(points, box, free, temperature=0.05, dt=0.0025, seed=3)
    coarse = vmsoft.Simulation(points, box, free, temperature=0.05, dt=0.01, seed=3)
    assert coarse.noise_refinement == 1
    with pytest.raises(ValueError, match="noise_refinement must be an integer from 1 to"):
        coarse.noise_refinement = -1
    coarse.noise_refinement = 4
    assert coarse.noise_refinement == 4
    coarse.step(25)
    fine.step(100)
    moved = np.abs(fine.unwrapped_positions - points).max()
    gap = np.abs(fine.unwrapped_positions - coarse.unwrapped_positions).max()
    assert moved > 0.1
    assert gap < 1e-10
    uncoupled = vmsoft.Simulation(points, box, free, temperature=0.05, dt=0.01, seed=3)
    uncoupled.step(25)
    assert np.abs(fine.unwrapped_positions - uncoupled.unwrapped_positions).max() > 0.01
    with pytest.raises(ValueError, match="at least 1"):
        coarse.noise_refinement = 0


def test_relax_then_minimize_from_random_points() -> None:
    # vmsoft simulate relaxes a random start before FIRE; Python can too.
    points, box = random_configuration(256, seed=80)
    sim = vmsoft.Simulation(points, box, vmsoft.VoronoiModel(box, p0=3.75), dt=0.01, seed=1)
    before = sim.energy
    target = 0.1 * np.sqrt(box.lx * box.ly / 256)
    drift = sim.relax()
    assert drift < target and sim.energy < before
    assert sim.relax(target_drift=0.5 * drift) < 0.5 * drift
    report = sim.minimize(tolerance=1e-8)
    assert report["converged"] and report["max_force"] < 1e-8
    with pytest.raises(ValueError, match="relaxation target must be > 0"):
        sim.relax(target_drift=-1.0)
