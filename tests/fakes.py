"""A tiny analytic backend for testing the core alone: the object is a sphere.

Distances between the hand's boxes and the sphere are exact (closest point on a box), so
the core's closing and hold protocol can be checked without any physics engine. It is
never used in place of the real backends.
"""

from __future__ import annotations

import numpy as np

from gkb.grasp import Contact
from gkb.sim import Simulator


def box_point_distance(center_G, half):
    """Signed distance from a point to a box (in the box frame) and the closest box point."""
    q = np.abs(center_G) - half
    outside = np.linalg.norm(np.maximum(q, 0.0))
    inside = min(np.max(q), 0.0)
    closest = np.clip(center_G, -half, half)
    return outside + inside, closest


class SphereSim(Simulator):
    name = "fake-sphere"

    def __init__(self, hand, options=None):
        super().__init__(hand, options)
        self.radius = float(self.options.get("radius", 0.03))
        self.script = None  # object poses the dynamics will report, for hold-protocol tests
        self._t = 0
        self.closed = False

    def close(self):
        self.closed = True

    def load_object(self, obj, X_WO=None):
        self.obj = obj
        self.X_WO = np.eye(4) if X_WO is None else np.array(X_WO, float)
        self._pose = self.X_WO.copy()

    def add_obstacle(self, obstacle):
        self.obstacles.append(obstacle)

    def set_hand(self, X_WH, q):
        self.X_WH = np.array(X_WH, float)
        self.q = np.array(q, float)
        self._poses = {n: self.X_WH @ X for n, X in self.hand.fk(self.q).items()}

    def set_object_pose(self, X_WO):
        self._pose = np.array(X_WO, float)

    def _link_query(self, link):
        c_W = self._pose[:3, 3]
        best = (np.inf, None)
        for b in self.hand.links[link].boxes:
            X_WG = self._poses[link] @ b.X_LG
            c_G = X_WG[:3, :3].T @ (c_W - X_WG[:3, 3])
            d, p_G = box_point_distance(c_G, 0.5 * np.asarray(b.size))
            if d < best[0]:
                best = (d, X_WG[:3, :3] @ p_G + X_WG[:3, 3])
        return best[0] - self.radius, best[1]

    def link_distances(self, links, distmax, obstacles=True):
        return np.array([self._link_query(l)[0] for l in links])

    def contacts(self, margin):
        out = []
        c_W = self._pose[:3, 3]
        for l in self.hand.link_names:
            d, p_link = self._link_query(l)
            if d < margin:
                n = c_W - p_link
                n = n / np.linalg.norm(n)
                out.append(Contact(c_W - n * self.radius, n, l, self.obj.friction, distance=d))
        return out

    # scripted dynamics: the object follows self.script (a list of 4x4 poses per step)
    def dynamics_begin(self, q_target, torque_limits, timestep):
        self.began = (np.array(q_target), np.array(torque_limits), timestep)
        self._t = 0

    def dynamics_step(self, steps, force_W, gravity):
        self._t += steps

    def object_pose(self):
        if self.script is None:
            return self._pose.copy()
        return self.script(self._t)

    def dynamics_end(self):
        self._pose = self.X_WO.copy()
