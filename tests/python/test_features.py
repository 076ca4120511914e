"""The 34 structure features and the descriptors against NumPy and SciPy references."""

from __future__ import annotations

import numpy as np
import pytest
import vmsoft
from conftest import random_configuration
from scipy.spatial import Voronoi

CENTRES = 0.7 + 0.1 * np.arange(24)
SIGMA = 0.1


def radial_reference(points: np.ndarray, box: vmsoft.Box) -> np.ndarray:
    """Direct O(N^2) radial functions, no cut-off, distances in units of sqrt(<A>)."""
    side = np.array([box.lx, box.ly])
    d = points[None, :, :] - points[:, None, :]
    d -= side * np.round(d / side)
    r = np.sqrt((d**2).sum(axis=-1)) * np.sqrt(len(points) / box.area)
    np.fill_diagonal(r, np.inf)
    return np.exp(-((r[:, :, None] - CENTRES) ** 2) / (2 * SIGMA**2)).sum(axis=1)


def test_names_and_layout() -> None:
    assert isinstance(vmsoft.FEATURE_NAMES, tuple)
    assert len(vmsoft.FEATURE_NAMES) == 34
    assert len(set(vmsoft.FEATURE_NAMES)) == 34
    assert vmsoft.FEATURE_NAMES[:2] == ("radial_0.70", "radial_0.80")
    assert vmsoft.FEATURE_NAMES[23:26] == ("radial_3.00", "edge_count", "shape_index")
    assert vmsoft.FEATURE_NAMES[-1] == "neighbour_shape_index_8"
    assert vmsoft.FEATURE_SET == "vmsoft-paper-34-v1"


@pytest.mark.parametrize(("n", "seed", "aspect"), [(64, 0, 1.0), (400, 1, 1.0), (900, 2, 3.0)])
def test_radial_features_match_numpy(n: int, seed: int, aspect: float) -> None:
    points, box = random_configuration(n, seed, aspect)
    # The tessellation rounds the points to the box grid: compare on those.
    positions = vmsoft.Tessellation(points, box).positions
    f = vmsoft.features(points, box)
    assert f.shape == (n, 34)
    assert f.dtype == np.float64
    expected = radial_reference(positions, box)
    assert np.abs(f[:, :24] - expected).max() <= 1e-12 * max(1.0, np.abs(expected).max())


def test_density_independent() -> None:
    points, box = random_configuration(300, 4, density=1.0)
    f1 = vmsoft.features(points, box)
    f2 = vmsoft.features(points * 2.5, vmsoft.Box(box.lx * 2.5, box.ly * 2.5))
    np.testing.assert_allclose(f2, f1, rtol=1e-10, atol=1e-10)


def test_voronoi_features_match_scipy() -> None:
    points, box = random_configuration(500, 3)
    t = vmsoft.Tessellation(points, box)
    f = vmsoft.features(t)
    np.testing.assert_array_equal(f, vmsoft.features(points, box))
    n = len(points)
    # Neighbours from scipy's Voronoi of the 3x3 tiled points (ridges of the
    # primary copy), edge counts and sorted neighbour shape indices from them.
    shifts = [(sx, sy) for sx in (-1, 0, 1) for sy in (-1, 0, 1)]
    tiled = np.concatenate(
        [t.positions + np.array([sx * box.lx, sy * box.ly]) for sx, sy in shifts]
    )
    vor = Voronoi(tiled)
    p = t.shape_indices
    neighbours: list[list[int]] = [[] for _ in range(n)]
    primary = shifts.index((0, 0)) * n
    for a, b in vor.ridge_points:
        for i, j in ((a, b), (b, a)):
            if primary <= i < primary + n:
                neighbours[i - primary].append(j % n)
    for i in range(n):
        assert f[i, 24] == len(neighbours[i])
        assert f[i, 25] == pytest.approx(p[i], abs=1e-12)
        expected = np.zeros(8)
        nearest = np.sort(p[neighbours[i]])[:8]
        expected[: len(nearest)] = nearest
        np.testing.assert_allclose(f[i, 26:], expected, atol=1e-12)


def test_descriptors() -> None:
    points, box = random_configuration(400, 5)
    t = vmsoft.Tessellation(points, box)
    d = vmsoft.descriptors(points, box)
    assert set(d) == {
        "shape_index",
        "max_neighbour_shape_index",
        "mean_neighbour_shape_index",
        "min_edge_length",
        "inverse_min_edge_length",
    }
    assert all(v.shape == (400,) and v.dtype == np.float64 for v in d.values())
    np.testing.assert_allclose(d["shape_index"], t.shape_indices, atol=1e-12)
    np.testing.assert_allclose(d["inverse_min_edge_length"], 1.0 / d["min_edge_length"])
    # l_min: minimum over the triangles around a cell of their three edges.
    pairs, lengths = t.neighbor_pairs, t.edge_lengths
    length = {(int(a), int(b)): float(x) for (a, b), x in zip(pairs, lengths)}
    l_min = np.full(400, np.inf)
    p = t.shape_indices
    neighbour_p: list[list[float]] = [[] for _ in range(400)]
    for (a, b), x in zip(pairs, lengths):
        if x > 0:
            neighbour_p[a].append(p[b])
            neighbour_p[b].append(p[a])
    for tri in t.triangles:
        edges = [length[tuple(sorted((int(tri[k]), int(tri[(k + 1) % 3]))))] for k in range(3)]
        for c in tri:
            l_min[c] = min(l_min[c], *edges)
    np.testing.assert_allclose(d["min_edge_length"], l_min, atol=1e-12)
    np.testing.assert_allclose(
        d["max_neighbour_shape_index"], [max(v) for v in neighbour_p], atol=1e-12
    )
    np.testing.assert_allclose(
        d["mean_neighbour_shape_index"], [np.mean(v) for v in neighbour_p], atol=1e-12
    )
    tess = vmsoft.descriptors(t)
    for key, value in d.items():
        np.testing.assert_array_equal(tess[key], value)


def test_hexagonal_lattice() -> None:
    # Unit cell area: lattice constant a = sqrt(2 / sqrt(3)) in units of sqrt(<A>).
    points, box = vmsoft.lattice.hexagonal(12, 14)
    a = np.sqrt(2 / np.sqrt(3))
    # Shells k a^2 = (m^2 + mn + n^2) a^2 with their multiplicities.
    shells = [(1, 6), (3, 6), (4, 6), (7, 12), (9, 6), (12, 6), (13, 12), (16, 6), (19, 12)]
    expected = sum(
        m * np.exp(-((a * np.sqrt(k) - CENTRES) ** 2) / (2 * SIGMA**2)) for k, m in shells
    )
    f = vmsoft.features(points, box)
    np.testing.assert_allclose(f[:, :24], np.tile(expected, (len(points), 1)), atol=1e-10)
    np.testing.assert_array_equal(f[:, 24], 6.0)
    np.testing.assert_allclose(f[:, 25:32], vmsoft.HEXAGON_SHAPE_INDEX, atol=1e-10)
    np.testing.assert_array_equal(f[:, 32:], 0.0)
    d = vmsoft.descriptors(points, box)
    np.testing.assert_allclose(d["min_edge_length"], a / np.sqrt(3), atol=1e-10)


def test_square_lattice_zero_edges() -> None:
    points, box = vmsoft.lattice.square(10, 10)
    f = vmsoft.features(points, box)
    np.testing.assert_array_equal(f[:, 24], 4.0)
    np.testing.assert_allclose(f[:, 25:30], 4.0, atol=1e-12)
    np.testing.assert_array_equal(f[:, 30:], 0.0)
    d = vmsoft.descriptors(points, box)
    np.testing.assert_array_equal(d["min_edge_length"], 0.0)
    assert np.all(np.isinf(d["inverse_min_edge_length"]))


def test_errors() -> None:
    points, box = random_configuration(50, 6)
    bad = points.copy()
    bad[7, 0] = np.nan
    with pytest.raises(vmsoft.GeometryError, match="point 7"):
        vmsoft.features(bad, box)
    with pytest.raises(ValueError, match="point 7"):
        vmsoft.descriptors(bad, box)
    with pytest.raises(ValueError, match="at least 2 points"):
        vmsoft.features(points[:1], box)
    with pytest.raises(ValueError, match="at least 2 points"):
        vmsoft.descriptors(points[:1], box)
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        vmsoft.features(points[:, :1], box)
    with pytest.raises(TypeError, match="box is required"):
        vmsoft.features(points)
    t = vmsoft.Tessellation(points, box)
    with pytest.raises(ValueError, match="differs"):
        vmsoft.features(t, vmsoft.Box.square(3.0))
    np.testing.assert_array_equal(vmsoft.features(t, t.box), vmsoft.features(t))
    twins = np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 2.0]])
    with pytest.raises(vmsoft.GeometryError, match="coincide"):
        vmsoft.features(twins, vmsoft.Box.square(4.0))


def test_a_pair_lx_ly_serves_as_a_box_everywhere() -> None:
    # Trajectory.box is a tuple (lx, ly), which features(), Tessellation,
    # VoronoiModel and Simulation refused with a TypeError.
    points, box = random_configuration(64, seed=8)
    pair = (box.lx, box.ly)
    np.testing.assert_array_equal(vmsoft.features(points, pair), vmsoft.features(points, box))
    t = vmsoft.Tessellation(points, pair)
    assert t.box == box
    model = vmsoft.VoronoiModel(pair, p0=3.8)
    assert model.energy(points) == vmsoft.VoronoiModel(box, p0=3.8).energy(points)
    sim = vmsoft.Simulation(points, np.array(pair), temperature=1e-3)
    assert sim.box == box
    with pytest.raises(TypeError, match=r"vmsoft.Box or a pair \(lx, ly\), got str"):
        vmsoft.Tessellation(points, "ab")
    with pytest.raises(ValueError):
        vmsoft.Tessellation(points, (-1.0, 2.0))
