"""Object types of the grasping knowledge base, and the force look-up table (paper III-VI).

An :class:`ObjectType` describes a class of objects by normal distributions of their
features and holds the class's pregrasp set:

- rough shape: the OBB's (length, width, height), sorted length >= width >= height as
  :class:`gkb.objects.OBB` sorts them, in metres, a trivariate normal (mean, 3x3 covariance);
- size: the OBB volume over the hand's largest graspable volume, a normal (mean, std);
- weight: kg, a normal (mean, std); unknown weights (NaN) are left out of it;
- material: a name of :data:`gkb.materials.MATERIALS`;
- pregrasps: the condensed representative grasps (:mod:`gkb.cluster`), in the type's box
  frame B (``Grasp.X_OH`` holds ``X_BH``): the training object's OBB frame, its origin at
  the box's centre and its x, y, z axes along the length, width and height
  (:class:`gkb.objects.OBB`). A rough shape is all a type knows of its objects, so its
  grasps are kept relative to it and carried to a new object through the new object's box
  (:func:`gkb.novel.transfer_grasp`).

Means and deviations (paper IV.A, VI, VII.A)
--------------------------------------------
A type's means are the means of the real objects it has absorbed (``objects``, one row per
object; the first is its training object). Its deviations are the sample deviations
(``ddof=1``) of ``samples``: the paper's seeding draws (:func:`seed_deviations`: 10 values
drawn uniformly in an empirical range around the training object's value, independently per
feature) plus one row per object absorbed later. The shape covariance is the sample
covariance of the samples' (length, width, height); its diagonal gives the three shape
deviations. Considering a new object recomputes every deviation with the object's row added
(:func:`would_join`), as the paper does.

Rows of ``samples`` and ``objects`` are ``FEATURES`` = (length, width, height, size, weight).

A type made by hand without samples (tests, imports) behaves as if its deviations came from
``N_SEED + n_objects - 1`` samples with its means: the same update formulas apply.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from gkb.grasp import Grasp
from gkb.materials import get_material

__all__ = [
    "DEFAULT_RANGES",
    "DEFAULT_SHAPE_MARGIN",
    "DEFAULT_THRESHOLDS",
    "DEFAULT_WEIGHT_EDGES",
    "FEATURES",
    "N_SEED",
    "ForceTable",
    "JoinCheck",
    "NearestType",
    "ObjectType",
    "absorb",
    "features_of",
    "grasp_from_dict",
    "grasp_to_dict",
    "join_check",
    "nearest_type",
    "resolve_half_widths",
    "seed_deviations",
    "shape_distance",
    "size_distance",
    "would_join",
]

#: The features of an object, in the column order of ``ObjectType.samples`` and ``objects``.
FEATURES = ("length", "width", "height", "size", "weight")

#: How many samples the paper draws to set a deviation.
N_SEED = 10

#: Half-widths of the empirical ranges the seeding samples are drawn in, relative to the
#: training object's value (a float is relative; ``{"absolute": a}`` is in the feature's unit).
#: 20 % of every feature: a relative half-width r gives a deviation of about r / sqrt(3) =
#: 0.115 of the mean (10 draws: 0.09-0.14 typically, at most r * sqrt(10/9) = 0.21). The
#: paper's Table II has deviations of 0.4-0.7 in on 1-7 in sides (10-40 %), 0.081 on sizes
#: 0.5-0.9 (9-16 %) and 5-13 % of the weight; they are not proportional to the means (the
#: same 0.7 in on 2, 3 and 7 in sides, the same 0.081 on every size) although its text says
#: they are: gkb follows the text.
DEFAULT_RANGES: dict = {"length": 0.2, "width": 0.2, "height": 0.2, "size": 0.2, "weight": 0.2}

#: Largest deviation a type may have after taking in an object, relative to the type's
#: (updated) mean: a coefficient of variation (``{"absolute": t}`` in the feature's unit).
#: It must sit above the seeding level (about range / sqrt(3)) or an object identical to the
#: training object could fail; 0.18 is about 1.55 times the level of :data:`DEFAULT_RANGES`
#: (no seed of 2000 tried failed an identical object). With 10 seed samples one object moves
#: a deviation little: a type seeded with these defaults takes in an object up to about 1.5
#: times as long (then 1.6x: 95 % of seeds, 1.8x: 17 %, 2x: none). Change both together.
DEFAULT_THRESHOLDS: dict = {"length": 0.18, "width": 0.18, "height": 0.18, "size": 0.18, "weight": 0.18}

#: In :func:`nearest_type`, types whose shape distance is within this many units of the
#: nearest's count as equally close in shape, and the size decides among them.
DEFAULT_SHAPE_MARGIN = 1.0


# ----------------------------------------------------------------------------------------
# Grasps as JSON


def grasp_to_dict(g: Grasp) -> dict:
    """A grasp as JSON-safe numbers (the keys of :meth:`gkb.grasp.Grasp.to_dict`, no approach)."""
    return {
        "X_OH": [[float(v) for v in row] for row in np.asarray(g.X_OH, dtype=np.float64).reshape(4, 4)],
        "spread": float(g.spread),
        "joints": None if g.joints is None else [float(v) for v in np.asarray(g.joints).reshape(-1)],
        "forces": [float(v) for v in np.asarray(g.forces).reshape(-1)],
        "epsilon": float(g.epsilon),
        "volume": float(g.volume),
    }


def _only_numbers(value) -> bool:
    """Whether ``value`` holds numbers alone (no text, no booleans), however nested."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    if isinstance(value, (list, tuple)):
        return all(_only_numbers(v) for v in value)
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _finite_array(value, shape, what: str) -> np.ndarray:
    if not _only_numbers(value):
        raise ValueError(f"{what} must be numbers, not {value!r}")
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be numbers, not {value!r}") from None
    if shape is not None and a.size == int(np.prod(shape)) and a.shape != shape:
        a = a.reshape(shape)
    if shape is not None and a.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, not {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite")
    return a


def _number(value, what: str, *, allow_none: bool = False) -> float:
    if value is None and allow_none:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, not {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, not {value!r}")
    return v


def grasp_from_dict(d: Mapping) -> Grasp:
    """The grasp of :func:`grasp_to_dict` (or :meth:`Grasp.to_dict`; ``approach`` is ignored).

    Raises:
        ValueError: a missing key, a wrong shape or a non-finite number.
    """
    if not isinstance(d, Mapping):
        raise ValueError(f"a grasp must be an object, not {type(d).__name__}")
    for key in ("X_OH", "spread", "forces"):
        if key not in d:
            raise ValueError(f"a grasp lacks '{key}'")
    X = _finite_array(d["X_OH"], (4, 4), "grasp X_OH")
    forces = _finite_array(d["forces"], None, "grasp forces").reshape(-1)
    joints = d.get("joints")
    joints = None if joints is None else _finite_array(joints, None, "grasp joints").reshape(-1)
    return Grasp(
        X_OH=X,
        spread=_number(d["spread"], "grasp spread"),
        forces=forces,
        joints=joints,
        epsilon=_number(d.get("epsilon", 0.0), "grasp epsilon"),
        volume=_number(d.get("volume", 0.0), "grasp volume"),
    )


# ----------------------------------------------------------------------------------------
# Features and seeding


def features_of(obj) -> dict:
    """The features of a :class:`gkb.objects.GraspObject`: length, width, height (its OBB's
    sorted extents, m), size, weight (kg) and material name."""
    e = np.asarray(obj.obb.extents, dtype=np.float64)
    e = np.sort(e)[::-1]
    return {
        "length": float(e[0]),
        "width": float(e[1]),
        "height": float(e[2]),
        "size": float(obj.size),
        "weight": float(obj.weight),
        "material": getattr(obj.material, "name", obj.material),
        "name": str(getattr(obj, "name", "")),
    }


def _feature_row(features) -> np.ndarray:
    """(5,) in FEATURES order from a mapping (missing weight: NaN) or a sequence."""
    if isinstance(features, Mapping):
        row = []
        for name in FEATURES:
            v = features.get(name)
            row.append(math.nan if v is None else float(v))
        row = np.array(row)
    else:
        row = np.array([math.nan if v is None else float(v) for v in features], dtype=np.float64)
        if row.shape != (5,):
            raise ValueError(f"features must be {len(FEATURES)} numbers {FEATURES}, not {len(row)}")
    row[:3] = np.sort(row[:3])[::-1]
    if not np.all(np.isfinite(row[:4])) or np.any(row[:4] <= 0):
        raise ValueError(f"length, width, height and size must be finite numbers > 0, not {row[:4].tolist()}")
    if math.isfinite(row[4]) and row[4] <= 0:
        raise ValueError(f"weight must be > 0 kg, not {row[4]}")
    if not math.isfinite(row[4]) and not math.isnan(row[4]):
        raise ValueError(f"weight must be finite, not {row[4]}")
    return row


def _spec(spec, name: str, what: str) -> tuple[float, bool]:
    """(value, relative) of a range or threshold spec: a float (relative) or a one-key mapping
    ``{"relative": r}`` / ``{"absolute": a}``."""
    if isinstance(spec, Mapping):
        keys = set(spec)
        if keys == {"relative"}:
            value, relative = spec["relative"], True
        elif keys == {"absolute"}:
            value, relative = spec["absolute"], False
        else:
            raise ValueError(f"{what} '{name}' must be a number or {{relative: r}} or {{absolute: a}}, not {dict(spec)!r}")
    else:
        value, relative = spec, True
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{what} '{name}' must be a finite number >= 0, not {value!r}")
    return float(value), relative


def resolve_half_widths(mean, ranges: Mapping | None = None) -> np.ndarray:
    """Absolute half-widths (5,) of the seeding ranges around ``mean`` (FEATURES order).

    ``ranges`` maps a feature to a relative half-width (a float, or ``{"relative": r}``) or an
    absolute one (``{"absolute": a}``); features it does not name take :data:`DEFAULT_RANGES`.
    """
    m = np.asarray(mean, dtype=np.float64).reshape(5)
    spec = dict(DEFAULT_RANGES)
    for key, value in (ranges or {}).items():
        if key not in spec:
            raise ValueError(f"unknown feature '{key}' in ranges; features: {', '.join(FEATURES)}")
        spec[key] = value
    out = np.zeros(5)
    for i, name in enumerate(FEATURES):
        value, relative = _spec(spec[name], name, "range")
        out[i] = value * abs(m[i]) if relative else value
    return out


def seed_deviations(mean, ranges: Mapping | None = None, n: int = N_SEED, rng=None):
    """The paper's deviations: ``n`` samples uniform in ``mean +- half-width``, and their std.

    Args:
        mean: the training object's features, a mapping or 5 numbers in FEATURES order
            (a NaN/None weight gives NaN samples and a NaN weight deviation).
        ranges: the half-widths (see :func:`resolve_half_widths`).
        n: how many samples, >= 2.
        rng: a ``numpy.random.Generator`` or a seed.

    Returns:
        ``(std, samples)``: (5,) sample deviations (``ddof=1``) and the (n, 5) samples.

    Raises:
        ValueError: ``n`` < 2; a range that reaches 0 or below for a positive feature.
    """
    if int(n) < 2:
        raise ValueError(f"seed_deviations needs n >= 2 samples, not {n!r}")
    m = _feature_row(mean) if isinstance(mean, Mapping) else np.asarray(mean, dtype=np.float64).reshape(5)
    half = resolve_half_widths(np.nan_to_num(m), ranges)
    known = np.isfinite(m)
    if np.any(known & (m - half <= 0)):
        bad = [FEATURES[i] for i in range(5) if known[i] and m[i] - half[i] <= 0]
        raise ValueError(f"seeding range of {', '.join(bad)} reaches 0: its half-width must be < the mean")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    u = rng.uniform(-1.0, 1.0, size=(int(n), 5))
    samples = m[None, :] + u * half[None, :]
    samples[:, ~known] = math.nan
    std = np.std(samples, axis=0, ddof=1)
    return std, samples


# ----------------------------------------------------------------------------------------
# The type


def _as_rows(a, what: str) -> np.ndarray:
    if a is None:
        return np.zeros((0, 5))
    rows = np.array([[math.nan if v is None else v for v in r] for r in a], dtype=np.float64) if len(a) else np.zeros((0, 5))
    if rows.ndim != 2 or rows.shape[1] != 5:
        raise ValueError(f"{what} must be rows of {len(FEATURES)} numbers {FEATURES}")
    if not np.all(np.isfinite(rows[:, :4])) or np.any(np.isinf(rows[:, 4])):
        raise ValueError(f"{what} must be finite (only a weight may be unknown)")
    return rows


@dataclass(kw_only=True, eq=False)
class ObjectType:
    """An object type: its feature distributions and its pregrasp set (module docstring).

    Types compare by identity; compare ``to_dict()`` for equal contents.

    Attributes:
        id: the store's id, None before it is stored.
        name: a label for reports ("wood box 1").
        material: the material's name.
        shape_mean: (3,) mean (length, width, height), m.
        shape_cov: (3, 3) covariance of the shape, m^2.
        size_mean, size_std: the size's normal.
        weight_mean, weight_std: the weight's normal, kg.
        pregrasps: the representative grasps in the box frame B, best first or in condensing order.
        n_objects: how many objects the type has absorbed (its training object included).
        n_good_grasps: how many good grasps the search found before condensing (Table III).
        samples: (n, 5) rows the deviations are computed from (seed draws, absorbed objects).
        objects: (n_objects, 5) features of the absorbed objects (the means are theirs).
        stats: JSON-safe notes on how the type was made (training time, time to its first
            good grasp, grasps executed, backend; the objects it absorbed).
    """

    id: int | None = None
    name: str
    material: str
    shape_mean: np.ndarray
    shape_cov: np.ndarray
    size_mean: float
    size_std: float
    weight_mean: float
    weight_std: float
    pregrasps: list = field(default_factory=list)
    n_objects: int = 1
    n_good_grasps: int = 0
    samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    objects: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    stats: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.size_mean, self.size_std = float(self.size_mean), float(self.size_std)
        self.weight_mean = math.nan if self.weight_mean is None else float(self.weight_mean)
        self.weight_std = math.nan if self.weight_std is None else float(self.weight_std)
        self.shape_mean = np.asarray(self.shape_mean, dtype=np.float64).reshape(3)
        self.shape_cov = np.asarray(self.shape_cov, dtype=np.float64).reshape(3, 3)
        self.samples = np.asarray(self.samples, dtype=np.float64).reshape(-1, 5)
        self.objects = np.asarray(self.objects, dtype=np.float64).reshape(-1, 5)
        self.pregrasps = list(self.pregrasps)

    # -- views -----------------------------------------------------------------------------
    @property
    def shape_std(self) -> np.ndarray:
        """(3,) deviations of length, width and height (the covariance's diagonal)."""
        return np.sqrt(np.maximum(np.diag(self.shape_cov), 0.0))

    def means(self) -> np.ndarray:
        """(5,) means in FEATURES order."""
        return np.array([*self.shape_mean, self.size_mean, self.weight_mean])

    def stds(self) -> np.ndarray:
        """(5,) deviations in FEATURES order."""
        return np.array([*self.shape_std, self.size_std, self.weight_std])

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def from_training_object(
        cls,
        obj_features,
        material: str | None = None,
        pregrasps: Sequence[Grasp] = (),
        ranges: Mapping | None = None,
        rng=None,
        *,
        name: str = "",
        n_good_grasps: int = 0,
    ) -> "ObjectType":
        """A new type seeded by one object (paper IV.A and VII.A).

        The means are the object's features; the deviations are :func:`seed_deviations`'s.

        Args:
            obj_features: a :class:`gkb.objects.GraspObject`, or a mapping with length,
                width, height (any order: sorted here), size, weight (kg, may be None) and
                optionally material.
            material: the material's name (default: the object's).
            pregrasps: the condensed grasps of the object.
            ranges: the seeding half-widths (:func:`resolve_half_widths`).
            rng: a ``numpy.random.Generator`` or a seed for the seeding draws.
        """
        feats = features_of(obj_features) if hasattr(obj_features, "obb") else dict(obj_features)
        material = material if material is not None else feats.get("material")
        if material is None:
            raise ValueError("from_training_object: the object's material is not known")
        material = get_material(material).name
        row = _feature_row(feats)
        std, samples = seed_deviations(row, ranges, N_SEED, rng)
        cov = np.cov(samples[:, :3], rowvar=False, ddof=1)
        return cls(
            name=name or feats.get("name", "") or f"{material} type",
            material=material,
            shape_mean=row[:3].copy(),
            shape_cov=cov,
            size_mean=float(row[3]),
            size_std=float(std[3]),
            weight_mean=float(row[4]),
            weight_std=float(std[4]),
            pregrasps=list(pregrasps),
            n_objects=1,
            n_good_grasps=int(n_good_grasps),
            samples=samples,
            objects=row[None, :].copy(),
        )

    # -- JSON ---------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-safe: numbers and lists of numbers (an unknown weight is None)."""

        def num(v):
            v = float(v)
            return None if math.isnan(v) else v

        return {
            "id": self.id,
            "name": self.name,
            "material": self.material,
            "shape_mean": [float(v) for v in self.shape_mean],
            "shape_cov": [[float(v) for v in row] for row in self.shape_cov],
            "shape_std": [float(v) for v in self.shape_std],
            "size_mean": float(self.size_mean),
            "size_std": float(self.size_std),
            "weight_mean": num(self.weight_mean),
            "weight_std": num(self.weight_std),
            "n_objects": int(self.n_objects),
            "n_good_grasps": int(self.n_good_grasps),
            "samples": [[num(v) for v in row] for row in self.samples],
            "objects": [[num(v) for v in row] for row in self.objects],
            "pregrasps": [grasp_to_dict(g) for g in self.pregrasps],
            "stats": dict(self.stats),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> "ObjectType":
        """The type of :meth:`to_dict` (``shape_std`` is derived and ignored).

        Raises:
            ValueError: a missing key, a wrong shape, a non-finite or out-of-range number,
                an unknown material.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"an object type must be an object, not {type(d).__name__}")
        for key in ("name", "material", "shape_mean", "shape_cov", "size_mean", "size_std"):
            if key not in d:
                raise ValueError(f"an object type lacks '{key}'")
        tid = d.get("id")
        if tid is not None and (isinstance(tid, bool) or not isinstance(tid, int)):
            raise ValueError(f"an object type's id must be an integer or null, not {tid!r}")
        if not isinstance(d["name"], str):
            raise ValueError(f"an object type's name must be a string, not {d['name']!r}")
        try:
            material = get_material(d["material"]).name
        except Exception as exc:
            raise ValueError(str(exc)) from None
        cov = _finite_array(d["shape_cov"], (3, 3), "shape_cov")
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15) or np.any(np.diag(cov) < 0):
            raise ValueError("shape_cov must be a symmetric covariance")
        n_objects = d.get("n_objects", 1)
        if isinstance(n_objects, bool) or not isinstance(n_objects, int) or n_objects < 0:
            raise ValueError(f"n_objects must be an integer >= 0, not {n_objects!r}")
        n_good = d.get("n_good_grasps", 0)
        if isinstance(n_good, bool) or not isinstance(n_good, int) or n_good < 0:
            raise ValueError(f"n_good_grasps must be an integer >= 0, not {n_good!r}")
        pregrasps = d.get("pregrasps", [])
        if not isinstance(pregrasps, list):
            raise ValueError("pregrasps must be a list")
        for k, g in enumerate(pregrasps):  # its quality orders a type's grasps: never a default
            if isinstance(g, Mapping) and "epsilon" not in g:
                raise ValueError(f"pregrasp {k} lacks 'epsilon'")
        for key in ("samples", "objects"):
            if not isinstance(d.get(key, []), list):
                raise ValueError(f"{key} must be a list of rows")
        std_s = _number(d["size_std"], "size_std")
        std_w = _number(d.get("weight_std"), "weight_std", allow_none=True)
        if std_s < 0 or (not math.isnan(std_w) and std_w < 0):
            raise ValueError("deviations must be >= 0")
        return cls(
            id=tid,
            name=d["name"],
            material=material,
            shape_mean=_finite_array(d["shape_mean"], (3,), "shape_mean"),
            shape_cov=cov,
            size_mean=_number(d["size_mean"], "size_mean"),
            size_std=std_s,
            weight_mean=_number(d.get("weight_mean"), "weight_mean", allow_none=True),
            weight_std=std_w,
            pregrasps=[grasp_from_dict(g) for g in pregrasps],
            n_objects=n_objects,
            n_good_grasps=n_good,
            samples=_as_rows(d.get("samples", []), "samples"),
            objects=_as_rows(d.get("objects", []), "objects"),
            stats=_stats(d.get("stats", {})),
        )


# ----------------------------------------------------------------------------------------
# Classification (paper V.A)


def _stats(value) -> dict:
    import json

    if not isinstance(value, Mapping):
        raise ValueError(f"an object type's stats must be an object, not {type(value).__name__}")
    try:
        return json.loads(json.dumps(dict(value), allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"an object type's stats must be JSON numbers and strings: {exc}") from None


def _spd_solve(C: np.ndarray, v: np.ndarray) -> float:
    """``v' C^-1 v`` with C regularised if it is near singular."""
    C = 0.5 * (C + C.T)
    scale = max(float(np.trace(C)) / 3.0, 1e-300)
    ridge = 1e-9 * scale
    for _ in range(8):
        try:
            L = np.linalg.cholesky(C + ridge * np.eye(3))
            y = np.linalg.solve(L, v)
            return float(y @ y)
        except np.linalg.LinAlgError:
            ridge *= 100.0
    return math.inf


def shape_distance(t: ObjectType, lwh) -> float:
    """The Mahalanobis distance of a shape from the type's shape normal.

    ``sqrt((x - mu)' Sigma^-1 (x - mu))`` with ``x`` the object's (length, width, height)
    sorted descending, ``mu`` and ``Sigma`` the type's shape mean and covariance (a ridge of
    1e-9 of its mean variance is added when it is not positive definite). It is in units of
    standard deviations: 1 is one sigma away along the direction of the difference.
    """
    x = np.sort(np.asarray(lwh, dtype=np.float64).reshape(3))[::-1]
    d = x - t.shape_mean
    if not np.any(d):
        return 0.0
    return math.sqrt(_spd_solve(t.shape_cov, d))


def size_distance(t: ObjectType, size: float) -> float:
    """``|size - mean| / std`` of the type's size normal (``inf`` for a zero std and a
    different size, 0 for the same)."""
    d = abs(float(size) - t.size_mean)
    if d == 0.0:
        return 0.0
    return d / t.size_std if t.size_std > 0 else math.inf


class NearestType(NamedTuple):
    """:func:`nearest_type`'s answer: the type, its index in the list, its two distances,
    and ``candidates``: per type ``{index, id, name, shape_distance, size_distance,
    shape_close}`` for the report."""

    type: ObjectType
    index: int
    shape_distance: float
    size_distance: float
    candidates: list


def nearest_type(
    types: Sequence[ObjectType], lwh, size: float, *, shape_margin: float = DEFAULT_SHAPE_MARGIN
) -> NearestType | None:
    """The type an object is classified to: by shape first, then by size (paper V.A).

    The rule: compute every type's :func:`shape_distance`; the *shape-close* types are those
    within ``shape_margin`` (in Mahalanobis units) of the smallest; among them the one with
    the smallest :func:`size_distance` wins (ties: the smaller shape distance, then the
    earlier type). With ``shape_margin=0`` this is a plain nearest neighbour on shape, sizes
    only breaking exact ties. None when ``types`` is empty.
    """
    types = list(types)
    if not types:
        return None
    if not (math.isfinite(shape_margin) and shape_margin >= 0):
        raise ValueError(f"shape_margin must be a finite number >= 0, not {shape_margin!r}")
    ds = [shape_distance(t, lwh) for t in types]
    dz = [size_distance(t, size) for t in types]
    best = min(ds)
    close = [i for i, d in enumerate(ds) if d <= best + shape_margin]
    pick = min(close, key=lambda i: (dz[i], ds[i], i))
    candidates = [
        {
            "index": i,
            "id": t.id,
            "name": t.name,
            "shape_distance": ds[i],
            "size_distance": dz[i],
            "shape_close": i in close,
        }
        for i, t in enumerate(types)
    ]
    return NearestType(types[pick], pick, ds[pick], dz[pick], candidates)


# ----------------------------------------------------------------------------------------
# Updating (paper VI)


def _moments(rows: np.ndarray, mean: np.ndarray, cov: np.ndarray, n_default: int):
    """(n, sample mean, sample covariance) of a block: from the rows if any, else from the
    type's mean and covariance as if from ``n_default`` samples."""
    rows = rows[np.all(np.isfinite(rows), axis=1)] if len(rows) else rows
    if len(rows) >= 2:
        return len(rows), rows.mean(axis=0), np.atleast_2d(np.cov(rows, rowvar=False, ddof=1))
    return max(int(n_default), 2), np.asarray(mean, float), np.atleast_2d(cov)


def _add_sample(n: int, m: np.ndarray, C: np.ndarray, x: np.ndarray):
    """Moments after adding the sample ``x`` (``ddof=1``)."""
    n1 = n + 1
    d = x - m
    m1 = m + d / n1
    C1 = ((n - 1) * C + np.outer(d, d) * n / n1) / (n1 - 1)
    return n1, m1, C1


def _updated(t: ObjectType, row: np.ndarray):
    """The type's means (over objects) and sample moments with ``row`` added."""
    n_def = N_SEED + max(t.n_objects, 1) - 1
    S = t.samples
    n, m, C = _moments(S[:, :3] if len(S) else S, t.shape_mean, t.shape_cov, n_def)
    _, _, C_shape = _add_sample(n, m, C, row[:3])
    n, m, C = _moments(S[:, 3:4] if len(S) else S, [t.size_mean], [[t.size_std**2]], n_def)
    _, _, C_size = _add_sample(n, m, C, row[3:4])
    weight_known = math.isfinite(row[4])
    w_std = float(t.weight_std)
    if weight_known:
        Wrows = S[:, 4:5][np.isfinite(S[:, 4])] if len(S) else np.zeros((0, 1))
        if math.isfinite(t.weight_mean) and math.isfinite(t.weight_std):
            n, m, C = _moments(Wrows, [t.weight_mean], [[t.weight_std**2]], n_def)
            _, _, C_w = _add_sample(n, m, C, row[4:5])
            w_std = math.sqrt(max(float(C_w[0, 0]), 0.0))
        elif len(Wrows) >= 1:
            w_std = float(np.std(np.vstack([Wrows, row[4:5][None, :]]), ddof=1))
        else:
            w_std = math.nan
    # means over the real objects
    k = max(int(t.n_objects), 0)
    objects = t.objects
    if len(objects) == k and k > 0:
        allrows = np.vstack([objects, row[None, :]])
        mean_shape = allrows[:, :3].mean(axis=0)
        mean_size = float(allrows[:, 3].mean())
        w = allrows[:, 4][np.isfinite(allrows[:, 4])]
        mean_w = float(w.mean()) if len(w) else math.nan
    else:
        mean_shape = (k * t.shape_mean + row[:3]) / (k + 1)
        mean_size = (k * t.size_mean + row[3]) / (k + 1)
        if weight_known and math.isfinite(t.weight_mean):
            mean_w = (k * t.weight_mean + row[4]) / (k + 1)
        elif weight_known:
            mean_w = float(row[4])
        else:
            mean_w = t.weight_mean
    stds = {
        "length": math.sqrt(max(C_shape[0, 0], 0.0)),
        "width": math.sqrt(max(C_shape[1, 1], 0.0)),
        "height": math.sqrt(max(C_shape[2, 2], 0.0)),
        "size": math.sqrt(max(float(C_size[0, 0]), 0.0)),
        "weight": w_std,
    }
    means = {
        "length": float(mean_shape[0]),
        "width": float(mean_shape[1]),
        "height": float(mean_shape[2]),
        "size": float(mean_size),
        "weight": float(mean_w),
    }
    return means, stds, C_shape


class JoinCheck(NamedTuple):
    """:func:`join_check`'s answer.

    ``stds`` and ``means`` are the type's deviations and means with the object included;
    ``limits`` the thresholds in the features' units; ``ratios`` each deviation over its
    limit (> 1 fails); ``worst`` the feature with the largest ratio (the one that tells the
    object from the type the most, paper VI); ``material_ok`` whether the materials agree
    (True when no material was given)."""

    joins: bool
    stds: dict
    means: dict
    limits: dict
    ratios: dict
    worst: str
    material_ok: bool


def _row(lwh, size, weight) -> np.ndarray:
    return _feature_row({"length": lwh[0], "width": lwh[1], "height": lwh[2], "size": size, "weight": weight})


def join_check(
    t: ObjectType, lwh, size: float, weight: float | None = None, thresholds: Mapping | None = None,
    *, material: str | None = None,
) -> JoinCheck:
    """Whether an object may join the type: every deviation, recomputed with it, under its
    threshold (paper VI).

    The deviations are recomputed from the type's samples with the object's row added (the
    weight only when it is known: an unknown weight leaves the weight out of the test).
    ``thresholds`` map a feature to a largest coefficient of variation (a float, or
    ``{"relative": r}``: the deviation over the updated mean) or a largest deviation in the
    feature's unit (``{"absolute": a}``); unnamed features take :data:`DEFAULT_THRESHOLDS`.
    A deviation equal to its limit passes. An object of another ``material`` never joins.
    """
    row = _row(np.asarray(lwh, dtype=np.float64).reshape(3), size, weight)
    means, stds, _ = _updated(t, row)
    spec = dict(DEFAULT_THRESHOLDS)
    for key, value in (thresholds or {}).items():
        if key not in spec:
            raise ValueError(f"unknown feature '{key}' in thresholds; features: {', '.join(FEATURES)}")
        spec[key] = value
    limits, ratios = {}, {}
    for name in FEATURES:
        value, relative = _spec(spec[name], name, "threshold")
        limit = value * abs(means[name]) if relative else value
        limits[name] = limit
        s = stds[name]
        if name == "weight" and (weight is None or not math.isfinite(s)):
            ratios[name] = 0.0
        elif limit > 0:
            ratios[name] = s / limit
        else:
            ratios[name] = 0.0 if s == 0 else math.inf
    material_ok = material is None or get_material(material).name == get_material(t.material).name
    worst = max(FEATURES, key=lambda f: ratios[f])
    joins = material_ok and all(r <= 1.0 for r in ratios.values())
    return JoinCheck(joins, stds, means, limits, ratios, worst, material_ok)


def would_join(
    t: ObjectType, lwh, size: float, weight: float | None = None, thresholds: Mapping | None = None,
    *, material: str | None = None,
) -> tuple[bool, dict]:
    """``(joins, new_stds)``: :func:`join_check`'s verdict and the recomputed deviations."""
    c = join_check(t, lwh, size, weight, thresholds, material=material)
    return c.joins, c.stds


def absorb(
    t: ObjectType, lwh, size: float, weight: float | None = None, *, pregrasps: Sequence[Grasp] | None = None
) -> ObjectType:
    """Take an object into the type, in place, and return the type (paper VI).

    The object's features are averaged into the means (over the type's objects; an unknown
    weight leaves the weight mean as it is), its row is added to the samples and the
    deviations and the shape covariance are recomputed. ``pregrasps``, when given, replace
    the pregrasp set (re-condensing is :mod:`gkb.cluster`'s). The caller decides first with
    :func:`would_join`; absorb does not check the thresholds.
    """
    row = _row(np.asarray(lwh, dtype=np.float64).reshape(3), size, weight)
    means, stds, C_shape = _updated(t, row)
    t.shape_mean = np.array([means["length"], means["width"], means["height"]])
    t.shape_cov = 0.5 * (C_shape + C_shape.T)
    t.size_mean, t.size_std = means["size"], stds["size"]
    t.weight_mean, t.weight_std = means["weight"], stds["weight"]
    if len(t.objects) == t.n_objects:
        t.objects = np.vstack([t.objects, row[None, :]])
    if len(t.samples):
        t.samples = np.vstack([t.samples, row[None, :]])
    t.n_objects += 1
    if pregrasps is not None:
        t.pregrasps = list(pregrasps)
    return t


# ----------------------------------------------------------------------------------------
# Force look-up table (paper V.B)

#: Default weight bin edges, kg: the paper's objects weigh 30-600 g.
DEFAULT_WEIGHT_EDGES = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8, math.inf)


class ForceTable:
    """Finger force (N) by weight bin and material, learned from training results.

    Each cell (material, bin) keeps the forces it was given (the least force with which a
    training object's grasp held) and answers their median. :meth:`lookup` falls back, in
    this order, when the cell is empty:

    1. ``bin``: the cell's median;
    2. ``nearest bin``: the nearest non-empty bin of the same material (by bin index; on a
       tie the heavier bin, which errs on the side of holding), its median as it is;
    3. ``other material``: the other materials in the query's bin, or else in the nearest bin
       any material has, each median scaled by ``friction(other) / friction(query)`` (the
       grip force a weight needs goes as 1/mu), and the median of those taken;
    4. ``default``: the table is empty: ``default_force``.

    Args:
        edges: increasing bin edges in kg from 0; the last may be inf. Bin i is
            ``[edges[i], edges[i+1])``; a weight past the last edge goes to the last bin.
        default_force: the force of an empty table, N.
    """

    def __init__(self, edges: Sequence[float] = DEFAULT_WEIGHT_EDGES, default_force: float = 10.0):
        e = [float(v) for v in edges]
        if len(e) < 2 or any(not (b > a) for a, b in zip(e, e[1:])) or e[0] < 0 or math.isnan(e[-1]):
            raise ValueError(f"force table edges must increase from >= 0, not {list(edges)!r}")
        if not (math.isfinite(default_force) and default_force > 0):
            raise ValueError(f"default_force must be a finite number > 0 N, not {default_force!r}")
        self.edges = tuple(e)
        self.default_force = float(default_force)
        self._cells: dict[tuple[str, int], list[float]] = {}

    # -- filling -------------------------------------------------------------------------------
    @property
    def n_bins(self) -> int:
        return len(self.edges) - 1

    def bin_of(self, weight: float) -> int:
        """The bin of a weight (kg)."""
        w = float(weight)
        if not (math.isfinite(w) and w >= 0):
            raise ValueError(f"weight must be a finite number >= 0 kg, not {weight!r}")
        i = int(np.searchsorted(np.asarray(self.edges), w, side="right")) - 1
        return min(max(i, 0), self.n_bins - 1)

    def add(self, weight: float, material: str, force: float) -> None:
        """Record a training result: an object of ``weight`` and ``material`` held with ``force``."""
        f = float(force)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"force must be a finite number > 0 N, not {force!r}")
        key = (get_material(material).name, self.bin_of(weight))
        self._cells.setdefault(key, []).append(f)

    @classmethod
    def learn(cls, results: Iterable, edges: Sequence[float] = DEFAULT_WEIGHT_EDGES, default_force: float = 10.0):
        """A table from ``(weight, material, least holding force)`` triples."""
        table = cls(edges, default_force)
        for weight, material, force in results:
            table.add(weight, material, force)
        return table

    def cells(self) -> dict:
        """``{(material, bin): [forces]}``, a copy."""
        return {k: list(v) for k, v in sorted(self._cells.items())}

    def force(self, material: str, bin_index: int) -> float | None:
        """The cell's median force, None when empty."""
        v = self._cells.get((get_material(material).name, int(bin_index)))
        return float(np.median(v)) if v else None

    def __len__(self) -> int:
        return len(self._cells)

    # -- looking up --------------------------------------------------------------------------
    def lookup(self, weight: float, material: str) -> tuple[float, str]:
        """``(force, source)`` for an object; ``source`` names the fallback step used."""
        mat = get_material(material)
        b = self.bin_of(weight)
        f = self.force(mat.name, b)
        if f is not None:
            return f, "bin"
        same = sorted(
            (abs(i - b), -i) for (m, i) in self._cells if m == mat.name
        )
        if same:
            return float(self.force(mat.name, -same[0][1])), "nearest bin"
        if self._cells:
            bins = sorted({i for (_, i) in self._cells}, key=lambda i: (abs(i - b), -i))
            nb = bins[0]
            scaled = [
                float(np.median(v)) * get_material(m).friction / mat.friction
                for (m, i), v in self._cells.items()
                if i == nb and v
            ] if mat.friction > 0 else []
            if scaled:
                return float(np.median(scaled)), "other material"
        return self.default_force, "default"

    # -- JSON -----------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        """One row per non-empty cell: material, bin, lower and upper edge (None for inf),
        median force, count and the forces."""
        out = []
        for (m, i), v in sorted(self._cells.items()):
            out.append(
                {
                    "material": m,
                    "bin": i,
                    "lower": self.edges[i],
                    "upper": None if math.isinf(self.edges[i + 1]) else self.edges[i + 1],
                    "force": float(np.median(v)),
                    "n": len(v),
                    "forces": [float(x) for x in v],
                }
            )
        return out

    def to_dict(self) -> dict:
        return {
            "edges": [None if math.isinf(e) else e for e in self.edges],
            "default_force": self.default_force,
            "cells": [{k: r[k] for k in ("material", "bin", "forces")} for r in self.rows()],
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> "ForceTable":
        """The table of :meth:`to_dict`.

        Raises:
            ValueError: a missing key, bad edges, an unknown material, a bin out of range,
                a force that is not a finite number > 0.
        """
        if not isinstance(d, Mapping) or "edges" not in d:
            raise ValueError("a force table must be an object with 'edges'")
        if not isinstance(d["edges"], list):
            raise ValueError("force table edges must be a list")
        edges = [math.inf if e is None else e for e in d["edges"]]
        for e in edges:
            if isinstance(e, bool) or not isinstance(e, (int, float)):
                raise ValueError(f"force table edges must be numbers, not {e!r}")
        default = d.get("default_force", 10.0)
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise ValueError(f"default_force must be a number, not {default!r}")
        table = cls(edges, float(default))
        cells = d.get("cells", [])
        if not isinstance(cells, list):
            raise ValueError("force table cells must be a list")
        for c in cells:
            if not isinstance(c, Mapping) or not {"material", "bin", "forces"} <= set(c):
                raise ValueError("a force table cell needs material, bin and forces")
            i = c["bin"]
            if isinstance(i, bool) or not isinstance(i, int) or not (0 <= i < table.n_bins):
                raise ValueError(f"force table bin {i!r} is not in 0..{table.n_bins - 1}")
            if not isinstance(c["forces"], list) or not c["forces"]:
                raise ValueError("a force table cell's forces must be a non-empty list")
            try:
                m = get_material(c["material"]).name
            except Exception as exc:
                raise ValueError(str(exc)) from None
            for f in c["forces"]:
                if isinstance(f, bool) or not isinstance(f, (int, float)) or not (math.isfinite(f) and f > 0):
                    raise ValueError(f"force table forces must be finite numbers > 0 N, not {f!r}")
                table._cells.setdefault((m, i), []).append(float(f))
        return table

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, ForceTable)
            and self.edges == other.edges
            and self.default_force == other.default_force
            and self.cells() == other.cells()
        )

    def __repr__(self) -> str:
        return f"ForceTable({len(self._cells)} cells, {self.n_bins} bins)"
