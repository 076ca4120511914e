"""The softness study of Voronoi-model runs (the paper's Secs. II-IV and Appendix;
``docs/physics.md`` sec. 4-8), from trajectories to a model, a report and
isoconfigurational ensembles, plus the building blocks on plain arrays.

The whole study, like the CLI's ``vmsoft train``, ``vmsoft analyze`` and
``vmsoft isoconf`` (same defaults, same files, same numbers):

* :func:`train` draws a balanced training set of rearranging and
  non-rearranging (cell, frame) samples from runs, computes their 34
  structure features, chooses ``C`` by cross-validation and fits the
  :class:`~vmsoft.Softness` model ``S = w . z + b``; :func:`build_training_set`
  returns the set itself;
* :func:`analyze` measures everything of the paper's analysis (``<P_R>``,
  ``P(S)``, ``P_R(S)``, the information ``I_X`` of softness and of the other
  structure quantities, correlations, relaxation functions, the Arrhenius
  decomposition, ``I_iso``) into a :class:`Report`; :func:`load_report` reads
  the JSON file back;
* :func:`isoconf` runs an isoconfigurational ensemble (:class:`Isoconf`);
  :func:`load_isoconf` reads one.

Building blocks, on NumPy arrays: :func:`hop_indicator`, :func:`t1_participation`,
:func:`binary_entropy`, :func:`binned_rate`, :func:`histogram`, :func:`information`,
:func:`information_of_rates`, :func:`isoconf_information`, :func:`percentile_ranks`,
:func:`rate_by_percentile`, :func:`pearson`, :func:`spearman`,
:func:`bootstrap_correlation`, :func:`weighted_linear_fit`, :func:`arrhenius`,
:func:`self_overlap`, :func:`self_intermediate_scattering`,
:func:`mean_squared_displacement`, :func:`relaxation_functions` (all three, and their
cage-relative forms, in one pass), :func:`log_spaced_lags`, :func:`relaxation_time`.

Structured results (:class:`Report`, :class:`BinnedRate`, :class:`Information`,
...) are read-only :class:`Record` objects: fields are attributes, numeric lists
are read-only NumPy arrays (``null`` entries become ``NaN`` in float arrays),
lists of ``[name, value]`` pairs are read-only dicts, and ``to_dict()`` /
``json`` give the raw data. Every computation runs in Rust with the GIL released.
Entropies are in bits; time windows are half-open, ``[t + a, t + b)``, in
steps after a frame: the flips of steps ``s_f + a/dt ... s_f + b/dt - 1``,
which the T1 log stamps ``(s + 1) dt``, so ``(t + a, t + b]`` in logged times.
"""

from __future__ import annotations

import copy
import json as _json
import math
import os
import types
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Union

import numpy as np
import numpy.typing as npt

from . import _vmsoft
from ._vmsoft import FeatureMismatchError, Softness

PathLike = Union[str, "os.PathLike[str]"]

# The densest log spacing of lags the library makes.
_MAX_LAGS_PER_DECADE: int = _vmsoft.MAX_LAGS_PER_DECADE

__all__ = [
    "ArrheniusBin",
    "ArrheniusFit",
    "BinnedRate",
    "Correlation",
    "Correlator",
    "FeatureMismatchError",
    "Histogram",
    "Information",
    "Isoconf",
    "IsoconfInformation",
    "LinearFit",
    "Record",
    "Report",
    "Softness",
    "T1Participation",
    "TrainingSet",
    "analyze",
    "arrhenius",
    "binary_entropy",
    "binned_rate",
    "bootstrap_correlation",
    "build_training_set",
    "histogram",
    "hop_indicator",
    "information",
    "information_of_rates",
    "isoconf",
    "isoconf_information",
    "load_isoconf",
    "load_report",
    "log_spaced_lags",
    "mean_squared_displacement",
    "pearson",
    "percentile_ranks",
    "rate_by_percentile",
    "relaxation_functions",
    "relaxation_time",
    "self_intermediate_scattering",
    "self_overlap",
    "spearman",
    "t1_participation",
    "train",
    "weighted_linear_fit",
]

REPORT_FORMAT = "vmsoft-analysis-report"

# ---------------------------------------------------------------------------
# Records: read-only views of the serde results
# ---------------------------------------------------------------------------

_RECORD_TYPES: list[type[Record]] = []


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _convert(value: Any) -> Any:
    """The Python view of one JSON value (see :class:`Record`)."""
    if isinstance(value, Mapping):
        return _record_of(value)
    if not isinstance(value, list):
        return value
    if not value:
        return ()
    if all(isinstance(v, bool) for v in value):
        return _readonly(np.array(value, dtype=bool))
    if all(_is_number(v) or v is None for v in value):
        if all(isinstance(v, int) for v in value):
            return _readonly(np.array(value, dtype=np.int64))
        return _readonly(np.array([np.nan if v is None else v for v in value], dtype=np.float64))
    if all(isinstance(v, str) for v in value):
        return tuple(value)
    if all(isinstance(v, list) and len(v) == 2 and isinstance(v[0], str) for v in value):
        # serde's Vec<(String, T)>: a read-only mapping name -> value.
        return types.MappingProxyType(
            {name: (np.nan if v is None else _convert(v)) for name, v in value}
        )
    items = [_convert(v) for v in value]
    if all(isinstance(v, np.ndarray) for v in items) and len({v.shape for v in items}) == 1:
        return _readonly(np.stack(items))
    return tuple(items)


def _record_of(raw: Mapping[str, Any]) -> Record:
    """A :class:`Record` of the most specific registered type whose fields
    all appear in ``raw`` (a plain :class:`Record` if none)."""
    keys = set(raw)
    best: type[Record] = Record
    for cls in _RECORD_TYPES:
        if cls._fields_required <= keys and len(cls._fields_required) > len(best._fields_required):
            best = cls
    return best(raw)


class Record:
    """A read-only result record: the fields of a JSON object as attributes.

    Numeric lists are read-only NumPy arrays (int64 for integers, float64
    otherwise, with ``null`` as ``NaN``; bool arrays for booleans), lists of
    objects are tuples of records, lists of ``[name, value]`` pairs read-only
    dicts, ``null`` scalars ``None``. ``record["name"]`` works as well as
    ``record.name``.

    Parameters
    ----------
    raw : Mapping
        The JSON object (as parsed by :func:`json.loads`).
    """

    __slots__ = ("_data", "_raw")
    _fields_required: ClassVar[frozenset[str]] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls._fields_required:
            _RECORD_TYPES.append(cls)

    def __init__(self, raw: Mapping[str, Any]) -> None:
        if not isinstance(raw, Mapping):
            raise TypeError(f"{type(self).__name__} needs a mapping, got {type(raw).__name__}")
        object.__setattr__(self, "_raw", dict(raw))
        object.__setattr__(self, "_data", {k: _convert(v) for k, v in raw.items()})

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._data[name]
        except KeyError:
            raise AttributeError(
                f"{type(self).__name__} has no field {name!r} (fields: {', '.join(self._data)})"
            ) from None

    def __getitem__(self, name: str) -> Any:
        return self._data[name]

    def __contains__(self, name: object) -> bool:
        return name in self._data

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(self._data))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Record):
            return NotImplemented
        return self._raw == other._raw

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self._raw,))

    @property
    def fields(self) -> tuple[str, ...]:
        """The field names, in file order."""
        return tuple(self._data)

    def to_dict(self) -> dict[str, Any]:
        """A deep copy of the raw JSON object (lists, dicts, ``None``)."""
        return copy.deepcopy(self._raw)

    @property
    def json(self) -> str:
        """The record as JSON text."""
        return _json.dumps(self._raw, indent=2)

    def __repr__(self) -> str:
        parts = []
        for k, v in self._data.items():
            if isinstance(v, np.ndarray):
                text = f"<{v.dtype} array {v.shape}>" if v.size > 6 else repr(v.tolist())
            elif isinstance(v, Record):
                text = f"{type(v).__name__}(...)"
            elif isinstance(v, tuple) and len(v) > 3:
                text = f"<{len(v)} items>"
            elif isinstance(v, str) and len(v) > 40:
                text = repr(v[:37] + "...")
            else:
                text = repr(v)
            parts.append(f"{k}={text}")
        return f"{type(self).__name__}({', '.join(parts)})"


class BinnedRate(Record):
    """``P_R(X)`` per bin of a scalar ``X`` (paper Sec. III B).

    Fields: ``edges`` (bins + 1,), ``centres``, ``counts`` (cells ``n_b``),
    ``events`` (rearranging cells ``k_b``), ``rate = k_b / n_b`` (``NaN`` for
    an empty bin), ``error`` (binomial ``sqrt(p (1 - p) / n)``, the Wilson
    bound where ``k_b`` is 0 or ``n_b``), ``lower`` / ``upper`` (Wilson 68 %
    interval), ``out_of_range`` (values outside the bins).
    """

    __slots__ = ()
    _fields_required = frozenset(
        ["edges", "centres", "counts", "events", "rate", "error", "lower", "upper"]
    )


class Histogram(Record):
    """A normalised histogram such as ``P(S)``.

    Fields: ``edges``, ``centres``, ``counts``, ``density = c_b / (N w_b)``,
    ``error = sqrt(c_b) / (N w_b)``, ``total`` (``N``, the samples inside the
    bins), ``out_of_range``.
    """

    __slots__ = ()
    _fields_required = frozenset(["edges", "centres", "counts", "density", "error", "total"])


class Information(Record):
    """Information about rearrangements from a scalar ``X`` (paper Sec. III B).

    Fields: ``mean_rate`` (``<P_R>``), ``h_max = H(<P_R>)``, ``information``
    (``I_X = (1/N) sum_i [H_max - H(P_R(X_i))]``, bits per cell),
    ``information_fraction`` (``I_X / H_max`` or ``None``), ``n`` (cells
    counted), ``excluded`` (cells outside the bins).
    """

    __slots__ = ()
    _fields_required = frozenset(["mean_rate", "h_max", "information", "n", "excluded"])


class IsoconfInformation(Record):
    """Isoconfigurational information ``I_iso`` with finite-``M`` estimates.

    Fields: ``replicas``, ``n_cells``, ``prior``, ``mean_rate``, ``h_max``,
    ``plug_in`` (the paper's estimate, biased high), ``miller_madow``,
    ``bayesian``, ``beta_empirical_bayes``, ``beta_prior_alpha``,
    ``beta_prior_beta``, ``nonparametric_empirical_bayes``,
    ``nonparametric_iterations``, ``nonparametric_converged``, ``recommended``
    (the name of the recommended estimate), ``recommended_information``,
    ``plug_in_bias_estimate``.
    """

    __slots__ = ()
    _fields_required = frozenset(
        ["replicas", "n_cells", "prior", "plug_in", "miller_madow", "recommended_information"]
    )


class Correlation(Record):
    """A correlation coefficient with its bootstrap error.

    Fields: ``kind`` (``"pearson"`` or ``"spearman"``), ``value`` (``None``
    when undefined), ``bootstrap_error``, ``resamples``, ``valid_resamples``.
    """

    __slots__ = ()
    _fields_required = frozenset(["kind", "value", "bootstrap_error", "resamples"])


class LinearFit(Record):
    """A (weighted) least-squares line ``y = intercept + slope x``.

    Fields: ``slope``, ``intercept``, ``slope_error``, ``intercept_error``,
    ``covariance``, ``chi_squared``, ``degrees_of_freedom``, ``points``,
    ``weighted``.
    """

    __slots__ = ()
    _fields_required = frozenset(
        ["slope", "intercept", "slope_error", "intercept_error", "covariance", "chi_squared"]
    )


class ArrheniusBin(Record):
    """The fit ``ln P_R(S) = Sigma(S) - DeltaE(S) / T`` of one softness bin.

    Fields: ``softness`` (bin centre), ``sigma``, ``sigma_error``,
    ``delta_e``, ``delta_e_error`` (``None`` when not fitted),
    ``temperatures_used``, ``fit`` (:class:`LinearFit` of ``ln P_R`` against
    ``1/T``, or ``None``).
    """

    __slots__ = ()
    _fields_required = frozenset(["softness", "sigma", "delta_e", "temperatures_used"])


class ArrheniusFit(Record):
    """The Arrhenius decomposition over softness bins (paper Sec. III D).

    Fields: ``bins`` (tuple of :class:`ArrheniusBin`), ``onset_temperature``
    (where the lines cross), ``onset_temperature_error``,
    ``onset_temperature_jackknife_error``, ``onset_log_rate``,
    ``onset_spread``, ``lines_used``. Properties :attr:`softness`,
    :attr:`sigma`, :attr:`delta_e` (and their errors) collect the bins into
    arrays.
    """

    __slots__ = ()
    _fields_required = frozenset(["bins", "onset_temperature", "lines_used"])

    def _column(self, name: str) -> np.ndarray:
        values = [getattr(b, name) for b in self.bins]
        return _readonly(np.array([np.nan if v is None else v for v in values], dtype=float))

    @property
    def softness(self) -> np.ndarray:
        """(bins,) float64: softness at the bin centres."""
        return self._column("softness")

    @property
    def sigma(self) -> np.ndarray:
        """(bins,) float64: ``Sigma(S)`` (``NaN`` where not fitted)."""
        return self._column("sigma")

    @property
    def sigma_error(self) -> np.ndarray:
        """(bins,) float64: standard error of ``Sigma(S)``."""
        return self._column("sigma_error")

    @property
    def delta_e(self) -> np.ndarray:
        """(bins,) float64: ``DeltaE(S)`` (``NaN`` where not fitted)."""
        return self._column("delta_e")

    @property
    def delta_e_error(self) -> np.ndarray:
        """(bins,) float64: standard error of ``DeltaE(S)``."""
        return self._column("delta_e_error")


class Correlator(Record):
    """A time correlation function at a set of lags.

    Fields: ``lag_frames``, ``lag_times`` (``lag_frames * frame_interval``),
    ``values`` (averaged over cells and time origins), ``origins`` (time
    origins per lag), ``cage_relative``.
    """

    __slots__ = ()
    _fields_required = frozenset(["lag_frames", "lag_times", "values", "origins"])


class Report(Record):
    """The report of :func:`analyze`: the JSON written by ``vmsoft analyze``,
    field by field in ``docs/report.md`` (schema ``docs/report.schema.json``).

    Top-level fields: ``format``, ``format_version``, ``vmsoft_version``,
    ``settings``, ``model`` (the model's weights, labels and CV scores),
    ``softness_edges``, ``groups`` (one record per state point, i.e. model
    ``family`` and temperature, with ``mean_rate`` ``<P_R>``, ``h_max``,
    ``softness_distribution`` (:class:`Histogram`), ``rate_by_softness``
    (:class:`BinnedRate`), ``quantities`` (the information and percentile
    curves of softness and the other structure quantities),
    ``feature_correlations``, ``relaxation``...), ``arrhenius`` (per family:
    ``family``, ``fit`` (:class:`ArrheniusFit` or ``None``), ``note``),
    ``angell``, ``isoconf``.

    :meth:`group` picks the group of a state point; :meth:`save` writes the
    JSON file.
    """

    __slots__ = ()
    _fields_required = frozenset(["format", "format_version", "groups", "softness_edges"])

    def group(self, temperature: float | None = None, family: str | None = None) -> Record:
        """The group at ``temperature`` (relative tolerance 1e-9) of ``family``;
        either may be left out when it leaves a single group.

        Raises
        ------
        KeyError
            if no group, or more than one, matches.
        """
        found = [
            g
            for g in self.groups
            if (family is None or g.family == family)
            and (
                temperature is None
                or abs(g.effective_temperature - temperature)
                <= 1e-9 * max(abs(g.effective_temperature), abs(temperature))
            )
        ]
        if len(found) != 1:
            points = "; ".join(
                f"{g.family} at T = {g.effective_temperature!r}" for g in self.groups
            )
            raise KeyError(
                f"{len(found)} groups match temperature={temperature!r}, family={family!r} "
                f"(groups: {points})"
            )
        return found[0]

    def save(self, path: PathLike, *, force: bool = False) -> None:
        """Write the report as JSON, atomically.

        Raises
        ------
        FileExistsError
            if ``path`` exists and ``force`` is not set.
        """
        _write_atomically(path, self.json, force)


def _write_atomically(path: PathLike, text: str, force: bool) -> None:
    # As model files are written (through a symbolic link, say): one writer.
    _vmsoft._save_text(os.fspath(path), text, bool(force))


def _raw_of(value: Record | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(value, Record):
        return value._raw
    if isinstance(value, Mapping):
        return dict(value)
    raise TypeError(f"expected a result record or a dict, got {type(value).__name__}")


# ---------------------------------------------------------------------------
# Argument conversion
# ---------------------------------------------------------------------------


def _paths(name: str, runs: PathLike | Iterable[PathLike]) -> list[str]:
    if isinstance(runs, (str, os.PathLike)):
        return [os.fspath(runs)]
    if isinstance(runs, bytes):
        raise TypeError(f"{name} must be a path or a list of paths, got bytes")
    return [os.fspath(r) for r in runs]


def _real(name: str, x: npt.ArrayLike) -> np.ndarray:
    """``x`` as a contiguous float64 array; complex values raise ``TypeError``
    (NumPy would drop their imaginary parts with only a warning)."""
    array = np.asarray(x)
    if array.dtype.kind == "c":
        raise TypeError(f"{name} must be real, got complex values (dtype {array.dtype})")
    # Not ascontiguousarray, which makes a 0-d array 1-d.
    return np.asarray(array, dtype=np.float64, order="C")


def _vector(name: str, x: npt.ArrayLike) -> np.ndarray:
    array = _real(name, x)
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-d, got shape {array.shape}")
    return array


def _ranked(name: str, x: npt.ArrayLike) -> np.ndarray:
    """A vector for rank statistics: ``-0.0`` becomes ``0.0`` (``x + 0.0``), so
    that the two zeros tie as they compare equal (the Rust ranks order them
    by ``total_cmp``)."""
    return _vector(name, x) + 0.0


def _finite(x: np.ndarray, name: str) -> np.ndarray:
    """``x``, refused if a value is NaN or infinite: a rank gives it no place
    (NaN sorted last would count as the largest value)."""
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise ValueError(f"{name} must be finite, got {x[bad[0]]} at index {bad[0]}")
    return x


def _flags(name: str, r: npt.ArrayLike, n: int) -> np.ndarray:
    array = np.asarray(r)
    if array.ndim != 1 or array.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},) (one flag per value), got {array.shape}")
    if array.dtype != bool:
        if array.dtype.kind not in "iuf" or not np.isin(array, (0, 1)).all():
            raise ValueError(f"{name} must hold booleans (or 0 and 1)")
        array = array != 0
    return np.ascontiguousarray(array, dtype=bool)


def _frames(name: str, frames: npt.ArrayLike) -> np.ndarray:
    array = _real(name, frames)
    if array.ndim != 3 or array.shape[2] != 2:
        raise ValueError(f"{name} must have shape (F, N, 2), got {array.shape}")
    return array


def _integers(name: str, values: npt.ArrayLike) -> list[int]:
    """``values`` flattened to Python ints, refused unless each is a whole
    number (``int()`` would truncate 1.9 to 1)."""
    array = np.atleast_1d(np.asarray(values)).ravel()
    if array.dtype.kind == "b" or array.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be integers, got {array.dtype}")
    if array.dtype.kind == "f" and not (np.isfinite(array) & (array == np.round(array))).all():
        bad = array[~(np.isfinite(array) & (array == np.round(array)))][0]
        raise ValueError(f"{name} must be whole numbers, got {bad}")
    return [int(v) for v in array]


def _lags(lags: Sequence[int] | None) -> list[int] | None:
    if lags is None:
        return None
    out = _integers("lags", lags)
    if any(v < 0 for v in out):
        raise ValueError("lags must be non-negative frame counts")
    return out


def _edges(x: np.ndarray, bins: int, edges: npt.ArrayLike | None, binning: str) -> list[float]:
    if edges is not None:
        return [float(e) for e in _real("edges", edges).ravel()]
    return _vmsoft._binning(x, _count("bins", bins, 1), binning)


def _window(name: str, window: Sequence[float]) -> list[float]:
    try:
        values = [float(v) for v in window]
    except (TypeError, ValueError):  # a single number, or not numbers
        values = []
    if len(values) != 2:
        raise ValueError(f"{name} must be a pair of numbers (a, b), got {window!r}")
    return values


# The paper's rules (Sec. II and IV): the defaults of each kind's options.
_T1_DEFAULTS: dict[str, Any] = {
    "positive_window": (4.0, 8.0),
    "quiet_window": 160.0,
    "min_lifetime": 0.0,
}
_HOP_DEFAULTS: dict[str, Any] = {
    "hop_window": 5.0,
    "active_quantile": 0.95,
    "active_threshold": None,
    "inactive_quantile": 0.25,
    "inactive_threshold": None,
    "inactive_duration": 200.0,
    "scale_by_temperature": False,
}


def _label_options(arguments: dict[str, Any]) -> dict[str, Any]:
    """The label-rule keyword arguments of :func:`train` or
    :func:`build_training_set`, picked from its ``locals()`` (both take the
    same ones, under the names of ``_T1_DEFAULTS`` and ``_HOP_DEFAULTS``)."""
    return {key: arguments[key] for key in (*_T1_DEFAULTS, *_HOP_DEFAULTS)}


def _label_rule(labels: str, **options: Any) -> str:
    """The JSON of a ``LabelRule`` (validated by the Rust side).

    ``options`` are the keyword arguments of :func:`train`; those left at
    ``None`` take the paper's values (``_T1_DEFAULTS``, ``_HOP_DEFAULTS``,
    the same as ``LabelRule::paper_t1`` and ``paper_hop`` in Rust, as a test
    checks). An option of the other kind of labels is refused, as
    ``vmsoft train`` refuses it, rather than ignored.
    """
    if labels not in ("t1", "hop"):
        raise ValueError(f"labels must be 't1' or 'hop', got {labels!r}")
    own, other, other_kind = (
        (_T1_DEFAULTS, _HOP_DEFAULTS, "hop")
        if labels == "t1"
        else (_HOP_DEFAULTS, _T1_DEFAULTS, "t1")
    )
    for key in other:
        # Given means not None (so a 0 counts, as on the command line); the
        # one flag is given when true.
        value = options[key]
        given = bool(value) if key == "scale_by_temperature" else value is not None
        if given:
            raise ValueError(f"{key} applies to labels={other_kind!r}, not to labels={labels!r}")
    for name in ("active", "inactive"):
        if options[f"{name}_quantile"] is not None and options[f"{name}_threshold"] is not None:
            raise ValueError(f"give {name}_quantile or {name}_threshold, not both")
    o = {key: default if options[key] is None else options[key] for key, default in own.items()}
    if labels == "t1":
        rule: dict[str, Any] = {
            "kind": "t1",
            "positive_window": _window("positive_window", o["positive_window"]),
            "quiet_window": float(o["quiet_window"]),
            "min_lifetime": float(o["min_lifetime"]),
        }
    else:

        def threshold(name: str) -> dict[str, Any]:
            value = o[f"{name}_threshold"]
            if value is None:
                return {"kind": "quantile", "value": float(o[f"{name}_quantile"])}
            return {"kind": "value", "value": float(value)}

        rule = {
            "kind": "hop",
            "window": float(o["hop_window"]),
            "active": threshold("active"),
            "inactive": threshold("inactive"),
            "inactive_duration": float(o["inactive_duration"]),
            "scale_by_temperature": bool(o["scale_by_temperature"]),
        }
    for key, v in rule.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"labels: {key} must be finite, got {v}")
    return _json.dumps(rule)


def _count(name: str, value: int, minimum: int, maximum: int | None = None) -> int:
    rule = f">= {minimum}" if maximum is None else f"between {minimum} and {maximum}"
    try:
        whole = not isinstance(value, bool) and int(value) == value
    except (TypeError, ValueError, OverflowError):  # None, a string, nan, inf
        whole = False
    if not whole or value < minimum or (maximum is not None and value > maximum):
        raise ValueError(f"{name} must be an integer {rule}, got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrainingSet:
    """A balanced training set of (run, frame, cell) samples.

    Attributes
    ----------
    X : (n, 34) numpy.ndarray of float64
        Raw (not standardised) structure features, in ``feature_names`` order.
    y : (n,) numpy.ndarray of int64
        ``+1`` rearranging, ``-1`` non-rearranging (the sign of the softness
        ``S`` the model aims for; any scikit-learn classifier accepts it).
    samples : (n, 3) numpy.ndarray of int64
        Columns (run, frame, cell): the index of the run in ``runs``, the
        frame of that trajectory, the cell. Sorted by run, frame, cell.
    feature_names : tuple of str
    positives_available, negatives_available : int
        Rearranging and non-rearranging (cell, frame) pairs in all runs.
    labels : dict
        The label rule, as stored in model files.
    runs : tuple of str
        The trajectories.
    """

    X: np.ndarray
    y: np.ndarray
    samples: np.ndarray
    feature_names: tuple[str, ...]
    positives_available: int
    negatives_available: int
    labels: dict[str, Any]
    runs: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.y.shape[0])


def train(
    runs: PathLike | Iterable[PathLike],
    output: PathLike | None = None,
    *,
    labels: str = "t1",
    per_class: int = 4000,
    C: float | str = "auto",
    folds: int = 10,
    seed: int = 0,
    positive_window: Sequence[float] | None = None,
    quiet_window: float | None = None,
    min_lifetime: float | None = None,
    hop_window: float | None = None,
    active_quantile: float | None = None,
    active_threshold: float | None = None,
    inactive_quantile: float | None = None,
    inactive_threshold: float | None = None,
    inactive_duration: float | None = None,
    scale_by_temperature: bool = False,
    force: bool = False,
) -> Softness:
    """Train a softness model on trajectories, like ``vmsoft train``.

    1. Every (cell, frame) of every run is labelled. ``labels="t1"`` (paper
       Sec. II): rearranging when the cell takes part in a T1 during
       ``[t + a, t + b)``, ``(a, b) = positive_window``; non-rearranging when
       it takes part in none during ``[t - q/2, t + q/2)``, ``q = quiet_window``.
       ``labels="hop"`` (Sec. IV, fluid regime): active when the hop indicator
       ``P_h(i; t)`` exceeds the ``active_quantile`` of the run's values (or
       ``active_threshold``), inactive when it stays below the
       ``inactive_quantile`` (or ``inactive_threshold``) for
       ``inactive_duration`` centred on ``t``.
    2. ``per_class`` samples of each class are drawn uniformly with ``seed``.
    3. Their 34 structure features are computed (Appendix).
    4. ``C`` is chosen by ``folds``-fold stratified cross-validation over the
       half-decade grid ``1e-3 ... 10`` (9 values; ``C="auto"``) or taken as
       given: the smallest ``C`` whose mean accuracy is within one standard
       error of the best (``model.c_selection["best_c"]``, the best itself;
       accuracy is flat over decades of ``C`` here, and the smallest such
       ``C`` is the most regularised). :func:`select_c` returns the best mean
       accuracy alone, on a grid up to ``1e2``. The linear SVM is then fitted
       on the whole set standardised by its mean and population deviation,
       giving ``S = w . z + b``.

    Parameters
    ----------
    runs : path or list of paths
        Trajectories recording positions and the T1 log.
    output : path, optional
        Write the model file (JSON) here, atomically.
    labels : {"t1", "hop"}, default "t1"
    per_class : int, default 4000
    C : float or "auto", default "auto"
    folds : int, default 10
    seed : int, default 0
        Seed of the sampling, the folds and the solver order.
    positive_window : (float, float), default (4.0, 8.0)
    quiet_window : float, default 160.0
    min_lifetime : float, default 0.0
        Drop T1 flip-backs shorter than this first (0 keeps every flip).
        These three apply to ``labels="t1"`` only, the rest to
        ``labels="hop"`` only: an option of the other kind raises
        ``ValueError`` rather than being ignored.
    hop_window : float, default 5.0
        Half-width ``w`` of the ``P_h`` windows.
    active_quantile, active_threshold, inactive_quantile, inactive_threshold : float
        Hop thresholds: a quantile (defaults 0.95 and 0.25) or a value, not
        both.
    inactive_duration : float, default 200.0
    scale_by_temperature : bool, default False
        Read threshold values in units of ``T`` (``P_h / T``).
    force : bool, default False
        Overwrite an existing ``output``.

    Returns
    -------
    Softness

    Raises
    ------
    FileNotFoundError
        for a missing trajectory.
    FileExistsError
        if ``output`` exists and ``force`` is not set (checked first).
    ValueError
        for a trajectory without positions or T1 log, bad windows or options,
        and too few samples of a class (the message gives the counts found).

    Notes
    -----
    The GIL is released for the whole call and results do not depend on the
    number of threads. Ctrl-C stops the feature computation at its next
    frame and raises ``KeyboardInterrupt`` (nothing is written).

    Examples
    --------
    >>> model = vmsoft.train(["run1.h5", "run2.h5"], "model.json")  # doctest: +SKIP
    >>> model.cross_validation["accuracy"]  # doctest: +SKIP
    0.83
    """
    rule = _label_rule(labels, **_label_options(locals()))
    if isinstance(C, str):
        if C != "auto":
            raise ValueError(f"C must be 'auto' or a number > 0, got {C!r}")
        c = None
    else:
        c = float(C)
        if not (c > 0 and math.isfinite(c)):
            raise ValueError(f"C must be 'auto' or a number > 0, got {C!r}")
    return _vmsoft._train(
        _paths("runs", runs),
        rule,
        _count("per_class", per_class, 1),
        c,
        _count("folds", folds, 2),
        _count("seed", seed, 0),
        None if output is None else os.fspath(output),
        bool(force),
    )


def build_training_set(
    runs: PathLike | Iterable[PathLike],
    *,
    labels: str = "t1",
    per_class: int = 4000,
    seed: int = 0,
    positive_window: Sequence[float] | None = None,
    quiet_window: float | None = None,
    min_lifetime: float | None = None,
    hop_window: float | None = None,
    active_quantile: float | None = None,
    active_threshold: float | None = None,
    inactive_quantile: float | None = None,
    inactive_threshold: float | None = None,
    inactive_duration: float | None = None,
    scale_by_temperature: bool = False,
) -> TrainingSet:
    """The balanced training set :func:`train` fits (steps 1-3 there), with
    its raw features.

    With the same ``runs``, label options, ``per_class`` and ``seed`` it holds
    exactly the samples :func:`train` uses, so ``X`` standardised by its mean
    and population deviation and fitted by ``vmsoft.LinearSVM(C=model.C,
    random_state=seed, max_iter=200_000)`` reproduces ``model`` (the final
    fit is solved to the tolerance; the default ``max_iter=1000`` can stop
    short of it, which ``converged_`` then shows).

    Parameters
    ----------
    runs : path or list of paths
    labels, per_class, seed, positive_window, quiet_window, min_lifetime, \
hop_window, active_quantile, active_threshold, inactive_quantile, \
inactive_threshold, inactive_duration, scale_by_temperature
        As for :func:`train`.

    Returns
    -------
    TrainingSet

    Raises
    ------
    FileNotFoundError, ValueError
        As for :func:`train`.
    """
    rule = _label_rule(labels, **_label_options(locals()))
    paths = _paths("runs", runs)
    d = _vmsoft._build_training_set(
        paths, rule, _count("per_class", per_class, 1), _count("seed", seed, 0)
    )
    return TrainingSet(
        X=_readonly(d["X"]),
        y=_readonly(d["y"]),
        samples=_readonly(d["samples"]),
        feature_names=tuple(d["feature_names"]),
        positives_available=int(d["positives_available"]),
        negatives_available=int(d["negatives_available"]),
        labels=d["labels"],
        runs=tuple(paths),
    )


# ---------------------------------------------------------------------------
# Analysis report
# ---------------------------------------------------------------------------


def analyze(
    runs: PathLike | Iterable[PathLike],
    model: Softness | PathLike,
    output: PathLike | None = None,
    *,
    iso: PathLike | Iterable[PathLike] | None = None,
    window: Sequence[float] = (0.0, 4.0),
    bins: int = 24,
    information_bins: int = 50,
    percentile_bins: int = 20,
    min_lifetime: float = 0.0,
    stride: int = 1,
    bootstrap: int = 200,
    seed: int = 0,
    overlap_cutoff: float = 0.5,
    wave_number: float = 2 * math.pi,
    lags_per_decade: int = 10,
    isoconf_prior: float = 0.5,
    hop_window: float = 5.0,
    hop_bins: int = 40,
    max_memory: float | None = None,
    force: bool = False,
) -> Report:
    """Everything the paper measures, like ``vmsoft analyze``.

    Runs are grouped into state points: model family (dynamics kind and
    cell parameters) and temperature (``T``, or ``T_eff`` for active runs).
    Every ``stride``-th frame whose window ``[t + a, t + b)``,
    ``(a, b) = window``, lies in the span the T1 log covers is a time origin;
    every cell at every origin is one sample with its softness ``S``, the
    other structure quantities and whether it takes part in a T1 of the
    steps after the frame within the window. Per group:
    ``<P_R>``, ``H_max = H(<P_R>)``, ``P(S)``, ``P(S|R)``, ``P_R(S)`` on
    ``bins`` equal-width softness bins common to all groups,
    ``I_X = (1/N) sum_i [H_max - H(P_R(X_i))]`` on ``information_bins`` equal-count bins
    of each quantity (softness, ``p``, ``p_hn``, mean neighbour ``p``,
    ``1/l_min``), ``P_R`` against percentile rank, Pearson correlations of
    every feature with ``S``, ``Q(t)``, ``F_s(k, t)`` and the MSD (also
    cage-relative) with ``tau_alpha``, and ``1 / P_R(<S>)``. Across the
    temperatures of each model family: the Arrhenius decomposition and the
    Angell data. With ensembles ``iso``:
    ``I_iso`` with its finite-``M`` estimates and the ratios of Table 1.

    Parameters
    ----------
    runs : path or list of paths
        Trajectories recording positions and the T1 log.
    model : Softness or path
        The model, or its JSON file.
    output : path, optional
        Write the report (JSON) here, atomically.
    iso : path or list of paths, optional
        Isoconfigurational ensembles (:func:`isoconf`).
    window : (float, float), default (0.0, 4.0)
        The ``P_R`` window ``[t + a, t + b)``.
    bins : int, default 24
        Softness bins of ``P(S)``, ``P_R(S)`` and the Arrhenius fits.
    information_bins : int, default 50
        Equal-count bins of each quantity for ``I_X``.
    percentile_bins : int, default 20
    min_lifetime : float, default 0.0
        Drop T1 flip-backs shorter than this.
    stride : int, default 1
        Use every ``stride``-th frame as a time origin, of the samples and
        of the relaxation functions.
    bootstrap : int, default 200
        Bootstrap resamples of the isoconfigurational correlations.
    seed : int, default 0
        Seed of the bootstrap.
    overlap_cutoff : float, default 0.5
        Cut-off ``a`` of ``Q(t)``, in units of ``sqrt(<A>)``.
    wave_number : float, default 2 pi
        ``k`` of ``F_s(k, t)``, in units of ``1 / sqrt(<A>)``.
    lags_per_decade : int, default 10
    isoconf_prior : float, default 0.5
        ``a`` of the ``Beta(a, a)`` prior of the Bayesian ``I_iso``.
    hop_window : float, default 5.0
        Half-width ``w`` of the hop indicator behind ``hop_distribution``.
    hop_bins : int, default 40
        Bins of ``log10(P_h / T)``.
    max_memory : float, optional
        The most memory the analysis may take, in GiB; by default what the
        machine and the process's control group (a batch job's limit) have
        available. An analysis that would need more (all samples are held
        until the end) is refused before it starts, naming the ``stride``
        that would fit.
    force : bool, default False
        Overwrite an existing ``output``.

    Returns
    -------
    Report

    Raises
    ------
    FileNotFoundError
        for a missing trajectory, model or ensemble file.
    FileExistsError
        if ``output`` exists and ``force`` is not set (checked first).
    FeatureMismatchError
        (a ``ValueError``) if the model was trained on another feature layout.
    ValueError
        for a trajectory without positions or T1 log, an empty window, a
        window longer than every run (no time origin), and an analysis that
        would need more memory than ``max_memory`` (or than is available).

    Notes
    -----
    The GIL is released for the whole call; Ctrl-C stops it at the next
    frame with ``KeyboardInterrupt`` (nothing is written). Results do not
    depend on the number of threads.

    Examples
    --------
    >>> report = vmsoft.analyze("run.h5", "model.json", iso="iso.h5")  # doctest: +SKIP
    >>> g = report.group()  # doctest: +SKIP
    >>> g.mean_rate, g.quantities[0].information.information  # doctest: +SKIP
    (0.33, 0.078)
    """
    # A model read from a file is an input the output must not replace.
    model_file = None if isinstance(model, Softness) else os.fspath(model)
    if not isinstance(model, Softness):
        model = Softness.load(model)
    options = {
        "window": _window("window", window),
        "bins": _count("bins", bins, 2),
        "information_bins": _count("information_bins", information_bins, 2),
        "percentile_bins": _count("percentile_bins", percentile_bins, 2),
        "min_lifetime": float(min_lifetime),
        "stride": _count("stride", stride, 1),
        "bootstrap": _count("bootstrap", bootstrap, 0),
        "seed": _count("seed", seed, 0),
        "overlap_cutoff": float(overlap_cutoff),
        "wave_number": float(wave_number),
        "lags_per_decade": _count("lags_per_decade", lags_per_decade, 1, _MAX_LAGS_PER_DECADE),
        "isoconf_prior": float(isoconf_prior),
        "hop_window": float(hop_window),
        "hop_bins": _count("hop_bins", hop_bins, 2),
    }
    # JSON has no NaN or infinity: name the option rather than the parser.
    for key, value in options.items():
        values = value if isinstance(value, list) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise ValueError(f"{key} must be finite, got {value!r}")
    budget = None
    if max_memory is not None:
        gib = float(max_memory)
        if not (math.isfinite(gib) and gib > 0):
            raise ValueError(f"max_memory must be a positive number of GiB, got {max_memory!r}")
        budget = min(int(gib * 2**30), 2**64 - 1)
    text = _vmsoft._analyze(
        _paths("runs", runs),
        model,
        model_file,
        [] if iso is None else _paths("iso", iso),
        _json.dumps(options),
        budget,
        None if output is None else os.fspath(output),
        bool(force),
    )
    return Report(_json.loads(text))


def load_report(path: PathLike) -> Report:
    """Read a report written by :func:`analyze` or ``vmsoft analyze``.

    Parameters
    ----------
    path : path

    Returns
    -------
    Report

    Raises
    ------
    OSError
        if the file cannot be read.
    ValueError
        if it is not a vmsoft analysis report.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a report (not UTF-8 text)") from None
    try:
        raw = _json.loads(text)
    except ValueError as e:
        raise ValueError(f"{path}: not JSON: {e}") from None
    if not isinstance(raw, dict) or raw.get("format") != REPORT_FORMAT:
        found = raw.get("format") if isinstance(raw, dict) else None
        raise ValueError(f"{path}: format is {found!r}, expected {REPORT_FORMAT!r}")
    return Report(raw)


# ---------------------------------------------------------------------------
# Isoconfigurational ensembles
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Isoconf:
    """An isoconfigurational ensemble (complete or partial).

    From each chosen frame of a source run, ``replicas`` runs start from
    exactly that configuration with independent noise and run for ``window``;
    ``rearranged[f, i]`` counts those in which cell ``i`` took part in a T1.

    Attributes
    ----------
    path : str
        The ensemble file.
    source : str
        The source trajectory.
    scene : str
        Its resolved scene (TOML).
    n : int
    box : (float, float)
    dt : float
        Time step of the replicas.
    effective_temperature : float
    window : float
    replicas : int
        ``M``.
    seed : int
    frames_planned : (P,) numpy.ndarray of int64
        The source frames asked for.
    frames : (F,) numpy.ndarray of int64
        Source frames done so far.
    times : (F,) numpy.ndarray of float64
        Their times in the source run.
    positions : (F, N, 2) numpy.ndarray of float64
        Their (wrapped) positions.
    rearranged : (F, N) numpy.ndarray of int64
        Replica counts.
    events : (F,) numpy.ndarray of int64
        T1 events summed over the replicas.
    """

    path: str
    source: str
    scene: str
    n: int
    box: tuple[float, float]
    dt: float
    effective_temperature: float
    window: float
    replicas: int
    seed: int
    frames_planned: np.ndarray
    frames: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    rearranged: np.ndarray
    events: np.ndarray

    @property
    def propensity(self) -> np.ndarray:
        """(F, N) float64: ``P_R^iso = rearranged / replicas``."""
        return self.rearranged / self.replicas

    @property
    def complete(self) -> bool:
        """Whether every planned frame is done."""
        return bool(np.array_equal(self.frames, self.frames_planned))

    def information(self, prior: float = 0.5) -> IsoconfInformation:
        """:func:`isoconf_information` of all (frame, cell) counts."""
        return isoconf_information(self.rearranged.ravel(), self.replicas, prior)


def _isoconf_of(path: str, d: dict[str, Any]) -> Isoconf:
    arrays = ("frames_planned", "frames", "times", "positions", "rearranged", "events")
    return Isoconf(
        path=path,
        source=d["source"],
        scene=d["scene"],
        n=int(d["n"]),
        box=tuple(d["box"]),
        dt=float(d["dt"]),
        effective_temperature=float(d["effective_temperature"]),
        window=float(d["window"]),
        replicas=int(d["replicas"]),
        seed=int(d["seed"]),
        **{k: _readonly(d[k]) for k in arrays},
    )


def isoconf(
    run: PathLike,
    output: PathLike,
    *,
    frames: int | Sequence[int],
    replicas: int = 100,
    window: float = 4.0,
    seed: int = 0,
    min_lifetime: float = 0.0,
    resume: bool = False,
    force: bool = False,
) -> Isoconf:
    """Run an isoconfigurational ensemble, like ``vmsoft isoconf`` (paper
    Sec. III B; Widmer-Cooper & Harrowell 2004).

    From each frame of ``frames``, ``replicas`` runs start from exactly that
    configuration with the run's dynamics and independent noise (seeded from
    ``seed``, the frame and the replica; independent polarisations for active
    runs) and run for ``window``; the file records, per cell, in how many
    replicas it took part in a T1 (after dropping flip-backs shorter than
    ``min_lifetime``). The propensity is ``P_R^iso(i) = k_i / M``. The file is
    rewritten atomically after every finished frame. Ctrl-C stops after the
    current frame (``KeyboardInterrupt``); ``resume=True`` continues. The
    result depends only on the inputs and the seed, not on the thread count.

    Parameters
    ----------
    run : path
        The source trajectory.
    output : path
        The ensemble file (HDF5).
    frames : int or sequence of int
        Source frames (negative counts from the end).
    replicas : int, default 100
    window : float, default 4.0
    seed : int, default 0
    min_lifetime : float, default 0.0
    resume : bool, default False
        Continue ``output`` (same source, scene, frames, replicas, window, seed).
    force : bool, default False
        Overwrite ``output``.

    Returns
    -------
    Isoconf

    Raises
    ------
    FileExistsError
        if ``output`` exists and neither ``resume`` nor ``force`` is set.
    ValueError
        for a missing frame, zero replicas, a bad window, or a resume with
        other settings.
    KeyboardInterrupt
        on Ctrl-C, after the frame in progress is written.
    """
    if resume and force:
        raise ValueError("force=True and resume=True exclude each other")
    frame_list = _integers("frames", frames)
    out = os.fspath(output)
    d = _vmsoft._isoconf(
        os.fspath(run),
        out,
        frame_list,
        _count("replicas", replicas, 1),
        float(window),
        _count("seed", seed, 0),
        float(min_lifetime),
        bool(resume),
        bool(force),
    )
    return _isoconf_of(out, d)


def load_isoconf(path: PathLike) -> Isoconf:
    """Read an isoconfigurational ensemble file.

    Raises
    ------
    FileNotFoundError
        if ``path`` does not exist.
    OSError, ValueError
        if it is not a readable vmsoft ensemble file.
    """
    path = os.fspath(path)
    return _isoconf_of(path, _vmsoft._read_isoconf(path))


# ---------------------------------------------------------------------------
# Rearrangements
# ---------------------------------------------------------------------------


def hop_indicator(
    unwrapped: npt.ArrayLike, times: npt.ArrayLike, window: float = 5.0
) -> tuple[np.ndarray, np.ndarray]:
    """The hop indicator (Candelier, Dauchot & Biroli 2009; paper Sec. IV)

    ``P_h(i; t) = sqrt(<(r_i - <r_i>_B)^2>_A <(r_i - <r_i>_A)^2>_B)``,

    ``A = [t - w, t]``, ``B = [t, t + w]`` (closed: the frame at ``t`` is in
    both), averages over the frames in each window.

    Parameters
    ----------
    unwrapped : (F, N, 2) array_like of float
        Unwrapped positions (e.g. ``Trajectory.unwrapped(f)`` stacked).
    times : (F,) array_like of float
        Strictly increasing frame times.
    window : float, default 5.0
        ``w``.

    Returns
    -------
    frames : (K,) numpy.ndarray of int64
        The frames where both windows lie inside the recorded span.
    values : (K, N) numpy.ndarray of float64
        ``P_h`` at those frames.

    Raises
    ------
    ValueError
        for mismatched lengths, non-increasing times, ``w <= 0``, or a run
        shorter than ``2 w``.
    """
    return _vmsoft._hop_indicator(
        _frames("unwrapped", unwrapped), _vector("times", times), float(window)
    )


@dataclass(frozen=True, eq=False)
class T1Participation:
    """Per-cell T1 participation times (compressed rows).

    The times of cell ``i`` are ``times[start[i]:start[i + 1]]``, sorted; each
    event counts for its four cells (the two losing their shared edge, the
    two gaining one; a cell listed twice counts once).

    Attributes
    ----------
    n_cells : int
    start : (N + 1,) numpy.ndarray of int64
    times : (P,) numpy.ndarray of float64
    kept : (E,) numpy.ndarray of bool
        Which events of the log survived the flip-back filter.
    flip_backs : int
        Flip-back pairs removed (each removes two events).
    """

    n_cells: int
    start: np.ndarray
    times: np.ndarray
    kept: np.ndarray
    flip_backs: int

    def __len__(self) -> int:
        return self.n_cells

    def times_of(self, i: int) -> np.ndarray:
        """The sorted event times of cell ``i`` (negative ``i`` counts from the end).

        Raises
        ------
        IndexError
            for a cell index out of range.
        """
        n = self.n_cells
        if isinstance(i, bool) or int(i) != i:
            raise TypeError(f"cell index must be an integer, got {i!r}")
        cell = int(i) + n if i < 0 else int(i)
        if not 0 <= cell < n:
            raise IndexError(f"cell index {i} out of range for {n} cells")
        return self.times[self.start[cell] : self.start[cell + 1]]

    def counts_in(self, begin: float, end: float) -> np.ndarray:
        """(N,) int64: events of each cell with ``begin <= time < end``."""
        inside = (self.times >= begin) & (self.times < end)
        owner = np.repeat(np.arange(self.n_cells), np.diff(self.start))
        return np.bincount(owner[inside], minlength=self.n_cells).astype(np.int64)

    def rearranging_at(self, t: float, window: Sequence[float] = (0.0, 4.0)) -> np.ndarray:
        """(N,) bool: does each cell take part in a T1 logged in ``[t + a, t + b)``?

        The times are the log's (a flip of step ``s`` is stamped ``(s + 1) dt``).
        To label as :func:`train` and :func:`analyze` do for the frame at time
        ``t_f``, pass ``t = t_f + dt / 2``: the window then holds the flips of
        the steps after the frame (``(t_f + a, t_f + b]`` in logged times).
        """
        a, b = _window("window", window)
        if not b > a:
            raise ValueError(f"window [{a}, {b}) is empty: it needs a < b")
        return self.counts_in(t + a, t + b) > 0


def t1_participation(
    n_cells: int,
    times: npt.ArrayLike,
    cells: npt.ArrayLike,
    min_lifetime: float = 0.0,
) -> T1Participation:
    """Which cells take part in T1 events, and when (paper Sec. II).

    Parameters
    ----------
    n_cells : int
    times : (E,) array_like of float
        Event times in logged order (``Trajectory.t1["time"]``).
    cells : (E, 4) array_like of int
        ``[i, j, k, l]``: edge ``i-j`` lost, ``k-l`` gained
        (``Trajectory.t1["cells"]``; ``-1`` for an unpaired change).
    min_lifetime : float, default 0.0
        An event that regains edge ``i-j`` less than this after an earlier
        (kept) event lost it and gained ``k-l`` undoes that event: both are
        dropped. 0 keeps every event.

    Returns
    -------
    T1Participation

    Raises
    ------
    ValueError
        for mismatched lengths, a non-finite time, times out of logged order
        (decreasing), a cell index out of range or a negative ``min_lifetime``.
    """
    cells = np.asarray(cells)
    if cells.size:
        # Checked before the cast to int32, which would wrap 2**32 + 2 to 2;
        # whole floats (as np.loadtxt reads a saved log) are indices too.
        numeric = cells.dtype.kind in "iuf"
        whole = numeric and (
            cells.dtype.kind in "iu"
            or bool(np.all(np.isfinite(cells) & (cells == np.round(cells))))
        )
        if not whole:
            detail = " with values that are not whole numbers" if numeric else ""
            raise ValueError(
                f"cells must be integer cell indices (or -1), got dtype {cells.dtype}{detail}"
            )
        low, high = cells.min(), cells.max()
        if low < np.iinfo(np.int32).min or high > np.iinfo(np.int32).max:
            raise ValueError(
                f"cells must be cell indices (or -1) within int32, got values in [{low}, {high}]"
            )
    cells = np.ascontiguousarray(cells, dtype=np.int32)
    if cells.ndim != 2 or (cells.size and cells.shape[1] != 4):
        raise ValueError(f"cells must have shape (E, 4), got {cells.shape}")
    cells = cells.reshape(-1, 4)
    start, t, kept, flip_backs = _vmsoft._t1_participation(
        _count("n_cells", n_cells, 0), _vector("times", times), cells, float(min_lifetime)
    )
    return T1Participation(
        n_cells=int(n_cells),
        start=_readonly(start),
        times=_readonly(t),
        kept=_readonly(kept),
        flip_backs=int(flip_backs),
    )


# ---------------------------------------------------------------------------
# Information
# ---------------------------------------------------------------------------


def binary_entropy(p: npt.ArrayLike) -> np.ndarray | float:
    """Shannon entropy of a binary outcome, in bits (paper Sec. III B):
    ``H(p) = -p log2 p - (1 - p) log2(1 - p)``.

    ``H(0) = H(1) = 0``; values outside ``[0, 1]`` give 0, ``NaN`` gives
    ``NaN``. Vectorised; accurate for small ``p``.

    Parameters
    ----------
    p : float or array_like of float

    Returns
    -------
    float or numpy.ndarray of float64
        The shape of ``p``.
    """
    q = _real("p", p)
    inside = (q > 0) & (q < 1)
    safe = np.where(inside, q, 0.5)
    h = -(safe * np.log(safe) + (1 - safe) * np.log1p(-safe)) / math.log(2)
    h = np.where(inside, h, 0.0)
    h = np.where(np.isnan(q), np.nan, h)
    return float(h) if h.ndim == 0 else h


def binned_rate(
    x: npt.ArrayLike,
    rearranged: npt.ArrayLike,
    bins: int = 24,
    *,
    edges: npt.ArrayLike | None = None,
    binning: str = "linear",
) -> BinnedRate:
    """``P_R(X)``: per bin of ``X``, the cells ``n_b``, the rearranging cells
    ``k_b`` and ``P_R = k_b / n_b`` with binomial errors and Wilson 68 %
    intervals (paper Sec. III B, Figs. "CVM_softness", "Qpercentile").

    Parameters
    ----------
    x : (n,) array_like of float
        One value per cell (or cell-origin sample).
    rearranged : (n,) array_like of bool
        Whether each sample rearranges in the window.
    bins : int, default 24
        Number of bins when ``edges`` is not given.
    edges : array_like of float, optional
        Strictly increasing bin edges; bin ``j`` is ``[edges[j], edges[j+1])``,
        the last one closed.
    binning : {"linear", "quantile"}, default "linear"
        Equal-width bins over the finite range of ``x``, or equal-count bins.

    Returns
    -------
    BinnedRate
        Values outside the bins are counted in ``out_of_range``.
    """
    xs = _vector("x", x)
    r = _flags("rearranged", rearranged, xs.shape[0])
    raw = _vmsoft._binned_rate(xs, r, _edges(xs, bins, edges, binning))
    return BinnedRate(_json.loads(raw))


def histogram(
    x: npt.ArrayLike,
    bins: int = 24,
    *,
    edges: npt.ArrayLike | None = None,
    binning: str = "linear",
) -> Histogram:
    """Normalised histogram with Poisson errors, e.g. ``P(S)`` (paper Fig.
    "PS_vs_T"): ``density_b = c_b / (N w_b)``, ``error_b = sqrt(c_b) / (N w_b)``.

    Parameters
    ----------
    x : (n,) array_like of float
    bins, edges, binning
        As for :func:`binned_rate`.

    Returns
    -------
    Histogram

    Raises
    ------
    ValueError
        if no value falls in the bins.
    """
    xs = _vector("x", x)
    return Histogram(_json.loads(_vmsoft._histogram(xs, _edges(xs, bins, edges, binning))))


def information(
    x: npt.ArrayLike,
    rearranged: npt.ArrayLike,
    bins: int = 24,
    *,
    edges: npt.ArrayLike | None = None,
    binning: str = "quantile",
) -> Information:
    """Information about rearrangements gained from ``X`` (paper Sec. III B):

    ``I_X = (1/N) sum_i [H_max - H(P_R(X_i))]``, ``H_max = H(<P_R>)``,

    with ``P_R`` the binned rate of the bin of ``X_i``, evaluated bin by bin;
    ``I_X >= 0`` and 0 exactly when every bin has the rate ``<P_R>``. By
    default on ``bins`` equal-count bins of the finite values, as the report
    does. The plug-in estimate is biased up by about ``(bins - 1) / (2 N ln 2)``
    bits for an uninformative ``X``.

    Parameters
    ----------
    x : (n,) array_like of float
    rearranged : (n,) array_like of bool
    bins, edges
        As for :func:`binned_rate`.
    binning : {"quantile", "linear"}, default "quantile"

    Returns
    -------
    Information
        Values outside the bins (and non-finite ones) are ``excluded``.
    """
    xs = _vector("x", x)
    r = _flags("rearranged", rearranged, xs.shape[0])
    raw = _vmsoft._information(xs, r, _edges(xs, bins, edges, binning))
    return Information(_json.loads(raw))


def information_of_rates(rates: npt.ArrayLike, mean_rate: float) -> float:
    """``I = (1/N) sum_i [H(mean_rate) - H(rates_i)]`` for per-cell
    probabilities (the plug-in ``I_iso`` for ``rates = P_R^iso``; prefer
    :func:`isoconf_information` for rates estimated from replicas).

    Parameters
    ----------
    rates : (N,) array_like of float in [0, 1]
    mean_rate : float in [0, 1]

    Returns
    -------
    float
    """
    return _vmsoft._information_of_rates(_vector("rates", rates), float(mean_rate))


def isoconf_information(
    counts: npt.ArrayLike, replicas: int, prior: float = 0.5
) -> IsoconfInformation:
    """Isoconfigurational information (paper Sec. III B, Table 1) from
    ``k_i`` rearrangements of cell ``i`` in ``M = replicas`` replicas:
    ``I_iso = H_max - (1/N) sum_i H_est(i)``, ``H_max = H(sum k / (N M))``.

    The plug-in ``H(k_i / M)`` (the paper's estimate) is biased low for
    finite ``M``, so the plug-in ``I_iso`` is biased high; the result also
    holds the Miller-Madow, fixed-prior Bayesian (``Beta(prior, prior)``),
    Beta empirical-Bayes and nonparametric empirical-Bayes estimates, and
    names the recommended one.

    Parameters
    ----------
    counts : array_like of int
        ``k_i`` (any shape, e.g. ``Isoconf.rearranged``; flattened).
    replicas : int
    prior : float, default 0.5
        ``a`` of the ``Beta(a, a)`` prior (0.5: Jeffreys).

    Returns
    -------
    IsoconfInformation

    Raises
    ------
    ValueError
        for no cells, ``replicas = 0``, ``k_i > M`` or a negative count.
    """
    k = np.asarray(counts).ravel()
    m = _count("replicas", replicas, 0)
    if k.dtype.kind not in "iuf" or (
        k.size and not (np.isfinite(k).all() and np.all(k >= 0) and np.all(k == np.round(k)))
    ):
        raise ValueError("counts must be finite non-negative integers")
    if k.size and k.max() > m:
        # Checked before the cast to uint32, which would wrap 2**32 + 3 to 3.
        raise ValueError(f"counts must be at most replicas = {m} (k_i > M), got {k.max()}")
    k = np.ascontiguousarray(k, dtype=np.uint32)
    raw = _vmsoft._isoconf_information(k, m, float(prior))
    return IsoconfInformation(_json.loads(raw))


def percentile_ranks(x: npt.ArrayLike) -> np.ndarray:
    """Percentile rank of each value in ``[0, 1]`` (paper Fig. "Qpercentile"):
    ``r_i / (n - 1)``, ``r_i`` the 0-based ascending rank, ties sharing their
    mean rank; a single value gets 0.5.

    Parameters
    ----------
    x : (n,) array_like of float

    Returns
    -------
    (n,) numpy.ndarray of float64

    Raises
    ------
    ValueError
        for a NaN or infinite value (it has no rank).
    """
    return _vmsoft._percentile_ranks(_finite(_ranked("x", x), "x"))


def rate_by_percentile(x: npt.ArrayLike, rearranged: npt.ArrayLike, bins: int = 20) -> BinnedRate:
    """``P_R`` against the percentile rank of ``X`` on ``bins`` equal bins of
    ``[0, 1]`` (paper Fig. "Qpercentile"): an uninformative ``X`` gives the
    flat line ``<P_R>``.

    Returns
    -------
    BinnedRate
    """
    xs = _finite(_ranked("x", x), "x")
    r = _flags("rearranged", rearranged, xs.shape[0])
    return BinnedRate(_json.loads(_vmsoft._rate_by_percentile(xs, r, _count("bins", bins, 1))))


def _pair(x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = _ranked("x", x), _ranked("y", y)
    if xs.shape != ys.shape:
        raise ValueError(f"x and y must have the same length, got {xs.shape[0]} and {ys.shape[0]}")
    return xs, ys


def pearson(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Pearson correlation ``sum dx dy / sqrt(sum dx^2 sum dy^2)`` (paper
    Appendix).

    Returns
    -------
    float
        ``NaN`` for fewer than 2 pairs, a non-finite value or a constant
        variable.
    """
    r = _vmsoft._correlation(*_pair(x, y), "pearson")
    return math.nan if r is None else r


def spearman(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """Spearman rank correlation: the Pearson correlation of the average
    ranks (ties share their mean rank).

    Returns
    -------
    float
        ``NaN`` where :func:`pearson` would be.
    """
    r = _vmsoft._correlation(*_pair(x, y), "spearman")
    return math.nan if r is None else r


def bootstrap_correlation(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    kind: str = "pearson",
    resamples: int = 200,
    seed: int = 0,
) -> Correlation:
    """A correlation coefficient with its bootstrap standard error: the
    deviation of the coefficient over ``resamples`` resamples of the pairs
    with replacement, each from its own seeded stream (the result depends
    only on ``seed``).

    Parameters
    ----------
    x, y : (n,) array_like of float
    kind : {"pearson", "spearman"}, default "pearson"
    resamples : int, default 200
    seed : int, default 0

    Returns
    -------
    Correlation
    """
    xs, ys = _pair(x, y)
    raw = _vmsoft._bootstrap_correlation(
        xs, ys, kind, _count("resamples", resamples, 0), _count("seed", seed, 0)
    )
    return Correlation(_json.loads(raw))


# ---------------------------------------------------------------------------
# Temperature dependence
# ---------------------------------------------------------------------------


def weighted_linear_fit(
    x: npt.ArrayLike, y: npt.ArrayLike, sigma: npt.ArrayLike | None = None
) -> LinearFit:
    """Least-squares line ``y = a + b x``: with ``sigma`` weighted by
    ``1 / sigma^2`` (errors from ``sigma`` alone), else unit weights with
    errors scaled by the residual variance ``chi^2 / (n - 2)``.

    Returns
    -------
    LinearFit
    """
    xs, ys = _pair(x, y)
    s = None if sigma is None else _vector("sigma", sigma)
    return LinearFit(_json.loads(_vmsoft._weighted_linear_fit(xs, ys, s)))


def arrhenius(
    temperatures: npt.ArrayLike, rates: Sequence[BinnedRate | Mapping[str, Any]]
) -> ArrheniusFit:
    """Arrhenius decomposition (paper Sec. III D, Fig. "Arrhenius"): per
    softness bin, ``ln P_R(S) = Sigma(S) - DeltaE(S) / T`` fitted over the
    temperatures at which the bin has events, weighted by the log-space
    Wilson error; the onset temperature where the lines cross.

    Parameters
    ----------
    temperatures : (K,) array_like of float > 0
        ``T`` (or ``T_eff``) of each rate.
    rates : sequence of K BinnedRate
        ``P_R(S)`` at each temperature, all on the same bins (e.g.
        ``report.groups[k].rate_by_softness`` or :func:`binned_rate` with
        common ``edges``).

    Returns
    -------
    ArrheniusFit
    """
    t = _vector("temperatures", temperatures)
    text = _json.dumps([_raw_of(r) for r in rates])
    return ArrheniusFit(_json.loads(_vmsoft._arrhenius(t, text)))


# ---------------------------------------------------------------------------
# Relaxation
# ---------------------------------------------------------------------------


def self_overlap(
    frames: npt.ArrayLike,
    frame_interval: float,
    cutoff: float = 0.5,
    lags: Sequence[int] | None = None,
    origin_stride: int = 1,
) -> Correlator:
    """Self-overlap ``Q(t) = < (1/N) sum_i Theta(a - |dr_i(t)|) >`` (paper
    Fig. "StrDyn", ``Q(tau_alpha) = 1/e``), ``a = cutoff``, averaged over
    cells and the time origins ``t0 = 0, s, 2s, ...`` (``s =
    origin_stride``), ``dr_i(t) = r_i(t0 + t) - r_i(t0)``.

    Parameters
    ----------
    frames : (F, N, 2) array_like of float
        Unwrapped positions, equally spaced in time.
    frame_interval : float
        Time between frames.
    cutoff : float, default 0.5
    lags : sequence of int, optional
        Lags in frames (each < F); default log-spaced, 10 per decade, up to
        ``F - 1`` (:func:`log_spaced_lags`).
    origin_stride : int, default 1
        Use every ``origin_stride``-th frame as a time origin (1: all of
        them); the work falls in proportion.

    Returns
    -------
    Correlator
    """
    f = _frames("frames", frames)
    raw = _vmsoft._self_overlap(
        f,
        float(frame_interval),
        float(cutoff),
        _lags(lags),
        _count("origin_stride", origin_stride, 1),
    )
    return Correlator(_json.loads(raw))


def self_intermediate_scattering(
    frames: npt.ArrayLike,
    frame_interval: float,
    k: float = 2 * math.pi,
    lags: Sequence[int] | None = None,
    origin_stride: int = 1,
) -> Correlator:
    """Self-intermediate scattering function averaged over the directions of
    ``k`` (exact in 2D): ``F_s(k, t) = < (1/N) sum_i J0(k |dr_i(t)|) >``.

    Parameters
    ----------
    frames, frame_interval, lags, origin_stride
        As for :func:`self_overlap`.
    k : float, default 2 pi
        Wave number (``2 pi / sigma``, ``sigma ~ 1`` the cell spacing).

    Returns
    -------
    Correlator
    """
    f = _frames("frames", frames)
    raw = _vmsoft._self_intermediate_scattering(
        f,
        float(frame_interval),
        float(k),
        _lags(lags),
        _count("origin_stride", origin_stride, 1),
    )
    return Correlator(_json.loads(raw))


def mean_squared_displacement(
    frames: npt.ArrayLike,
    frame_interval: float,
    lags: Sequence[int] | None = None,
    origin_stride: int = 1,
) -> Correlator:
    """Mean squared displacement ``< (1/N) sum_i |dr_i(t)|^2 >`` (``4 D t``
    for diffusion in 2D).

    Parameters
    ----------
    frames, frame_interval, lags, origin_stride
        As for :func:`self_overlap`.

    Returns
    -------
    Correlator
    """
    f = _frames("frames", frames)
    raw = _vmsoft._mean_squared_displacement(
        f, float(frame_interval), _lags(lags), _count("origin_stride", origin_stride, 1)
    )
    return Correlator(_json.loads(raw))


def relaxation_functions(
    frames: npt.ArrayLike,
    frame_interval: float,
    cutoff: float = 0.5,
    k: float = 2 * math.pi,
    lags: Sequence[int] | None = None,
    origin_stride: int = 1,
    cage_pairs: Sequence[npt.ArrayLike] | None = None,
) -> Record:
    """:func:`self_overlap`, :func:`self_intermediate_scattering` and
    :func:`mean_squared_displacement` in one pass, and with ``cage_pairs``
    their cage-relative forms: displacements relative to the mean
    displacement of the cell's Voronoi neighbours at the time origin, which
    removes the long-wavelength (Mermin-Wagner) fluctuations of 2D. The
    values are those of the separate functions bit for bit, and those of
    :func:`analyze`'s ``relaxation`` for the same cages.

    Parameters
    ----------
    frames, frame_interval, lags, origin_stride
        As for :func:`self_overlap`.
    cutoff : float, default 0.5
        The overlap's ``a``.
    k : float, default 2 pi
        The scattering function's wave number.
    cage_pairs : sequence of (M, 2) array_like of int, optional
        One array per time origin (frames ``0, s, 2s, ...``, ``s =
        origin_stride``): the neighbour pairs at that frame, e.g.
        ``Tessellation(positions, box).neighbor_pairs``.

    Returns
    -------
    Record
        ``overlap``, ``scattering``, ``msd`` (:class:`Correlator`), and
        ``overlap_cage``, ``scattering_cage``, ``msd_cage`` (``None``
        without ``cage_pairs``).
    """
    f = _frames("frames", frames)
    cages = None
    if cage_pairs is not None:
        cages = []
        for o, pairs in enumerate(cage_pairs):
            array = np.asarray(pairs)
            if array.shape == (0,):  # [] (NumPy reads it as float64): no pairs
                array = np.empty((0, 2), dtype=np.int64)
            if array.ndim != 2 or array.shape[1] != 2:
                raise ValueError(
                    f"cage_pairs[{o}] must be an (M, 2) array of cell indices, "
                    f"got shape {array.shape}"
                )
            if array.size and array.dtype.kind not in "iu":
                raise ValueError(
                    f"cage_pairs[{o}] must hold integer cell indices, got dtype {array.dtype}"
                )
            if array.size and array.dtype.kind == "u" and array.max() > np.iinfo(np.int64).max:
                # The cast to int64 would wrap it to a negative index.
                raise ValueError(f"cage_pairs[{o}]: cell index {array.max()} out of range")
            cages.append(np.ascontiguousarray(array, dtype=np.int64))
    raw = _vmsoft._relaxation_functions(
        f,
        float(frame_interval),
        float(cutoff),
        float(k),
        _lags(lags),
        _count("origin_stride", origin_stride, 1),
        cages,
    )
    return Record(_json.loads(raw))


def log_spaced_lags(max_lag: int, per_decade: int = 10) -> np.ndarray:
    """Lags roughly evenly spaced in ``log t``: ``round(10^(j / per_decade))``,
    duplicates removed, up to ``max_lag`` (appended when not hit).

    Returns
    -------
    numpy.ndarray of int64
        Strictly increasing, starting at 1; empty for ``max_lag = 0``.
    """
    lags = _vmsoft._log_spaced_lags(
        # The lags are returned as int64.
        _count("max_lag", max_lag, 0, np.iinfo(np.int64).max),
        _count("per_decade", per_decade, 0, _MAX_LAGS_PER_DECADE),
    )
    return np.array(lags, dtype=np.int64)


def relaxation_time(
    correlator: Correlator | Mapping[str, Any], threshold: float = math.exp(-1.0)
) -> float | None:
    """The first time a correlator falls to ``threshold`` (``tau_alpha`` for
    ``Q`` or ``F_s`` at ``1/e``), interpolated linearly in ``log t`` between
    the bracketing lags.

    Returns
    -------
    float or None
        ``None`` if it never falls that low, or already is at the first lag.

    Raises
    ------
    ValueError
        for a threshold that is not finite.
    """
    threshold = float(threshold)
    if not math.isfinite(threshold):
        raise ValueError(f"threshold must be finite, got {threshold}")
    return _vmsoft._relaxation_time(_json.dumps(_raw_of(correlator)), threshold)
