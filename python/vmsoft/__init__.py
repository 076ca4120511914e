"""vmsoft: exact periodic Voronoi tessellations and the Voronoi model of dense tissue.

The classes are implemented in Rust (:mod:`vmsoft._vmsoft`) and release the GIL
while they compute:

* :class:`Box`: the rectangular periodic domain ``[0, lx) x [0, ly)`` and its exact
  coordinate grid;
* :class:`Tessellation`: the exact periodic Voronoi tessellation of ``N`` points
  (cell areas ``A_i``, perimeters ``P_i``, neighbours, triangles, polygons);
* :class:`VoronoiModel`: the energy
  ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]``, ``P0_i = p0_i sqrt(A0_i)``,
  and its analytic forces ``F_i = -dE/dr_i``.

:mod:`vmsoft.lattice` builds lattice configurations (e.g. the hexagonal ground state).

Geometry failures (bad box, non-finite or coinciding points) raise
:class:`GeometryError`, a subclass of ``ValueError``; bad parameters and array
shapes raise ``ValueError``.

Example
-------
>>> import numpy as np, vmsoft
>>> box = vmsoft.Box.square(8.0)
>>> points = np.random.default_rng(0).uniform(0.0, 8.0, size=(64, 2))
>>> t = vmsoft.Tessellation(points, box)
>>> bool(np.isclose(t.areas.sum(), box.area))
True
>>> model = vmsoft.VoronoiModel(box, p0=3.75)
>>> model.forces(points).shape
(64, 2)
"""

from . import lattice
from ._vmsoft import (
    GRID_BITS,
    HEXAGON_SHAPE_INDEX,
    Box,
    GeometryError,
    Tessellation,
    VoronoiModel,
    __version__,
)

__all__ = [
    "GRID_BITS",
    "HEXAGON_SHAPE_INDEX",
    "Box",
    "GeometryError",
    "Tessellation",
    "VoronoiModel",
    "__version__",
    "lattice",
]
