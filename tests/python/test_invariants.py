"""Topological and metric invariants, array conventions, input handling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import vmsoft
from conftest import random_configuration


@pytest.mark.parametrize("n", [1, 2, 3, 7, 50, 500, 3000])
@pytest.mark.parametrize("aspect", [1.0, 0.3])
def test_counts_and_area_sum(n: int, aspect: float) -> None:
    points, box = random_configuration(n, seed=n, aspect=aspect)
    t = vmsoft.Tessellation(points, box)
    assert len(t) == t.n_cells == n
    assert abs(t.areas.sum() - box.area) <= 1e-12 * box.area
    assert np.all(t.areas > 0) and np.all(t.perimeters > 0)

    pairs, lengths, triangles = t.neighbor_pairs, t.edge_lengths, t.triangles
    assert pairs.shape == (3 * n, 2) and pairs.dtype == np.int64
    assert lengths.shape == (3 * n,) and lengths.dtype == np.float64
    assert triangles.shape == (2 * n, 3) and triangles.dtype == np.int64
    assert t.vertices.shape == (2 * n, 2)
    assert np.all(pairs[:, 0] <= pairs[:, 1])
    assert np.all((pairs >= 0) & (pairs < n)) and np.all((triangles >= 0) & (triangles < n))
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    assert np.array_equal(order, np.arange(3 * n)), "pairs are not sorted"
    # Every cell is a corner of as many triangles as it has Voronoi vertices.
    corner_counts = np.bincount(triangles.ravel(), minlength=n)
    assert np.array_equal(corner_counts, [len(t.polygon(i)) for i in range(n)])
    # Each Delaunay edge is counted from both ends (2 * 3N half-edges, 6N slots).
    assert corner_counts.sum() == 6 * n
    # Voronoi edge lengths add up to the perimeters (each edge bounds two cells).
    assert abs(lengths.sum() - 0.5 * t.perimeters.sum()) < 1e-9 * t.perimeters.sum()


def test_polygons_areas_and_shape_indices(config64) -> None:
    points, box = config64
    t = vmsoft.Tessellation(points, box)
    n = len(points)
    for i, polygon in enumerate(t.polygons):
        x, y = polygon[:, 0], polygon[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        assert area == pytest.approx(t.areas[i], rel=1e-12)
        np.testing.assert_array_equal(polygon, t.polygon(i))
        np.testing.assert_array_equal(polygon, t.polygon(i - n))
    np.testing.assert_allclose(t.shape_indices, t.perimeters / np.sqrt(box.area / n), rtol=1e-14)
    assert np.all((t.positions >= 0) & (t.positions < [box.lx, box.ly]))
    np.testing.assert_allclose(t.positions, np.mod(points, [box.lx, box.ly]), atol=1e-12)
    np.testing.assert_array_equal(t.positions, box.wrap(points))


def test_box_snaps_sides_to_grid() -> None:
    box = vmsoft.Box(np.sqrt(1000.0), 7.3)
    assert box.lx == pytest.approx(np.sqrt(1000.0), rel=2e-14)
    assert box.ly == pytest.approx(7.3, rel=2e-14)
    assert box.area == box.lx * box.ly
    assert box.lx / box.grid == round(box.lx / box.grid)
    assert box.grid == 2.0 ** (np.ceil(np.log2(box.lx)) - vmsoft.GRID_BITS)
    assert vmsoft.Box.square(3.0) == vmsoft.Box(3.0, 3.0)
    assert vmsoft.Box(box.lx, box.ly) == box and hash(vmsoft.Box(box.lx, box.ly)) == hash(box)
    assert vmsoft.Box(3.0, 4.0) != vmsoft.Box(4.0, 3.0)


def test_input_forms_agree(config64) -> None:
    points, box = config64
    reference = vmsoft.Tessellation(points, box).areas
    wide = np.zeros((len(points), 4))
    wide[:, ::2] = points
    variants = [
        points.tolist(),
        np.asfortranarray(points),
        wide[:, ::2],  # non-contiguous view
        points[::-1][::-1],
        points + np.array([3 * box.lx, -2 * box.ly]),  # periodic images
    ]
    for variant in variants:
        np.testing.assert_allclose(
            vmsoft.Tessellation(variant, box).areas, reference, rtol=0, atol=1e-11
        )
    integer = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
    t = vmsoft.Tessellation(integer, vmsoft.Box.square(2.0))
    np.testing.assert_allclose(t.areas, 1.0, rtol=1e-14)


def test_square_lattice_degenerate_edges() -> None:
    points, box = vmsoft.lattice.square(6, 4, spacing=1.5)
    t = vmsoft.Tessellation(points, box)
    np.testing.assert_allclose(t.areas, 2.25, rtol=1e-13)
    np.testing.assert_allclose(t.perimeters, 6.0, rtol=1e-13)
    assert np.all(t.edge_counts == 4)
    # 3N Delaunay edges, of which N are diagonals with zero-length dual edges.
    assert int((t.edge_lengths > 1e-12).sum()) == 2 * len(points)
    assert np.all(t.count_edges(1e-12) == 4)


def test_pickle_round_trip(config64) -> None:
    points, box = config64
    t = vmsoft.Tessellation(points, box)
    t2 = pickle.loads(pickle.dumps(t))
    np.testing.assert_array_equal(t2.areas, t.areas)
    np.testing.assert_array_equal(t2.neighbor_pairs, t.neighbor_pairs)
    assert pickle.loads(pickle.dumps(box)) == box
    model = vmsoft.VoronoiModel(box, p0=np.linspace(3.6, 3.9, len(points)), a0=1.2, kp=0.5)
    model2 = pickle.loads(pickle.dumps(model))
    assert model2.energy(points) == model.energy(points)
    assert model2.n_cells == len(points) and model2.kp == 0.5


def test_arrays_are_copies(config64) -> None:
    points, box = config64
    t = vmsoft.Tessellation(points, box)
    areas = t.areas
    areas[:] = 0.0
    assert t.areas.sum() == pytest.approx(box.area)


def test_concurrent_calls_agree() -> None:
    """The GIL is released during the computation: threads must not interfere."""
    from concurrent.futures import ThreadPoolExecutor

    configs = [random_configuration(2000, seed=s) for s in range(4)]
    models = [vmsoft.VoronoiModel(box, p0=3.8) for _, box in configs]
    serial = [m.forces(p) for m, (p, _) in zip(models, configs)]
    with ThreadPoolExecutor(max_workers=4) as pool:
        threaded = list(pool.map(lambda k: models[k].forces(configs[k][0]), range(4)))
    for a, b in zip(serial, threaded):
        np.testing.assert_array_equal(a, b)
