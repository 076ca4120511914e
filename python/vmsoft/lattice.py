"""Lattice configurations in periodic boxes."""

from __future__ import annotations

import math
import operator

import numpy as np

from ._vmsoft import Box

__all__ = ["hexagonal", "square"]


def _integer(name: str, value: int) -> int:
    # operator.index accepts ints and NumPy integers but not 2.5 (or 2.0),
    # which would otherwise give a box that is not a whole number of cells.
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, got {value!r}") from None


def hexagonal(nx: int, ny: int, cell_area: float = 1.0) -> tuple[np.ndarray, Box]:
    """A triangular lattice of ``nx * ny`` points, whose Voronoi cells are regular hexagons.

    Rows are spaced ``a sqrt(3) / 2`` apart and every other row is shifted by ``a / 2``,
    with the lattice constant ``a`` fixed by the hexagon area ``cell_area = sqrt(3)/2 a**2``.
    The box ``nx a x ny a sqrt(3)/2`` is commensurate only for even ``ny``. Each cell has
    perimeter ``sqrt(8 sqrt(3) cell_area)``, i.e. shape index
    ``HEXAGON_SHAPE_INDEX = sqrt(8 sqrt(3)) = 3.7224...``.

    Parameters
    ----------
    nx : int
        Points per row (>= 1).
    ny : int
        Number of rows (even, >= 2).
    cell_area : float, default 1.0
        Area of every hexagonal cell.

    Returns
    -------
    points : (nx * ny, 2) numpy.ndarray of float64
    box : Box
    """
    nx, ny = _integer("nx", nx), _integer("ny", ny)
    if nx < 1 or ny < 2 or ny % 2:
        raise ValueError(f"need nx >= 1 and an even ny >= 2, got nx={nx}, ny={ny}")
    if not (math.isfinite(cell_area) and cell_area > 0.0):
        raise ValueError(f"cell_area must be finite and > 0, got {cell_area}")
    a = math.sqrt(2.0 * cell_area / math.sqrt(3.0))
    dy = a * math.sqrt(3.0) / 2.0
    box = Box(nx * a, ny * dy)
    # Lattice spacings of the snapped box, so the lattice closes exactly on the torus.
    ax, ay = box.lx / nx, box.ly / ny
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    x = (i + 0.25 + 0.5 * (j % 2)) * ax
    y = (j + 0.5) * ay
    return np.column_stack([x.ravel(), y.ravel()]), box


def square(nx: int, ny: int, spacing: float = 1.0) -> tuple[np.ndarray, Box]:
    """A square lattice of ``nx * ny`` points with the given spacing.

    Every Voronoi vertex is four-fold degenerate: each cell is a ``spacing x spacing``
    square, and the tessellation carries zero-length edges on the diagonals.

    Parameters
    ----------
    nx, ny : int
        Points along x and y (>= 1).
    spacing : float, default 1.0

    Returns
    -------
    points : (nx * ny, 2) numpy.ndarray of float64
    box : Box
    """
    nx, ny = _integer("nx", nx), _integer("ny", ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"need nx, ny >= 1, got nx={nx}, ny={ny}")
    box = Box(nx * spacing, ny * spacing)
    ax, ay = box.lx / nx, box.ly / ny
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    points = np.column_stack([((i + 0.5) * ax).ravel(), ((j + 0.5) * ay).ravel()])
    return points, box
