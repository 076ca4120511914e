"""Voronoi-model energy and forces: finite differences, symmetries, exact hexagonal ground state."""

from __future__ import annotations

import numpy as np
import pytest
import vmsoft
from conftest import random_configuration

HEXAGON = np.sqrt(8.0 * np.sqrt(3.0))


def reference_energy(t: vmsoft.Tessellation, p0, a0, ka: float, kp: float) -> float:
    """``E = sum_i [ka/2 (A_i - A0_i)^2 + kp/2 (P_i - p0_i sqrt(A0_i))^2]``, in numpy."""
    a0 = np.broadcast_to(a0, t.areas.shape)
    target_perimeter = np.asarray(p0) * np.sqrt(a0)
    return float(
        np.sum(0.5 * ka * (t.areas - a0) ** 2 + 0.5 * kp * (t.perimeters - target_perimeter) ** 2)
    )


@pytest.mark.parametrize(
    ("p0", "a0", "ka", "kp"),
    [(3.75, 1.0, 1.0, 1.0), (3.95, 1.3, 0.7, 2.0), ("per-cell", "per-cell", 1.0, 1.0)],
)
def test_energy_formula(config64, p0, a0, ka, kp) -> None:
    points, box = config64
    n = len(points)
    rng = np.random.default_rng(11)
    if isinstance(p0, str):
        p0 = rng.uniform(3.5, 4.0, n)
        a0 = rng.uniform(0.8, 1.2, n)
    model = vmsoft.VoronoiModel(box, p0=p0, a0=a0, ka=ka, kp=kp)
    t = vmsoft.Tessellation(points, box)
    expected = reference_energy(t, p0, a0, ka, kp)
    assert model.energy(points) == pytest.approx(expected, rel=1e-12)
    energy, forces = model.energy_and_forces(points)
    assert energy == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(forces, model.forces(points))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("parameters", ["scalar", "per-cell"])
def test_forces_match_finite_differences(seed: int, parameters: str) -> None:
    points, box = random_configuration(64, seed=100 + seed)
    rng = np.random.default_rng(seed)
    if parameters == "scalar":
        model = vmsoft.VoronoiModel(box, p0=3.8, a0=1.0, ka=1.0, kp=1.0)
    else:
        model = vmsoft.VoronoiModel(
            box, p0=rng.uniform(3.5, 4.1, 64), a0=rng.uniform(0.7, 1.3, 64), ka=2.0, kp=0.5
        )
    forces = model.forces(points)
    assert forces.shape == (64, 2) and forces.dtype == np.float64
    scale = np.abs(forces).max()
    h = 1e-6
    for i in rng.choice(64, size=8, replace=False):
        for axis in (0, 1):
            plus, minus = points.copy(), points.copy()
            plus[i, axis] += h
            minus[i, axis] -= h
            numeric = -(model.energy(plus) - model.energy(minus)) / (2 * h)
            assert abs(numeric - forces[i, axis]) < 1e-6 * scale, (i, axis)


def test_force_sum_and_translation_invariance(config64) -> None:
    points, box = config64
    model = vmsoft.VoronoiModel(box, p0=3.7, a0=1.1)
    energy, forces = model.energy_and_forces(points)
    assert np.abs(forces).max() > 0.1
    assert np.abs(forces.sum(axis=0)).max() < 1e-11 * np.abs(forces).sum()
    shifted = points + np.array([0.3 * box.lx, -1.7 * box.ly])
    e2, f2 = model.energy_and_forces(shifted)
    assert e2 == pytest.approx(energy, rel=1e-10)
    np.testing.assert_allclose(f2, forces, rtol=0, atol=1e-9 * np.abs(forces).max())


def test_scalar_model_adapts_to_n() -> None:
    box = vmsoft.Box.square(10.0)
    model = vmsoft.VoronoiModel(box)
    assert model.n_cells is None and model.p0 == 3.75 and model.a0 == 1.0
    for n in (10, 100):
        points, _ = random_configuration(n, seed=n)
        assert model.forces(points * (box.lx / np.sqrt(n))).shape == (n, 2)

    fixed = vmsoft.VoronoiModel(box, a0=np.ones(10))
    assert fixed.n_cells == 10
    np.testing.assert_array_equal(fixed.a0, np.ones(10))
    with pytest.raises(ValueError, match="10 cells"):
        fixed.energy(np.random.default_rng(0).uniform(0, 10, (11, 2)))


@pytest.mark.parametrize("p0", [3.0, 3.5, 3.72, 3.81, 4.2])
@pytest.mark.parametrize(("nx", "ny"), [(4, 4), (8, 6), (12, 10)])
def test_hexagonal_ground_state(p0: float, nx: int, ny: int) -> None:
    points, box = vmsoft.lattice.hexagonal(nx, ny)
    n = nx * ny
    t = vmsoft.Tessellation(points, box)
    np.testing.assert_allclose(t.areas, 1.0, rtol=1e-12)
    np.testing.assert_allclose(t.perimeters, HEXAGON, rtol=1e-12)
    assert np.all(t.edge_counts == 6)

    model = vmsoft.VoronoiModel(box, p0=p0, a0=1.0, ka=1.0, kp=1.0)
    energy, forces = model.energy_and_forces(points)
    assert energy / n == pytest.approx((HEXAGON - p0) ** 2 / 2, rel=1e-10, abs=1e-24)
    assert np.abs(forces).max() < 1e-10


def test_hexagonal_general_parameters() -> None:
    """Cells of area 2 against A0 = 1.5: both terms of the energy contribute."""
    points, box = vmsoft.lattice.hexagonal(6, 6, cell_area=2.0)
    ka, kp, a0, p0 = 0.8, 1.7, 1.5, 3.9
    model = vmsoft.VoronoiModel(box, p0=p0, a0=a0, ka=ka, kp=kp)
    energy, forces = model.energy_and_forces(points)
    per_cell = (
        0.5 * ka * (2.0 - a0) ** 2 + 0.5 * kp * (HEXAGON * np.sqrt(2.0) - p0 * np.sqrt(a0)) ** 2
    )
    assert energy / 36 == pytest.approx(per_cell, rel=1e-12)
    assert np.abs(forces).max() < 1e-10
    assert vmsoft.HEXAGON_SHAPE_INDEX == pytest.approx(HEXAGON, rel=1e-15)
