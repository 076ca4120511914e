"""vmsoft: exact periodic Voronoi tessellations and the Voronoi model of dense tissue.

Everything is implemented in Rust (:mod:`vmsoft._vmsoft`) and releases the GIL
while it computes. Geometry and mechanics:

* :class:`Box`: the rectangular periodic domain ``[0, lx) x [0, ly)`` and its exact
  coordinate grid;
* :class:`Tessellation`: the exact periodic Voronoi tessellation of ``N`` points
  (cell areas ``A_i``, perimeters ``P_i``, neighbours, triangles, polygons);
* :class:`VoronoiModel`: the energy
  ``E = sum_i [ka/2 (A_i - A0_i)**2 + kp/2 (P_i - P0_i)**2]``, ``P0_i = p0_i sqrt(A0_i)``,
  and its analytic forces ``F_i = -dE/dr_i``.

:mod:`vmsoft.lattice` builds lattice configurations (e.g. the hexagonal ground state).

Dynamics, runs and trajectories:

* :class:`Simulation`: overdamped dynamics stepped in place, thermal
  ``dr_i = mu F_i dt + sqrt(2 mu T dt) xi_i`` or active
  ``dr_i = (mu F_i + v0 n_i) dt`` with rotational diffusion ``Dr``, and FIRE
  minimisation;
* :func:`simulate`: run a whole scene (a dict shaped like the TOML scene file,
  TOML text or a path) into an HDF5 trajectory, exactly like ``vmsoft simulate``;
  :func:`resolve_scene` validates a scene and returns its fully resolved TOML,
  :func:`example_scene` returns a commented example;
* :class:`Trajectory`: read a trajectory (frames, image counters, energies,
  the T1 log) as NumPy arrays.

Softness analysis (the paper's Methods, "Calculation of softness"):

* :class:`LinearSVM`: the hinge-loss linear SVM, solved by dual coordinate
  descent (Hsieh et al. 2008), shaped like scikit-learn's ``LinearSVC``;
* :func:`cross_validate` (stratified folds from :func:`stratified_folds`,
  standardised inside each fold) and :func:`select_c` (``C`` by CV accuracy).

The softness study (:mod:`vmsoft.analysis`, like ``vmsoft train``, ``analyze``
and ``isoconf``):

* :func:`train` fits a :class:`Softness` model ``S = w . z + b`` to a balanced
  set of rearranging / non-rearranging (cell, frame) samples of trajectories
  (:func:`build_training_set` returns the set);
* :func:`analyze` measures ``<P_R>``, ``P(S)``, ``P_R(S)``, the information
  ``I_X``, correlations, relaxation times, the Arrhenius decomposition and
  ``I_iso`` into a :class:`Report` (:func:`load_report`);
* :func:`isoconf` runs isoconfigurational ensembles (:func:`load_isoconf`);
* building blocks on arrays: :func:`hop_indicator`, :func:`t1_participation`,
  :func:`binned_rate`, :func:`information`, :func:`isoconf_information`,
  :func:`bootstrap_correlation`, :func:`arrhenius`, :func:`self_overlap`, ...
  A model applied to features of another layout raises
  :class:`FeatureMismatchError` (a ``ValueError``).

Geometry failures (bad box, non-finite or coinciding points) raise
:class:`GeometryError`, a subclass of ``ValueError``; bad parameters, array
shapes and scene keys raise ``ValueError`` (naming the key); an existing run
output ``FileExistsError``; unreadable files ``OSError``; a blown-up run
``RuntimeError``.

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
>>> summary = vmsoft.simulate(  # doctest: +SKIP
...     vmsoft.example_scene("thermal"), "run.h5",
...     system={"n": 256}, run={"steps": 1000}, output={"every": 10},
... )
>>> vmsoft.Trajectory("run.h5").frames.shape  # doctest: +SKIP
(101, 256, 2)
"""

from . import lattice
from ._vmsoft import (
    FEATURE_NAMES,
    FEATURE_SET,
    GRID_BITS,
    HEXAGON_SHAPE_INDEX,
    Box,
    GeometryError,
    LinearSVM,
    RunSummary,
    Simulation,
    Tessellation,
    Trajectory,
    VoronoiModel,
    __version__,
    cross_validate,
    descriptors,
    example_scene,
    features,
    resolve_scene,
    select_c,
    simulate,
    stratified_folds,
)

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_SET",
    "GRID_BITS",
    "HEXAGON_SHAPE_INDEX",
    "Box",
    "GeometryError",
    "LinearSVM",
    "RunSummary",
    "Simulation",
    "Tessellation",
    "Trajectory",
    "VoronoiModel",
    "__version__",
    "cross_validate",
    "descriptors",
    "example_scene",
    "features",
    "lattice",
    "resolve_scene",
    "select_c",
    "simulate",
    "stratified_folds",
]

from . import analysis

# The study API: every public name of vmsoft.analysis, re-exported.
from .analysis import *  # noqa: F403
from .analysis import __all__ as _analysis_all

__all__ += ["analysis", *_analysis_all]
