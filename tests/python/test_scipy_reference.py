"""Cell geometry and neighbours against scipy.spatial.Voronoi on 3x3 periodic images."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
import vmsoft
from conftest import random_configuration
from scipy.spatial import Voronoi, cKDTree

TOL = 1e-9
CASES = [(n, seed, aspect) for n in (50, 200, 1000) for seed in (0, 1, 2) for aspect in (1.0, 2.5)]


def tiled_voronoi(points: np.ndarray, box: vmsoft.Box) -> Voronoi:
    """Voronoi of the points and their 8 surrounding images; the primary copy comes first."""
    shifts = [(0, 0)] + [(sx, sy) for sx in (-1, 0, 1) for sy in (-1, 0, 1) if (sx, sy) != (0, 0)]
    images = [points + np.array([sx * box.lx, sy * box.ly]) for sx, sy in shifts]
    return Voronoi(np.concatenate(images))


def ccw_polygon(vertices: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A convex cell's vertices sorted counter-clockwise around its generator."""
    d = vertices - centre
    return vertices[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]


def shoelace(polygon: np.ndarray) -> tuple[float, float]:
    x, y = polygon[:, 0], polygon[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    perimeter = np.sum(np.linalg.norm(np.roll(polygon, -1, axis=0) - polygon, axis=1))
    return float(area), float(perimeter)


@pytest.mark.parametrize(("n", "seed", "aspect"), CASES)
def test_cells_match_scipy(n: int, seed: int, aspect: float) -> None:
    points, box = random_configuration(n, seed, aspect)
    t = vmsoft.Tessellation(points, box)
    centres = t.positions
    vor = tiled_voronoi(centres, box)

    areas = np.empty(n)
    perimeters = np.empty(n)
    for i in range(n):
        region = vor.regions[vor.point_region[i]]
        assert region and -1 not in region, f"cell {i} unbounded in the 3x3 tiling"
        polygon = ccw_polygon(vor.vertices[region], centres[i])
        areas[i], perimeters[i] = shoelace(polygon)

        ours = t.polygon(i)
        assert ours.shape == polygon.shape, f"cell {i}: {len(ours)} vs {len(polygon)} vertices"
        # Every vertex of ours is a vertex of scipy's cell, and vice versa.
        gaps = np.linalg.norm(ours[:, None, :] - polygon[None, :, :], axis=2)
        assert gaps.min(axis=1).max() < TOL and gaps.min(axis=0).max() < TOL
        assert t.edge_counts[i] == len(region)

    np.testing.assert_allclose(t.areas, areas, rtol=0, atol=TOL)
    np.testing.assert_allclose(t.perimeters, perimeters, rtol=0, atol=TOL)


@pytest.mark.parametrize(("n", "seed", "aspect"), CASES)
def test_neighbours_match_scipy(n: int, seed: int, aspect: float) -> None:
    points, box = random_configuration(n, seed, aspect)
    t = vmsoft.Tessellation(points, box)
    vor = tiled_voronoi(t.positions, box)

    # Every periodic Voronoi edge between cells i and j bounds the primary copy of
    # i and the primary copy of j: collect it from both ends, i.e. twice.
    reference: dict[tuple[int, int], list[float]] = defaultdict(list)
    for (p, q), ridge in zip(vor.ridge_points, vor.ridge_vertices):
        if p >= n and q >= n:
            continue  # the ridge touches no primary point
        assert -1 not in ridge
        length = float(np.linalg.norm(vor.vertices[ridge[0]] - vor.vertices[ridge[1]]))
        if length <= TOL:
            continue
        pair = (min(p % n, q % n), max(p % n, q % n))
        reference[pair] += [length] * (int(p < n) + int(q < n))

    pairs = t.neighbor_pairs
    lengths = t.edge_lengths
    keep = lengths > TOL
    ours: dict[tuple[int, int], list[float]] = defaultdict(list)
    for (i, j), length in zip(pairs[keep], lengths[keep]):
        ours[(int(i), int(j))] += [float(length)] * 2

    assert set(ours) == set(reference)
    for pair, ell in ours.items():
        # Two cells may share more than one edge (through different images) in small boxes.
        np.testing.assert_allclose(sorted(ell), sorted(reference[pair]), rtol=0, atol=TOL)


@pytest.mark.parametrize(("n", "seed", "aspect"), [(200, 3, 1.0), (200, 4, 3.0)])
def test_vertices_are_empty_circumcentres(n: int, seed: int, aspect: float) -> None:
    """Each Voronoi vertex is equidistant from its triangle's corners, with no point closer."""
    points, box = random_configuration(n, seed, aspect)
    t = vmsoft.Tessellation(points, box)
    size = np.array([box.lx, box.ly])
    vertices = t.vertices
    assert np.all(vertices >= 0.0) and np.all(vertices <= size)
    vertices = np.where(vertices >= size, vertices - size, vertices)

    def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = a - b
        d -= size * np.round(d / size)
        return np.linalg.norm(d, axis=-1)

    corners = t.positions[t.triangles]  # (2N, 3, 2)
    radii = distance(vertices[:, None, :], corners)
    assert np.ptp(radii, axis=1).max() < TOL
    nearest, _ = cKDTree(t.positions, boxsize=size).query(vertices)
    np.testing.assert_allclose(nearest, radii[:, 0], rtol=0, atol=TOL)
