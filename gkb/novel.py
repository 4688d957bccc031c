"""Grasping a novel object with the knowledge base, and learning from it (paper V and VI).

:func:`grasp_novel` takes an object the base has never seen, loaded in a simulator with its
scene (support and obstacles), and the base's types:

1. **classify** it to its nearest type, shape first and then size
   (:func:`gkb.gkbtypes.nearest_type`); every type's two distances are reported;
2. **carry the type's pregrasps** to the object (:func:`transfer_grasp`): a pregrasp is kept
   in its type's box frame B; the hand's position is scaled with the box, from the type's
   mean extents to the object's, and moved along its approach so that the palm keeps its
   gap to the box. A box frame is defined up to a half turn about each of its axes (and, for
   sides of nearly equal length, a quarter turn exchanging them), so each pregrasp also gives
   its copies under the box's symmetries (``symmetric``, :func:`box_symmetries`): the same
   grasp taken from the other sides;
3. **drop the blocked ones**: the open hand must reach the grasp along its approach without
   touching an obstacle or the support (:meth:`gkb.scene.Scene.free_start`): a start clear of
   them, at the grasp or backed off along the approach by up to ``obstacle_backoff``, with the
   ``approach_check`` metres behind it clear too. A pregrasp without one is not tried; the
   rest are tried best stored epsilon first: those the open hand reaches and whose hand
   closed as stored stays clear, then those whose closed hand would meet an obstacle
   (closing, a finger stops where it meets an obstacle, as at the object: a weaker grasp),
   then those that must start backed off from the grasp (the palm cannot reach the object);
4. **set the finger force** from the object's weight and material when they are known: the
   pregrasp's least holding force on its training object, scaled by the weight ratio and the
   friction ratio, times ``force_safety``; from the learned look-up table
   (:class:`gkb.gkbtypes.ForceTable`) when they are not (the type's mean weight and material
   stand in for what is unknown);
5. **execute and adjust**: a grasp is good when its epsilon reaches the threshold and it
   passes the hold test. The collision-free pregrasps are executed as they are, a batch of
   ``probe`` at a time; when none of a batch is good, a first-improvement hill climb over the spread, the
   approach (advance or retreat along it, shift across it, tilt it, roll about it) and the
   force looks for a good one: a neighbour that raises epsilon (or, short of force closure,
   brings the grasp wrench space nearer the origin) is taken; a grasp whose
   epsilon is good but does not hold gets more force. The climbs start from the batch's most
   promising grasps (highest epsilon, or nearest force closure) and, at a local maximum,
   restart from the next; then the next batch follows, until a good grasp is found or ``budget``
   executions are spent (the result says which). When the nearest type's pregrasps are
   spent, those of the next ``neighbour_types - 1`` types by shape distance follow (a
   database planner's few nearest neighbours): the result names the type the grasp came from.

Counting: an *evaluation* is one execution of a grasp (the fingers closed and the grasp
scored); *adjustment steps* are the grasps tried after the first one, each an adjustment of
spread, approach or force, or the next pregrasp: a first pregrasp that is good takes 0 steps.
Hold tests are counted apart. ``time_s`` runs from the start of the classification to the
first good grasp (the convex decomposition is timed apart, by the caller).

:func:`learn` then updates the base (paper VI): the object joins the type it was classified
to when every deviation recomputed with it stays under its threshold and the materials agree
(:func:`gkb.gkbtypes.join_check`); classification sees shape and size only, so when that
type refuses it the nearest types of its own material (by shape, ``neighbour_types - 1`` of
them) are asked in turn. Joining, the means and deviations take it in, and its good grasps
join the pregrasp set, which is condensed again (:func:`gkb.cluster.condense_grasps`).
Otherwise a new type is trained from it with a fresh exhaustive search
(:func:`gkb.train.train_object`), named after it and noting the feature that tells it most
from its nearest type; when that search finds nothing but the base's grasp was good, the new
type keeps that grasp. Either change is one transaction of the store.
"""

from __future__ import annotations

import logging
import math
import time
import weakref
from dataclasses import dataclass, field, replace

import numpy as np

from gkb.errors import ConfigError, GkbError, finite_number, whole_number
from gkb.gkbtypes import (
    DEFAULT_THRESHOLDS,
    ForceTable,
    ObjectType,
    features_of,
    join_check,
    nearest_type,
    shape_distance,
)
from gkb.materials import get_material
from gkb.grasp import Grasp, GraspOutcome, HoldResult
from gkb.closing import wrench_inputs
from gkb.hold import HoldConfig
from gkb.quality import wrench_space_gap
from gkb.scene import Scene, boxes_overlap, hand_boxes
from gkb.search import palm_contact_pose
from gkb.transforms import axis_angle, check_pose, inv, make_pose

log = logging.getLogger(__name__)

__all__ = ["Candidate", "GraspSettings", "NovelResult", "box_symmetries", "candidates_for", "check_graspable", "graspable_problem",
           "grasp_novel", "learn", "planner_force", "transfer_grasp"]


def box_symmetries(extents, tol: float = 0.1) -> list[np.ndarray]:
    """The rotations (4x4) that map a box of ``extents`` onto itself, up to ``tol``.

    A box frame fits its box four ways: the identity and the half turns about its three
    axes. When two sides are within ``tol`` (relative) of each other, the quarter turns
    that exchange them fit too (a cube: all 24 rotations of the octahedral group). The
    identity comes first, then the half turns, then the rest.
    """
    import itertools

    e = np.asarray(extents, dtype=np.float64).reshape(3)
    out = []
    for perm in itertools.permutations(range(3)):
        if any(abs(e[i] - e[j]) > tol * max(e[i], e[j]) for i, j in enumerate(perm)):
            continue
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            for i, j in enumerate(perm):
                R[j, i] = signs[i]
            if np.linalg.det(R) > 0:
                moved = sum(1 for i, j in enumerate(perm) if i != j)
                out.append((moved, -sum(signs), len(out), make_pose(R)))
    out.sort(key=lambda x: x[:3])
    return [x[3] for x in out]


@dataclass
class GraspSettings:
    """How a novel object is grasped (the ``grasp`` group of the Hydra config)."""

    budget: int = 300  # grasp executions before giving up
    epsilon_threshold: float | None = None  # None: the search's (search.epsilon_threshold)
    symmetric: bool = True  # try each pregrasp's copies under the object box's symmetries too
    approach_check: float = 0.10  # m back along the approach that must be free of obstacles
    obstacle_margin: float = 0.002  # m: the hand must stay this far from obstacles
    spread_step_deg: float = 10.0
    shift: float = 0.005  # m: one step along or across the approach
    tilt_deg: float = 8.0
    roll_deg: float = 15.0
    force_step: float = 2.0  # N: the grid of more force for a grasp of good epsilon that does not hold
    force_safety: float = 1.5  # times the scaled least holding force
    snap_travel: float = 0.05  # m along the approach the palm may move to touch the object
    backoff_step: float = 0.005  # m: a start the open hand penetrates is backed off by this
    backoff_max: float = 0.03  # m at most back or forth along the approach to start clear of the object
    # m at most to start clear of obstacles; None: the open hand's reach to its distal joints
    # (80 mm on the Barrett): from farther back only the distal links could reach the object
    obstacle_backoff: float | None = None
    probe: int = 8  # pregrasps executed as they are before the climbs start from the best of them
    neighbour_types: int = 3  # types whose pregrasps are tried: the nearest, then the next by shape
    repair_shifts: list = field(default_factory=lambda: [0.01, 0.02, 0.03])  # m, for blocked pregrasps
    shape_margin: float = 1.0  # nearest_type's margin (Mahalanobis units)
    min_length: float = 0.015  # m: an object whose longest side is shorter cannot be held
    learn: bool = False
    thresholds: dict | None = None  # join thresholds (None: train.thresholds or the defaults)

    def validate(self) -> None:
        for key in ("budget", "probe", "neighbour_types"):
            v = getattr(self, key)
            if not whole_number(v):
                raise ConfigError(f"grasp.{key} must be a whole number, got {v!r}")
        if self.budget < 1:
            raise ConfigError(f"grasp.budget must be >= 1, got {self.budget}")
        for key in ("probe", "neighbour_types"):
            if getattr(self, key) < 1:
                raise ConfigError(f"grasp.{key} must be >= 1, got {getattr(self, key)}")
        for key in ("learn", "symmetric"):  # a typo must not be read as true (learning writes the store)
            if not isinstance(getattr(self, key), (bool, np.bool_)):
                raise ConfigError(f"grasp.{key} must be true or false, got {getattr(self, key)!r}")
        for key, lo in (("obstacle_margin", 0.0), ("snap_travel", 0.0), ("shape_margin", 0.0)):
            v = getattr(self, key)
            if not (finite_number(v) and v >= lo):
                raise ConfigError(f"grasp.{key} must be a finite number >= {lo:g}, got {v!r}")
        r = self.repair_shifts
        if isinstance(r, (str, bytes)) or not hasattr(r, "__len__") or not all(finite_number(v) and v > 0 for v in r):
            raise ConfigError(f"grasp.repair_shifts must be a list of distances > 0 m, got {r!r}")
        if self.thresholds is not None:
            if not hasattr(self.thresholds, "keys"):
                raise ConfigError(f"grasp.thresholds must be a mapping of features to thresholds or null, got "
                                  f"{self.thresholds!r}")
            from gkb.train import check_seeding

            try:
                check_seeding(None, self.thresholds)
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("train.thresholds", "grasp.thresholds", 1)) from None
        e = self.epsilon_threshold
        if e is not None and not (isinstance(e, (int, float)) and math.isfinite(e) and e >= 0):
            raise ConfigError(f"grasp.epsilon_threshold must be a number >= 0 or null (the search's), got {e!r}")
        b = self.obstacle_backoff
        if b is not None and not (isinstance(b, (int, float)) and math.isfinite(b) and b >= 0):
            raise ConfigError(f"grasp.obstacle_backoff must be a number >= 0 or null, got {b!r}")
        for key in ("approach_check", "shift", "spread_step_deg", "tilt_deg", "roll_deg", "force_step",
                    "force_safety", "backoff_step", "backoff_max", "min_length"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"grasp.{key} must be a number > 0, got {v!r}")


# ----------------------------------------------------------------------------------------
# Carrying a type's grasps to a new object


def _box_entry(p: np.ndarray, a: np.ndarray, half: np.ndarray) -> float | None:
    """Distance along ``a`` from ``p`` to where the ray enters the centred box (negative when
    ``p`` is inside), or None when the ray misses it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - p) / a
        t2 = (half - p) / a
    lo = np.where(np.abs(a) > 1e-12, np.minimum(t1, t2), np.where(np.abs(p) <= half, -np.inf, np.inf))
    hi = np.where(np.abs(a) > 1e-12, np.maximum(t1, t2), np.where(np.abs(p) <= half, np.inf, -np.inf))
    t_in, t_out = float(np.max(lo)), float(np.min(hi))
    if t_in > t_out or t_out < 0:
        return None
    return t_in


def transfer_grasp(X_BH: np.ndarray, from_extents, to_extents) -> np.ndarray:
    """A hand pose in a box frame carried to a box of other extents (both in box frames).

    The palm's position is scaled per axis with the box; then, when its approach ray meets
    both boxes, it is moved along the approach so that its gap to the new box equals its gap
    to the old one. The orientation is kept.
    """
    X = np.array(X_BH, dtype=np.float64)
    e0 = np.asarray(from_extents, dtype=np.float64).reshape(3)
    e1 = np.asarray(to_extents, dtype=np.float64).reshape(3)
    p, a = X[:3, 3].copy(), X[:3, 2].copy()
    gap0 = _box_entry(p, a, 0.5 * e0)
    p1 = p * (e1 / e0)
    gap1 = _box_entry(p1, a, 0.5 * e1)
    if gap0 is not None and gap1 is not None:
        p1 = p1 + a * (gap1 - gap0)
    X[:3, 3] = p1
    return X


@dataclass
class Candidate:
    """A pregrasp carried to the object: ``X_OH`` in the object's mesh frame."""

    X_OH: np.ndarray
    spread: float
    joints: np.ndarray | None
    stored_epsilon: float
    least_force: float
    index: int  # in the type's pregrasp set
    flip: int  # 0: as stored; else the index of the box symmetry applied (box_symmetries)
    type_index: int = 0  # of the type it comes from, in the list of types


def candidates_for(t: ObjectType, obj, symmetric: bool = True, tol: float = 0.1) -> list[Candidate]:
    """The type's pregrasps carried to ``obj`` (and their copies under the symmetries of
    ``obj``'s box, :func:`box_symmetries`), best stored epsilon first (as stored before its
    copies on a tie)."""
    X_OB = np.asarray(obj.obb.X_OB)
    syms = box_symmetries(obj.obb.extents, tol) if symmetric else [np.eye(4)]
    out = []
    for i, g in enumerate(t.pregrasps):
        X_B1H = transfer_grasp(g.X_OH, t.shape_mean, obj.obb.extents)
        for k, F in enumerate(syms):
            out.append(Candidate(X_OB @ F @ X_B1H, float(g.spread), None if g.joints is None else np.asarray(g.joints),
                                 float(g.epsilon), float(np.max(g.forces)), i, k))
    out.sort(key=lambda c: (-c.stored_epsilon, c.flip, c.index))
    return out


# ----------------------------------------------------------------------------------------
# Checks and force


#: How many times wider than the widest box the open hand encloses an object may be: beyond
#: it no part of it fits the hand (a unit error is 10x or 1000x); within it a handle, a rim
#: or an edge can be grasped (pybullet_data's 100 mm mug, with its handle, holds in the
#: 94 mm Barrett's palm grasps).
WIDTH_FACTOR = 2.0


#: the scales of meshes drawn in other units, for the hints of :func:`graspable_problem`
_UNITS = ((1.0, "metres"), (0.001, "mm"), (0.01, "cm"), (0.0254, "inches"))


def _fits(e: np.ndarray, m: np.ndarray, min_length: float) -> bool:
    return bool(e[1] <= WIDTH_FACTOR * m[1] + 1e-9 and e[0] >= min_length)


def _units_hint(e: np.ndarray, scale: float, m: np.ndarray, min_length: float) -> str:
    """'a mesh in other units? ...': the object.scale values (of a mesh drawn in metres, mm,
    cm or inches) at which an object of extents ``e`` at ``scale`` would fit the hand."""
    drawn = e / scale  # its extents in the file's own units
    fit = [f"object.scale={f:g} if it is in {unit}" for f, unit in _UNITS
           if f != scale and _fits(drawn * f, m, min_length)]
    now = f"object.scale is {scale:g} now" if scale != 1.0 else "object.scale is 1 (metres) now"
    if not fit:
        return f"a mesh in other units? {now}"
    return f"a mesh in other units? {', or '.join(fit)} ({now})"


def graspable_problem(obj, hand, min_length: float = 0.015) -> tuple[str, str] | None:
    """``("error" | "warning", message)`` when the hand cannot grasp ``obj`` or only a part of
    it (see :func:`check_graspable`), None when it fits."""
    e = np.sort(np.asarray(obj.obb.extents))[::-1]
    m = np.sort(np.asarray(hand.max_graspable_extents))[::-1]
    dims = f"{1e3 * e[0]:.0f} x {1e3 * e[1]:.0f} x {1e3 * e[2]:.0f} mm"
    scale = float((getattr(obj.mesh, "metadata", None) or {}).get("scale", 1.0))
    if e[1] > WIDTH_FACTOR * m[1] + 1e-9:
        return "error", (
            f"object '{obj.name}': {dims} is larger than the {hand.name} hand can grasp (its middle side is more than "
            f"{WIDTH_FACTOR:g} x the {1e3 * m[1]:.0f} mm the open hand encloses); "
            f"{_units_hint(e, scale, m, min_length)}")
    if e[0] < min_length:
        return "error", (
            f"object '{obj.name}': its longest side is {1e3 * e[0]:.1f} mm, shorter than the {1e3 * min_length:.0f} mm "
            f"the {hand.name} hand can hold (grasp.min_length); {_units_hint(e, scale, m, min_length)}")
    if e[1] > m[1] + 1e-9:
        return "warning", (f"object '{obj.name}': {dims} is wider than the {1e3 * m[1]:.0f} mm the open {hand.name} "
                           "hand encloses: only grasps of a part of it (a handle, a rim, an edge) can hold")
    return None


def check_graspable(obj, hand, min_length: float = 0.015) -> None:
    """Raise :class:`ConfigError` for an object the hand cannot grasp: its middle side more
    than :data:`WIDTH_FACTOR` times the widest box the open hand encloses, or its longest side
    shorter than ``min_length``. An object wider than that box but within the factor gets a
    warning: only grasps of a part of it can hold. The longest side is not bounded (a rod or a
    bottle is grasped across)."""
    problem = graspable_problem(obj, hand, min_length)
    if problem is None:
        return
    level, message = problem
    if level == "error":
        raise ConfigError(message)
    log.warning("%s", message)


def planner_force(t: ObjectType, cand: Candidate, obj, *, weight_known: bool, material_known: bool,
                  table: ForceTable | None, settings: GraspSettings, hand) -> tuple[float, str]:
    """``(force N per finger, how it was set)`` for a candidate (module docstring, step 4)."""
    from gkb.materials import get_material

    f_max = max(float(f.force_limit) for f in hand.fingers)
    if weight_known and material_known and math.isfinite(t.weight_mean) and t.weight_mean > 0:
        mu_t = get_material(t.material).friction
        f = cand.least_force * (obj.weight / t.weight_mean) * (mu_t / obj.material.friction) * settings.force_safety
        how = "weight and material"
    else:
        w = obj.weight if weight_known else t.weight_mean
        mat = obj.material.name if material_known else t.material
        if table is not None and len(table) and math.isfinite(w):
            f0, src = table.lookup(w, get_material(mat).name)
            f, how = f0 * settings.force_safety, f"look-up table ({src})"
        else:
            f, how = cand.least_force * settings.force_safety, "the pregrasp's force"
    return float(min(max(f, 1.0), f_max)), how


# ----------------------------------------------------------------------------------------
# The search


@dataclass
class NovelResult:
    """What grasping a novel object gave (``result.json``'s core)."""

    object: dict
    type: dict | None
    classification: list
    good: bool
    grasp: Grasp | None  # in the object's mesh frame
    outcome: GraspOutcome | None
    hold: HoldResult | None
    epsilon: float
    held: bool
    adjustment_steps: int
    evaluations: int
    hold_tests: int
    time_s: float  # classification start to the first good grasp (or to giving up)
    candidates: int
    blocked: int
    force_source: str
    message: str = ""
    good_grasps: list = field(default_factory=list, repr=False)  # every good grasp met, mesh frame
    learned: dict | None = None

    def to_dict(self) -> dict:
        g = self.grasp
        return {
            "object": self.object,
            "type": self.type,
            "new_type": None if not self.learned else self.learned.get("new_type"),
            "classification": self.classification,
            "good": self.good,
            "epsilon": self.epsilon,
            "held": self.held,
            "adjustment_steps": self.adjustment_steps,
            "evaluations": self.evaluations,
            "hold_tests": self.hold_tests,
            "time_s": self.time_s,
            "candidates": self.candidates,
            "blocked": self.blocked,
            "force_source": self.force_source,
            "message": self.message,
            "grasp": None if g is None else {
                "X_OH": np.asarray(g.X_OH).tolist(), "spread": float(g.spread),
                "joints": None if g.joints is None else [float(v) for v in g.joints],
                "forces": [float(v) for v in g.forces]},
            "hold": None if self.hold is None else self.hold.to_dict(),
            "learned": self.learned,
        }


def _neighbours(X_WH: np.ndarray, spread: float, s: GraspSettings, spread_limits, pivot: np.ndarray):
    """Adjusted grasps around (X_WH, spread), in the order they are tried."""
    out = []
    step = math.radians(s.spread_step_deg)
    for ds in (step, -step):
        v = spread + ds
        if spread_limits[0] - 1e-9 <= v <= spread_limits[1] + 1e-9:
            out.append(("spread", X_WH, float(np.clip(v, *spread_limits))))
    a, x, y = X_WH[:3, 2], X_WH[:3, 0], X_WH[:3, 1]
    for d in (s.shift, -s.shift):
        X = X_WH.copy()
        X[:3, 3] += a * d
        out.append(("advance" if d > 0 else "retreat", X, spread))
    for ang in (math.radians(s.roll_deg), -math.radians(s.roll_deg)):
        X = X_WH.copy()
        X[:3, :3] = axis_angle(a, ang) @ X_WH[:3, :3]
        out.append(("roll", X, spread))
    for axis in (x, y):
        for d in (s.shift, -s.shift):
            X = X_WH.copy()
            X[:3, 3] += axis * d
            out.append(("shift", X, spread))
    for axis in (x, y):
        for ang in (math.radians(s.tilt_deg), -math.radians(s.tilt_deg)):
            R = axis_angle(axis, ang)
            X = X_WH.copy()
            X[:3, :3] = R @ X_WH[:3, :3]
            X[:3, 3] = pivot + R @ (X_WH[:3, 3] - pivot)
            out.append(("tilt", X, spread))
    return out


_REACH: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def distal_reach(hand) -> float:
    """How far along the approach the open hand's distal joints stand from the palm (m)."""
    if hand not in _REACH:
        P = hand.fk(hand.open_configuration(hand.spread_limits[0]))
        _REACH[hand] = max(float(P[link][2, 3]) for f in hand.fingers for link in f.distal_links)
    return _REACH[hand]


def _start(scene: Scene, hand, X_WH, q, s: GraspSettings) -> float | None:
    back = s.obstacle_backoff if s.obstacle_backoff is not None else distal_reach(hand)
    return scene.free_start(hand, X_WH, q, approach=s.approach_check, step=s.backoff_step,
                            max_backoff=back, margin=s.obstacle_margin)


def _shifted(X_WH: np.ndarray, d: float):
    """The hand moved by ``d`` along +-x and +-y of H (across its approach)."""
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            X = X_WH.copy()
            X[:3, 3] += sign * d * X_WH[:3, axis]
            yield X


def grasp_novel(sim, obj, types: list[ObjectType], scene: Scene | None = None, *, settings: GraspSettings | None = None,
                hold: HoldConfig | None = None, epsilon_threshold: float = 0.03, force_table: ForceTable | None = None,
                weight_known: bool = True, material_known: bool = True) -> NovelResult:
    """Grasp ``obj`` (loaded in ``sim`` at ``scene.X_WO`` with the scene's obstacles) guided
    by ``types`` (module docstring). Raises :class:`ConfigError` when ``types`` is empty or
    ``obj`` is not the object loaded in ``sim``."""
    from gkb.sim import check_loaded

    s = settings or GraspSettings()
    if not isinstance(s, GraspSettings):
        raise ConfigError(f"grasp_novel: settings must be a gkb.novel.GraspSettings (GraspSettings(**mapping) makes "
                          f"one of a mapping), got {type(s).__name__}")
    s.validate()
    hold = hold or HoldConfig()
    scene = scene or Scene(X_WO=np.asarray(sim.X_WO))
    thr = s.epsilon_threshold if s.epsilon_threshold is not None else epsilon_threshold
    if not (finite_number(thr) and thr >= 0):
        raise ConfigError(f"grasp_novel: epsilon_threshold must be a finite number >= 0, got {thr!r}")
    thr = float(thr)
    if not isinstance(types, (list, tuple)) or not all(isinstance(t, ObjectType) for t in types):
        raise ConfigError("grasp_novel: types must be a list of gkb.gkbtypes.ObjectType (GraspStore.types() reads "
                          "them), got " + (type(types).__name__ if not isinstance(types, (list, tuple)) else
                                           "a list holding " + ", ".join(sorted({type(t).__name__ for t in types}))))
    if not types:
        raise ConfigError("the knowledge base has no object types: train first: gkb task=train")
    check_loaded(sim, obj, "grasp_novel")
    hand = sim.hand
    # what task=grasp refuses before it builds anything: an object the hand cannot grasp, a
    # pose that is no pose, an object inside an obstacle
    problem = graspable_problem(obj, hand, s.min_length)
    if problem is not None and problem[0] == "error":
        raise ConfigError(problem[1])
    check_pose(scene.X_WO, "grasp_novel: the scene's object pose X_WO")
    scene.check_object(obj)
    feats = features_of(obj)
    lwh = (feats["length"], feats["width"], feats["height"])
    t0 = time.perf_counter()
    near = nearest_type(types, lwh, obj.size, shape_margin=float(s.shape_margin))
    t = near.type
    # the nearest type's pregrasps, then those of the next types by shape distance; each
    # type's unblocked ones first, then its blocked ones moved clear (found lazily: the
    # first good grasp usually comes long before the last candidate)
    order = [near.index] + sorted((i for i in range(len(types)) if i != near.index),
                                  key=lambda i: near.candidates[i]["shape_distance"])[: max(s.neighbour_types - 1, 0)]
    X_WO = np.asarray(scene.X_WO)
    per_type: dict[int, list] = {}

    def type_candidates(ti: int) -> list:
        if ti not in per_type:  # carried over when first needed
            per_type[ti] = [replace(c, type_index=ti) for c in candidates_for(types[ti], obj, s.symmetric)]
        return per_type[ti]

    def q_open_of(c):
        return hand.open_configuration(float(np.clip(c.spread, *hand.spread_limits)))

    def closes_clear(c) -> bool:
        """Whether the hand closed as the pregrasp was (its stored joints) stays clear of the
        obstacles: fingers that would close onto an obstacle make a weaker grasp."""
        if not scene.obstacles or c.joints is None or len(c.joints) != hand.n_joints:
            return True
        Xh, hh = hand_boxes(hand, X_WO @ c.X_OH, np.asarray(c.joints))
        return not bool(boxes_overlap(Xh, hh, *scene.boxes, s.obstacle_margin).any())

    starts: dict[tuple, float | None] = {}

    def start_of(c) -> float | None:
        """The candidate's clear start (``_start``), checked once."""
        key = (c.type_index, c.index, c.flip)
        if key not in starts:
            starts[key] = _start(scene, hand, X_WO @ c.X_OH, q_open_of(c), s)
        return starts[key]

    def free_candidates():
        for ti in order:
            blocked_here, crowded, held_back = [], [], []
            for c in type_candidates(ti):
                d = start_of(c)
                if d is None:
                    blocked_here.append(c)
                elif d > 0.0:
                    held_back.append(c)  # must start back from the grasp: the palm cannot reach it
                elif closes_clear(c):
                    yield c
                else:
                    crowded.append(c)
            yield from crowded
            yield from held_back
            for c in blocked_here:
                X_WH = X_WO @ c.X_OH
                for d in s.repair_shifts:
                    moved = next((X for X in _shifted(X_WH, d) if _start(scene, hand, X, q_open_of(c), s) is not None),
                                 None)
                    if moved is not None:
                        yield replace(c, X_OH=inv(X_WO) @ moved)
                        break

    free = free_candidates()
    info = {"id": t.id, "name": t.name, "material": t.material, "shape_distance": near.shape_distance,
            "size_distance": near.size_distance, "n_objects": t.n_objects, "n_pregrasps": len(t.pregrasps)}
    evaluations = hold_tests = 0
    best: tuple | None = None  # (epsilon, outcome, spread)
    good_list: list[Grasp] = []
    force_how = ""
    found = None
    pivot = X_WO[:3, :3] @ obj.obb.center + X_WO[:3, 3]
    n_fingers = len(hand.fingers)
    f_cap = max(float(f.force_limit) for f in hand.fingers)

    def evaluate(X_WH, spread, snap=True):
        """Execute the grasp from where the palm touches the object along its approach (as
        Algorithm 1's nearest pose: the palm is a contact of a power grasp) when that start is
        clear, else from the nearest start along the approach whose open hand touches neither
        an obstacle (with the approach behind it clear) nor the object; None when there is
        none or the execution failed. ``snap=False`` skips the palm contact (advancing or
        retreating is the adjustment then)."""
        q = hand.open_configuration(spread)
        forward = True
        if snap:
            Xs = palm_contact_pose(sim, X_WH, max_travel=s.snap_travel)
            if Xs is not None:
                X_WH, forward = Xs, False  # the palm touches: nearer is inside the object
                if _start(scene, hand, Xs, q, s) == 0.0 and not sim.hand_in_collision(Xs, q):
                    return execute_at(Xs, spread)
        d = _start(scene, hand, X_WH, q, s)
        if d is None:
            return None
        X0 = X_WH.copy()
        X0[:3, 3] -= X0[:3, 2] * d
        # the open fingertips curl inwards: an object passes into the hand only at some palm
        # distances, so the nearest free placement is looked for on both sides
        X = None
        for k in range(int(round(s.backoff_max / s.backoff_step)) * 2 + 1):
            off = s.backoff_step * ((k + 1) // 2) * (1 if k % 2 else -1)  # 0, back, forward, ...
            if off < 0 and (d > 0 or not forward):
                continue  # the obstacles (or the palm on the object) set how near it may start
            Xk = X0.copy()
            Xk[:3, 3] -= Xk[:3, 2] * off
            if not sim.hand_in_collision(Xk, q):
                X = Xk
                break
        return None if X is None else execute_at(X, spread)

    def execute_at(X, spread):
        """One evaluation: the close from X (at the hand's force limit: epsilon does not depend
        on the force); None when the engine fails it."""
        nonlocal evaluations
        evaluations += 1
        try:
            out = sim.execute(X, spread, np.full(n_fingers, f_cap))
        except GkbError as exc:
            log.debug("grasp execution failed: %s", exc)
            return None
        return None if out.failed else out

    def score(out) -> float:
        """What the climb raises: epsilon; without force closure, minus the distance from the
        origin to the grasp wrench space (gkb.quality.wrench_space_gap), a slope towards it."""
        if out is None:
            return -math.inf
        if out.epsilon > 0:
            return float(out.epsilon)
        if not out.contacts:
            return -1e3
        return -wrench_space_gap(*wrench_inputs(sim, out.contacts))

    def holds(out, force):
        nonlocal hold_tests
        hold_tests += 1
        return sim.hold(out, np.full(n_fingers, force), hold)

    def judge(out, force):
        """(good, hold result, force used) of a grasp whose epsilon is good: held at the planned
        force; else, if it holds at the hand's limit, the least force that holds on a grid of
        ``force_step`` above the planned one (bisection, more force never hurting); else not
        good (two hold tests)."""
        if out.epsilon < thr:
            return False, None, force
        h = holds(out, force)
        if h.held or force >= f_cap - 1e-9:
            return bool(h.held), h, force
        h_cap = holds(out, f_cap)
        if not h_cap.held:
            return False, h_cap, f_cap
        grid = list(np.arange(force + s.force_step, f_cap, s.force_step)) + [f_cap]
        lo, hi, best_h = 0, len(grid) - 1, h_cap  # grid[hi] holds
        while lo < hi:
            mid = (lo + hi) // 2
            hm = holds(out, float(grid[mid]))
            if hm.held:
                hi, best_h = mid, hm
            else:
                lo = mid + 1
        return True, best_h, float(grid[hi])

    def note(out, spread):
        nonlocal best
        if best is None or out.epsilon > best[0]:
            best = (float(out.epsilon), out, spread)

    def climb(c, X_WH, spread, out, force):
        """First-improvement hill climb from an executed pregrasp; the good grasp or None."""
        current = score(out)
        while evaluations < s.budget:
            for kind, Xn, sn in _neighbours(X_WH, spread, s, hand.spread_limits, pivot):
                if evaluations >= s.budget:
                    return None
                on = evaluate(Xn, sn, snap=kind not in ("advance", "retreat"))
                if on is None:
                    continue
                note(on, sn)
                s_on = score(on)
                if s_on > current:
                    ok, h, f_used = judge(on, force)
                    if ok:
                        return on, sn, f_used, h, c
                    X_WH, spread, current = Xn, sn, s_on
                    break
            else:
                return None  # a local maximum
        return None

    # probe a batch of collision-free pregrasps as they are, best stored epsilon first; then
    # climb from the most promising of them (highest score first); then the next batch
    pending = iter(free)
    while found is None and evaluations < s.budget:
        probed = []
        for c in pending:
            if evaluations >= s.budget:
                break
            force, how = planner_force(types[c.type_index], c, obj, weight_known=weight_known,
                                       material_known=material_known, table=force_table, settings=s, hand=hand)
            force_how = force_how or how
            X_WH, spread = X_WO @ c.X_OH, float(np.clip(c.spread, *hand.spread_limits))
            out = evaluate(X_WH, spread)
            if out is None:
                continue  # no collision-free start near it
            note(out, spread)
            ok, h, f_used = judge(out, force)
            if ok:
                found = (out, spread, f_used, h, c)
                break
            probed.append((score(out), len(probed), c, X_WH, spread, out, force))
            if len(probed) >= s.probe:
                break
        if found is not None or not probed:
            break
        probed.sort(key=lambda p: (-p[0], p[1]))
        for _score, _i, c, X_WH, spread, out, force in probed:
            if evaluations >= s.budget:
                break
            found = climb(c, X_WH, spread, out, force)
            if found is not None:
                break
    elapsed = time.perf_counter() - t0
    n_cands = len(type_candidates(near.index))
    blocked = sum(1 for c in type_candidates(near.index) if start_of(c) is None)
    X_OW = inv(X_WO)
    if found is not None:
        out, spread, f_used, h, c = found
        info["grasp_from"] = types[c.type_index].name
        g = Grasp(X_OW @ out.X_WH, spread, np.full(n_fingers, f_used), out.joints.copy(), float(out.epsilon))
        good_list.append(g)
        msg = "good grasp found" + (" with the first pregrasp tried" if evaluations <= 1 else
                                    f" after {evaluations - 1} adjustment step{'' if evaluations == 2 else 's'}")
        return NovelResult(_object_info(obj), info, near.candidates, True, g, out, h, float(out.epsilon), True,
                           max(evaluations - 1, 0), evaluations, hold_tests, elapsed, n_cands, blocked, force_how,
                           msg, good_list)
    if blocked == n_cands:
        msg = f"every one of the {n_cands} pregrasps of type '{t.name}' is blocked by an obstacle or the support"
    else:
        if evaluations == 0:
            msg = "no pregrasp had a collision-free start near it: none was executed"
        elif evaluations >= s.budget:
            msg = (f"no good grasp within the budget of {s.budget} executions (best epsilon "
                   f"{best[0] if best else float('nan'):.3f}, threshold {thr:g})")
        else:
            msg = (f"no good grasp: every pregrasp was tried ({evaluations} executions of a budget of {s.budget}; "
                   f"best epsilon {best[0] if best else float('nan'):.3f}, threshold {thr:g})")
    bo = best[1] if best else None
    g = None if bo is None else Grasp(X_OW @ bo.X_WH, best[2], np.full(n_fingers, f_cap), bo.joints.copy(),
                                      float(bo.epsilon))
    return NovelResult(_object_info(obj), info, near.candidates, False, g, bo, None,
                       float(best[0]) if best else 0.0, False, max(evaluations - 1, 0), evaluations, hold_tests,
                       elapsed, n_cands, blocked, force_how, msg, good_list)


def _object_info(obj) -> dict:
    f = features_of(obj)
    return {"name": obj.name, "source": obj.source, "weight": obj.weight, "material": obj.material.name,
            "obb_extents": [f["length"], f["width"], f["height"]], "size": obj.size, "pieces": len(obj.pieces)}


# ----------------------------------------------------------------------------------------
# Learning (paper VI)


def learn(store, result: NovelResult, obj, types: list[ObjectType], *, hand, train_sim, settings: GraspSettings,
          weight_known: bool = True, material_known: bool = True, search_cfg=None, hold_cfg=None, cluster=None,
          ranges=None, thresholds=None, rng=None, run: dict | None = None) -> dict:
    """Update the base with what grasping ``obj`` taught (module docstring); return a summary.

    ``train_sim()`` gives a simulator without obstacles (a context manager) for a fresh
    exhaustive search; the object is loaded into it here. Each change is one transaction of
    ``store``: nothing is written when an error is raised. ``run`` (``task``, ``backend``,
    ``hand``, ``config``) is recorded as the run that made a new type, in its transaction,
    with the object's mesh file (or name) as its source; a type joined keeps its run.
    """
    from gkb.cluster import condense_grasps
    from gkb.gkbtypes import absorb
    from gkb.train import ClusterConfig, _plain, to_box_frame, train_object

    if not isinstance(result, NovelResult):
        raise ConfigError(f"learn: the result must be grasp_novel's NovelResult, got {type(result).__name__}")
    mine = _object_info(obj)
    if result.object and (result.object.get("name") != mine["name"] or not np.allclose(
            result.object.get("obb_extents", []), mine["obb_extents"], rtol=1e-9, atol=1e-12)):
        raise ConfigError(f"learn: the result is of object '{result.object.get('name')}', not of '{obj.name}' "
                          "(grasp_novel's result of the object learned from)")
    cluster = cluster or ClusterConfig()
    feats = features_of(obj)
    lwh = (feats["length"], feats["width"], feats["height"])
    weight = obj.weight if weight_known else None
    material = obj.material.name if material_known else None
    t = {t.id: t for t in types}.get((result.type or {}).get("id"))
    limits = thresholds or settings.thresholds or DEFAULT_THRESHOLDS
    check = None if t is None else join_check(t, lwh, obj.size, weight, limits, material=material)
    known = weight_known and material_known
    # the type it was classified to, else the nearest (by shape) of its material that takes it:
    # classification sees shape and size only, joining also the material and the weight
    joins = None
    if result.good and check is not None and check.joins:
        joins = (t, check)
    elif result.good and material is not None:
        same = sorted((u for u in types if u is not t and u.material == get_material(material).name),
                      key=lambda u: shape_distance(u, lwh))
        for u in same[: max(settings.neighbour_types - 1, 0)]:
            c = join_check(u, lwh, obj.size, weight, limits, material=material)
            if c.joins:
                joins = (u, c)
                break
    # a good grasp holds at the force it was executed with: the planner's scaled least force
    # times force_safety. Kept as a least force (at the type's weight for a pregrasp), so that
    # the next object's planner applies the safety factor once, not once more for every
    # object the type has learned from
    def least(g, type_weight: float):
        w = obj.weight if weight_known else type_weight
        scale = (type_weight / w if w > 0 and math.isfinite(type_weight) and type_weight > 0 else 1.0)
        return replace(g, forces=np.asarray(g.forces, dtype=float) * scale / settings.force_safety)

    f_least = float(np.max(result.grasp.forces)) / settings.force_safety if result.grasp is not None else None
    if joins is not None:
        t, check = joins
        kept = [0]

        def join(current: ObjectType) -> ObjectType:
            """The object absorbed into the type as the store holds it now (another process
            may have changed it since ``types`` was read: its change is kept too). The type
            the id names now must still be one the object joins: an import that replaced the
            types meanwhile may have given the id to another."""
            now = join_check(current, lwh, obj.size, weight, limits, material=material)
            if current.name != t.name or not now.joins:
                from gkb.store import StoreError

                raise StoreError(f"gkb store '{store.path}': object type {t.id} changed while '{obj.name}' was "
                                 f"grasped (it is '{current.name}' now, and the object "
                                 f"{'joins' if now.joins else 'does not join'} it): nothing learned; run again")
            u = ObjectType.from_dict(current.to_dict())
            absorb(u, lwh, obj.size, weight)
            # the object's good grasps, from its box frame to the type's (updated) box
            new = [replace(least(b, u.weight_mean), X_OH=transfer_grasp(b.X_OH, obj.obb.extents, u.shape_mean))
                   for b in (to_box_frame(g, obj) for g in result.good_grasps)]
            # the type's grasps, from its old mean box to the updated one (a pregrasp is read
            # against the type's mean box: kept as it was, its palm would drift with every join)
            old = [replace(g, X_OH=transfer_grasp(g.X_OH, current.shape_mean, u.shape_mean))
                   for g in current.pregrasps]
            merged = old + new
            # grasps imported without joints cluster with the others on pose and spread alone
            bare = any(g.joints is None for g in merged)
            idx, _ = condense_grasps([replace(g, joints=None) for g in merged] if bare else merged,
                                     float(np.linalg.norm(u.shape_mean)), hand=hand, ks=list(cluster.ks),
                                     tol=float(cluster.tol), target=(int(cluster.target[0]), int(cluster.target[1])),
                                     seed=int(cluster.seed), method=cluster.method, weights=_plain(cluster.weights))
            u.pregrasps = [merged[int(i)] for i in idx]
            u.stats = dict(u.stats)
            u.stats["absorbed"] = list(u.stats.get("absorbed", [])) + [obj.name]
            kept[0] = int(sum(1 for i in idx if int(i) >= len(current.pregrasps)))
            return u

        u = store.modify_type(t.id, join, force_sample=(obj.weight, obj.material.name, f_least) if known else None)
        return {"action": "joined", "type_id": u.id, "type": u.name, "new_type": None, "ratios": check.ratios,
                "worst": check.worst, "n_objects": u.n_objects, "n_pregrasps": len(u.pregrasps),
                "kept_new_grasps": kept[0]}
    # a new type, from a fresh exhaustive search on the object
    if t is None:
        why = "the base has no type for it"
    elif not result.good:
        why = f"no good grasp was found from type '{t.name}'"
    elif not check.material_ok:
        why = f"its material differs from type '{t.name}'s"
    else:
        why = (f"its {check.worst} sets it apart from type '{t.name}' (deviation {check.ratios[check.worst]:.2f} "
               "times the threshold)")
    with train_sim() as tsim:
        tsim.load_object(obj)
        res = train_object(tsim, obj, search_cfg, hold_cfg, cluster, rng, ranges=ranges)
    if res.type is None and result.good:
        # the search found nothing the base's grasp did: the type keeps that grasp
        u = ObjectType.from_training_object(obj, pregrasps=[least(to_box_frame(g, obj), obj.weight)
                                                            for g in result.good_grasps],
                                            ranges=ranges, rng=rng, name=obj.name, n_good_grasps=len(result.good_grasps))
        res.force = f_least
    elif res.type is None:
        return {"action": "none", "type_id": None, "type": None, "new_type": None, "reason": why,
                "warning": res.warning, "train_s": res.train_s}
    else:
        u = res.type
    u.stats = dict(u.stats)
    u.stats.update({"created_from": "novel object", "nearest_type": None if t is None else t.name, "reason": why,
                    "distinguishing_feature": None if check is None else check.worst})
    new_run = None if run is None else {**run, "source": str(obj.source or obj.name)}
    tid = store.save_type(u, force_sample=(obj.weight, obj.material.name, res.force) if known else None,
                          new_run=new_run)
    return {"action": "new type", "type_id": tid, "type": u.name, "new_type": u.name, "reason": why,
            "distinguishing_feature": None if check is None else check.worst, "train_s": res.train_s,
            "first_good_s": res.first_good_s, "n_good_grasps": res.n_good, "n_pregrasps": len(u.pregrasps)}
