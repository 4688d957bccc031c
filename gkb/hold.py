"""The hold test: does the closed hand keep the object under gravity and disturbances?

Defined once here, run by every backend over its dynamics primitives
(:meth:`gkb.sim.Simulator.dynamics_begin` and friends), configured under ``hold`` in
``conf/``. From the closed (kinematic) grasp, each finger is driven at the stall torque of
the grasp's finger force (the force times the lever from the joint to the finger's
contacts) and the object, now free, settles in the fingers without gravity: soft contacts
need a little penetration to carry force, and fingers at equal torque on opposite sides do
not balance (two fingers push the object against the third until the geometry or the
servos' squeeze does), so the object moves while it settles: under a millimetre to several
centimetres (a box pushed across the palm), which the result reports
(``settle_displacement``, ``settle_rotation``) and judges only where
``max_settle_displacement`` / ``max_settle_rotation_deg`` are set (failed phase
``settle``). Then the load phases, each measured against the settled pose: gravity alone,
then gravity plus a force of ``disturbance`` times the object's weight along +x, -x, +y, -y,
+z, -z of the world (as DexGraspBench does). The grasp holds when the object's centre of mass moves less than ``max_displacement`` and the
object turns less than ``max_rotation_deg`` in every phase. A simulation that produces
non-finite poses or throws the object far is reported as unstable, never as held. A grasp
whose closed hand starts deeper than ``max_start_penetration`` in the object or an obstacle
(an outcome of another object, or made by hand) fails at the start (failed phase ``start``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from gkb.grasp import GraspOutcome, HoldResult
from gkb.transforms import quat_wxyz

log = logging.getLogger(__name__)

G = 9.81
DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}


@dataclass
class HoldConfig:
    """Settings of the hold test (``hold`` in the Hydra config)."""

    timestep: float = 0.004
    settle_steps: int = 30
    gravity_steps: int = 20
    disturbance_steps: int = 15
    disturbance: float = 1.0  # force as a multiple of the object's weight
    directions: list[str] = field(default_factory=lambda: ["+x", "-x", "+y", "-y", "+z", "-z"])
    max_displacement: float = 0.01  # m
    max_rotation_deg: float = 10.0
    squeeze: float = 0.3  # rad: how far past the closed pose the fingers are driven
    sample_every: int = 5  # steps between pose checks
    unstable_distance: float = 0.5  # m: farther than this in one phase is a blown-up simulation
    max_settle_displacement: float | None = None  # m the object may move while it settles (None: not judged)
    max_settle_rotation_deg: float | None = None  # deg it may turn while it settles (None: not judged)
    max_start_penetration: float = 0.002  # m: a closed hand deeper in the object or an obstacle fails at the start

    def validate(self) -> None:
        """A ConfigError naming the first bad setting (every hold test checks its settings)."""
        from gkb.errors import ConfigError

        def number(k, lo, strict):
            v = getattr(self, k)
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)
            if not ok or v < lo or (strict and v <= lo):
                raise ConfigError(f"hold.{k} must be a finite number {'>' if strict else '>='} {lo:g}, got {v!r}")

        for k in ("settle_steps", "gravity_steps", "disturbance_steps", "sample_every"):
            v = getattr(self, k)
            least = 1 if k == "sample_every" else 0
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
                raise ConfigError(f"hold.{k} must be a whole number of steps >= {least}, got {v!r}")
        number("timestep", 0.0, True)
        number("disturbance", 0.0, False)
        number("max_displacement", 0.0, True)
        number("max_rotation_deg", 0.0, True)
        number("squeeze", 0.0, False)
        number("unstable_distance", 0.0, True)
        number("max_start_penetration", 0.0, True)
        for k in ("max_settle_displacement", "max_settle_rotation_deg"):
            if getattr(self, k) is not None:
                number(k, 0.0, True)
        if isinstance(self.directions, str) or not all(isinstance(d, str) for d in self.directions):
            raise ConfigError(f"hold.directions must be a list of {', '.join(DIRECTIONS)}, got {self.directions!r}")
        bad = [d for d in self.directions if d not in DIRECTIONS]
        if bad:
            raise ConfigError(f"hold.directions: unknown {bad}; known: {', '.join(DIRECTIONS)}")

    def samples(self, n: int) -> list[int]:
        """The steps done in a phase of ``n`` steps at which the object is sampled: every
        ``sample_every`` steps and at the phase's end."""
        return list(range(self.sample_every, n, self.sample_every)) + ([n] if n > 0 else [])

    def phases(self) -> list[tuple[str, int, np.ndarray]]:
        """(name, steps, force direction) of every measured phase, in order."""
        out = [("gravity", self.gravity_steps, np.zeros(3))]
        out += [(f"force {d}", self.disturbance_steps, np.asarray(DIRECTIONS[d], float)) for d in self.directions]
        return out


class _DrivePlan:
    """What :func:`drive_targets` needs of a hand, fixed by the hand, so computed once: per
    finger joint (the proximal, then the distal joint of every finger, in finger order) the
    finger, the joint's name, index, effort and upper limit, its parent link, its frame in
    the parent and its axis, the links it moves, and the lever used when none of them
    touches (half the links' reach)."""

    def __init__(self, hand):
        rows = []
        for k, f in enumerate(hand.fingers):
            for jname, moved in ((f.proximal_joint, f.proximal_links + f.distal_links), (f.distal_joint, f.distal_links)):
                j = hand.joint(jname)
                rows.append((k, jname, hand.joint_index(jname), float(j.effort), float(j.upper), frozenset(moved),
                             0.5 * max(hand.origin_reach(l) for l in moved), j.parent))
        self.rows = rows
        self.efforts = np.array([hand.joint(n).effort for n in hand.joint_names], dtype=float)
        self.finger = np.array([r[0] for r in rows], dtype=np.intp)
        self.index = np.array([r[2] for r in rows], dtype=np.intp)
        self.effort = np.array([r[3] for r in rows])
        self.upper = np.array([r[4] for r in rows])
        self.fallback = np.array([r[6] for r in rows])
        self.X_PJ = np.array([hand.joint(r[1]).X_PJ for r in rows], dtype=float)
        self.axis = np.array([hand.joint(r[1]).axis for r in rows], dtype=float)
        self.moves = {}  # link -> rows whose joint moves it
        for n, r in enumerate(rows):
            for link in r[5]:
                self.moves.setdefault(link, []).append(n)


def _drive_plan(hand) -> _DrivePlan:
    plan = hand.__dict__.get("_gkb_drive")
    if plan is None:
        plan = _DrivePlan(hand)
        hand.__dict__["_gkb_drive"] = plan
    return plan


_CAPPED: set[tuple[str, str]] = set()  # (hand, joint) already warned about in this process


def _warn_capped(hand, finger, joint: str, force: float, effort: float) -> None:
    """Say once a process that a joint cannot push as hard as a finger force asks: a warning
    when the force is beyond the finger's rated force (the input asks the impossible), else
    at info level (a contact far out on a link needs more torque than the joint has)."""
    if (hand.name, joint) in _CAPPED:
        return
    _CAPPED.add((hand.name, joint))
    beyond = force > float(finger.force_limit)
    (log.warning if beyond else log.info)(
        "hold test: a finger force of %.4g N%s needs more torque than joint %s of hand '%s' has (%.4g N m); "
        "it pushes with that (said once a joint)", force,
        f" (beyond the finger's rated {float(finger.force_limit):.4g} N)" if beyond else "", joint, hand.name, effort)


def drive_targets(sim, outcome: GraspOutcome, forces, squeeze: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint targets and torque limits that make each finger push at its grasp force.

    A finger joint is driven ``squeeze`` rad past its closed angle with at most the force
    times its lever: the mean distance from the joint's axis to the contacts on the links it
    moves (half the links' reach when they touch nothing). The spread keeps its angle.
    """
    hand = sim.hand
    plan = _drive_plan(hand)
    q = np.asarray(outcome.joints, dtype=float)
    forces = hand.finger_forces(forces)
    target = q.copy()
    limits = plan.efforts.copy()
    lever = plan.fallback.copy()
    mine = np.zeros((len(plan.rows), len(outcome.contacts)))  # 1 where a row's joint moves the contact's link
    for n, c in enumerate(outcome.contacts):
        mine[plan.moves.get(c.link, ()), n] = 1.0
    count = mine.sum(axis=1)
    touching = count > 0
    if touching.any():
        poses = hand.fk(q)
        X_WH = np.asarray(outcome.X_WH, dtype=float)
        R, t = X_WH[:3, :3], X_WH[:3, 3]
        pts_H = (np.array([c.point for c in outcome.contacts], dtype=float).reshape(-1, 3) - t) @ R
        X_HJ = np.array([poses[r[7]] for r in plan.rows]) @ plan.X_PJ
        p = X_HJ[:, :3, 3]
        a = np.einsum("rij,rj->ri", X_HJ[:, :3, :3], plan.axis)
        v = pts_H[None, :, :] - p[:, None, :]  # (rows, contacts, 3); distance to the axis: |v - (v.a) a|
        dist = np.sqrt(np.maximum(np.einsum("rcj,rcj->rc", v, v) - np.einsum("rcj,rj->rc", v, a) ** 2, 0.0))
        lever[touching] = (dist * mine).sum(axis=1)[touching] / count[touching]
    want = forces[plan.finger] * np.maximum(lever, 0.01)
    for n in np.flatnonzero(want > plan.effort):
        k, jname = plan.rows[n][0], plan.rows[n][1]
        _warn_capped(hand, hand.fingers[k], jname, float(forces[k]), float(plan.effort[n]))
    limits[plan.index] = np.minimum(plan.effort, want)
    target[plan.index] = np.minimum(q[plan.index] + squeeze, plan.upper)
    return target, limits


class HoldJudge:
    """The hold test's verdict over sampled object poses, phase by phase.

    Shared by :func:`hold_test` and by backends that run the protocol their own way (batched
    rollouts), so every implementation judges alike. A pose is the object's centre of mass
    in W and its orientation as a unit quaternion (w, x, y, z), or None when the simulation
    gave non-finite values. Usage: ``judge = HoldJudge(cfg, p0, q0, settle_steps)``; for
    every phase ``judge.begin(name)``, then ``judge.sample(steps_done, pose)`` after each
    block of steps (it returns a final :class:`HoldResult` when the test is over, True when
    the phase may stop early, False to go on), then ``judge.end_phase()`` (a final result,
    or None to go on); at the end ``judge.held()``.
    """

    def __init__(self, cfg: HoldConfig, p0, q0, steps: int):
        self.cfg = cfg
        self.p0 = tuple(float(v) for v in p0)
        self.q0 = tuple(float(v) for v in q0)
        self.max_d = cfg.max_displacement
        self.max_r = float(np.deg2rad(cfg.max_rotation_deg))
        self.steps = steps
        self.phases: list[dict] = []
        self.worst_d = self.worst_r = 0.0
        self.name, self.d, self.r, self.done = "", 0.0, 0.0, 0

    @staticmethod
    def settle_failed(cfg: HoldConfig, closed, settled, steps: int) -> HoldResult | None:
        """The verdict when the settling moved or turned the object past
        ``max_settle_displacement`` or ``max_settle_rotation_deg`` (when they are set): the
        grasp that holds would not be the one executed. None when it may go on."""
        if cfg.max_settle_displacement is None and cfg.max_settle_rotation_deg is None:
            return None
        d, r = pose_change(closed, settled)
        if cfg.max_settle_displacement is not None and d > cfg.max_settle_displacement:
            why = f"object moved {d * 1e3:.1f} mm while the fingers settled"
        elif cfg.max_settle_rotation_deg is not None and r > math.radians(cfg.max_settle_rotation_deg):
            why = f"object turned {math.degrees(r):.1f} deg while the fingers settled"
        else:
            return None
        return HoldResult(False, d, r, "settle", why, [{"phase": "settle", "displacement": d, "rotation": r}],
                          steps=steps)

    @staticmethod
    def unstable_at_settle(steps: int) -> HoldResult:
        return HoldResult(False, float("inf"), float("inf"), "settle", "simulation unstable (non-finite pose)",
                          steps=steps)

    def begin(self, name: str) -> None:
        self.name, self.d, self.r, self.done = name, 0.0, 0.0, 0

    def sample(self, done: int, pose) -> HoldResult | bool:
        self.done = done
        if pose is None:
            return HoldResult(False, float("inf"), float("inf"), self.name, "simulation unstable (non-finite pose)",
                              self.phases, self.steps + done)
        dist, rot = pose_change((self.p0, self.q0), pose)
        self.d, self.r = max(self.d, dist), max(self.r, rot)
        if dist > self.cfg.unstable_distance:
            self.phases.append({"phase": self.name, "displacement": self.d, "rotation": self.r})
            return HoldResult(False, self.d, self.r, self.name, "object thrown or simulation unstable", self.phases,
                              self.steps + done)
        return dist > self.max_d or rot > self.max_r

    def run_phase(self, name: str, n: int, advance, pose) -> HoldResult | None:
        """Judge one phase of ``n`` steps: ``advance(k)`` steps the simulation k steps and
        ``pose()`` samples the object; a final result, or None when the test goes on."""
        self.begin(name)
        done = 0
        for at in self.cfg.samples(n):
            advance(at - done)
            done = at
            verdict = self.sample(done, pose())
            if isinstance(verdict, HoldResult):
                return verdict
            if verdict:
                break
        return self.end_phase()

    def record_phase(self, name: str, steps: int, displacement: float, rotation: float) -> HoldResult | None:
        """Judge a phase of ``steps`` steps whose samples the caller reduced itself: the
        largest ``displacement`` and ``rotation`` of any (finite, none beyond
        ``unstable_distance``, none past a threshold before the last: else use
        :meth:`sample`). What :meth:`end_phase` gives after those samples."""
        self.begin(name)
        self.done, self.d, self.r = steps, max(0.0, displacement), max(0.0, rotation)
        return self.end_phase()

    def end_phase(self) -> HoldResult | None:
        self.steps += self.done
        self.phases.append({"phase": self.name, "displacement": self.d, "rotation": self.r})
        self.worst_d, self.worst_r = max(self.worst_d, self.d), max(self.worst_r, self.r)
        if self.d > self.max_d or self.r > self.max_r:
            what = "moved" if self.d > self.max_d else "turned"
            return HoldResult(False, self.worst_d, self.worst_r, self.name, f"object {what} too far", self.phases,
                              self.steps)
        return None

    def held(self) -> HoldResult:
        return HoldResult(True, self.worst_d, self.worst_r, "", "", self.phases, self.steps)


def com_pose(X_WO: np.ndarray, com_O: np.ndarray):
    """(centre of mass in W, unit quaternion w, x, y, z) of an object at ``X_WO``; None when
    the pose is not finite. What :class:`HoldJudge` samples."""
    if not np.all(np.isfinite(X_WO)):
        return None
    return tuple(X_WO[:3, :3] @ com_O + X_WO[:3, 3]), tuple(quat_wxyz(X_WO[:3, :3]))


def pose_change(P0, P1) -> tuple[float, float]:
    """Distance (m) between the centres of mass and angle (rad) between the orientations of
    two sampled poses (:func:`com_pose`'s); inf when either is None (non-finite)."""
    if P0 is None or P1 is None:
        return float("inf"), float("inf")
    (x0, y0, z0), (w0, a0, b0, c0) = P0
    (x1, y1, z1), (w1, a1, b1, c1) = P1
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0  # products, not ** 2: numpy's arrays square so, to the bit
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    return dist, 2.0 * math.acos(min(1.0, abs(w0 * w1 + a0 * a1 + b0 * b1 + c0 * c1)))


def finish(res: HoldResult, joints, closed, settled) -> HoldResult:
    """``res`` with the hand's final ``joints`` and how far the object moved and turned while
    it settled, from the ``closed`` pose (the executed grasp's) to the ``settled`` one."""
    res.joints = None if joints is None else [float(v) for v in joints]
    res.settle_displacement, res.settle_rotation = pose_change(closed, settled)
    return res


def hold_config(config) -> HoldConfig:
    """``config`` as a validated :class:`HoldConfig`: None is the defaults, a mapping its
    fields (``hold`` of the Hydra config); else a ConfigError."""
    from gkb.errors import ConfigError

    if config is None:
        cfg = HoldConfig()
    elif isinstance(config, HoldConfig):
        cfg = config
    elif hasattr(config, "keys"):
        known = {f.name for f in dataclasses.fields(HoldConfig)}
        unknown = sorted(set(map(str, config.keys())) - known)
        if unknown:
            raise ConfigError(f"hold: unknown setting(s) {unknown}; known: {', '.join(sorted(known))}")
        cfg = HoldConfig(**{str(k): config[k] for k in config.keys()})
    else:
        raise ConfigError(f"the hold test's config must be a gkb.hold.HoldConfig or a mapping of its settings, "
                          f"not {type(config).__name__}")
    cfg.validate()
    return cfg


def check_outcome(sim, outcome) -> None:
    """A ConfigError unless ``outcome`` is a :class:`GraspOutcome` of ``sim``'s hand (its
    joints, its hand pose a rigid transform); a BackendError when ``sim`` has no object."""
    from gkb.errors import BackendError, ConfigError
    from gkb.transforms import check_pose

    if not isinstance(outcome, GraspOutcome):
        raise ConfigError(f"a hold test takes the GraspOutcome of an execute, not {type(outcome).__name__}")
    if outcome.failed:
        return
    q = np.asarray(outcome.joints, dtype=float).reshape(-1)
    if len(q) != sim.hand.n_joints or not np.all(np.isfinite(q)):
        raise ConfigError(f"the grasp's joints must be {sim.hand.n_joints} finite angles of hand '{sim.hand.name}', "
                          f"got {q.tolist()}")
    check_pose(outcome.X_WH, "the grasp's hand pose X_WH")
    if sim.obj is None:
        raise BackendError(f"{sim.name}: a hold test needs an object: call load_object first")


def penetrating_start(sim, outcome: GraspOutcome, cfg: HoldConfig) -> HoldResult | None:
    """The failed result of a grasp whose closed hand lies deeper than
    ``cfg.max_start_penetration`` in the object or an obstacle (None: it does not). An
    executed grasp's closed hand touches the object within a millimetre; deeper, the outcome
    is of another object or pose, or made by hand, and the engine would push the object out of
    the hand (or throw it) and might call that held. A grasp this simulator executed in the
    scene it has (:func:`gkb.sim.executed_here`) is not measured again; else the hand is left
    at the grasp."""
    from gkb.sim import executed_here

    if executed_here(sim, outcome):
        return None
    limit = float(cfg.max_start_penetration)
    links = sim.hand.link_names
    sim.set_hand(outcome.X_WH, outcome.joints)
    d = np.asarray(sim.link_distances(links, distmax=limit), dtype=float)
    k = int(np.argmin(d))
    if not d[k] < -limit:
        return None
    return HoldResult(False, float("nan"), float("nan"), failed_phase="start",
                      reason=f"the closed hand starts in penetration ({-d[k] * 1e3:.1f} mm at {links[k]}; "
                             f"hold.max_start_penetration is {limit * 1e3:g} mm)")


def hold_test(sim, outcome: GraspOutcome, forces, config: HoldConfig | None = None) -> HoldResult:
    """Run the hold test of an executed grasp on ``sim`` (see the module docstring)."""
    cfg = hold_config(config)
    check_outcome(sim, outcome)
    if outcome.failed:
        return HoldResult(False, float("nan"), float("nan"), failed_phase="execute", reason=outcome.reason)
    stuck = penetrating_start(sim, outcome, cfg)
    if stuck is not None:
        return stuck
    obj = sim.obj
    weight_N = obj.weight * G
    com_O = np.asarray(obj.com, dtype=float)
    target, limits = drive_targets(sim, outcome, forces, cfg.squeeze)
    sim.set_hand(outcome.X_WH, outcome.joints)
    sim.dynamics_begin(target, limits, cfg.timestep)
    try:
        closed = sim.object_com_pose(com_O)
        sim.dynamics_step(cfg.settle_steps, np.zeros(3), gravity=False)
        P0 = sim.object_com_pose(com_O)
        if P0 is None:
            return finish(HoldJudge.unstable_at_settle(cfg.settle_steps), sim.hand_joints(), closed, P0)
        moved = HoldJudge.settle_failed(cfg, closed, P0, cfg.settle_steps)
        if moved is not None:
            return finish(moved, sim.hand_joints(), closed, P0)
        judge = HoldJudge(cfg, *P0, cfg.settle_steps)
        for name, n, direction in cfg.phases():
            force = direction * cfg.disturbance * weight_N
            failed = judge.run_phase(name, n, lambda k: sim.dynamics_step(k, force, gravity=True),
                                     lambda: sim.object_com_pose(com_O))
            if failed is not None:
                return finish(failed, sim.hand_joints(), closed, P0)
        return finish(judge.held(), sim.hand_joints(), closed, P0)
    finally:
        sim.dynamics_end()
