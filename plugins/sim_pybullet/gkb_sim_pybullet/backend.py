"""The pybullet backend: gkb's :class:`~gkb.sim.Simulator` protocol on pybullet (Bullet 3).

Two worlds
----------
A simulator owns two pybullet physics clients, both in ``DIRECT`` mode (no window, no GUI
thread, ever), each with the hand (the generated URDF, a fixed-base multibody), the object
(one body whose collision shape is a compound of its convex pieces, loaded from a URDF
written for it, one ``<collision>`` mesh per piece) and the obstacles:

* the *kinematic* world answers the distance and contact queries of the close. Its object is
  static (mass 0) and its shapes are plain convex hulls and boxes, so ``getClosestPoints``
  runs GJK/EPA: one closest point per pair, signed distances;
* the *dynamic* world runs the hold test. Its shapes carry polyhedral features, so a face
  resting on a face gets its whole clipped contact patch in one step. Without them Bullet adds
  one GJK point a step to a manifold, and a box squeezed into the palm kept sliding and
  turning in the fingers instead of settling (the contract's firm grasp failed). Polyhedral
  features change ``getClosestPoints``, though: it measures hulls without their margins and a
  penetration along the axis the clipping used (up to 15 mm deeper than EPA's minimum
  translation), and with SAT on it misses separated pairs altogether. That is why the queries
  have a world of their own.

Both worlds are built with the simulator, and the object and the obstacles go into both
when they are loaded (about 20 ms a world, 10-20 ms for the mug's 29 pieces): a hold test
then costs what its steps cost.

Obstacles are static bodies in both worlds. The kinematic world measures the hand against
them; in the dynamic world the object's collisions with every obstacle are switched off
(``setCollisionFilterPair``), so the hold test judges the hand alone (an object resting on a
support falls unless the hand holds it), while the hand's links still meet the obstacles.

Frames and pybullet's conventions
---------------------------------
* Quaternions are ``xyzw`` in pybullet (gkb's transforms spell the order out).
* A body's base pose in pybullet is the pose of its *inertial* frame, not of its link frame.
  The palm frame H is converted with the hand base's local inertial frame
  (``getDynamicsInfo(...)[3:5]``); the object's inertial frame is written at its centre of mass
  on its principal axes and read back the same way, so ``set_object_pose`` and
  ``object_pose`` speak of the mesh frame O, never of the inertial frame.

Collision margins (kinematic world)
-----------------------------------
Bullet pads convex shapes with a collision margin (1 mm for what the URDF importer builds)
and pybullet does not let a link's margin be changed. The two kinds of shape differ:

* a convex *hull* (every object piece) is inflated by its margin ``m_o``: the reported
  distance is the true one less ``m_o`` exactly (for separated shapes), and the reported point
  on the object lies ``m_o`` off its surface along the normal;
* a *box* (every hand link) keeps its size, its edges and corners rounded with radius
  ``m_h``: faces are exact, an edge or a corner looks up to ``(sqrt(3) - 1) m_h`` farther than
  it is.

:meth:`PybulletSimulator.link_distances` therefore reports, for each closest pair with unit
normal ``n``, the separation of the *true* shapes along ``n``:
``d + m_o - m_h (|n.a1| + |n.a2| + |n.a3| - 1)`` (``a_i`` the box's axes). It is exact for a
face against anything and for a box corner against a face, and never more than the true
distance, so conservative advancement stays conservative. Below ``_EXACT_BAND`` (where the
close decides that a finger stops) a pair whose closest feature is a rounded edge or corner
is measured again on an exact, margin-0 copy of the link's box (pybullet lets a *base*'s
margin be set). Against Bullet itself on margin-0 shapes: within 1e-9 m at the median, 1.5 um
near contact, 0.15 mm short at worst farther away (raw: 0.3-1.0 mm short). ``m_o`` is
measured once per simulator, by a probe against an exact box, not assumed.

Other pitfalls handled here
---------------------------
* ``createCollisionShapeArray`` keeps at most 16 children and drops the rest silently (the
  CoACD mug has 29 pieces): objects come from a URDF instead, which has no such cap.
* Contact manifolds (with their warm-start impulses) survive a reset of a body's pose, so
  the same grasp held twice in a row moved differently the second time (0.12 then 0.17 mm
  on a cylinder grasp; after another grasp the manifolds no longer matched and the first
  figure came back). Each hold test drops the object's manifolds first (its collision filter
  set anew takes it out of the broadphase and back): a hold test is bit-reproducible episode
  after episode, in any order.
* A maximal-coordinates rigid body is 10 % cheaper a step, but ``getDynamicsInfo`` reports a
  wrong inertial frame for it, and it carried state from one hold test into the next even
  with its manifolds dropped: the object is a one-link multibody.
* OBJ file caching is keyed by file name: it is switched off and every object gets fresh files.
* Friction of two bodies is multiplied: hand links get 1.0, the object its material's.
* Bodies may fall asleep (the sleeping timer survives episodes): sleeping is disabled.
* External forces are cleared after every ``stepSimulation``: the load is applied every step.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np
import pybullet as p

from gkb.decompose import box_pose
from gkb.errors import BackendError, ConfigError
from gkb.grasp import Contact
from gkb.resources import hand_asset
from gkb.sim import Obstacle, Simulator, check_distmax, check_dynamics, check_load, check_obstacle, dynamics_pieces
from gkb.transforms import check_pose, quat_wxyz, quat_wxyz_matrix, wxyz_to_xyzw, xyzw_to_wxyz

log = logging.getLogger(__name__)

G = 9.81

#: The backend's options (``sim`` in the Hydra config) and their defaults; see
#: ``conf/sim/pybullet.yaml`` for what each one does.
DEFAULTS: dict[str, Any] = {
    # the hold test (the dynamic world)
    "solver_iterations": 20,
    "contact_erp": 0.2,
    "friction_erp": 0.2,
    "contact_breaking_threshold": 0.005,
    "polyhedral_features": True,
    "enable_sat": False,
    "primitive_boxes": True,
    "friction_anchor": True,
    "cone_friction": False,
    "object_linear_damping": 0.0,
    "object_angular_damping": 0.0,
    "position_gain": 0.1,
    "velocity_gain": 1.0,
    "max_joint_velocity": None,
    # distance queries (the kinematic world)
    "distance_cutoff": None,
    "correct_margins": True,
}

_FAR = [1.0e4, 1.0e4, 1.0e4]

#: Objects loaded into one pair of pybullet clients before both are started afresh
#: (:meth:`PybulletSimulator._renew_worlds`).
RENEW_EVERY = 25

#: Below this corrected distance (m), a link's distance to a rounded edge or corner of its box
#: is measured again on an exact (margin-0) copy of the box. The correction is off by at most
#: 0.15 mm (and never too far), so above the band no finger can be within the close's stop
#: tolerance; below it the stop is decided on exact distances.
_EXACT_BAND = 3.0e-4


def _options(options: dict[str, Any]) -> dict[str, Any]:
    opts = dict(DEFAULTS)
    unknown = sorted(set(options) - set(DEFAULTS) - {"name"})
    if unknown:
        raise ConfigError(f"sim: unknown pybullet option(s) {unknown}; known: {', '.join(sorted(DEFAULTS))}")
    opts.update({k: v for k, v in options.items() if k != "name"})

    def number(key, lo=0.0, allow_none=False, strict=False):
        v = opts[key]
        if v is None and allow_none:
            return
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or v < lo or (strict and v <= lo):
            what = f"> {lo:g}" if strict else f">= {lo:g}"
            raise ConfigError(f"sim.{key} must be a finite number {what}{' or null' if allow_none else ''}, got {v!r}")

    if not (isinstance(opts["solver_iterations"], int) and not isinstance(opts["solver_iterations"], bool)
            and opts["solver_iterations"] >= 1):
        raise ConfigError(f"sim.solver_iterations must be an integer >= 1, got {opts['solver_iterations']!r}")
    for key in ("contact_erp", "friction_erp", "object_linear_damping", "object_angular_damping",
                "position_gain", "velocity_gain"):
        number(key)
    number("contact_breaking_threshold", strict=True)
    number("max_joint_velocity", allow_none=True, strict=True)
    number("distance_cutoff", allow_none=True, strict=True)
    for key in ("enable_sat", "polyhedral_features", "friction_anchor", "correct_margins", "primitive_boxes",
                "cone_friction"):
        if not isinstance(opts[key], bool):
            raise ConfigError(f"sim.{key} must be true or false, got {opts[key]!r}")
    return opts


# -- small pure-Python / numpy helpers -------------------------------------------------------
def _pose(X: np.ndarray) -> tuple[list[float], list[float]]:
    """Position and xyzw quaternion of a 4x4 pose."""
    return X[:3, 3].tolist(), wxyz_to_xyzw(quat_wxyz(X[:3, :3])).tolist()


def _matrix(pos, orn_xyzw) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = quat_wxyz_matrix(xyzw_to_wxyz(orn_xyzw))
    X[:3, 3] = pos
    return X


def _inv(X: np.ndarray) -> np.ndarray:
    Xi = np.eye(4)
    Xi[:3, :3] = X[:3, :3].T
    Xi[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return Xi


def _qmul(a, b) -> tuple[float, float, float, float]:
    """Product of two xyzw quaternions (a then b in the body frame)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _qapply(q, v, t=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """The xyzw quaternion ``q`` applied to the vector ``v``, plus ``t``."""
    x, y, z, w = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty + t[0], vy + w * ty + z * tx - x * tz + t[1],
            vz + w * tz + x * ty - y * tx + t[2])


def _rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw of a rotation (R = Rz(y) Ry(p) Rx(r))."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:
        return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def reach_table(hand) -> dict[str, list[tuple[int, float]]]:
    """Per link, (joint index, reach) for every movable joint between the base and the link: the
    largest distance from the joint's origin (on its axis) to a point of the link in any
    configuration (the chain's lengths plus the link's own reach). A joint change of ``dq``
    moves no point of the link farther than ``reach * |dq|``."""
    by_child = {j.child: j for j in hand.joints}
    out = {}
    for name in hand.link_names:
        terms = []
        acc = hand.origin_reach(name)
        cur = name
        while cur in by_child:
            j = by_child[cur]
            if not j.fixed:
                terms.append((hand.joint_index(j.name), acc))
            acc += float(np.linalg.norm(np.asarray(j.X_PJ)[:3, 3]))
            cur = j.parent
        out[name] = terms
    return out


def object_inertia(pieces, weight: float, com: np.ndarray) -> np.ndarray:
    """Inertia tensor (kg m^2) about ``com`` of ``weight`` spread uniformly over the convex pieces."""
    vols = np.array([abs(float(pc.volume)) for pc in pieces])
    total = vols.sum()
    if not np.isfinite(total) or total <= 0.0:
        raise BackendError("the object's convex pieces have no volume")
    I = np.zeros((3, 3))
    for pc, v in zip(pieces, vols):
        if v <= 0.0:
            continue
        m = weight * v / total
        # trimesh: moment_inertia about the piece's centre of mass, for its density
        I_c = np.asarray(pc.moment_inertia, dtype=float) * (m / (abs(float(pc.mass)) or v))
        d = np.asarray(pc.center_mass, dtype=float) - com
        I += I_c + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    I = 0.5 * (I + I.T)
    return I + 1e-9 * max(weight, 1e-6) * np.eye(3)  # a thin object stays invertible


def principal_axes(I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and a proper rotation whose columns are the principal axes."""
    w, V = np.linalg.eigh(I)
    if np.linalg.det(V) < 0.0:
        V[:, 2] = -V[:, 2]
    return w, V


def _write_obj(path: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    with open(path, "w", encoding="ascii") as fh:
        fh.write("\n".join(lines) + "\n")


def _as_box(vertices: np.ndarray, faces: np.ndarray):
    """(pose, full extents) when a convex piece is a box (:func:`gkb.decompose.box_pose`)."""
    if len(vertices) != 8:
        return None
    import trimesh  # noqa: PLC0415

    return box_pose(trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False))


class _Body:
    """What a world needs to load the object or a convex obstacle: pieces and mass properties."""

    def __init__(self, tag, pieces, mass=0.0, com=None, R_OI=None, I_diag=None, friction=1.0):
        self.tag = tag
        self.pieces = pieces  # [(vertices, faces)]
        self.mass = float(mass)
        self.com = np.zeros(3) if com is None else np.asarray(com, float)
        self.com_key = tuple(float(v) for v in self.com)  # the inertial frame's origin, as plain floats
        self.R_OI = np.eye(3) if R_OI is None else np.asarray(R_OI, float)
        self.I_diag = np.zeros(3) if I_diag is None else np.asarray(I_diag, float)
        self.friction = float(friction)


class _World:
    """One pybullet client with the hand, and the object and obstacles once they are added."""

    def __init__(self, hand, opts: dict[str, Any], sat: bool, features: bool, anchor: bool = False,
                 object_ignores_obstacles: bool = False):
        self.hand = hand
        self.opts = opts
        self.sat = sat
        self.anchor = anchor
        self.object_ignores_obstacles = object_ignores_obstacles
        self.cid: int | None = None
        self.obj_id: int | None = None
        self.obstacles: list[tuple[int, float]] = []  # (body, hull margin)
        self.last_X_WH: np.ndarray | None = None
        self.base_pos = (0.0, 0.0, 0.0)
        self.base_orn = (0.0, 0.0, 0.0, 1.0)
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise BackendError("pybullet could not start a DIRECT physics client")
        self.cid = cid
        try:
            self._setup(sat, features)
        except BaseException:
            self.close()  # a half-built world must not keep its client
            raise

    def _setup(self, sat: bool, features: bool) -> None:
        cid, opts = self.cid, self.opts
        p.setPhysicsEngineParameter(
            enableFileCaching=0,
            deterministicOverlappingPairs=1,
            numSolverIterations=int(opts["solver_iterations"]),
            contactERP=float(opts["contact_erp"]),
            frictionERP=float(opts["friction_erp"]),
            contactBreakingThreshold=float(opts["contact_breaking_threshold"]),
            enableSAT=int(sat),
            enableConeFriction=int(opts["cone_friction"]),
            physicsClientId=cid,
        )
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        self.flags = p.URDF_USE_INERTIA_FROM_FILE | (p.URDF_INITIALIZE_SAT_FEATURES if features else 0)
        self._load_hand()

    def close(self) -> None:
        cid, self.cid = self.cid, None
        if cid is not None:
            try:
                p.disconnect(physicsClientId=cid)
            except p.error:  # the client is gone already: nothing left to free
                pass
        self.obj_id = None
        self.obstacles = []

    # -- the hand --------------------------------------------------------------------------
    def _load_hand(self) -> None:
        cid, hand = self.cid, self.hand
        try:
            path = hand_asset(hand.name, "urdf")
        except FileNotFoundError as exc:
            raise BackendError(f"pybullet: {exc}") from None
        try:
            hid = p.loadURDF(str(path), useFixedBase=True, flags=self.flags, physicsClientId=cid)
        except p.error as exc:
            raise BackendError(f"pybullet cannot load the hand URDF {path}: {exc}") from None
        self.hand_id = hid
        n = p.getNumJoints(hid, physicsClientId=cid)
        joints: dict[str, int] = {}
        links: dict[str, int] = {p.getBodyInfo(hid, physicsClientId=cid)[0].decode(): -1}
        for i in range(n):
            info = p.getJointInfo(hid, i, physicsClientId=cid)
            joints[info[1].decode()] = i
            links[info[12].decode()] = i
        missing = [j for j in hand.joint_names if j not in joints] + [l for l in hand.link_names if l not in links]
        if missing:
            raise BackendError(f"pybullet: the hand URDF {path.name} lacks {missing}")
        self.joint_idx = [joints[j] for j in hand.joint_names]
        self.link_idx = {l: links[l] for l in hand.link_names}
        # the base's pose in pybullet is its inertial frame: X_HI converts the palm frame
        dyn = p.getDynamicsInfo(hid, -1, physicsClientId=cid)
        self.X_HI = _matrix(dyn[3], dyn[4])
        # friction is multiplied by the object's: 1 on the hand leaves the material's
        for i in range(-1, n):
            p.changeDynamics(hid, i, lateralFriction=1.0, spinningFriction=0.0, rollingFriction=0.0,
                             restitution=0.0, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                             frictionAnchor=int(self.anchor), physicsClientId=cid)
        # per link: its box's margin (the rounding radius of its edges) and the box's orientation
        # in the link's inertial frame (what getLinkStates reports), for the margin correction
        self.box: dict[int, tuple[float, tuple | None]] = {}
        self.box_shape: dict[int, tuple] = {}  # full size, position and orientation in the inertial frame
        self.probes: dict[int, int] = {}  # exact (margin 0) copies of the link boxes, made on demand
        for name, i in self.link_idx.items():
            shapes = p.getCollisionShapeData(hid, i, physicsClientId=cid)
            if len(shapes) == 1 and shapes[0][2] == p.GEOM_BOX:
                q_IG = tuple(float(v) for v in shapes[0][6])
                identity = abs(abs(q_IG[3]) - 1.0) < 1e-12
                self.box[i] = (float(p.getDynamicsInfo(hid, i, physicsClientId=cid)[11]), None if identity else q_IG)
                self.box_shape[i] = (tuple(shapes[0][3]), tuple(shapes[0][5]), q_IG)
            elif shapes:
                log.debug("hand link '%s' is not one box: its margin is not corrected", name)

    def set_hand(self, X_WH: np.ndarray, qlist: list[float]) -> bool:
        """Place the hand (no dynamics); whether its base moved."""
        cid = self.cid
        moved = self.last_X_WH is None or not np.array_equal(X_WH, self.last_X_WH)
        if moved:
            pos, orn = _pose(X_WH @ self.X_HI)
            p.resetBasePositionAndOrientation(self.hand_id, pos, orn, physicsClientId=cid)
            self.last_X_WH = X_WH.copy()
            self.base_pos = tuple(pos)
            self.base_orn = tuple(orn)
        p.resetJointStatesMultiDof(self.hand_id, self.joint_idx, [[v] for v in qlist],
                                   targetVelocities=[[0.0]] * len(qlist), physicsClientId=cid)
        return moved

    def probe(self, link: int, pos, orn) -> int:
        """The exact copy of a link's box (margin 0: sharp edges), placed at the box's world pose."""
        b = self.probes.get(link)
        if b is None:
            size = self.box_shape[link][0]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.5 * float(v) for v in size],
                                           physicsClientId=self.cid)
            b = p.createMultiBody(0.0, shape, basePosition=_FAR, physicsClientId=self.cid)
            p.changeDynamics(b, -1, collisionMargin=0.0, physicsClientId=self.cid)
            self.probes[link] = b
        p.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=self.cid)
        return b

    # -- bodies from convex pieces -----------------------------------------------------------
    def load_pieces(self, body: _Body, dynamic: bool) -> tuple[int, np.ndarray]:
        """One multibody whose link frame is the pieces' frame, from a URDF with one mesh per
        piece; its id and ``X_OI`` (its inertial frame in that frame, as pybullet has it)."""
        cid = self.cid
        tmp = tempfile.mkdtemp(prefix=f"gkb_pybullet_{body.tag}_")
        try:
            cols = []
            for k, (v, f) in enumerate(body.pieces):
                box = _as_box(v, f) if dynamic and self.opts["primitive_boxes"] else None
                if box is not None:  # Bullet's box: the same solid, analytic box-box contacts
                    X, ext = box
                    cols.append(f'    <collision><origin xyz="{_fmt(X[:3, 3])}" rpy="{_fmt(_rpy(X[:3, :3]))}"/>'
                                f'<geometry><box size="{_fmt(ext)}"/></geometry></collision>')
                    continue
                fn = os.path.join(tmp, f"piece_{k}.obj")
                _write_obj(fn, v, f)
                cols.append(f'    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="{fn}"/>'
                            "</geometry></collision>")
            mass = body.mass if dynamic else 0.0
            Ixx, Iyy, Izz = (float(x) for x in (body.I_diag if dynamic else np.zeros(3)))
            urdf = "\n".join([
                '<?xml version="1.0"?>',
                f'<robot name="{body.tag}">',
                f'  <link name="{body.tag}">',
                f'    <inertial><origin xyz="{_fmt(body.com)}" rpy="{_fmt(_rpy(body.R_OI))}"/>'
                f'<mass value="{mass:.12g}"/><inertia ixx="{Ixx:.12g}" iyy="{Iyy:.12g}" izz="{Izz:.12g}" '
                'ixy="0" ixz="0" iyz="0"/></inertial>',
                *cols,
                "  </link>",
                "</robot>",
            ])
            path = os.path.join(tmp, f"{body.tag}.urdf")
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(urdf)
            try:
                # a one-link multibody, not a maximal-coordinates rigid body (see the module docstring)
                bid = p.loadURDF(path, useFixedBase=not dynamic, flags=self.flags, physicsClientId=cid)
            except p.error as exc:
                raise BackendError(f"pybullet cannot load {body.tag} ({len(body.pieces)} convex pieces): "
                                   f"{exc}") from None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # pybullet keeps no reference to the files
        dyn = p.getDynamicsInfo(bid, -1, physicsClientId=cid)
        p.changeDynamics(bid, -1, lateralFriction=body.friction, spinningFriction=0.0, rollingFriction=0.0,
                         restitution=0.0, linearDamping=float(self.opts["object_linear_damping"]),
                         angularDamping=float(self.opts["object_angular_damping"]),
                         activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, frictionAnchor=int(self.anchor),
                         physicsClientId=cid)
        return bid, _matrix(dyn[3], dyn[4])

    def set_object(self, body: _Body | None, dynamic: bool) -> None:
        if self.obj_id is not None:
            p.removeBody(self.obj_id, physicsClientId=self.cid)
            self.obj_id = None
        if body is not None:
            self.obj_id, self.X_OI = self.load_pieces(body, dynamic)
            self.X_IO = _inv(self.X_OI)
            for bid, _ in self.obstacles:
                self._object_ignores(bid)

    def _object_ignores(self, obstacle_id: int) -> None:
        """No collision between the object and an obstacle, in a world that asks for it.

        A pair filter outlives its bodies, and a removed body's id may be given to a new one;
        but in such a world every body except the hand is the object or an obstacle, so a
        stale filter can only ever keep apart two bodies that are meant to be apart."""
        if self.object_ignores_obstacles and self.obj_id is not None:
            p.setCollisionFilterPair(self.obj_id, obstacle_id, -1, -1, 0, physicsClientId=self.cid)

    def place_object(self, X_WO: np.ndarray) -> None:
        pos, orn = _pose(X_WO @ self.X_OI)
        p.resetBasePositionAndOrientation(self.obj_id, pos, orn, physicsClientId=self.cid)
        p.resetBaseVelocity(self.obj_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.cid)

    def object_pose(self) -> np.ndarray:
        pos, orn = p.getBasePositionAndOrientation(self.obj_id, physicsClientId=self.cid)
        return _matrix(pos, orn) @ self.X_IO

    def add_obstacle(self, obstacle: Obstacle, hull_margin: float) -> None:
        cid = self.cid
        X = np.asarray(obstacle.X_WB, dtype=float)
        if obstacle.extents is not None:  # checked (gkb.sim.check_obstacle): three lengths > 0
            half = [0.5 * float(e) for e in obstacle.extents]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            pos, orn = _pose(X)
            bid = p.createMultiBody(0.0, shape, basePosition=pos, baseOrientation=orn, physicsClientId=cid)
            p.changeDynamics(bid, -1, collisionMargin=0.0, lateralFriction=1.0, physicsClientId=cid)  # exact
            margin = 0.0
        else:  # its convex pieces (an obstacle has one or the other: gkb.sim.check_obstacle)
            data = _piece_data(obstacle.pieces, f"obstacle '{obstacle.name}'")
            bid, X_BI = self.load_pieces(_Body("obstacle", data), dynamic=False)
            pos, orn = _pose(X @ X_BI)
            p.resetBasePositionAndOrientation(bid, pos, orn, physicsClientId=cid)
            margin = hull_margin
        self.obstacles.append((bid, margin))
        self._object_ignores(bid)

    def clear_obstacles(self) -> None:
        for bid, _ in self.obstacles:
            p.removeBody(bid, physicsClientId=self.cid)
        self.obstacles = []


def _piece_data(pieces, what: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Vertices and faces of every convex piece, checked: BackendError names a piece the engine
    cannot build a hull from."""
    data = []
    for k, pc in enumerate(pieces):
        v = np.asarray(pc.vertices, dtype=float)
        f = np.asarray(pc.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1:] != (3,) or len(v) < 4 or len(f) < 4:
            raise BackendError(f"pybullet cannot load {what}: convex piece {k} has {len(v)} vertices, "
                               f"{len(f)} faces")
        if not np.all(np.isfinite(v)):
            raise BackendError(f"pybullet cannot load {what}: convex piece {k} has non-finite vertices")
        c = v - v.mean(axis=0)
        if np.linalg.svd(c, compute_uv=False)[-1] < 1e-7:
            raise BackendError(f"pybullet cannot load {what}: convex piece {k} is flat")
        data.append((v, f))
    if not data:
        raise BackendError(f"pybullet cannot load {what}: it has no convex pieces")
    return data


class PybulletSimulator(Simulator):
    """gkb's simulator protocol on pybullet, headless (see the module docstring)."""

    name = "pybullet"

    def __init__(self, hand, options: dict[str, Any] | None = None):
        super().__init__(hand, options)
        self.opts = _options(self.options)
        self._kin: _World | None = None
        self._dyn: _World | None = None
        self._body: _Body | None = None  # the object's pieces and mass properties
        self._in_dynamics = False
        self._gravity_on = False
        self._version = 0  # bumped whenever the base, the object or the obstacles move
        self._raw_cache: dict[tuple[int, int], tuple] = {}
        self._correct = bool(self.opts["correct_margins"])
        self._qlist = self.q.tolist()
        self._loads = 0  # objects loaded into the current pair of worlds
        try:
            self._kin, self._dyn = self._new_worlds()
            self._m_hull = self._measure_hull_margin() if self._correct else 0.0
            # Bullet reports distances of padded shapes: a box link looks up to (sqrt(3) - 1) m_h
            # farther than it is, a hull piece m_o nearer. Queries reach that much farther, so no
            # pair that matters after the correction is left out.
            m_h = max((b[0] for b in self._kin.box.values()), default=0.0) if self._correct else 0.0
            self._pad = 0.75 * m_h + 1e-6
            self._reach = {self._kin.link_idx[n]: t for n, t in reach_table(hand).items()}
            self.set_hand(self.X_WH, self.q)
        except BaseException:
            self.close()
            raise

    def _new_worlds(self) -> tuple[_World, _World]:
        """A kinematic and a dynamic world with the hand alone."""
        o = self.opts
        kin = _World(self.hand, o, sat=False, features=False)
        try:
            dyn = _World(self.hand, o, sat=bool(o["enable_sat"]), features=bool(o["polyhedral_features"]),
                         anchor=bool(o["friction_anchor"]), object_ignores_obstacles=True)
        except BaseException:
            kin.close()
            raise
        return kin, dyn

    def _renew_worlds(self) -> None:
        """Both worlds built anew, with the obstacles: pybullet keeps a removed body's collision
        shapes until its client ends (0.5 MB an object loaded, measured), so a simulator that
        loads object after object (training, a stream of novel objects) starts fresh clients
        every :data:`RENEW_EVERY` objects. Nothing else changes: a hold test does not depend on
        what the worlds simulated before (the contract kit checks it)."""
        for w in (self._kin, self._dyn):  # first: the old clients' memory serves the new ones
            if w is not None:
                w.close()
        self._kin = self._dyn = None
        self._kin, self._dyn = kin, dyn = self._new_worlds()  # on failure the simulator stays closed
        try:
            for ob in self.obstacles:
                kin.add_obstacle(ob, self._m_hull)
                dyn.add_obstacle(ob, 0.0)
        except BaseException:
            self.close()
            raise
        self._raw_cache.clear()
        self._version += 1
        self._loads = 0
        self.set_hand(self.X_WH, self.q)

    def _renew_keeping_object(self) -> None:
        """:meth:`_renew_worlds` with the loaded object put back where it was (a scene whose
        obstacles change on one object: each mesh obstacle leaves its shapes in the clients)."""
        body, obj, X_WO = self._body, self.obj, self.X_WO
        if self._in_dynamics:
            self.dynamics_end()
        self._renew_worlds()
        if body is not None:
            self._world().set_object(body, dynamic=False)
            self._dyn.set_object(body, dynamic=True)
            self._body, self.obj = body, obj
            self.set_object_pose(X_WO)

    # -- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        for w in (self._kin, self._dyn):
            if w is not None:
                w.close()
        self._kin = self._dyn = None
        self._in_dynamics = False

    def __del__(self):  # a forgotten close() must not leak the clients
        try:
            self.close()
        except Exception:  # interpreter shutdown: modules may be gone
            pass

    @property
    def client(self) -> int:
        """The kinematic world's pybullet client id (every pybullet call passes its client)."""
        return self._world().cid

    def _world(self) -> _World:
        if self._kin is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        return self._kin

    def _measure_hull_margin(self) -> float:
        """The margin pybullet's URDF importer pads a convex mesh with, measured: a cube piece
        loaded the way objects are, against an exact box (margin 0) 30 mm away."""
        w = self._kin
        cid = w.cid
        cube = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.01, 0.01) for z in (-0.01, 0.01)])
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        body, _ = w.load_pieces(_Body("probe", [(cube, faces)]), dynamic=False)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.01, 0.01, 0.01], physicsClientId=cid)
        probe = p.createMultiBody(0.0, box, basePosition=[0.0, 0.0, 0.05], physicsClientId=cid)
        p.changeDynamics(probe, -1, collisionMargin=0.0, physicsClientId=cid)
        pts = p.getClosestPoints(probe, body, 0.1, physicsClientId=cid)
        p.removeBody(probe, physicsClientId=cid)  # (the box shape stays: pybullet will not free it)
        p.removeBody(body, physicsClientId=cid)
        if not pts:
            raise BackendError(f"{self.name}: the collision-margin probe found no distance")
        margin = 0.03 - min(pt[8] for pt in pts)
        if not (-1e-6 <= margin <= 0.01):
            raise BackendError(f"{self.name}: implausible convex-mesh collision margin {margin:.3g} m")
        return max(margin, 0.0)

    # -- scene -----------------------------------------------------------------------------
    def load_object(self, obj, X_WO: np.ndarray | None = None) -> None:
        self._world()
        X_WO = check_load(obj, X_WO)
        if self._in_dynamics:
            self.dynamics_end()
        if self._loads >= RENEW_EVERY:
            self._renew_worlds()
        self._loads += 1
        w = self._world()
        what = f"object '{obj.name}'"
        pieces = dynamics_pieces(obj, self.name)  # not decomposed and convex: its hull
        data = _piece_data(pieces, what)
        weight = float(obj.weight)  # finite and > 0, the com finite (gkb.sim.check_load)
        com = np.asarray(obj.com, dtype=float).reshape(3)
        mu = float(obj.friction)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise BackendError(f"{self.name} cannot load {what}: friction {mu!r}")
        I_diag, R_OI = principal_axes(object_inertia(pieces, weight, com))
        body = _Body("object", data, weight, com, R_OI, I_diag, mu)
        self.obj = None
        self._body = None
        try:
            w.set_object(body, dynamic=False)
            self._dyn.set_object(body, dynamic=True)
        except BaseException:
            w.set_object(None, dynamic=False)  # neither world keeps half an object
            self._dyn.set_object(None, dynamic=True)
            raise
        self._body = body
        self.obj = obj
        self.set_object_pose(X_WO)

    def add_obstacle(self, obstacle: Obstacle) -> None:
        self._world()
        check_obstacle(obstacle)
        if obstacle.extents is None:  # its mesh shapes stay in the clients, as an object's do
            if self._loads >= RENEW_EVERY:
                self._renew_keeping_object()
            self._loads += 1
        w = self._world()
        w.add_obstacle(obstacle, self._m_hull)
        self._dyn.add_obstacle(obstacle, 0.0)
        self.obstacles.append(obstacle)
        self._version += 1

    def clear_obstacles(self) -> None:
        """Remove every obstacle from both worlds (their ids may be reused: the distance cache
        is dropped)."""
        w = self._world()
        w.clear_obstacles()
        self._dyn.clear_obstacles()
        self.obstacles = []
        self._raw_cache.clear()
        self._version += 1

    # -- kinematic state -------------------------------------------------------------------
    def set_hand(self, X_WH: np.ndarray, q: np.ndarray) -> None:
        w = self._world()
        X_WH = np.asarray(X_WH, dtype=float)
        q = np.asarray(q, dtype=float)
        qlist = q.tolist()
        if w.set_hand(X_WH, qlist):
            self._version += 1
        self.X_WH = X_WH.copy()
        self.q = q.copy()
        self._qlist = qlist

    def set_object_pose(self, X_WO: np.ndarray) -> None:
        w = self._world()
        if w.obj_id is None:
            raise BackendError(f"{self.name}: set_object_pose before load_object")
        X_WO = check_pose(X_WO, "set_object_pose: the object pose X_WO")
        w.place_object(X_WO)
        self.X_WO = X_WO.copy()
        self._version += 1

    # -- distance queries ------------------------------------------------------------------
    def _box_frames(self, links: Sequence[int]) -> dict[int, tuple]:
        """World pose (position, xyzw) of each link's collision box."""
        w = self._kin
        out = {}
        movable = [i for i in links if i >= 0 and i in w.box]
        states = p.getLinkStates(w.hand_id, movable, physicsClientId=w.cid) if movable else []
        frames = [(st[0], st[1]) for st in states]
        if -1 in links and -1 in w.box:
            movable.append(-1)
            frames.append((w.base_pos, w.base_orn))
        for i, (pos, orn) in zip(movable, frames):
            _, lp, lo = w.box_shape[i]
            out[i] = (_qapply(orn, lp, pos), orn if w.box[i][1] is None else _qmul(orn, lo))
        return out

    def _corrected(self, pt, m_other: float, frames, link: int) -> tuple[float, float]:
        """A closest-point result's distance between the true shapes along its normal (see the
        module docstring): the hull's padding added back, the box's rounding taken off; and the
        rounding term (0 for a face: then the distance is exact)."""
        d = pt[8] + m_other
        box = self._kin.box.get(link)
        if box is None or box[0] <= 0.0:
            return d, 0.0
        nx, ny, nz = pt[7]
        x, y, z, w = frames[link][1]
        # the normal in the box's frame: rotated by the conjugate quaternion
        x, y, z = -x, -y, -z
        tx = 2.0 * (y * nz - z * ny)
        ty = 2.0 * (z * nx - x * nz)
        tz = 2.0 * (x * ny - y * nx)
        s = (abs(nx + w * tx + y * tz - z * ty) + abs(ny + w * ty + z * tx - x * tz)
             + abs(nz + w * tz + x * ty - y * tx))
        rounding = box[0] * (s - 1.0)
        return d - rounding, rounding

    def _exact_points(self, link: int, body: int, radius: float, frames):
        """Closest points of the link's exact box (a margin-0 copy placed where the link is)."""
        w = self._kin
        pos, orn = frames[link]
        probe = w.probe(link, pos, orn)
        return p.getClosestPoints(probe, body, radius if radius > 0.0 else 0.0, physicsClientId=w.cid)

    def _targets(self, obstacles: bool) -> list[tuple[int, float]]:
        w = self._kin
        m_o = self._m_hull if self._correct else 0.0
        bodies = [(w.obj_id, m_o)] if w.obj_id is not None else []
        if obstacles:
            bodies += [(b, m if self._correct else 0.0) for b, m in w.obstacles]
        return bodies

    def link_distances(self, links: Sequence[str], distmax: float, obstacles: bool = True) -> np.ndarray:
        """Signed distances link by link (see :meth:`gkb.sim.Simulator.link_distances`).

        Exact (up to Bullet's GJK/EPA, margins corrected) below ``distmax``, and cheap along a
        close: a link's last raw distance plus a bound on how far its points moved since (each
        joint's change times the link's reach from that joint) bounds its distance now, so
        Bullet is asked only for pieces within that bound instead of within ``distmax`` and the
        compound's AABB tree skips the others. The bound restarts whenever the hand's base,
        the object or an obstacle moves. Within ``_EXACT_BAND`` of contact, a pair whose
        closest feature is a rounded edge or corner of the link's box is measured again with
        an exact (margin-0) copy of the box, so where a finger stops does not depend on
        Bullet's rounding.
        """
        w = self._world()
        check_distmax(self, distmax)
        cid, hid = w.cid, w.hand_id
        cutoff = self.opts["distance_cutoff"]
        dq = max(float(distmax) if cutoff is None else min(float(distmax), float(cutoff)), 0.0)
        far = max(float(distmax), 0.0) if cutoff is None else dq  # what a link beyond the query reports
        out = [far] * len(links)
        bodies = self._targets(obstacles)
        if not bodies:
            return np.array(out)
        pad = self._pad
        qn = self._qlist
        ver = self._version
        cache = self._raw_cache
        frames = None
        closest = p.getClosestPoints
        idx = [w.link_idx.get(name) for name in links]
        if None in idx:
            raise BackendError(f"{self.name}: unknown hand link '{links[idx.index(None)]}'")
        for k, li in enumerate(idx):
            best = far
            for body, m in bodies:
                full = dq - m + pad
                r = full
                key = (li, body)
                c = cache.get(key)
                if c is not None and c[0] == ver and c[2] < full:
                    qp = c[1]
                    u = c[2] + pad
                    for j, reach in self._reach[li]:
                        u += abs(qn[j] - qp[j]) * reach
                    if u < full:
                        r = u
                pts = closest(hid, body, r if r > 0.0 else 0.0, linkIndexA=li, physicsClientId=cid)
                if not pts and r < full:  # the bound missed (it cannot): ask again, in full
                    r = full
                    pts = closest(hid, body, r if r > 0.0 else 0.0, linkIndexA=li, physicsClientId=cid)
                if not pts:
                    cache[key] = (ver, qn, math.inf)
                    continue
                raw = min(pt[8] for pt in pts)
                cache[key] = (ver, qn, raw)
                if not self._correct:
                    d = raw
                else:
                    if frames is None:
                        frames = self._box_frames(idx)
                    corr = [self._corrected(pt, m, frames, li) for pt in pts]
                    d = min(c[0] for c in corr)
                    if d < _EXACT_BAND and li in w.box_shape and any(c[1] > 1e-12 for c in corr):
                        exact = self._exact_points(li, body, raw + 1e-6, frames)
                        if exact:
                            d = min(pt[8] for pt in exact) + m
                if d < best:
                    best = d
            if best < far:
                out[k] = best
        return np.array(out)

    def contacts(self, margin: float) -> list[Contact]:
        """One contact per (link, convex piece) pair within ``margin``: the closest point on the
        object's surface, the normal into the object (pybullet's normal on B points from the
        object to the link: flipped), the object's friction. A link's box is taken exact
        (margin 0) when its closest feature is a rounded edge or corner."""
        w = self._world()
        if w.obj_id is None or self.obj is None:
            return []
        m_o = self._m_hull if self._correct else 0.0
        mu = float(self.obj.friction)
        out: list[Contact] = []
        frames = None
        radius = max(float(margin) - m_o + self._pad, 0.0)
        for name in self.hand.link_names:
            li = w.link_idx[name]
            pts = p.getClosestPoints(w.hand_id, w.obj_id, radius, linkIndexA=li, physicsClientId=w.cid)
            if not pts:
                continue
            dist = [pt[8] for pt in pts]
            if self._correct:
                if frames is None:
                    frames = self._box_frames(list(w.link_idx.values()))
                corr = [self._corrected(pt, m_o, frames, li) for pt in pts]
                if li in w.box_shape and any(r > 1e-12 for _, r in corr):
                    pts = self._exact_points(li, w.obj_id, max(float(margin) - m_o, 0.0) + 1e-6, frames)
                    dist = [pt[8] + m_o for pt in pts]
                else:
                    dist = [d for d, _ in corr]
            for pt, d in zip(pts, dist):
                if d > margin:
                    continue
                n_BA = np.asarray(pt[7], dtype=float)
                nn = float(np.linalg.norm(n_BA))
                if not nn > 0.0:
                    continue
                n_BA /= nn
                point = np.asarray(pt[6], dtype=float) - m_o * n_BA  # off the padding, onto the surface
                out.append(Contact(point=point, normal=-n_BA, link=name, mu=mu, distance=float(d)))
        return out

    # -- dynamics --------------------------------------------------------------------------
    def dynamics_begin(self, q_target: np.ndarray, torque_limits: np.ndarray, timestep: float) -> None:
        self._world()
        q_target, torque_limits, dt = check_dynamics(self, q_target, torque_limits, timestep)
        if self._body is None:
            raise BackendError(f"{self.name}: dynamics_begin before load_object")
        w = self._dyn
        cid = w.cid
        p.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=cid)
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        self._gravity_on = False
        # the object free where it is, at rest; the hand at its kinematic state, at rest
        w.place_object(self.X_WO)
        # and no contact cache from the last episode: Bullet keeps its contact manifolds (and
        # their warm-start impulses) over a reset of the pose, so the same grasp held twice in a
        # row moved differently the second time. Filtering the object anew (its default group
        # and mask: a dynamic body that meets everything) takes it out of the broadphase and
        # back, which drops every manifold it had.
        p.setCollisionFilterGroupMask(w.obj_id, -1, 1, -1, physicsClientId=cid)
        w.set_hand(self.X_WH, self._qlist)
        q_target = np.asarray(q_target, dtype=float).reshape(-1)
        limits = np.asarray(torque_limits, dtype=float).reshape(-1)
        n = len(w.joint_idx)
        if len(q_target) != n or len(limits) != n:
            raise BackendError(f"{self.name}: dynamics_begin needs {n} joint targets and torque limits")
        vmax = self.opts["max_joint_velocity"]
        kp, kd = float(self.opts["position_gain"]), float(self.opts["velocity_gain"])
        if vmax is None:
            p.setJointMotorControlArray(w.hand_id, w.joint_idx, p.POSITION_CONTROL, targetPositions=q_target.tolist(),
                                        targetVelocities=[0.0] * n, forces=np.maximum(limits, 0.0).tolist(),
                                        positionGains=[kp] * n, velocityGains=[kd] * n, physicsClientId=cid)
        else:
            for k, j in enumerate(w.joint_idx):
                p.setJointMotorControl2(w.hand_id, j, p.POSITION_CONTROL, targetPosition=float(q_target[k]),
                                        targetVelocity=0.0, force=max(float(limits[k]), 0.0), positionGain=kp,
                                        velocityGain=kd, maxVelocity=float(vmax), physicsClientId=cid)
        self._in_dynamics = True

    def dynamics_step(self, steps: int, force_W: np.ndarray, gravity: bool) -> None:
        if not self._in_dynamics or self._dyn is None:
            raise BackendError(f"{self.name}: dynamics_step outside dynamics_begin/dynamics_end")
        w = self._dyn
        cid = w.cid
        if bool(gravity) != self._gravity_on:
            p.setGravity(0.0, 0.0, -G if gravity else 0.0, physicsClientId=cid)
            self._gravity_on = bool(gravity)
        f = [float(x) for x in np.asarray(force_W, dtype=float).reshape(3)]
        body = w.obj_id
        step = p.stepSimulation
        if f[0] == 0.0 and f[1] == 0.0 and f[2] == 0.0:
            for _ in range(int(steps)):
                step(physicsClientId=cid)
            return
        apply, base, frame = p.applyExternalForce, p.getBasePositionAndOrientation, p.WORLD_FRAME
        for _ in range(int(steps)):
            # the base position is the inertial frame's origin: the centre of mass
            apply(body, -1, f, base(body, physicsClientId=cid)[0], frame, physicsClientId=cid)
            step(physicsClientId=cid)

    def object_pose(self) -> np.ndarray:
        if self._in_dynamics and self._dyn is not None:
            return self._dyn.object_pose()
        w = self._world()
        return w.object_pose() if w.obj_id is not None else self.X_WO.copy()

    def object_com_pose(self, com_O: np.ndarray):
        """In a hold test, the base pose as pybullet reports it: its position is the inertial
        frame's origin, which the object's URDF puts at its centre of mass, and its orientation
        that of the inertial frame, fixed in the object."""
        w, body = self._dyn, self._body
        if not (self._in_dynamics and w is not None and w.obj_id is not None and body is not None) \
                or tuple(map(float, com_O)) != body.com_key:
            return super().object_com_pose(com_O)
        pos, (x, y, z, qw) = p.getBasePositionAndOrientation(w.obj_id, physicsClientId=w.cid)
        if not all(map(math.isfinite, (*pos, x, y, z, qw))):
            return None
        return pos, (qw, x, y, z)

    def hand_joints(self) -> np.ndarray:
        if not (self._in_dynamics and self._dyn is not None):
            return self.q.copy()
        w = self._dyn
        return np.array([s[0] for s in p.getJointStates(w.hand_id, w.joint_idx, physicsClientId=w.cid)])

    def dynamics_end(self) -> None:
        """The dynamic world back at rest: the object at the pose it was loaded at, the hand at
        its kinematic state, motors and gravity off. The kinematic world never moved."""
        self._in_dynamics = False
        w = self._dyn
        if w is None or w.cid is None:
            return
        cid = w.cid
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        self._gravity_on = False
        n = len(w.joint_idx)
        p.setJointMotorControlArray(w.hand_id, w.joint_idx, p.VELOCITY_CONTROL, targetVelocities=[0.0] * n,
                                    forces=[0.0] * n, physicsClientId=cid)
        if w.obj_id is not None:
            w.place_object(self.X_WO)
        w.set_hand(self.X_WH, self._qlist)
