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
        ({"ka": np.ones(4)}, "ka must be a single number"),
        ({"kp": [1.0] * 4}, "kp must be a single number"),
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
    # A pair (lx, ly) is a box; three numbers or a string are not.
    assert vmsoft.Tessellation(GOOD, (4.0, 4.0)).box == vmsoft.Box(4.0, 4.0)
    for bad in [(4.0, 4.0, 1.0), "44", None]:
        with pytest.raises(TypeError, match="a pair"):
            vmsoft.Tessellation(GOOD, bad)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_box_wrap_refuses_non_finite_points(bad: float) -> None:
    points = GOOD.copy()
    points[3, 0] = bad
    with pytest.raises(vmsoft.GeometryError, match="point 3 has a non-finite"):
        BOX.wrap(points)


@pytest.mark.parametrize("far", [1e12, -1e300, 1e308, np.finfo(float).max])
def test_points_beyond_the_image_counts_are_refused_not_hung_on(far: float) -> None:
    # 1e308 once looped for ever: k * side overflowed and the shift by a
    # side never brought the coordinate back into the box.
    points = GOOD.copy()
    points[1, 1] = far
    for call in (
        lambda: vmsoft.Tessellation(points, BOX),
        lambda: BOX.wrap(points),
        lambda: vmsoft.VoronoiModel(BOX).forces(points),
        lambda: vmsoft.features(points, BOX),
    ):
        with pytest.raises(vmsoft.GeometryError, match=r"point 1 .* more than 2\^31 box lengths"):
            call()


def test_complex_values_are_refused_not_truncated() -> None:
    points = GOOD.astype(complex)
    points[0, 0] += 5j
    with pytest.raises(TypeError, match="points must be real"):
        vmsoft.Tessellation(points, BOX)
    with pytest.raises(TypeError, match="p0 must be real"):
        vmsoft.VoronoiModel(BOX, p0=3.7 + 1j)
    with pytest.raises(TypeError, match="must be real"):
        vmsoft.binary_entropy(np.array([0.5 + 0.1j]))


def test_count_edges_refuses_nan() -> None:
    t = vmsoft.Tessellation(GOOD, BOX)
    with pytest.raises(ValueError, match="min_length must be a number"):
        t.count_edges(np.nan)
    assert t.count_edges(-1.0).sum() == 6 * len(GOOD)


@pytest.mark.parametrize("builder", [vmsoft.lattice.square, vmsoft.lattice.hexagonal])
@pytest.mark.parametrize("nx", [2.5, 4.0, "4", True])
def test_lattice_sizes_must_be_integers(builder, nx) -> None:
    with pytest.raises(TypeError, match="nx must be an integer"):
        builder(nx, 4)
    points, _ = builder(np.int64(4), 4)
    assert points.shape == (16, 2)


def test_box_messages_name_the_problem_readably() -> None:
    with pytest.raises(vmsoft.GeometryError, match=r"box 1e-320 x 1\.0 is out of range"):
        vmsoft.Box(1e-320, 1.0)
    # Snapping 1e-12 to the grid that the side 1 sets would cut it by 0.5%.
    with pytest.raises(vmsoft.GeometryError, match=r"too elongated.*change a side by 5\.2"):
        vmsoft.Box(1.0, 1e-12)
    b = vmsoft.Box(100.0, 1.0 / 3.0)
    assert abs(b.ly - 1.0 / 3.0) * 3.0 < 300 * 2.0**-46  # aspect ratio 300


def test_negative_counts_are_value_errors_that_name_the_argument() -> None:
    # pyo3 raised an unnamed OverflowError ("can't convert negative int to unsigned").
    points, box = GOOD, vmsoft.Box.square(4.0)
    sim = vmsoft.Simulation(points, box, temperature=1e-3)
    calls = {
        "n": lambda: sim.step(-1),
        "max_iterations": lambda: sim.minimize(max_iterations=-1),
        "seed": lambda: vmsoft.Simulation(points, box, seed=-1),
        "max_iter": lambda: vmsoft.LinearSVM(max_iter=-1),
        "random_state": lambda: vmsoft.LinearSVM(random_state=-1),
        "folds": lambda: vmsoft.stratified_folds([True, False] * 5, -1),
    }
    for name, call in calls.items():
        with pytest.raises(ValueError, match=f"{name} must be an integer from 0"):
            call()
    # Seeds keep the whole 64-bit range.
    vmsoft.Simulation(points, box, seed=2**64 - 1, temperature=1e-3).step(1)
