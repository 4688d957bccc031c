"""The exhaustive grasp search of the paper's Algorithm 1, on any backend.

Approach vectors come from the object's oriented bounding box (Fig. 1): through several
positions on each face (against the face's outward normal) and through the middle of each
edge (against the bisector of its two faces), each with a few rolls of the hand about the
approach. Along each approach the open hand starts a safe distance away (backed off until
the fingers' reach); then, for each step towards the object until the palm meets it, for
each spread from the minimum to the maximum by a step, the grasp is executed once and
scored, skipping poses where the open hand already touches the object.

The nearest pose is the one where the palm touches the object (:func:`palm_contact_pose`,
found with the backend's distances), and the steps are counted back from it. That pose is
the only one that gives the palm a contact: the close holds the object still, so an object
shorter than the fingers, which close over it and press it towards the palm, is in force
closure only when the palm is there to push back (a 51 mm ball, a 20 mm rod lying across
the palm). A palm a step away (5 mm) is outside the contact margin, so without this pose
every such grasp scores 0 however well the fingers wrap the object.

Epsilon does not depend on the finger force, so the force sweep
of Algorithm 1 is done only where it matters: for every grasp whose epsilon passes the
threshold, the least force (on the force grid) with which it passes the hold test is
found by bisection, and the grasp is recorded with that force.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gkb.approach import standoff_pose
from gkb.closing import grasp_volume
from gkb.errors import ConfigError, finite_number, whole_number
from gkb.grasp import Grasp
from gkb.hold import HoldConfig
from gkb.sim import CloseSettings
from gkb.transforms import inv

log = logging.getLogger(__name__)


@dataclass
class SearchConfig:
    """Settings of the exhaustive search (``search`` in the Hydra config)."""

    face_positions: int = 5  # 1: face centres; 5: centre and 4 points at +-1/3 of the face; 9: a 3x3 grid
    edges: bool = True
    rolls_deg: list[float] = field(default_factory=lambda: [0.0, 90.0])
    spread_min_deg: float = 0.0
    spread_max_deg: float = 90.0
    spread_step_deg: float = 15.0
    retreat_step: float = 0.005  # m between palm positions along an approach (the paper: "+10 units", 10 mm in GraspIt!)
    max_steps: int = 25  # palm positions along one approach: from 12 cm away to the nearest
    start_clearance: float = 0.0  # m between the palm and the object at the nearest position (0: touching)
    force_min: float = 1.0  # N per finger
    force_max: float = 20.0
    force_step: float = 1.0
    epsilon_threshold: float = 0.03  # calibrated on the training set: see benchmarks/README.md, Training
    hold_check: bool = True  # find each good grasp's least holding force
    hold_warm_start: bool = True  # start each least-force search at the answer of the approach's previous good grasp

    def validate(self) -> None:
        number = finite_number
        for key in ("spread_min_deg", "spread_max_deg", "spread_step_deg", "retreat_step", "start_clearance",
                    "force_min", "force_max", "force_step", "epsilon_threshold"):
            if not number(getattr(self, key)):
                raise ConfigError(f"search.{key} must be a finite number, got {getattr(self, key)!r}")
        for key in ("edges", "hold_check", "hold_warm_start"):
            if not isinstance(getattr(self, key), (bool, np.bool_)):
                raise ConfigError(f"search.{key} must be true or false, got {getattr(self, key)!r}")
        if not whole_number(self.max_steps):
            raise ConfigError(f"search.max_steps must be a whole number >= 1, got {self.max_steps!r}")
        rolls = self.rolls_deg
        if (isinstance(rolls, (str, bytes)) or not hasattr(rolls, "__len__") or not len(rolls)
                or not all(number(r) for r in rolls)):
            raise ConfigError(f"search.rolls_deg must be a non-empty list of finite angles (deg), got {rolls!r}")
        if not self.epsilon_threshold >= 0:
            raise ConfigError(f"search.epsilon_threshold must be >= 0, got {self.epsilon_threshold!r}")
        if self.face_positions not in (1, 5, 9):
            raise ConfigError(f"search.face_positions must be 1, 5 or 9, got {self.face_positions}")
        if not (0 < self.force_min <= self.force_max) or self.force_step <= 0:
            raise ConfigError("search: need 0 < force_min <= force_max and force_step > 0")
        if self.spread_step_deg <= 0 or self.spread_min_deg > self.spread_max_deg:
            raise ConfigError("search: need spread_step_deg > 0 and spread_min_deg <= spread_max_deg")
        if self.retreat_step <= 0 or self.max_steps < 1:
            raise ConfigError("search: need retreat_step > 0 and max_steps >= 1")
        for what, lo, hi, step in (("force", self.force_min, self.force_max, self.force_step),
                                   ("spread", self.spread_min_deg, self.spread_max_deg, self.spread_step_deg)):
            if (hi - lo) / step > 10000:
                raise ConfigError(f"search: the {what} grid from {lo:g} to {hi:g} in steps of {step:g} has more than "
                                  "10000 values")
        if not self.start_clearance >= 0:
            raise ConfigError(f"search.start_clearance must be >= 0, got {self.start_clearance}")
        for key in ("retreat_step", "start_clearance"):  # metres a hand-sized search moves: not kilometres
            if getattr(self, key) > 1.0:
                raise ConfigError(f"search.{key} must be at most 1 m, got {getattr(self, key)!r}")

    def spreads(self) -> np.ndarray:
        return np.deg2rad(np.arange(self.spread_min_deg, self.spread_max_deg + 1e-9, self.spread_step_deg))

    def forces(self) -> np.ndarray:
        return np.arange(self.force_min, self.force_max + 1e-9, self.force_step)


def approach_lines(obj, cfg: SearchConfig) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """(direction, point it passes through, label) in the object frame, from the OBB."""
    X_OB = obj.obb.X_OB
    R, c = X_OB[:3, :3], X_OB[:3, 3]
    h = 0.5 * np.asarray(obj.obb.extents)
    offsets = {1: [(0, 0)], 5: [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)],
               9: [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)]}[cfg.face_positions]
    lines = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for sign in (1.0, -1.0):
            n = sign * R[:, axis]
            for u, v in offsets:
                p = c + R[:, others[0]] * (u * h[others[0]] / 3) + R[:, others[1]] * (v * h[others[1]] / 3)
                lines.append((-n, p, f"face{'+' if sign > 0 else '-'}{'lwh'[axis]}({u},{v})"))
    if cfg.edges:
        for a, b in ((0, 1), (0, 2), (1, 2)):
            for sa in (1.0, -1.0):
                for sb in (1.0, -1.0):
                    n = sa * R[:, a] + sb * R[:, b]
                    n /= np.linalg.norm(n)
                    p = c + sa * R[:, a] * h[a] + sb * R[:, b] * h[b]
                    lines.append((-n, p, f"edge{'lwh'[a]}{'lwh'[b]}({sa:+.0f},{sb:+.0f})"))
    return lines


def palm_contact_pose(sim, X_WH: np.ndarray, gap: float | None = None, max_travel: float = 0.05,
                      max_iterations: int = 40) -> np.ndarray | None:
    """The pose on the approach line of ``X_WH`` (the hand's +z) where the palm touches the
    object: within ``gap`` of it (default: the close's stop tolerance, so the palm counts as
    a contact) and not inside it. None when the palm does not meet the object within
    ``max_travel`` of ``X_WH`` either way.

    ``X_WH`` is an estimate (the palm's plane at the mesh's extreme vertex along the
    approach); the backend's collision geometry (convex pieces, polygonal cylinders) differs
    from the vertices by up to a few millimetres, and the nearest point may lie outside the
    palm's footprint. So the palm is first backed off while it penetrates, then advanced by
    conservative advancement: by its distance to the object (less half the gap), which no
    point of the palm can cover before it touches. Only the palm and the object count: the
    fingers and obstacles are judged by the collision test of each pose afterwards.
    """
    gap = CloseSettings().tolerance if gap is None else float(gap)
    hand = sim.hand
    link, q = [hand.base_link], hand.open_configuration(hand.spread_limits[0])
    X = np.array(X_WH, dtype=float)
    a = X[:3, 2].copy()
    travel = 0.0  # along +a from X_WH
    for _ in range(max_iterations):
        sim.set_hand(X, q)
        d = float(sim.link_distances(link, distmax=max_travel, obstacles=False)[0])
        if 0.0 <= d < gap:
            return X
        # forward by the distance (it may be any value >= distmax when farther), or back out
        # of a penetration by its depth; either way stopping half the gap short
        step = min(d, max_travel) - 0.5 * gap if d >= 0.0 else min(d, -0.5 * gap) - 0.5 * gap
        travel += step
        if abs(travel) > max_travel:
            return None
        X[:3, 3] += a * step
    return None


@dataclass
class SearchResult:
    grasps: list[Grasp]  # recorded good grasps (forces = least holding force when checked)
    executed: int  # grasp executions (closes)
    hold_tests: int
    approaches: int
    time_s: float
    time_to_first_good_s: float | None  # in Algorithm 1's order: the first grasp past the threshold
    evaluations_to_first_good: int | None
    epsilons: list[float] = field(default_factory=list)  # of every executed grasp, for calibration
    work_s: float | None = None  # the units' own times summed (a shared search's units ran elsewhere too)

    @property
    def throughput(self) -> float:
        """Grasps executed per second of search work: of the units' own times when known (a
        search shared with other processes took less wall time than work)."""
        t = self.time_s if self.work_s is None else self.work_s
        return self.executed / t if t > 0 else 0.0


def least_holding_force(sim, outcome, forces: np.ndarray, hold: HoldConfig,
                        hint: int | None = None) -> tuple[float | None, int]:
    """The smallest force of the grid with which the grasp holds (assuming more force never
    hurts), or None when even the largest does not; and the hold tests run.

    Without ``hint`` the largest force is tried first, then the grid is bisected. With
    ``hint`` (an index into ``forces``, e.g. the answer for the previous grasp of the same
    object, whose least forces are alike) the search starts there and gallops away from it
    (steps of 1, 2, 4, ...: down while the force holds, up while it does not) until the
    answer is bracketed, then bisects the bracket: two tests when the hint is right, about as
    many as plain bisection when it is far off. On the training set this runs a third fewer
    hold tests than bisection from the largest force (benchmarks/README.md, Training).
    """
    n = len(sim.hand.fingers)
    last = len(forces) - 1
    tests = 0

    def holds(i: int) -> bool:
        nonlocal tests
        tests += 1
        return bool(sim.hold(outcome, np.full(n, forces[i]), hold).held)

    if hint is None:
        if not holds(last):
            return None, tests
        lo, hi = 0, last  # the answer lies in [lo, hi]; hi holds
    else:
        h = min(max(int(hint), 0), last)
        if holds(h):
            hi, step, lo = h, 1, 0
            while hi > 0:  # gallop down: find a failing index below hi
                probe = max(hi - step, 0)
                if holds(probe):
                    hi = probe
                    step *= 2
                else:
                    lo = probe + 1
                    break
        else:
            lo, step = h + 1, 1
            while True:  # gallop up: find a holding index above the failing ones
                if lo > last:
                    return None, tests
                probe = min(h + step, last)
                if holds(probe):
                    hi = probe
                    break
                if probe == last:
                    return None, tests
                lo, step = probe + 1, step * 2
    while lo < hi:
        mid = (lo + hi) // 2
        if holds(mid):
            hi = mid
        else:
            lo = mid + 1
    return float(forces[lo]), tests


@dataclass
class Unit:
    """One unit of Algorithm 1: an approach line and a roll of the hand about it."""

    index: int  # in Algorithm 1's order: lines (faces, then edges) outer, rolls inner
    direction: np.ndarray  # approach direction, object frame
    through: np.ndarray  # point the line passes through, object frame
    roll: float  # rad


def search_units(obj, cfg: SearchConfig) -> list[Unit]:
    """The search's units in Algorithm 1's order."""
    rolls = np.deg2rad(cfg.rolls_deg)
    out = []
    for direction, through, _label in approach_lines(obj, cfg):
        for roll in rolls:
            out.append(Unit(len(out), direction, through, float(roll)))
    return out


@dataclass
class UnitResult:
    """What one unit of the search found. Units are independent of each other (each starts
    its least-force searches afresh), so they may run in any order or process and combine
    into the same :class:`SearchResult`."""

    grasps: list[Grasp]
    executed: int
    hold_tests: int
    time_s: float
    epsilons: list[float]
    first_good: tuple[int, float] | None = None  # (executions up to it, seconds) within the unit

    def to_dict(self) -> dict:
        return {"grasps": [g.to_dict() for g in self.grasps], "executed": self.executed,
                "hold_tests": self.hold_tests, "time_s": self.time_s, "epsilons": list(self.epsilons),
                "first_good": None if self.first_good is None else list(self.first_good)}

    @classmethod
    def from_dict(cls, d) -> "UnitResult":
        from gkb.gkbtypes import grasp_from_dict

        first = d.get("first_good")
        return cls([grasp_from_dict(g) for g in d["grasps"]], int(d["executed"]), int(d["hold_tests"]),
                   float(d["time_s"]), [float(e) for e in d["epsilons"]],
                   None if first is None else (int(first[0]), float(first[1])))


def run_unit(sim, obj, cfg: SearchConfig, hold: HoldConfig, unit: Unit, *, volumes: bool = True,
             stop_at_first: bool = False) -> UnitResult:
    """Algorithm 1 along one approach and roll (``obj`` loaded in ``sim`` at ``sim.X_WO``).

    With ``cfg.hold_warm_start`` each least-force search starts at the previous good grasp's
    answer on this approach, the first at the grid's lowest force: the unit depends on
    nothing outside it."""
    hand = sim.hand
    spreads, forces = cfg.spreads(), cfg.forces()
    X_WO, X_OW = sim.X_WO, inv(sim.X_WO)
    t0 = time.perf_counter()
    executed = tests = 0
    first = None
    good: list[Grasp] = []
    eps_all: list[float] = []
    hint: int | None = 0 if cfg.hold_warm_start else None
    X_OH = standoff_pose(obj.mesh.vertices, unit.direction, 0.0, unit.roll, through_O=unit.through)
    X_near = X_WO @ X_OH
    a = X_near[:3, 2].copy()
    X_touch = palm_contact_pose(sim, X_near)
    if X_touch is not None:  # else the vertices' estimate (the palm meets nothing near it)
        X_near = X_touch
    X_near[:3, 3] -= a * cfg.start_clearance
    # from the farthest start (the fingers' reach away) towards the object until the palm
    # meets it; a pose where the open hand touches anything is skipped (the open Barrett's
    # fingertips curl inwards: an object passes into the hand's cage only between the right
    # distances)
    for k in range(cfg.max_steps - 1, -1, -1):
        X_WH = X_near.copy()
        X_WH[:3, 3] -= a * (k * cfg.retreat_step)
        for s in spreads:
            if sim.hand_in_collision(X_WH, hand.open_configuration(float(s))):
                continue
            out = sim.execute(X_WH, float(s), np.full(len(hand.fingers), forces[-1]))
            executed += 1
            eps_all.append(out.epsilon)
            if out.failed or out.epsilon < cfg.epsilon_threshold:
                continue
            force = float(forces[-1])
            if cfg.hold_check:
                f, n = least_holding_force(sim, out, forces, hold, hint)
                tests += n
                if f is None:
                    continue
                force = f
                if cfg.hold_warm_start:
                    hint = int(np.searchsorted(forces, f - 1e-9))
            if first is None:
                first = (executed, time.perf_counter() - t0)
            good.append(Grasp(X_OW @ out.X_WH, float(s), np.full(len(hand.fingers), force),
                              out.joints.copy(), out.epsilon, grasp_volume(sim, out) if volumes else 0.0))
            if stop_at_first:
                return UnitResult(good, executed, tests, time.perf_counter() - t0, eps_all, first)
    return UnitResult(good, executed, tests, time.perf_counter() - t0, eps_all, first)


def combine(parts: Sequence[UnitResult], n_units: int) -> SearchResult:
    """The search result of its units' results, in Algorithm 1's order. The time to the first
    good grasp is that of running the units one after the other: the units before it and its
    own time up to it."""
    grasps, eps = [], []
    executed = tests = 0
    elapsed = 0.0
    first_t = first_n = None
    for r in parts:
        if first_t is None and r.first_good is not None:
            first_n, first_t = executed + r.first_good[0], elapsed + r.first_good[1]
        grasps += r.grasps
        eps += r.epsilons
        executed += r.executed
        tests += r.hold_tests
        elapsed += r.time_s
    return SearchResult(grasps, executed, tests, n_units, elapsed, first_t, first_n, eps, work_s=elapsed)


def search(sim, obj, cfg: SearchConfig | None = None, hold: HoldConfig | None = None,
           progress: Callable[[int, int], None] | None = None, stop_at_first: bool = False,
           volumes: bool = True, runner: Callable | None = None) -> SearchResult:
    """Run Algorithm 1 on ``obj`` (already loaded in ``sim`` at ``sim.X_WO``), unit by unit.

    ``volumes=False`` leaves each good grasp's GWS volume 0 (a 6-D hull costs about 10 ms:
    training computes it only for the grasps it keeps). ``runner``, when given, runs the
    units instead: ``runner(units, run, tick)`` returns one :class:`UnitResult` per unit, in
    order, where ``run(unit)`` runs one here and ``tick()`` reports one run elsewhere
    (:mod:`gkb.share` hands units to other processes). ``time_s`` is the search's wall time."""
    from gkb.sim import check_loaded

    check_loaded(sim, obj, "search")
    cfg = cfg or SearchConfig()
    hold = hold or HoldConfig()
    cfg.validate()
    for key in ("spread_min_deg", "spread_max_deg"):  # the hand's, which validate() does not know
        sim.hand.check_spread(math.radians(getattr(cfg, key)), f"search.{key} ({getattr(cfg, key):g} deg)")
    units = search_units(obj, cfg)
    n = len(units)
    t0 = time.perf_counter()
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, n)

    def run(unit: Unit) -> UnitResult:
        r = run_unit(sim, obj, cfg, hold, unit, volumes=volumes, stop_at_first=stop_at_first)
        tick()
        return r

    if runner is not None and not stop_at_first:
        parts = list(runner(units, run, tick))
    else:
        parts = []
        for unit in units:
            parts.append(run(unit))
            if stop_at_first and parts[-1].grasps:
                break
    res = combine(parts, len(parts) if stop_at_first else n)
    res.time_s = time.perf_counter() - t0
    return res
