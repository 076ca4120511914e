"""Failures surface as Python exceptions carrying the Rust message."""

from __future__ import annotations

import numpy as np
import pytest
import vmsoft

BOX = vmsoft.Box.square(4.0)
GOOD = np.array([[0.5, 0.5], [1.5, 2.5], [3.0, 1.0], [2.2, 3.3]])


def test_geometry_error_is_value_error() -> None:
    assert issubclass(vmsoft.GeometryError, ValueError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_point(bad: float) -> None:
    points = GOOD.copy()
    points[2, 1] = bad
    with pytest.raises(vmsoft.GeometryError, match="point 2 has a non-finite"):
        vmsoft.Tessellation(points, BOX)
    model = vmsoft.VoronoiModel(BOX)
    for call in (model.energy, model.forces, model.energy_and_forces):
        with pytest.raises(ValueError, match="non-finite"):
            call(points)


@pytest.mark.parametrize(
    "duplicate",
    [GOOD[1], GOOD[1] + [4.0, 0.0], GOOD[1] - [8.0, 12.0], GOOD[1] + [1e-15, 0.0]],
    ids=["same", "image-x", "image-xy", "below-grid"],
)
def test_coincident_points(duplicate: np.ndarray) -> None:
    points = np.vstack([GOOD, duplicate])
    with pytest.raises(vmsoft.GeometryError, match="coincide"):
        vmsoft.Tessellation(points, BOX)
    with pytest.raises(ValueError, match="coincide"):
        vmsoft.VoronoiModel(BOX).forces(points)


def test_empty() -> None:
    with pytest.raises(vmsoft.GeometryError, match="at least 1 point"):
        vmsoft.Tessellation(np.zeros((0, 2)), BOX)


@pytest.mark.parametrize(
    ("lx", "ly"),
    [(0.0, 1.0), (-1.0, 1.0), (1.0, -2.0), (np.nan, 1.0), (1.0, np.inf), (1.0, 1e-14)],
)
def test_bad_box(lx: float, ly: float) -> None:
    with pytest.raises(vmsoft.GeometryError, match="box"):
        vmsoft.Box(lx, ly)


def test_bad_square_box() -> None:
    with pytest.raises(ValueError, match="box"):
        vmsoft.Box.square(0.0)


@pytest.mark.parametrize(
    "points",
    [
        np.zeros((4, 3)),
        np.zeros(8),
        np.zeros((2, 4)),
        np.zeros((4, 2, 1)),
        np.float64(1.0),
        [[0.1, 0.2], [0.3]],
    ],
    ids=["Nx3", "flat", "2xN", "3d", "scalar", "ragged"],
)
def test_wrong_shape(points) -> None:
    with pytest.raises(ValueError):
        vmsoft.Tessellation(points, BOX)
    with pytest.raises(ValueError):
        vmsoft.VoronoiModel(BOX).forces(points)
    with pytest.raises(ValueError):
        BOX.wrap(points)


def test_wrong_shape_message() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, 2\), got shape \(4, 3\)"):
        vmsoft.Tessellation(np.zeros((4, 3)), BOX)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"ka": -1.0}, "ka must be finite"),
        ({"kp": np.nan}, "kp must be finite"),
        ({"a0": -1.0}, "a0"),
        ({"p0": -3.0}, "target shape index"),
        ({"p0": [3.7, np.inf]}, r"p0\[1\]"),
        ({"a0": [1.0, -1.0, 1.0]}, r"a0\[1\]"),
        ({"a0": np.ones(3), "p0": np.full(4, 3.7)}, "3 entries but p0 has 4"),
        ({"p0": np.ones((2, 2))}, "scalar or have shape"),
    ],
)
def test_bad_model_parameters(kwargs, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        vmsoft.VoronoiModel(BOX, **kwargs)


def test_polygon_index() -> None:
    t = vmsoft.Tessellation(GOOD, BOX)
    with pytest.raises(IndexError):
        t.polygon(4)
    with pytest.raises(IndexError):
        t.polygon(-5)


def test_box_type_checked() -> None:
    with pytest.raises(TypeError):
        vmsoft.Tessellation(GOOD, (4.0, 4.0))
