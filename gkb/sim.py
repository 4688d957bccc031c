"""The simulator protocol: what a physics backend implements.

A backend is a subclass of :class:`Simulator`, registered through the ``gkb_backends`` hook
(:mod:`gkb.hookspecs`). It loads the hand (from the generated URDF or MJCF) and an object
(its convex pieces, its mass, centre of mass and friction), places the hand kinematically,
answers signed-distance queries between hand links and the scene, reports contacts, and
steps the dynamics for the hold test. The grasp itself (closing the fingers) and the hold
test's protocol are defined once in the core over these primitives, so every engine closes
the hand and judges a grasp the same way; a backend may override :meth:`execute` or
:meth:`hold` with a faster engine-specific path that keeps their meaning.

A backend is a context manager: leaving it (or :meth:`close`) frees every engine resource,
so a reused worker process (Hydra's joblib launcher) starts the next job clean.

Frames: W world; O object; H hand; ``X_WO`` is where the object is, ``X_WH`` the hand.
The world's gravity is along -z of W.
"""

from __future__ import annotations

import abc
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

        Raises :class:`gkb.errors.BackendError` when the engine cannot load it.
        """

    @abc.abstractmethod
    def add_obstacle(self, obstacle: Obstacle) -> None:
        """Add a static obstacle that the hand must not touch."""

    def reset(self) -> None:
        """Back to the state after :meth:`load_object`: object at X_WO, hand open, at rest."""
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
        >= distmax when the link is farther than distmax."""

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
        body (mass, centre of mass and friction from the object), the hand's base stays fixed,
        every hand joint is driven towards ``q_target`` with at most ``torque_limits`` (N m,
        one per joint); gravity off until :meth:`dynamics_step` asks for it."""

    @abc.abstractmethod
    def dynamics_step(self, steps: int, force_W: np.ndarray, gravity: bool) -> None:
        """Advance ``steps`` steps with an external force (N) on the object's centre of mass."""

    @abc.abstractmethod
    def object_pose(self) -> np.ndarray:
        """The object's current pose X_WO (its mesh frame, not its inertial frame)."""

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

        return close_hand(self, X_WH, spread, forces, settings)

    def hold(self, outcome: GraspOutcome, forces: np.ndarray, config: "HoldConfig | None" = None) -> HoldResult:
        """The hold test of an executed grasp (:func:`gkb.hold.hold_test`)."""
        from gkb.hold import HoldConfig, hold_test

        return hold_test(self, outcome, forces, config or HoldConfig())


@dataclass
class CloseSettings:
    """How the kinematic close runs: stop distance, contact margin, iteration cap."""

    tolerance: float = 3e-5  # a link within 0.03 mm stops
    contact_margin: float = 5e-4  # links within 0.5 mm count as touching
    max_iterations: int = 400
    start_penetration: float = 1e-3  # deeper than 1 mm at the start: the grasp fails
