"""Scenes: an object on a support, obstacles beside it, and kinematic checks against them.

A scene places the object at ``X_WO`` and holds static obstacles (:class:`gkb.sim.Obstacle`:
boxes, or convex pieces of a mesh). When the scene has a support, it is a wide thin box whose
top face is at the object's lowest point (the object rests on it), added as one more
obstacle named ``support``.

The grasp selection of :mod:`gkb.novel` asks whether a stored grasp's approach is blocked
(paper V.B) without the physics engine: the hand's collision boxes (:class:`gkb.hand.BoxGeom`)
along the approach are tested against each obstacle's box (a box obstacle's own, or the
oriented bounding box of a mesh obstacle: conservative) by the separating-axis test, all
pairs at once in numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from gkb.errors import ConfigError
from gkb.sim import Obstacle
from gkb.transforms import make_pose, rpy_matrix

__all__ = ["Scene", "boxes_overlap", "hand_boxes", "obstacle_box", "pose_from", "support_for"]


def pose_from(xyz=(0.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 0.0), what: str = "pose") -> np.ndarray:
    """``X`` from a position (m) and roll, pitch, yaw in degrees; a one-line error otherwise."""
    try:
        p = np.asarray(xyz, dtype=np.float64).reshape(3)
        r = np.deg2rad(np.asarray(rpy_deg, dtype=np.float64).reshape(3))
    except (TypeError, ValueError):
        raise ConfigError(f"{what}: xyz and rpy_deg must be three numbers each, got {xyz!r} and {rpy_deg!r}") from None
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
        raise ConfigError(f"{what}: xyz and rpy_deg must be finite, got {np.asarray(p, float).tolist()} and "
                          f"{np.rad2deg(np.asarray(r, float)).tolist()}")
    return make_pose(rpy_matrix(r), p)


def obstacle_box(ob: Obstacle) -> tuple[np.ndarray, np.ndarray]:
    """``(X_WB, half_extents)`` of an obstacle: its box, or its pieces' oriented bounding box."""
    X = np.asarray(ob.X_WB, dtype=np.float64)
    if ob.extents is not None:
        return X, 0.5 * np.asarray(ob.extents, dtype=np.float64)
    pts = np.vstack([np.asarray(p.vertices) for p in ob.pieces])
    box = trimesh.PointCloud(pts).bounding_box_oriented
    T = np.asarray(box.primitive.transform, dtype=np.float64)
    return X @ T, 0.5 * np.asarray(box.primitive.extents, dtype=np.float64)


def hand_boxes(hand, X_WH: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand's collision boxes at X_WH and joints q: ``(poses (n,4,4), half extents (n,3))``."""
    poses = hand.fk(q)
    Xs, halves = [], []
    for name in hand.link_names:
        X_WL = X_WH @ poses[name]
        for b in hand.links[name].boxes:
            Xs.append(X_WL @ b.X_LG)
            halves.append(0.5 * np.asarray(b.size, dtype=np.float64))
    return np.asarray(Xs), np.asarray(halves)


def boxes_overlap(Xa: np.ndarray, ha: np.ndarray, Xb: np.ndarray, hb: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether box a[i] and box b[j] overlap (separating-axis test), as an (na, nb) array.

    ``Xa`` (na, 4, 4) and ``ha`` (na, 3) are poses and half extents; so are ``Xb``, ``hb``.
    ``margin`` (m) grows every box: boxes closer than it count as overlapping; a negative
    margin lets them touch and interpenetrate that much.
    """
    ha = np.asarray(ha, dtype=np.float64) + 0.5 * margin
    hb = np.asarray(hb, dtype=np.float64) + 0.5 * margin
    d = Xb[None, :, :3, 3] - Xa[:, None, :3, 3]  # (na, nb, 3)
    out = np.zeros(d.shape[:2], dtype=bool)
    # pairs whose world-aligned bounding boxes are apart are separated (along a world axis):
    # the 15-axis test is for the rest
    wa = np.abs(Xa[:, :3, :3]) @ np.abs(ha)[..., None]  # (na, 3, 1): half extents along x, y, z
    wb = np.abs(Xb[:, :3, :3]) @ np.abs(hb)[..., None]
    i, j = np.nonzero(np.all(np.abs(d) <= wa[:, None, :, 0] + wb[None, :, :, 0], axis=-1))
    if not len(i):
        return out
    A = np.swapaxes(Xa[i, :3, :3], -1, -2)  # (n, 3, 3): rows are a's axes
    B = np.swapaxes(Xb[j, :3, :3], -1, -2)
    d = d[i, j]
    # candidate axes: 3 of a, 3 of b, 9 cross products
    cross = np.cross(A[:, :, None, :], B[:, None, :, :]).reshape(-1, 9, 3)
    axes = np.concatenate([A, B, cross], axis=1)  # (n, 15, 3)
    norms = np.linalg.norm(axes, axis=-1)
    valid = norms > 1e-9
    axes = axes / np.where(valid, norms, 1.0)[..., None]
    ra = np.sum(np.abs(axes @ np.swapaxes(A, -1, -2)) * ha[i][:, None, :], axis=-1)
    rb = np.sum(np.abs(axes @ np.swapaxes(B, -1, -2)) * hb[j][:, None, :], axis=-1)
    dist = np.abs((axes @ d[..., None])[..., 0])
    separated = (dist > ra + rb) & valid
    out[i, j] = ~np.any(separated, axis=-1)
    return out


def support_for(vertices_W: np.ndarray, extents=(0.6, 0.6, 0.3)) -> Obstacle:
    """A support box under the object: centred below it, its top at the object's lowest point. It
    is deep (30 cm by default) so that no start below the table top counts as free."""
    v = np.asarray(vertices_W, dtype=np.float64)
    e = np.asarray(extents, dtype=np.float64).reshape(3)
    if np.any(e <= 0) or not np.all(np.isfinite(e)):
        raise ConfigError(f"support extents must be three lengths > 0, got {list(e)}")
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    top = float(v[:, 2].min())
    return Obstacle("support", make_pose(p=[c[0], c[1], top - 0.5 * e[2]]), extents=tuple(float(x) for x in e))


@dataclass
class Scene:
    """Where the object is and what is around it (all in the world frame)."""

    X_WO: np.ndarray = field(default_factory=lambda: np.eye(4))
    obstacles: list[Obstacle] = field(default_factory=list)

    @property
    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(poses (n,4,4), half extents (n,3))`` of the obstacles' boxes."""
        if not self.obstacles:
            return np.zeros((0, 4, 4)), np.zeros((0, 3))
        pairs = [obstacle_box(o) for o in self.obstacles]
        return np.asarray([p[0] for p in pairs]), np.asarray([p[1] for p in pairs])

    def check_object(self, obj, tolerance: float = 1e-3) -> None:
        """Raise :class:`ConfigError` when the object at X_WO reaches into an obstacle by more
        than ``tolerance`` (m): a pose that puts the object inside an obstacle. The object's
        vertices, face centres and edge midpoints are tested against each obstacle's box, and
        the box centres against the object (a watertight mesh)."""
        m = obj.mesh
        pts = np.vstack([m.vertices, m.triangles_center, m.vertices[m.edges_unique].mean(axis=1)])
        v = pts @ self.X_WO[:3, :3].T + self.X_WO[:3, 3]
        inside = np.zeros(len(self.obstacles), dtype=bool)
        if self.obstacles and m.is_watertight:
            from gkb.decompose import winding_number

            X_OW = np.linalg.inv(self.X_WO)
            centres = np.asarray([obstacle_box(o)[0][:3, 3] for o in self.obstacles])
            inside = np.abs(winding_number(m, centres @ X_OW[:3, :3].T + X_OW[:3, 3])) > 0.5
        for ob, centre_in_object in zip(self.obstacles, inside):
            X, h = obstacle_box(ob)
            p_B = (v - X[:3, 3]) @ X[:3, :3]
            depth = np.min(h - np.abs(p_B), axis=1)  # > 0: inside, by that much
            if centre_in_object or float(depth.max(initial=-np.inf)) > tolerance:
                raise ConfigError(
                    f"obstacle '{ob.name}': the object '{obj.name}' at its pose reaches "
                    f"{1e3 * max(float(depth.max()), 0.0):.1f} mm into it: move the object or the obstacle")

    def free_start(self, hand, X_WH: np.ndarray, q: np.ndarray, *, approach: float = 0.10, step: float = 0.005,
                   max_backoff: float = 0.15, margin: float = 0.0) -> float | None:
        """How far back along its approach (m) the open hand must start to be clear of every
        obstacle, with the approach behind it clear for ``approach`` metres; None when no start
        within ``max_backoff`` is (the grasp's approach is blocked). 0.0 without obstacles.

        The hand at joints ``q`` is placed at X_WH moved back by 0, ``step``, 2 ``step``, ...
        along -z of H (the approach); its boxes are tested against the obstacles' boxes.
        """
        Xo, ho = self.boxes
        if not len(Xo):
            return 0.0
        Xh, hh = hand_boxes(hand, np.asarray(X_WH, dtype=np.float64), q)
        a = np.asarray(X_WH, dtype=np.float64)[:3, 2]
        n_back = int(round(max_backoff / step)) + 1
        n_app = max(int(math.ceil(approach / step)), 1)
        ds = step * np.arange(n_back + n_app)
        X = np.repeat(Xh[None], len(ds), axis=0)
        X[:, :, :3, 3] -= ds[:, None, None] * a
        hit = boxes_overlap(X.reshape(-1, 4, 4), np.tile(hh, (len(ds), 1)), Xo, ho, margin)
        free = ~hit.reshape(len(ds), -1).any(axis=1)
        # first start whose approach (the n_app placements behind it) is free as well
        run = np.convolve(free.astype(int), np.ones(n_app + 1, dtype=int), mode="valid") == n_app + 1
        ok = np.flatnonzero(run[:n_back])
        return float(ds[ok[0]]) if len(ok) else None
