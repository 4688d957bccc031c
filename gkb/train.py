"""Building the grasping knowledge base: training object types (paper IV and VII.A).

Each object of the training set seeds one object type:

1. **search** (:func:`gkb.search.search`, the paper's Algorithm 1): every good grasp of the
   object, with the least finger force with which it holds the object's weight;
2. **condense** (:func:`gkb.cluster.condense_grasps`): K-medoids for K = 2..6, K chosen by
   the Partition and Separation indices, the M most different grasps of each cluster kept,
   K*M in 10-15: the type's pregrasp set;
3. **seed the type** (:meth:`gkb.gkbtypes.ObjectType.from_training_object`): the object's
   features as the means, the deviations from 10 draws in the configured ranges;
4. **commit** it to the store (:class:`gkb.store.GraspStore`), with its contribution to the
   force look-up table, in one transaction.

:func:`train_object` does steps 1-3 on one loaded object; :func:`train_set` checks a whole
training set, builds its objects, trains them one after the other on one simulator and
commits each type as soon as it is trained: a run killed mid-way keeps the types committed
before, whole, and nothing of the object it was training.

The training set
----------------
A list of entries, the ``objects`` of ``conf/train/*.yaml`` or of a user's YAML file
(``train.file=PATH``: a mapping with ``objects:`` and optionally ``ranges``, ``thresholds``,
or just the list). An entry is an :class:`gkb.catalog.ObjectSpec` as a mapping::

    - name: my_mug                # default: the mesh file's stem
      mesh: meshes/mug.obj        # relative to the YAML file; shape 'mesh' is implied
      scale: 0.001                # optional: the mesh is in millimetres
      weight: 0.31                # kg, required, > 0
      material: ceramic           # required: a name of gkb.materials.MATERIALS
      com: [0.0, 0.0, 0.04]       # optional: centre of mass in the mesh frame, m
    - {name: block, shape: box, extents: [0.05, 0.05, 0.1], weight: 0.2, material: wood}

The paper inputs weight and material by hand (IV.A), so both are required here. Every entry
is checked (keys, shape, mesh file, material, weight, scale, com) and every object built
(mesh read and checked, convex pieces) before the first search starts; the first problem
is a one-line :class:`~gkb.errors.ConfigError` naming the entry.

The force look-up table
-----------------------
Each trained object adds one value to its (weight bin, material) cell: the median of the
least holding forces of its good grasps. A cell answers the median of its values.
"""

from __future__ import annotations

import logging
import math
import os
import sqlite3
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from gkb.cluster import DEFAULT_TARGET, DEFAULT_TOL, FEATURE_BLOCKS, condense_grasps
from gkb.errors import ConfigError, GkbError, finite_number, whole_number
from gkb.gkbtypes import (
    DEFAULT_RANGES,
    DEFAULT_THRESHOLDS,
    DEFAULT_WEIGHT_EDGES,
    FEATURES,
    ForceTable,
    ObjectType,
    features_of,
    resolve_half_widths,
)

__all__ = [
    "ClusterConfig",
    "LogProgress",
    "Progress",
    "StoreConfig",
    "TrainConfig",
    "TrainResult",
    "TrainSetResult",
    "build_training_objects",
    "load_training_set",
    "open_store",
    "training_specs",
    "train_object",
    "train_set",
]

log = logging.getLogger(__name__)

ENTRY_KEYS = ("name", "shape", "extents", "radius", "height", "mesh", "scale", "weight", "material", "com")
EXISTING = ("skip", "add")
PROGRESS = ("auto", "bar", "log", "none")


# ----------------------------------------------------------------------------------------
# Settings (the ``train``, ``store`` groups of the Hydra config)


@dataclass
class ClusterConfig:
    """Clustering and condensing the good grasps of an object (:mod:`gkb.cluster`)."""

    ks: list[int] = field(default_factory=lambda: [2, 3, 4, 5, 6])
    tol: float = DEFAULT_TOL
    target: list[int] = field(default_factory=lambda: list(DEFAULT_TARGET))
    method: str = "pam"
    weights: Optional[dict[str, float]] = None
    seed: int = 0

    def validate(self) -> None:
        whole = whole_number
        ks = self.ks
        if isinstance(ks, (str, bytes)) or not hasattr(ks, "__len__") or not len(ks) or not all(
                whole(k) and k >= 2 for k in ks):
            raise ConfigError(f"train.cluster.ks must be a list of whole numbers K >= 2, got {ks!r}")
        if not (isinstance(self.tol, (int, float)) and math.isfinite(self.tol) and self.tol >= 0):
            raise ConfigError(f"train.cluster.tol must be a number >= 0, got {self.tol}")
        t = self.target
        if (isinstance(t, (str, bytes)) or not hasattr(t, "__len__") or len(t) != 2 or not all(whole(v) for v in t)
                or not (1 <= t[0] <= t[1])):
            raise ConfigError(f"train.cluster.target must be [lo, hi], whole numbers with 1 <= lo <= hi, got {t!r}")
        if self.method not in ("pam", "alternate"):
            raise ConfigError(f"train.cluster.method must be 'pam' or 'alternate', got '{self.method}'")
        if self.weights is not None and not hasattr(self.weights, "keys"):
            raise ConfigError(f"train.cluster.weights must be a mapping of feature blocks to weights, got "
                              f"{self.weights!r}")
        for key in (self.weights or {}):
            if key not in FEATURE_BLOCKS:
                raise ConfigError(f"train.cluster.weights: unknown block '{key}'; blocks: {', '.join(FEATURE_BLOCKS)}")


@dataclass
class TrainConfig:
    """What to train and how (``train`` in the Hydra config; see ``conf/train/paper.yaml``)."""

    name: str = "paper"
    file: Optional[str] = None  # a YAML file of objects replacing ``objects``
    only: Any = None  # a name or a list of names to train (None: all)
    objects: list[Any] = field(default_factory=list)
    ranges: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_RANGES))
    thresholds: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_THRESHOLDS))
    cluster: ClusterConfig = field(default_factory=ClusterConfig)
    force_edges: list[Optional[float]] = field(
        default_factory=lambda: [None if math.isinf(e) else e for e in DEFAULT_WEIGHT_EDGES]
    )
    existing: str = "skip"  # an object whose name the store already has: skip it, or add another type
    seed: int = 0
    progress: str = "auto"  # auto (a bar on a terminal, else log lines) | bar | log | none
    log_every_s: float = 10.0
    share: Any = "auto"  # share grasp searches with the other jobs of a sweep (gkb.share): auto (jobs side by side) | true | false

    def validate(self) -> None:
        self.cluster.validate() if isinstance(self.cluster, ClusterConfig) else ClusterConfig(**dict(self.cluster)).validate()
        if self.existing not in EXISTING:
            raise ConfigError(f"train.existing must be one of {', '.join(EXISTING)}, got '{self.existing}'")
        if self.progress not in PROGRESS:
            raise ConfigError(f"train.progress must be one of {', '.join(PROGRESS)}, got '{self.progress}'")
        if not (isinstance(self.share, bool) or self.share == "auto"):
            raise ConfigError(f"train.share must be auto, true or false, got '{self.share}'")
        if not (finite_number(self.log_every_s) and self.log_every_s > 0):
            raise ConfigError(f"train.log_every_s must be a finite number > 0 s, got {self.log_every_s}")
        if not whole_number(self.seed) or self.seed < 0:
            raise ConfigError(f"train.seed must be a whole number >= 0, got {self.seed!r}")
        only = self.only
        if only is not None and not isinstance(only, str) and not (
                isinstance(only, (list, tuple)) or type(only).__name__ == "ListConfig"):
            raise ConfigError(f"train.only must be a name or a list of names, got {only!r}")
        if isinstance(self.force_edges, (str, bytes)) or not all(
                v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in self.force_edges):
            raise ConfigError(f"train.force_edges must be a list of weights (kg; null for the open end), got "
                              f"{self.force_edges!r}")
        check_seeding(self.ranges, self.thresholds)
        self.edges()

    def edges(self) -> tuple[float, ...]:
        """The force table's bin edges, ``None`` read as +inf; checked."""
        e = [math.inf if v is None else v for v in self.force_edges]
        try:
            return ForceTable(e).edges
        except ValueError as exc:
            raise ConfigError(f"train.force_edges: {exc}") from None

    def only_names(self) -> list[str] | None:
        if self.only is None:
            return None
        if isinstance(self.only, str):
            return [self.only]
        return [str(v) for v in self.only]


@dataclass
class StoreConfig:
    """Where the knowledge base lives (``store`` in the Hydra config)."""

    path: str = "gkb.sqlite"  # relative to the directory gkb is started in
    timeout: float = 60.0  # s a write waits for another process's write


def check_seeding(ranges: Mapping | None, thresholds: Mapping | None) -> None:
    """One-line errors for seeding ranges or join thresholds that name an unknown feature or
    are not numbers >= 0 (a relative range must stay below 1: the draws must stay > 0)."""
    for what, spec in (("ranges", ranges), ("thresholds", thresholds)):
        for key, value in dict(spec or {}).items():
            if key not in FEATURES:
                raise ConfigError(f"train.{what}: unknown feature '{key}'; features: {', '.join(FEATURES)}")
            try:
                resolve_half_widths(np.ones(5), {key: _plain(value)})
            except ValueError as exc:
                text = str(exc) if what == "ranges" else str(exc).replace(f"range '{key}' ", "")
                raise ConfigError(f"train.{what}.{key}: {text}") from None
            if what == "ranges" and not isinstance(_plain(value), Mapping) and float(value) >= 1.0:
                raise ConfigError(f"train.ranges.{key} must be < 1 (a relative half-width), got {value}")


def _plain(value):
    """OmegaConf containers as plain Python."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(value, (DictConfig, ListConfig)):
            return OmegaConf.to_container(value, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    return value


# ----------------------------------------------------------------------------------------
# The training set


def _entry_error(index: int, name: str | None, source: str, problem: str, kind: str = "training") -> ConfigError:
    who = f"'{name}'" if name else f"#{index + 1}"
    return ConfigError(f"{kind} object {who} (entry {index + 1} of {source}): {problem}")


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def training_specs(entries: Sequence, *, base_dir: str | os.PathLike | None = None, source: str = "train.objects",
                   kind: str = "training"):
    """Check every entry of a training set and return their :class:`~gkb.catalog.ObjectSpec`.

    Relative mesh paths are taken from ``base_dir`` (the YAML file's folder; default the
    working directory). Raises a one-line :class:`ConfigError` naming the first bad entry:
    not a mapping, an unknown key, an unknown shape, a missing mesh file, a missing or
    unknown material, a missing, zero or negative weight, a bad scale, com or dimension, a
    duplicate name. An empty set is an error too. ``kind`` names the set in the errors
    (the main job's novel set has the same format: ``"novel"``).
    """
    from gkb.catalog import SHAPES, ObjectSpec, check_entry
    from gkb.materials import get_material

    def bad(index, name, problem):
        return _entry_error(index, name, source, problem, kind)

    entries = _plain(entries)
    if entries is None or isinstance(entries, (str, bytes)) or not isinstance(entries, Sequence):
        raise ConfigError(f"{source}: the {kind} set must be a list of objects, not {type(entries).__name__}")
    if not entries:
        raise ConfigError(f"{source}: the {kind} set has no objects")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    specs, seen = [], {}
    for i, e in enumerate(entries):
        name = check_entry(i, e, ENTRY_KEYS, bad)
        e = dict(e)
        if e.get("mesh") and e.get("shape") not in (None, "mesh"):
            raise bad(i, name, f"gives both shape '{e['shape']}' and a mesh: one or the other")
        shape = e.get("shape") or ("mesh" if e.get("mesh") else None)
        if shape is None:
            raise bad(i, name, f"needs a mesh (mesh: PATH) or a shape ({', '.join(s for s in SHAPES if s != 'mesh')})")
        if shape not in SHAPES:
            raise bad(i, name, f"unknown shape '{shape}'; known: {', '.join(SHAPES)}")
        mesh = None
        if shape == "mesh":
            if not e.get("mesh"):
                raise bad(i, name, "shape 'mesh' needs mesh: PATH")
            from gkb.resources import ASSET_SCHEME, resolve_path

            text = str(e["mesh"])
            try:  # assets://REL names a file shipped with gkb; other paths are the user's
                p = Path(resolve_path(text)) if text.startswith(ASSET_SCHEME) else Path(os.path.expanduser(text))
            except FileNotFoundError as exc:
                raise bad(i, name, str(exc)) from None
            if not p.is_absolute():
                p = base / p
            name = name or p.stem
            if p.is_dir():
                raise bad(i, name, f"mesh file '{p}' is a directory, not a mesh file")
            if not p.is_file():
                raise bad(i, name, f"mesh file '{p}' does not exist")
            mesh = str(p)
        name = str(name or f"object{i + 1}")
        if name in seen:
            raise bad(i, name, f"the name is used by entry {seen[name] + 1} too")
        if "material" not in e or e["material"] is None:
            raise bad(i, name, "needs a material (material: NAME)")
        try:
            material = get_material(e["material"]).name
        except GkbError as exc:
            raise bad(i, name, str(exc)) from None
        if "weight" not in e or e["weight"] is None:
            raise bad(i, name, "needs a weight in kg (weight: W > 0)")
        if not _positive(e["weight"]):
            raise bad(i, name, f"weight must be a number > 0 kg, got {e['weight']!r}")
        scale = e.get("scale", 1.0)
        if not _positive(scale):
            raise bad(i, name, f"scale must be a number > 0, got {scale!r}")
        com = e.get("com")
        if com is not None:
            if isinstance(com, (str, bytes)) or not isinstance(com, Sequence) or len(com) != 3 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in com
            ):
                raise bad(i, name, f"com must be 3 numbers (m), got {com!r}")
            com = [float(v) for v in com]
        kw: dict[str, Any] = {}
        if shape == "box":
            ext = e.get("extents")
            if ext is None or isinstance(ext, (str, bytes)) or not isinstance(ext, Sequence) or len(ext) != 3 or not all(
                _positive(v) for v in ext
            ):
                raise bad(i, name, f"a box needs extents: [x, y, z] > 0 m, got {ext!r}")
            kw["extents"] = [float(v) for v in ext]
        elif shape == "cylinder":
            for key in ("radius", "height"):
                if not _positive(e.get(key)):
                    raise bad(i, name, f"a cylinder needs {key} > 0 m, got {e.get(key)!r}")
                kw[key] = float(e[key])
        seen[name] = i
        specs.append(ObjectSpec(name=name, shape=shape, mesh=mesh, scale=float(scale), weight=float(e["weight"]),
                                material=material, com=com, **kw))
    return specs


def load_training_set(settings: TrainConfig, *, cwd: str | os.PathLike | None = None):
    """``(specs, settings, source)``: the checked training set a :class:`TrainConfig` names.

    With ``settings.file`` the objects (and any ``ranges``, ``thresholds`` given there) come
    from that YAML file (relative to ``cwd``), its mesh paths relative to the file; else from
    ``settings.objects``, mesh paths relative to ``cwd``. ``settings.only`` selects objects
    by name (an unknown name is an error). The returned settings carry the file's ranges and
    thresholds.
    """
    import dataclasses

    cwd = Path(cwd) if cwd is not None else Path.cwd()
    if settings.file:
        import yaml

        path = Path(os.path.expanduser(str(settings.file)))
        path = path if path.is_absolute() else cwd / path
        source = str(path)
        if not path.is_file():
            raise ConfigError(f"train.file: '{path}' does not exist")
        try:
            doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            first = " ".join(str(exc).split())
            raise ConfigError(f"train.file '{path}' is not readable YAML: {first}") from None
        if isinstance(doc, list):
            doc = {"objects": doc}
        if not isinstance(doc, dict) or "objects" not in doc:
            raise ConfigError(f"train.file '{path}' must hold a list of objects or a mapping with 'objects:'")
        extra = sorted(set(doc) - {"objects", "ranges", "thresholds"})
        if extra:
            raise ConfigError(f"train.file '{path}': unknown keys {extra}; known: objects, ranges, thresholds")
        ranges = dict(settings.ranges)
        ranges.update(doc.get("ranges") or {})
        thresholds = dict(settings.thresholds)
        thresholds.update(doc.get("thresholds") or {})
        check_seeding(ranges, thresholds)
        settings = dataclasses.replace(settings, ranges=ranges, thresholds=thresholds)
        specs = training_specs(doc["objects"], base_dir=path.parent, source=source)
    else:
        source = f"train '{settings.name}'"
        specs = training_specs(settings.objects, base_dir=cwd, source=source)
    only = settings.only_names()
    if only is not None:
        names = [s.name for s in specs]
        missing = [n for n in only if n not in names]
        if missing:
            raise ConfigError(f"train.only: no object {', '.join(repr(m) for m in missing)} in {source}; "
                              f"objects: {', '.join(names)}")
    return specs, settings, source


def build_training_objects(specs, hand, *, cache_dir=None, source: str = "the training set", kind: str = "training",
                           min_length: float = 0.015, seconds: list | None = None) -> list:
    """Build every object (mesh read and checked, the hand able to grasp it and, at least
    ``min_length`` m long, hold it; convex pieces); the first failure is a one-line
    :class:`ConfigError` naming the entry (``kind`` as in :func:`training_specs`). Each
    object's building time is appended to ``seconds`` when given."""
    from gkb.catalog import build_object
    from gkb.decompose import decompose
    from gkb.novel import check_graspable

    objects = []
    for i, spec in enumerate(specs):
        t0 = time.perf_counter()
        try:
            obj = build_object(spec, hand, decompose=False)
            check_graspable(obj, hand, min_length)  # before CoACD: an object out of the hand's range is an error
            obj.pieces = decompose(obj.mesh, cache_dir=cache_dir, name=obj.name)
        except GkbError as exc:
            text = str(exc).replace("object.scale=", "scale: ")  # an entry's key, not the object group's
            text = text.removeprefix(f"object '{spec.name}': ")  # the entry is named once
            raise _entry_error(i, spec.name, source, text, kind) from None
        objects.append(obj)
        if seconds is not None:
            seconds.append(time.perf_counter() - t0)
    return objects


# ----------------------------------------------------------------------------------------
# Progress


class Progress:
    """What training reports as it goes; the default reports nothing."""

    def object_start(self, index: int, total: int, obj) -> None:
        """Object ``index`` (0-based) of ``total`` starts training."""

    def object_skipped(self, index: int, total: int, result: "TrainResult", obj=None) -> None:
        """Object ``index`` is not trained (``result.skipped``: the store has its type). By
        default reported as an object that starts and ends at once."""
        if obj is not None:
            self.object_start(index, total, obj)
        self.object_end(result)

    def search(self, done: int, total: int, elapsed: float) -> None:
        """``done`` of the object's ``total`` approaches searched, ``elapsed`` s into its search."""

    def object_end(self, result: "TrainResult") -> None:
        """The object is trained (or skipped, or had no good grasp)."""


class LogProgress(Progress):
    """Log lines: one when an object starts, one every ``every_s`` seconds of its search,
    one with its result (for sweeps and logs, where a bar would garble)."""

    def __init__(self, every_s: float = 10.0, logger: logging.Logger | None = None):
        self.every_s = float(every_s)
        self.log = logger or log
        self._next = 0.0
        self._name = ""
        self._tag = ""

    def object_start(self, index: int, total: int, obj) -> None:
        self._name = obj.name
        self._tag = f"[{index + 1}/{total}]"
        self._next = self.every_s
        self.log.info("%s training %s (%s, %.0f g, size %.2f)", self._tag, obj.name, obj.material.name,
                      1000 * obj.weight, obj.size)

    def search(self, done: int, total: int, elapsed: float) -> None:
        if elapsed >= self._next:
            self._next = elapsed + self.every_s
            self.log.info("%s %s: %d/%d approaches searched, %.0f s", self._tag, self._name, done, total, elapsed)

    def object_skipped(self, index: int, total: int, result: "TrainResult", obj=None) -> None:
        self.log.info("[%d/%d] %s", index + 1, total, result.warning)  # not "training" it first

    def object_end(self, result: "TrainResult") -> None:
        if result.type is not None or result.skipped:  # a missing type is logged as a warning already
            self.log.info("%s %s: %s", self._tag, result.name, result.describe())


# ----------------------------------------------------------------------------------------
# Training one object


@dataclass
class TrainResult:
    """What training one object gave (one row of the paper's Tables III and IV)."""

    name: str
    features: dict
    type: ObjectType | None  # None: no good grasp, or skipped
    n_good: int  # good grasps found (Table III)
    executed: int  # grasps executed by the search
    hold_tests: int
    approaches: int
    search_s: float
    condense_s: float
    train_s: float  # search + clustering + condensing + seeding (Table IV's training time)
    first_good_s: float | None  # time to the first good grasp from scratch (Table IV)
    throughput: float  # grasps executed per second of search work
    force: float | None = None  # the force-table value: median least holding force, N
    condense: dict | None = None  # k, m, the K table, cluster sizes (gkb.cluster.condense_grasps)
    epsilons: list[float] = field(default_factory=list, repr=False)  # of every executed grasp
    least_forces: list[float] = field(default_factory=list, repr=False)  # of every good grasp
    warning: str = ""
    skipped: bool = False
    type_id: int | None = None
    units_by_others: int = 0  # search units other jobs of a sweep ran (gkb.share)

    def describe(self) -> str:
        if self.skipped:
            return self.warning or "skipped"
        if self.type is None:
            return self.warning
        return (f"{self.n_good} good grasps of {self.executed} executed, {len(self.type.pregrasps)} pregrasps "
                f"(K={self.condense['k']}, M={self.condense['m']}), trained in {self.train_s:.1f} s"
                + (f", type {self.type_id}" if self.type_id is not None else ""))

    def summary(self) -> dict:
        """JSON-safe, without the per-grasp lists."""
        c = self.condense or {}
        return {
            "name": self.name,
            "features": self.features,
            "type_id": self.type_id,
            "skipped": self.skipped,
            "warning": self.warning,
            "n_good_grasps": self.n_good,
            "n_pregrasps": len(self.type.pregrasps) if self.type is not None else 0,
            "executed": self.executed,
            "hold_tests": self.hold_tests,
            "approaches": self.approaches,
            "time_s": {"search": self.search_s, "condense": self.condense_s, "train": self.train_s,
                       "first_good": self.first_good_s},
            "throughput": self.throughput,
            "units_by_others": self.units_by_others,
            "force": self.force,
            "cluster": {k: c.get(k) for k in ("k", "m", "table", "cluster_sizes")} if c else None,
        }


def to_box_frame(g, obj):
    """The grasp ``g`` (hand pose in ``obj``'s mesh frame) with its pose in the object's box
    frame B, as object types keep their pregrasps (:mod:`gkb.gkbtypes`)."""
    from dataclasses import replace

    from gkb.transforms import inv

    return replace(g, X_OH=inv(np.asarray(obj.obb.X_OB)) @ np.asarray(g.X_OH))


def _with_volume(sim, g):
    """The grasp with its GWS volume, from executing it again (only the kept grasps pay for
    the 6-D hull)."""
    from dataclasses import replace

    from gkb.closing import grasp_volume

    out = sim.execute(sim.X_WO @ np.asarray(g.X_OH), g.spread, g.forces)
    return replace(g, volume=grasp_volume(sim, out) if not out.failed else 0.0)


def train_object(sim, obj, search_cfg=None, hold_cfg=None, cluster: ClusterConfig | None = None, rng=None, *,
                 ranges: Mapping | None = None, progress: Progress | None = None, runner=None) -> TrainResult:
    """Train one object: search, condense, seed its type (no store involved).

    ``obj`` is loaded into ``sim`` unless it is already its object. ``rng`` (a
    ``numpy.random.Generator`` or a seed) draws the seeding samples; ``ranges`` are their
    half-widths (default :data:`gkb.gkbtypes.DEFAULT_RANGES`). ``runner`` runs the search's
    units (:func:`gkb.search.search`; :func:`gkb.share.shared_runner`). When no grasp is good
    the result has ``type`` None and a ``warning``.
    """
    from gkb.search import SearchConfig, search

    search_cfg = search_cfg or SearchConfig()
    cluster = cluster or ClusterConfig()
    progress = progress or Progress()
    if getattr(sim, "obj", None) is not obj:
        sim.load_object(obj)
    t0 = time.perf_counter()

    def on_search(done: int, total: int) -> None:
        progress.search(done, total, time.perf_counter() - t0)

    r = search(sim, obj, search_cfg, hold_cfg, progress=on_search, volumes=False, runner=runner)
    feats = features_of(obj)
    common = dict(
        name=obj.name, features=feats, n_good=len(r.grasps), executed=r.executed, hold_tests=r.hold_tests,
        approaches=r.approaches, search_s=r.time_s, first_good_s=r.time_to_first_good_s,
        throughput=r.throughput, epsilons=[float(e) for e in r.epsilons],
    )
    if not r.grasps:
        warning = (f"no grasp of {obj.name} passed epsilon >= {search_cfg.epsilon_threshold:g}"
                   + (" and the hold test" if search_cfg.hold_check else "")
                   + f" ({r.executed} executed): no type stored")
        return TrainResult(type=None, condense_s=0.0, train_s=time.perf_counter() - t0, warning=warning, **common)
    t1 = time.perf_counter()
    indices, report = condense_grasps(
        r.grasps, obj, hand=sim.hand, ks=list(cluster.ks), tol=float(cluster.tol),
        target=(int(cluster.target[0]), int(cluster.target[1])), seed=int(cluster.seed), method=cluster.method,
        weights=_plain(cluster.weights),
    )
    pregrasps = [to_box_frame(_with_volume(sim, r.grasps[int(i)]), obj) for i in indices]
    t = ObjectType.from_training_object(obj, pregrasps=pregrasps, ranges=_plain(ranges), rng=rng, name=obj.name,
                                        n_good_grasps=len(r.grasps))
    t2 = time.perf_counter()
    t.stats = {"backend": getattr(sim, "name", ""), "train_s": t2 - t0, "search_s": r.time_s,
               "first_good_s": r.time_to_first_good_s, "evaluations_to_first_good": r.evaluations_to_first_good,
               "executed": r.executed, "hold_tests": r.hold_tests, "absorbed": []}
    least = [float(g.forces[0]) for g in r.grasps]
    return TrainResult(type=t, condense_s=t2 - t1, train_s=t2 - t0, force=float(np.median(least)), condense=report,
                       least_forces=least, **common)


# ----------------------------------------------------------------------------------------
# Training a set into a store


@dataclass
class TrainSetResult:
    results: list[TrainResult]
    store: str
    run_id: int | None  # None when nothing was committed
    time_s: float
    warnings: list[str] = field(default_factory=list)

    @property
    def type_ids(self) -> list[int]:
        return [r.type_id for r in self.results if r.type_id is not None]


def open_store(path, timeout: float = 60.0):
    """The :class:`gkb.store.GraspStore` at ``path`` (created when missing); processes that
    create one store at once wait for each other (see ``GraspStore``)."""
    from gkb.store import GraspStore

    return GraspStore(path, timeout=timeout)


class _Run:
    """The run record of a training: written with its first type, in that type's transaction."""

    def __init__(self, fields: dict):
        self.fields = fields
        self.id: int | None = None


def _stored_names(store) -> set[str]:
    return {str(r[0]) for r in store._sql(lambda: store.con.execute("SELECT name FROM types").fetchall())}


def _commit(store, t: ObjectType, result: TrainResult, run: _Run, edges, existing: str) -> int | None:
    """Add the type, its force-table value and (first time) the run, in one transaction.

    Returns the type's id, or None when ``existing`` is 'skip' and another process stored a
    type of that name meanwhile (nothing is written then)."""
    import json

    from gkb.store import _json

    v = store._valid(t)

    def go():
        with store._write() as con:
            if existing == "skip" and con.execute("SELECT 1 FROM types WHERE name = ?", (t.name,)).fetchone():
                return None, None
            run_id = run.id
            if run_id is None:
                f = run.fields
                run_id = store._insert_run(con, "train", f["backend"], f["hand"], f["source"],
                                           _json(json.loads(json.dumps(f["config"], default=str))),
                                           started=f["started"])
            tid = store._insert_type(con, v, run_id)
            ft = store._load_force_table(con)
            if not len(ft) and ft.edges != edges:
                ft = ForceTable(edges, ft.default_force)
            ft.add(result.features["weight"], v.material, result.force)
            store._write_force_table(con, ft)
            return tid, run_id

    tid, run_id = store._sql(go)
    if run_id is not None:
        run.id = run_id
    return tid


def _open_board(store_path, backend: str, sim_options, hand, sim):
    """(the store's search board, this job's share key), or None when the board cannot be
    opened (sharing is then off, with a warning: training goes on alone)."""
    from gkb.share import Board, board_path, share_key

    try:
        return Board(board_path(store_path)), share_key(backend, sim_options, hand, sim)
    except (sqlite3.Error, OSError) as exc:
        log.warning("training alone: the search board %s cannot be used (%s)", board_path(store_path), exc)
        return None


def _help(board, sim) -> None:
    """Run units of the other jobs' searches (this job's own types are stored and its run
    finished). A failure here ends the helping, not the job: the owners run what is left."""
    from gkb.share import help_searches

    try:
        helped = help_searches(board[0], board[1], sim)
    except (GkbError, sqlite3.Error, OSError) as exc:  # the job's own work is stored: it ends well
        log.warning("stopped helping the other jobs: %s", exc)
        return
    for name, (k, seconds) in helped.items():
        log.info("helped another job train %s: %d search unit%s (%.1f s)", name, k, "" if k == 1 else "s", seconds)


def train_set(specs_or_settings, *, backend: str, hand, store_path, search_cfg=None, hold_cfg=None,
              settings: TrainConfig | None = None, sim_options: dict | None = None, cache_dir=None,
              progress: Progress | None = None, run_config: Mapping | None = None, store_timeout: float = 60.0,
              cwd=None, sim=None, share: bool = False) -> TrainSetResult:
    """Train a training set into the store at ``store_path``, one transaction per type.

    ``specs_or_settings`` is a :class:`TrainConfig` (its objects or file, ``only``, ranges,
    cluster settings and force-table edges are used) or a list of entries/specs (trained
    with ``settings``, default :class:`TrainConfig`). Before the first search: every entry is
    checked, every object built, the store opened (a bad store file is a one-line
    :class:`gkb.store.StoreError`, the file untouched) and its force table's bins compared
    with the configured ones. Then each object is trained on one simulator of ``backend``
    (or ``sim``) and its type committed with its force-table value; the run is recorded with
    the first type. An object without a good grasp is logged as a warning and stores
    nothing; with ``settings.existing == 'skip'`` an object whose name the store already has
    is not trained again.

    With ``share``, each search's units are published on the store's board
    (:mod:`gkb.share`) for other processes training into the same store, and once its own
    objects are done this process runs units of their searches until none is left.
    """
    from gkb.plugins import create_simulator
    from gkb.store import _now

    t_start = time.perf_counter()
    if isinstance(specs_or_settings, TrainConfig):
        settings = specs_or_settings
        specs, settings, source = load_training_set(settings, cwd=cwd)
    else:
        settings = settings or TrainConfig()
        specs_in = list(specs_or_settings)
        from gkb.catalog import ObjectSpec

        if all(isinstance(s, ObjectSpec) for s in specs_in):
            specs, source = specs_in, "the training set"
        else:
            source = "the training set"
            specs = training_specs(specs_in, base_dir=cwd, source=source)
    settings.validate()
    edges = settings.edges()
    names = [s.name for s in specs]
    only = settings.only_names()
    chosen = [i for i, n in enumerate(names) if only is None or n in only]
    progress = progress or Progress()
    built = build_training_objects([specs[i] for i in chosen], hand, cache_dir=cache_dir, source=source)
    results: list[TrainResult] = []
    warnings: list[str] = []
    with open_store(store_path, store_timeout) as store:
        store.check_writable()  # a store that cannot take the types fails now, not after the search
        ft = store.force_table()
        if len(ft) and ft.edges != edges:
            raise ConfigError(f"train.force_edges {list(settings.force_edges)} differ from the force table bins of "
                              f"store '{store.path}' ({[None if math.isinf(e) else e for e in ft.edges]})")
        run = _Run({"started": _now(), "backend": backend, "hand": hand.name, "source": source,
                    "config": dict(run_config or {})})
        own_sim = sim is None
        sim = create_simulator(backend, hand, sim_options) if own_sim else sim
        board = _open_board(store.path, backend, sim_options, hand, sim) if share else None
        try:
            for n, (i, obj) in enumerate(zip(chosen, built)):
                if settings.existing == "skip" and obj.name in _stored_names(store):
                    res = TrainResult(name=obj.name, features=features_of(obj), type=None, n_good=0, executed=0,
                                      hold_tests=0, approaches=0, search_s=0.0, condense_s=0.0, train_s=0.0,
                                      first_good_s=None, throughput=0.0, skipped=True,
                                      warning=f"{obj.name}: the store has a type of this name already: not trained "
                                              "(train.existing=add trains it again)")
                    results.append(res)
                    progress.object_skipped(n, len(built), res, obj)
                    continue
                progress.object_start(n, len(built), obj)
                rng = np.random.default_rng([int(settings.seed), int(i)])
                runner = None
                if board is not None:
                    from gkb.hold import HoldConfig
                    from gkb.search import SearchConfig
                    from gkb.share import search_spec, shared_runner

                    spec = search_spec(obj, search_cfg or SearchConfig(), hold_cfg or HoldConfig(), volumes=False)
                    runner = shared_runner(board[0], board[1], spec, name=obj.name)
                res = train_object(sim, obj, search_cfg, hold_cfg, settings.cluster, rng, ranges=settings.ranges,
                                   progress=progress, runner=runner)
                if runner is not None and runner.remote:
                    res.units_by_others = runner.remote
                    log.info("training object %s: %d of its %d search units run by other jobs", obj.name,
                             runner.remote, res.approaches)
                if res.type is None:
                    log.warning("training object %s: %s", obj.name, res.warning)
                    warnings.append(res.warning)
                else:
                    tid = _commit(store, res.type, res, run, edges, settings.existing)
                    if tid is None:
                        res.skipped = True
                        res.warning = f"{obj.name}: another process stored a type of this name meanwhile: not stored"
                        log.warning("training object %s: %s", obj.name, res.warning)
                    else:
                        res.type_id = tid
                        res.type.id = tid
                results.append(res)
                progress.object_end(res)
            if run.id is not None:
                store.finish_run(run.id)
            time_s = time.perf_counter() - t_start
            if board is not None:
                _help(board, sim)
        finally:
            if board is not None:
                board[0].close()
            if own_sim:
                sim.close()
        return TrainSetResult(results, str(store.path), run.id, time_s, warnings)
