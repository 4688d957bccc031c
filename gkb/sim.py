"""The simulator protocol: what a physics backend implements.

A backend is a subclass of :class:`Simulator`, registered through the ``gkb_backends`` hook
(:mod:`gkb.hookspecs`). It loads the hand (from the generated URDF or MJCF) and an object
(its convex pieces, its mass, centre of mass and friction), places the hand kinematically,
answers signed-distance queries between hand links and the scene, reports contacts, and
steps the dynamics for the hold test. The grasp itself (closing the fingers) and the hold
test's protocol are defined once in the core over these primitives, so every engine closes
the hand and judges a grasp the same way; a backend may override :meth:`execute` or
:meth:`hold` with a faster engine-specific path that keeps their meaning.

Obstacles (a support, a cube beside the object) are static and have one meaning in every
backend: the hand must not touch them, so the kinematic queries see them (the close stops a
finger at an obstacle, :meth:`Simulator.hand_in_collision` rejects a hand pose inside one),
but the object never touches them. The hold test judges the grasp by the hand alone, as if
the object had been lifted off its support.

A backend is a context manager: leaving it (or :meth:`close`) frees every engine resource,
so a reused worker process (Hydra's joblib launcher) starts the next job clean.

Frames: W world; O object; H hand; ``X_WO`` is where the object is, ``X_WH`` the hand.
The world's gravity is along -z of W.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from gkb.grasp import Contact, GraspOutcome, HoldResult
from gkb.hand import HandModel

if TYPE_CHECKING:  # pragma: no cover
    from gkb.hold import HoldConfig
    from gkb.objects import GraspObject


@dataclass
class Obstacle:
    """A static obstacle: a box (``extents``) or convex pieces (``pieces``) placed at ``X_WB``."""

    name: str
    X_WB: np.ndarray
    extents: tuple[float, float, float] | None = None
    pieces: list | None = None  # trimesh.Trimesh convex pieces in the obstacle frame


def check_load(obj, X_WO) -> np.ndarray:
    """What every :meth:`Simulator.load_object` checks before it touches its engine: ``obj`` is
    a :class:`gkb.objects.GraspObject` and ``X_WO`` (None: the identity) a rigid transform;
    returns X_WO as a float 4x4 array, or raises a ConfigError naming the bad input."""
    from gkb.errors import ConfigError
    from gkb.objects import GraspObject
    from gkb.transforms import check_pose

    if not isinstance(obj, GraspObject):
        raise ConfigError(f"load_object: the object must be a gkb.objects.GraspObject (gkb.catalog.build_object "
                          f"makes one), got {type(obj).__name__}")
    what = f"load_object: object '{obj.name}'"
    w = obj.weight
    if isinstance(w, bool) or not isinstance(w, (int, float, np.integer, np.floating)) or not (math.isfinite(w) and w > 0):
        raise ConfigError(f"{what}: its weight must be a finite number > 0 kg, got {w!r}")
    try:
        com = np.asarray(obj.com, dtype=np.float64)
    except (TypeError, ValueError):
        com = None
    if com is None or com.shape != (3,) or not np.all(np.isfinite(com)):
        raise ConfigError(f"{what}: its centre of mass must be 3 finite numbers, got {obj.com!r}")
    if isinstance(obj.pieces, (str, bytes)) or not isinstance(obj.pieces, (list, tuple)):
        raise ConfigError(f"{what}: its pieces must be a list of convex meshes (gkb.decompose.decompose makes "
                          f"them), got {type(obj.pieces).__name__}")
    for k, piece in enumerate(obj.pieces):
        problem = _piece_problem(piece)
        if problem:
            raise ConfigError(f"{what}: convex piece {k} {problem}")
    return np.eye(4) if X_WO is None else check_pose(X_WO, f"X_WO (the pose of object '{obj.name}')")


def check_distmax(sim, distmax) -> None:
    """The ConfigError of :meth:`Simulator.link_distances` for a ``distmax`` that is no number
    >= 0 (a negative one read as penetration on one engine and as 0 on another)."""
    if isinstance(distmax, (bool, np.bool_)) or not isinstance(distmax, (int, float, np.integer, np.floating)) \
            or not distmax >= 0:
        from gkb.errors import ConfigError

        raise ConfigError(f"{sim.name}: link_distances' distmax must be a number >= 0 m, not {distmax!r}")


def check_loaded(sim, obj, what: str) -> None:
    """A ConfigError unless ``obj`` is the object loaded in ``sim`` (a planner run on a
    simulator holding another object, or none, grasped that one or nothing)."""
    from gkb.errors import ConfigError

    loaded = getattr(sim, "obj", None)
    if loaded is None:
        raise ConfigError(f"{what}: the simulator has no object: sim.load_object(obj) first")
    if loaded is not obj:
        raise ConfigError(f"{what}: the simulator holds object '{getattr(loaded, 'name', loaded)}', not "
                          f"'{getattr(obj, 'name', obj)}': sim.load_object(obj) first")


def check_dynamics(sim, q_target, torque_limits, timestep) -> tuple[np.ndarray, np.ndarray, float]:
    """What every :meth:`Simulator.dynamics_begin` checks: the timestep a finite number > 0 s,
    the joint targets and torque limits one finite number a joint (or one for all), the limits
    >= 0. Returns them as float arrays of the hand's joints and a float; else a ConfigError."""
    from gkb.errors import ConfigError

    from gkb.errors import finite_number

    name = getattr(sim, "name", "") or type(sim).__name__
    if not (finite_number(timestep) and timestep > 0):
        raise ConfigError(f"{name}: the timestep must be a finite number > 0 s, not {timestep!r}")
    n = sim.hand.n_joints
    out = []
    for what, v in (("joint targets", q_target), ("torque limits", torque_limits)):
        try:
            a = np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()
        except (TypeError, ValueError):
            a = None
        if a is None or not np.all(np.isfinite(a)):
            raise ConfigError(f"{name}: the {what} must be {n} finite numbers (one a joint) or one for all, "
                              f"not {v!r}")
        out.append(a)
    if np.any(out[1] < 0):
        raise ConfigError(f"{name}: the torque limits must be >= 0 N m, not {out[1].tolist()}")
    return out[0], out[1], float(timestep)


def check_obstacle(obstacle) -> None:
    """What every :meth:`Simulator.add_obstacle` checks before it touches its engine: an
    :class:`Obstacle` whose pose is a rigid transform within :data:`gkb.transforms.MAX_DISTANCE`
    and which is a box of three finite lengths > 0 m or a list of convex pieces (each solid and
    finite); else a ConfigError naming the obstacle and the problem."""
    from gkb.errors import ConfigError, finite_number
    from gkb.transforms import check_pose

    if not isinstance(obstacle, Obstacle):
        raise ConfigError(f"add_obstacle: the obstacle must be a gkb.sim.Obstacle, got {type(obstacle).__name__}")
    what = f"add_obstacle: obstacle '{obstacle.name}'"
    check_pose(obstacle.X_WB, f"{what}: its pose X_WB")
    e = obstacle.extents
    if e is not None:
        ok = (not isinstance(e, (str, bytes)) and hasattr(e, "__len__") and len(e) == 3
              and all(finite_number(v) and v > 0 for v in e))
        if not ok:
            raise ConfigError(f"{what}: its extents must be three finite lengths > 0 m, got {e!r}")
        return
    if not obstacle.pieces or isinstance(obstacle.pieces, (str, bytes)) or not isinstance(obstacle.pieces, (list, tuple)):
        raise ConfigError(f"{what}: give it extents (a box) or a list of convex pieces, got neither")
    for k, piece in enumerate(obstacle.pieces):
        problem = _piece_problem(piece)
        if problem:
            raise ConfigError(f"{what}: convex piece {k} {problem}")


def dynamics_pieces(obj, backend: str) -> list:
    """The convex pieces an engine loads for ``obj``: its pieces, or, for an object not
    decomposed whose mesh is convex, that mesh's hull; a BackendError naming ``backend`` for
    an undecomposed object that is not convex (its hull would fill its cavities)."""
    from gkb.errors import BackendError

    pieces = list(obj.pieces)
    if pieces:
        return pieces
    from gkb.decompose import is_convex

    if not is_convex(obj.mesh):
        raise BackendError(f"{backend}: object '{obj.name}' has no convex pieces: decompose it first "
                           "(gkb.catalog.build_object does)")
    return [obj.mesh.convex_hull]


def _piece_problem(piece) -> str | None:
    """What makes ``piece`` no convex piece an engine can load (None: nothing): not a mesh,
    fewer than 4 vertices or faces, non-finite vertices, or flat (no volume)."""
    try:
        v = np.asarray(piece.vertices, dtype=np.float64)
        f = np.asarray(piece.faces)
    except (AttributeError, TypeError, ValueError):
        return f"is not a mesh (got {type(piece).__name__})"
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or len(f) < 4:
        return f"is degenerate ({len(v)} vertices, {len(f)} faces; a solid has at least 4 of each)"
    if not np.all(np.isfinite(v)):
        return "has non-finite vertices"
    sv = np.linalg.svd(v - v.mean(axis=0), compute_uv=False)
    if not sv[0] > 0 or sv[2] <= 1e-9 * sv[0]:
        return f"is flat (its {len(v)} vertices lie in a plane or a line): it has no volume"
    return None


class Simulator(abc.ABC):
    """A physics engine running gkb's hand and one object, headless.

    Subclasses set :attr:`name` and implement the abstract methods. ``options`` are the
    backend's own settings (its Hydra config under ``sim``).
    """

    name: ClassVar[str] = ""

    def __init__(self, hand: HandModel, options: dict[str, Any] | None = None):
        self.hand = hand
        self.options = dict(options or {})
        self.obj: GraspObject | None = None
        self.X_WO = np.eye(4)
        self.X_WH = np.eye(4)
        self.q = hand.open_configuration(hand.spread_limits[0])
        self.obstacles: list[Obstacle] = []

    # -- lifetime --------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @abc.abstractmethod
    def close(self) -> None:
        """Free every engine resource; the instance is unusable afterwards. Idempotent."""

    # -- scene -----------------------------------------------------------------------------
    @abc.abstractmethod
    def load_object(self, obj: GraspObject, X_WO: np.ndarray | None = None) -> None:
        """Load ``obj`` (replacing any previous object) from its convex pieces, static at X_WO.

        Checks its input with :func:`check_load` first (a ConfigError for what is no object or
        no rigid pose); raises :class:`gkb.errors.BackendError` when the engine cannot load it.
        """

    @abc.abstractmethod
    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Add a static obstacle (appended to :attr:`obstacles`) that the hand must not touch.

        The kinematic queries see it: :meth:`link_distances` with ``obstacles=True`` and
        :meth:`hand_in_collision` measure the hand against it, so the close stops a finger at
        it; :meth:`contacts` never lists it (contacts are with the object only). The object
        does not touch it: during a dynamic episode (:meth:`dynamics_begin`) the object passes
        through every obstacle, so an object resting on a support is held by the hand alone or
        falls. The hand's links do collide with it in the episode, as in the close (the hand's
        base is fixed there anyway)."""

    def clear_obstacles(self) -> None:
        """Remove every obstacle (the object, the hand and their poses stay): the distances and
        collisions are the object's alone again, and :attr:`obstacles` is empty.

        Backends implement it: bodies cannot be taken out of an engine's scene in an
        engine-independent way, so the default raises NotImplementedError (a backend that
        lacks it keeps working for every scene it never has to clear)."""
        raise NotImplementedError(f"the {self.name or type(self).__name__} backend ({type(self).__qualname__}) "
                                  "does not implement Simulator.clear_obstacles()")

    def reset(self) -> None:
        """Back to the state after :meth:`load_object`: object at X_WO, hand open, at rest; a
        dynamic episode under way is ended first (a backend marks one with ``_in_dynamics``)."""
        if getattr(self, "_in_dynamics", False):
            self.dynamics_end()
        if self.obj is not None:
            self.set_object_pose(self.X_WO)
        self.set_hand(self.X_WH, self.hand.open_configuration(self.hand.spread_limits[0]))

    # -- kinematic queries -----------------------------------------------------------------
    @abc.abstractmethod
    def set_hand(self, X_WH: np.ndarray, q: np.ndarray) -> None:
        """Place the hand's base at X_WH with joint angles q (no dynamics)."""

    @abc.abstractmethod
    def set_object_pose(self, X_WO: np.ndarray) -> None:
        """Move the object (static) to X_WO."""

    @abc.abstractmethod
    def link_distances(self, links: Sequence[str], distmax: float, obstacles: bool = True) -> np.ndarray:
        """Signed distances (m) from each link to the object (and the obstacles when asked),
        at the current hand placement; negative is penetration. A value may be any number
        >= distmax when the link is farther than distmax; ``distmax`` is a number >= 0 (else
        a ConfigError: :func:`check_distmax`)."""

    @abc.abstractmethod
    def contacts(self, margin: float) -> list[Contact]:
        """Contacts between the hand's links and the object, at the current hand placement:
        every link within ``margin`` of the object, one contact a (link, convex piece) pair,
        at the closest points, the normal pointing into the object."""

    def hand_in_collision(self, X_WH: np.ndarray, q: np.ndarray, tolerance: float = 0.0,
                          obstacles: bool = True) -> bool:
        """Whether the hand at X_WH with joints q penetrates the object or an obstacle by
        more than ``tolerance``."""
        self.set_hand(X_WH, q)
        d = self.link_distances(self.hand.link_names, distmax=0.0, obstacles=obstacles)
        return bool(np.min(d) < -tolerance)

    # -- dynamics for the hold test --------------------------------------------------------
    @abc.abstractmethod
    def dynamics_begin(self, q_target: np.ndarray, torque_limits: np.ndarray, timestep: float) -> None:
        """Start a dynamic episode from the current kinematic state: the object becomes a free
        body (mass, centre of mass and friction from the object), the hand's base stays fixed
        (kinematic, at X_WH), every hand joint is driven towards ``q_target`` with at most
        ``torque_limits`` (N m, one per joint); gravity off until :meth:`dynamics_step` asks
        for it. The object collides with the hand only, never with the obstacles: the hold
        test judges the hand alone (as if the object were lifted off its support), while the
        hand's links still meet the obstacles as they did in the close."""

    @abc.abstractmethod
    def dynamics_step(self, steps: int, force_W: np.ndarray, gravity: bool) -> None:
        """Advance ``steps`` steps with an external force (N) on the object's centre of mass."""

    @abc.abstractmethod
    def object_pose(self) -> np.ndarray:
        """The object's current pose X_WO (its mesh frame, not its inertial frame)."""

    def object_com_pose(self, com_O: np.ndarray):
        """What the hold test samples: the object's centre of mass ``com_O`` (in O) in W, and
        the orientation of a frame fixed in the object as a unit quaternion (w, x, y, z); None
        when the pose is not finite. The default derives both from :meth:`object_pose`; a
        backend may answer from its engine's state directly, and its quaternion may be of any
        frame fixed in the object (the test compares orientations only with each other)."""
        from gkb.hold import com_pose

        return com_pose(self.object_pose(), np.asarray(com_O, dtype=float))

    @abc.abstractmethod
    def dynamics_end(self) -> None:
        """End the episode: the object static again at the pose it was loaded at."""

    def hand_joints(self) -> np.ndarray:
        """The hand's current joint angles (after dynamics, the simulated ones)."""
        return self.q.copy()

    # -- the grasp -------------------------------------------------------------------------
    def execute(self, X_WH: np.ndarray, spread: float, forces: np.ndarray,
                settings: "CloseSettings | None" = None) -> GraspOutcome:
        """Close the open hand at X_WH and ``spread`` until every finger stalls; the contacts
        and their quality. The default closes kinematically (:func:`gkb.closing.close_hand`)."""
        from gkb.closing import close_hand

        out = close_hand(self, X_WH, spread, forces, settings)
        if not out.failed:
            remember_outcome(self, out)
        return out

    def hold(self, outcome: GraspOutcome, forces: np.ndarray, config: "HoldConfig | None" = None) -> HoldResult:
        """The hold test of an executed grasp (:func:`gkb.hold.hold_test`)."""
        from gkb.hold import HoldConfig, hold_test

        return hold_test(self, outcome, forces, config or HoldConfig())


#: how many of its latest executed grasps a simulator remembers (:func:`executed_here`)
_REMEMBERED = 512


def _scene(sim) -> tuple:
    """What an executed grasp's closed hand was checked against: the object, its pose, the obstacles."""
    return id(sim.obj), np.asarray(sim.X_WO, dtype=float).tobytes(), tuple(id(o) for o in sim.obstacles)


def _grasp_bytes(outcome) -> tuple[bytes, bytes]:
    return (np.asarray(outcome.X_WH, dtype=float).tobytes(), np.asarray(outcome.joints, dtype=float).tobytes())


def remember_outcome(sim, outcome) -> None:
    """Note that ``sim`` executed ``outcome`` in its current scene (see :func:`executed_here`)."""
    import weakref

    book = sim.__dict__.setdefault("_executed", {})
    if len(book) >= _REMEMBERED:
        book.pop(next(iter(book)))
    book[id(outcome)] = (weakref.ref(outcome), _scene(sim), _grasp_bytes(outcome))


def executed_here(sim, outcome) -> bool:
    """Whether ``outcome`` is one of ``sim``'s latest executed grasps, unchanged, in the scene it
    was executed in (same object, pose and obstacles): its closed hand was then checked to
    start free and stopped at contact, so a hold test need not measure it again."""
    rec = getattr(sim, "_executed", {}).get(id(outcome))
    return (rec is not None and rec[0]() is outcome and rec[1] == _scene(sim)
            and rec[2] == _grasp_bytes(outcome))


@dataclass
class CloseSettings:
    """How the kinematic close runs: stop distance, contact margin, iteration cap."""

    tolerance: float = 3e-5  # a link within 0.03 mm stops
    contact_margin: float = 5e-4  # links within 0.5 mm count as touching
    max_iterations: int = 400
    start_penetration: float = 1e-3  # deeper than 1 mm at the start: the grasp fails
