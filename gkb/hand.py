"""The hand interface: a hand is a tree of links, revolute joints with limits, and fingers.

A :class:`HandModel` is pure data plus forward kinematics in numpy. Physics backends build
their models from it (through the URDF and MJCF generated from it, see
:mod:`gkb.hands.generate`), and the core closes the hand over the backends' distance queries
(:mod:`gkb.closing`). A second hand is a new description (links, joints, fingers) plus a
small subclass where its closing behaviour differs.

Frames: ``H`` is the hand frame (the palm's centre on its surface, z along the palm normal,
i.e. the approach direction); every link ``L`` has its own frame; ``X_HL`` is the pose of a
link in the hand frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class BoxGeom:
    """A collision and visual box of a link: full side lengths and its pose in the link frame."""

    size: tuple[float, float, float]
    X_LG: np.ndarray = field(default_factory=lambda: np.eye(4))

    def corners_L(self) -> np.ndarray:
        """The eight corners in the link frame, (8, 3)."""
        h = 0.5 * np.asarray(self.size)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        c = signs * h
        return c @ self.X_LG[:3, :3].T + self.X_LG[:3, 3]


@dataclass(frozen=True)
class Link:
    name: str
    mass: float
    boxes: tuple[BoxGeom, ...]
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def inertia(self) -> np.ndarray:
        """Inertia about the link's centre of mass (boxes of uniform density, parallel axes)."""
        vols = np.array([np.prod(b.size) for b in self.boxes])
        if len(self.boxes) == 0 or vols.sum() <= 0:
            return np.eye(3) * 1e-6
        I = np.zeros((3, 3))
        c = np.asarray(self.com)
        for b, v in zip(self.boxes, vols):
            m = self.mass * v / vols.sum()
            x, y, z = b.size
            Ib = m / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
            R = b.X_LG[:3, :3]
            d = b.X_LG[:3, 3] - c
            I += R @ Ib @ R.T + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        return I


@dataclass(frozen=True)
class Joint:
    """A revolute joint; ``X_PJ`` is the joint frame in the parent link frame, the child link
    frame coincides with the joint frame at angle 0 and turns about ``axis`` (in that frame)."""

    name: str
    parent: str
    child: str
    axis: tuple[float, float, float]
    X_PJ: np.ndarray
    lower: float
    upper: float
    effort: float  # N m
    velocity: float  # rad/s
    fixed: bool = False


@dataclass(frozen=True)
class Finger:
    """A finger that closes as a non-back-drivable Barrett finger does.

    ``proximal`` drives ``distal`` through ``coupling`` (distal = coupling * proximal) until the
    proximal links are stopped; then the distal joint breaks away and closes alone.
    """

    name: str
    proximal_joint: str
    distal_joint: str
    proximal_links: tuple[str, ...]
    distal_links: tuple[str, ...]
    coupling: float
    force_limit: float  # N at the finger pads


class HandModel:
    """Links, joints, fingers and the spread of a hand, with forward kinematics."""

    def __init__(
        self,
        name: str,
        base_link: str,
        links: list[Link],
        joints: list[Joint],
        fingers: list[Finger],
        spread_joints: dict[str, float],
        spread_limits: tuple[float, float],
        max_graspable_extents: tuple[float, float, float],
        description: str = "",
    ):
        self.name = name
        self.base_link = base_link
        self.links = {l.name: l for l in links}
        self.link_names = [l.name for l in links]
        self.joints = joints
        self.joint_names = [j.name for j in joints if not j.fixed]
        self.fingers = fingers
        self.spread_joints = dict(spread_joints)  # joint name -> sign times the spread angle
        self.spread_limits = spread_limits
        self.max_graspable_extents = tuple(max_graspable_extents)
        self.description = description
        self._joint_index = {n: i for i, n in enumerate(self.joint_names)}
        self._joints = {j.name: j for j in joints}
        self._by_child = {j.child: j for j in joints}
        # topological order of joints from the base
        order: list[Joint] = []
        known = {base_link}
        pending = list(joints)
        while pending:
            nxt = [j for j in pending if j.parent in known]
            if not nxt:
                raise ValueError(f"hand '{name}': joints do not form a tree from '{base_link}'")
            for j in nxt:
                order.append(j)
                known.add(j.child)
                pending.remove(j)
        self._order = order
        # forward kinematics, per joint in that order: parent, child, the joint frame in the
        # parent, its rotation, and the cross-product matrix of its unit axis and its square
        # (Rodrigues: R(a) = I + sin a K + (1 - cos a) K^2); the index of a moving joint
        self._fk_terms = []
        for j in order:
            X_PJ = np.array(j.X_PJ, dtype=float)
            k = np.asarray(j.axis, dtype=float)
            k = k / np.linalg.norm(k)
            K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
            self._fk_terms.append((j.parent, j.child, X_PJ, X_PJ[:3, :3].copy(), K, K @ K,
                                   None if j.fixed else self._joint_index[j.name]))

    # -- joint vectors ---------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def joint_index(self, name: str) -> int:
        return self._joint_index[name]

    def joint(self, name: str) -> Joint:
        return self._joints[name]

    def lower(self) -> np.ndarray:
        return np.array([self.joint(n).lower for n in self.joint_names])

    def upper(self) -> np.ndarray:
        return np.array([self.joint(n).upper for n in self.joint_names])

    def open_configuration(self, spread: float) -> np.ndarray:
        """Joint vector of the completely open hand at a spread angle (radians)."""
        lo, hi = self.spread_limits
        if not (lo - 1e-9 <= spread <= hi + 1e-9):
            raise ValueError(f"spread {spread:.3f} rad outside [{lo:.3f}, {hi:.3f}]")
        q = self.lower().copy()
        for name, sign in self.spread_joints.items():
            q[self.joint_index(name)] = sign * spread
        return q

    def finger_forces(self, forces, what: str = "forces") -> np.ndarray:
        """``forces`` as one finite force >= 0 N per finger (a single number is every
        finger's); else a ConfigError naming ``what``."""
        from gkb.errors import ConfigError

        n = len(self.fingers)
        raw = forces if isinstance(forces, np.ndarray) else np.asarray(forces, dtype=object)
        try:  # text and truth values are no forces, though numpy would read them as numbers
            if raw.dtype.kind in "USb" or (raw.dtype.kind == "O" and any(
                    isinstance(v, (str, bytes, bool, np.bool_)) for v in raw.reshape(-1))):
                raise TypeError
            f = np.asarray(forces, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"{what} must be numbers (N), one a finger of hand '{self.name}', "
                              f"not {forces!r}") from None
        if f.ndim > 1 and f.size in (1, n):  # a column (3, 1) or a row (1, 3) of forces
            f = f.reshape(-1)
        if f.ndim > 1 or (f.ndim == 1 and len(f) not in (1, n)):
            raise ConfigError(f"{what}: hand '{self.name}' has {n} fingers, got {f.size} forces")
        if not (np.all(np.isfinite(f)) and np.all(f >= 0.0)):
            raise ConfigError(f"{what} must be finite numbers >= 0 N, not {f.tolist()}")
        return np.broadcast_to(f.reshape(-1) if f.ndim else f, (n,)).copy()

    def check_spread(self, spread, what: str = "spread") -> float:
        """``spread`` (rad) as a float within the hand's spread limits; else a ConfigError."""
        from gkb.errors import ConfigError

        lo, hi = self.spread_limits
        try:
            if isinstance(spread, (str, bytes, bool, np.bool_)):
                raise TypeError
            s = float(spread)
        except (TypeError, ValueError):
            raise ConfigError(f"{what} must be a number (rad), not {spread!r}") from None
        if not (lo - 1e-9 <= s <= hi + 1e-9):
            raise ConfigError(f"{what} {s!r} rad is outside the spread limits [{lo:.6g}, {hi:.6g}] of hand "
                              f"'{self.name}'")
        return s

    def spread_of(self, q: np.ndarray) -> float:
        name, sign = next(iter(self.spread_joints.items()))
        return float(sign * q[self.joint_index(name)])

    # -- kinematics ------------------------------------------------------------------------
    def fk(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Poses ``X_HL`` of every link for the joint vector ``q``."""
        X = {self.base_link: np.eye(4)}
        eye3 = np.eye(3)
        for parent, child, X_PJ, R_PJ, K, K2, i in self._fk_terms:
            if i is None:
                X[child] = X[parent] @ X_PJ
                continue
            a = float(q[i])
            T = X_PJ.copy()
            T[:3, :3] = R_PJ @ (eye3 + math.sin(a) * K + (1.0 - math.cos(a)) * K2)
            X[child] = X[parent] @ T
        return X

    def joint_axis_H(self, q: np.ndarray, joint: str, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """A point on and the direction of a joint's axis in the hand frame."""
        poses = poses if poses is not None else self.fk(q)
        j = self.joint(joint)
        X_HJ = poses[j.parent] @ j.X_PJ
        return X_HJ[:3, 3], X_HJ[:3, :3] @ np.asarray(j.axis, float)

    def origin_reach(self, link: str) -> float:
        """The largest distance from a link's frame origin to a corner of its boxes."""
        return max((float(np.linalg.norm(b.corners_L(), axis=1).max()) for b in self.links[link].boxes), default=0.0)

    @property
    def max_graspable_volume(self) -> float:
        """Volume of the largest box the open hand can enclose (the paper's size denominator)."""
        return float(np.prod(self.max_graspable_extents))

    def dof_names(self) -> list[str]:
        return ["spread"] + [f.name for f in self.fingers]
