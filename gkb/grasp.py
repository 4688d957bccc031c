"""Grasps, contacts and the outcomes of executing and holding them.

Frames: W world, O object (its mesh's frame), H hand (see :mod:`gkb.hand`). A stored grasp
is relative to the object, ``X_OH``; a backend places the hand at ``X_WH = X_WO @ X_OH``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Contact:
    """A contact between a hand link and the object, in the world frame.

    ``normal`` is a unit vector pointing into the object (the direction the link pushes);
    ``force`` the normal force in N (0 for a kinematic contact not yet loaded); ``mu`` the
    Coulomb friction coefficient of the pair.
    """

    point: np.ndarray
    normal: np.ndarray
    link: str
    mu: float
    force: float = 0.0
    distance: float = 0.0  # signed distance of the pair, m (negative: penetration)

    def to_dict(self) -> dict:
        return {
            "point": [float(v) for v in self.point],
            "normal": [float(v) for v in self.normal],
            "link": self.link,
            "mu": float(self.mu),
            "force": float(self.force),
            "distance": float(self.distance),
        }


@dataclass
class Grasp:
    """A grasp of an object: the hand pose in the object frame, spread, joints and forces.

    ``joints`` are the final (closed) joint angles in the hand's joint order, or None before
    the grasp was executed; ``forces`` one finger force limit in N per finger.
    """

    X_OH: np.ndarray
    spread: float
    forces: np.ndarray
    joints: np.ndarray | None = None
    epsilon: float = 0.0
    volume: float = 0.0

    @property
    def approach(self) -> np.ndarray:
        """The approach direction (the palm normal, z of H) in the object frame."""
        return self.X_OH[:3, 2].copy()

    def to_dict(self) -> dict:
        return {
            "X_OH": np.asarray(self.X_OH).tolist(),
            "approach": self.approach.tolist(),
            "spread": float(self.spread),
            "joints": None if self.joints is None else [float(v) for v in self.joints],
            "forces": [float(v) for v in self.forces],
            "epsilon": float(self.epsilon),
            "volume": float(self.volume),
        }


@dataclass
class GraspOutcome:
    """What executing a grasp gave: the closed joints, the contacts and their quality.

    ``volume`` is the GWS volume, 0 until :func:`gkb.closing.grasp_volume` computes it (a full
    6-D hull costs more than the rest of the grasp). ``failed`` is set with a ``reason`` when the grasp could not be executed at all (the hand
    starts in penetration, the simulation became unstable, ...); such a grasp never holds.
    """

    X_WH: np.ndarray
    spread: float
    joints: np.ndarray
    contacts: list[Contact] = field(default_factory=list)
    epsilon: float = 0.0
    volume: float = 0.0
    failed: bool = False
    reason: str = ""
    iterations: int = 0
    stopped_links: list[str] = field(default_factory=list)

    @property
    def force_closure(self) -> bool:
        return (not self.failed) and self.epsilon > 0.0

    def links_in_contact(self) -> list[str]:
        return sorted({c.link for c in self.contacts})

    def to_dict(self) -> dict:
        return {
            "X_WH": np.asarray(self.X_WH).tolist(),
            "spread": float(self.spread),
            "joints": [float(v) for v in self.joints],
            "contacts": [c.to_dict() for c in self.contacts],
            "epsilon": float(self.epsilon),
            "volume": float(self.volume),
            "failed": self.failed,
            "reason": self.reason,
            "iterations": self.iterations,
        }


@dataclass
class HoldResult:
    """The verdict of the hold test: whether the object stayed in the hand under every load.

    ``displacement`` (m) and ``rotation`` (rad) are the worst seen in any measured phase,
    relative to the object's pose once it settled in the fingers; ``failed_phase`` names
    the first phase that broke a limit ('' when it held). ``settle_displacement`` and
    ``settle_rotation`` are how far the object moved and turned while it settled (from the
    executed grasp's pose; not judged), and ``joints`` the hand's simulated joint angles
    when the test ended (None where nothing was simulated).
    """

    held: bool
    displacement: float
    rotation: float
    failed_phase: str = ""
    reason: str = ""
    phases: list[dict] = field(default_factory=list)
    steps: int = 0
    settle_displacement: float = float("nan")
    settle_rotation: float = float("nan")
    joints: list[float] | None = None

    def to_dict(self) -> dict:
        return {
            "held": self.held,
            "displacement": float(self.displacement),
            "rotation": float(self.rotation),
            "failed_phase": self.failed_phase,
            "reason": self.reason,
            "phases": self.phases,
            "steps": self.steps,
            "settle_displacement": float(self.settle_displacement),
            "settle_rotation": float(self.settle_rotation),
            "joints": None if self.joints is None else [float(v) for v in self.joints],
        }
