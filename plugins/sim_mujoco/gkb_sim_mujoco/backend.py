"""gkb's MuJoCo backend: :class:`MujocoSimulator`.

The model is the hand's generated MJCF (``gkb.resources.hand_asset(hand, 'mjcf')``) with
its base link turned into a mocap body (placing the hand is setting a pose, not simulating
an arm), plus the object as one free body with one mesh geom per convex piece (MuJoCo hulls
every mesh, so a concave mesh must come as pieces) and the obstacles as static world geoms.
It is compiled with ``mujoco.MjSpec`` and recompiled whenever the object or the obstacles
change.

Kinematic path (closing, contacts): the hand is placed with ``mj_kinematics`` only and
distances come from ``mj_geomDistance``, pair by pair. With many pairs (an object of many
pieces) a query calls it only on the pairs whose lower bound is below the best distance
found so far for the link, nearest bound first (branch and bound), so the minimum is exactly
the one over all pairs at a fraction of the calls. The bounds (each hand geom's box against
each piece's bounding sphere, in numpy) are kept between queries and loosened by how far the
joints moved since (:class:`_Bounds`), so most queries of a close compute no bound at all.

Dynamic path (hold test): the object's free joint is released, the hand's position servos
push at the torque limits the core asks for (gravity-compensated links), gravity and the
disturbance are applied and ``mj_step`` runs. Gravity is applied as forces, every body's
weight at its centre of mass (``xfrc_applied``; ``opt.gravity`` stays zero), which is the
force MuJoCo's gravity gives, so the hold test's phases differ only in applied forces and
:meth:`MujocoSimulator.hold_many` runs a whole test as one open-loop rollout. Outside an
episode the object never moves (nothing steps). :meth:`MujocoSimulator.hold` runs the core's
protocol with cheaper pose checks.

Collision filtering: hand geoms are contype 2 / conaffinity 1 (the generated MJCF's
defaults), the object and the obstacles contype 1 / conaffinity 0, so the hand's links never
collide with each other, the hand collides with the object and the obstacles, and the object
does not rest on an obstacle during the hold test (the test judges the hand alone).

Frames: the object body's frame is the object frame O (its mesh frame); its centre of mass
and inertia go in the body's explicit inertial. MuJoCo quaternions are (w, x, y, z).
"""

from __future__ import annotations

import copy
import math
import os
from bisect import bisect_left
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from gkb.decompose import box_pose, cylinder_pose
from gkb.errors import BackendError, ConfigError, one_line
from gkb.grasp import Contact, GraspOutcome, HoldResult
from gkb.hand import HandModel
from gkb.hold import (G, HoldConfig, HoldJudge, check_outcome, drive_targets, finish, hold_config, hold_test,
                      penetrating_start)
from gkb.resources import hand_asset
from gkb.sim import Obstacle, Simulator, check_distmax, check_dynamics, check_load, check_obstacle, dynamics_pieces, executed_here
from gkb.transforms import check_pose



#: The backend's options and their defaults (``conf/sim/mujoco.yaml`` documents them).
DEFAULT_OPTIONS: dict[str, Any] = {
    "integrator": "implicitfast",
    "cone": "elliptic",
    "impratio": 10.0,
    "solver": "newton",
    "jacobian": "dense",
    "iterations": 50,
    "ls_iterations": 20,
    "tolerance": 1e-8,
    "noslip_iterations": 0,
    "multiccd": True,
    "primitive_boxes": True,
    "primitive_cylinders": True,
    "armature": 0.0005,
    "damping": 0.05,
    "kp": 20.0,
    "kv": 0.5,
    "hand_gravcomp": True,
    "torsional_friction": 0.005,
    "solref": [0.008, 1.0],
    "solimp": [0.9, 0.95, 0.001, 0.5, 2.0],
    "log_file": None,
}

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG, "pgs": mujoco.mjtSolver.mjSOL_PGS}
_JACOBIANS = {"dense": mujoco.mjtJacobian.mjJAC_DENSE, "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
              "auto": mujoco.mjtJacobian.mjJAC_AUTO}

_OBJECT_BODY = "gkb_object"
_PRIM_PREFIX = "gkb_dynprim"  # the box or cylinder geom a piece has in the dynamics, beside its mesh
_DIRECT_PAIRS = 12  # queries with at most this many pairs skip the bounds (calling is cheaper)
_DISTMAX = 0.05  # m: bounds are kept for queries this far at least (gkb.closing's cut-off)
_SKIN = 0.02  # m: a link moving more than this since the cached distance bounds refreshes them
_ZERO_SEGMENT = 1e-7  # m: closest points closer than this give no direction: use the face normal


def _options(options: dict[str, Any] | None) -> dict[str, Any]:
    """The backend's options: the defaults updated by ``options`` (its Hydra ``sim`` node)."""
    opts = dict(DEFAULT_OPTIONS)
    given = dict(options or {})
    given.pop("name", None)
    unknown = sorted(set(given) - set(DEFAULT_OPTIONS))
    if unknown:
        raise ConfigError(f"sim: unknown mujoco option(s) {unknown}; known: {', '.join(sorted(DEFAULT_OPTIONS))}")
    opts.update(given)
    for key, table in (("integrator", _INTEGRATORS), ("cone", _CONES), ("solver", _SOLVERS), ("jacobian", _JACOBIANS)):
        if str(opts[key]).lower() not in table:
            raise ConfigError(f"sim.{key}: unknown '{opts[key]}'; known: {', '.join(table)}")
        opts[key] = str(opts[key]).lower()
    for key in ("impratio", "tolerance", "armature", "damping", "kp", "kv", "torsional_friction"):
        try:
            v = float(opts[key])
        except (TypeError, ValueError):
            raise ConfigError(f"sim.{key} must be a number, not {opts[key]!r}") from None
        if not math.isfinite(v) or v < 0 or (key in ("impratio", "kp") and v <= 0):
            raise ConfigError(f"sim.{key} must be a finite number {'> 0' if key in ('impratio', 'kp') else '>= 0'}, "
                              f"not {opts[key]!r}")
        opts[key] = v
    for key in ("iterations", "ls_iterations", "noslip_iterations"):
        v = opts[key]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if key == "noslip_iterations" else 1):
            raise ConfigError(f"sim.{key} must be an integer >= {0 if key == 'noslip_iterations' else 1}, not {v!r}")
        opts[key] = int(v)
    for key, n in (("solref", 2), ("solimp", 5)):
        try:
            v = [float(x) for x in opts[key]]
        except (TypeError, ValueError):
            raise ConfigError(f"sim.{key} must be {n} numbers, not {opts[key]!r}") from None
        if len(v) != n or not all(math.isfinite(x) for x in v):
            raise ConfigError(f"sim.{key} must be {n} finite numbers, not {opts[key]!r}")
        opts[key] = v
    for key in ("hand_gravcomp", "multiccd", "primitive_boxes", "primitive_cylinders"):
        if not isinstance(opts[key], (bool, np.bool_)):
            raise ConfigError(f"sim.{key} must be true or false, not {opts[key]!r}")
        opts[key] = bool(opts[key])
    log = opts["log_file"]
    if log is not None and (not isinstance(log, str) or not log.strip()):
        raise ConfigError(f"sim.log_file must be a file path or null, not {log!r}")
    return opts


def _set_log_file(path: str | None) -> None:
    """Where MuJoCo writes its warnings' log (a setting of the whole process, MuJoCo >= 4):
    nowhere for None, else appended to ``path``. MuJoCo's default is ``MUJOCO_LOG.TXT`` in
    the working folder; gkb reports an unstable step in the hold result, and MuJoCo still
    prints its warning. MuJoCo 3 has no such setting and keeps its default."""
    config = getattr(mujoco, "MjLogConfig", None)
    if config is None:
        return
    c = config.get()
    c.logto_file = path is not None
    if path is not None:
        c.logfile = os.path.abspath(os.path.expanduser(path))
    c.set()


def _set_damping(joint, value: float) -> None:
    """Joint damping in MjSpec: a scalar up to MuJoCo 3, a polynomial (3 numbers) in MuJoCo 4."""
    try:
        joint.damping = value
    except TypeError:
        joint.damping = [value, 0.0, 0.0]


def _set_multiccd(option, on: bool) -> None:
    """Multi-point convex contacts: on by default in MuJoCo 4 (a disable bit), off in MuJoCo 3."""
    if hasattr(mujoco.mjtDisableBit, "mjDSBL_MULTICCD"):
        bit = int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)
        option.disableflags = (option.disableflags & ~bit) if on else (option.disableflags | bit)
    elif hasattr(mujoco.mjtEnableBit, "mjENBL_MULTICCD"):
        bit = int(mujoco.mjtEnableBit.mjENBL_MULTICCD)
        option.enableflags = (option.enableflags | bit) if on else (option.enableflags & ~bit)


@lru_cache(maxsize=8)
def _hand_xml(hand_name: str) -> str:
    return hand_asset(hand_name, "mjcf").read_text()


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _solid_inertia(mesh) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(volume, centroid, inertia about the centroid at unit density) of a closed mesh, else None."""
    try:
        if not mesh.is_watertight:
            return None
        vol = float(mesh.volume)
        if not (vol > 0 and math.isfinite(vol)):
            return None
        return vol, np.asarray(mesh.center_mass, float), np.asarray(mesh.moment_inertia, float)
    except Exception:  # trimesh's mass properties on odd meshes
        return None


def object_inertia(obj) -> np.ndarray:
    """The object's inertia tensor (kg m^2, in O's axes) about its centre of mass ``obj.com``.

    Uniform density over the mesh when it is closed, else over the union of its convex
    pieces, else over its bounding box; scaled to ``obj.weight`` and moved from the solid's
    centroid to ``obj.com`` (parallel axes) when the two differ.
    """
    mass = float(obj.weight)
    parts = None
    whole = _solid_inertia(obj.mesh)
    if whole is not None:
        parts = [whole]
    elif obj.pieces:
        parts = [p for p in (_solid_inertia(piece) for piece in obj.pieces) if p is not None] or None
    if parts is not None:
        vol = sum(p[0] for p in parts)
        c = sum(p[0] * p[1] for p in parts) / vol
        I = np.zeros((3, 3))
        for v, ci, Ii in parts:  # unit density: mass = volume
            r = ci - c
            I += Ii + v * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        I *= mass / vol
    else:
        x, y, z = obj.obb.extents
        R = obj.obb.axes
        I = R @ np.diag([y * y + z * z, x * x + z * z, x * x + y * y]) * (mass / 12.0) @ R.T
        c = obj.obb.center
    r = np.asarray(obj.com, float) - c
    I = I + mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    return 0.5 * (I + I.T)


def _principal(I: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (with MuJoCo's triangle inequality kept) and the frame's quaternion."""
    w, V = np.linalg.eigh(I)
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    w = np.maximum(w, 1e-12 + 1e-9 * max(float(w.max()), 0.0))
    return w, _quat(V)


def _planes(piece) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (k, 3) and offsets (k,) of a convex piece's faces (in O)."""
    v = np.asarray(piece.vertices, float)
    try:
        from scipy.spatial import ConvexHull

        eq = ConvexHull(v).equations
        return np.ascontiguousarray(eq[:, :3]), np.ascontiguousarray(-eq[:, 3])
    except Exception:  # a flat or degenerate piece: trimesh's face normals
        n = np.asarray(piece.face_normals, float)
        off = np.einsum("ij,ij->i", n, v[np.asarray(piece.faces)[:, 0]])
        return n, off


class _Bounds:
    """Lower bounds of the distances from every hand geom to one set of target geoms (the
    object's pieces, with or without the obstacles), cached at a reference placement.

    Between two placements with the same base pose, a point of a hand geom moves by at most
    ``sum_j |q_j - q_ref_j| * reach_j`` (``reach_j`` bounds the distance from joint j's axis to
    any point of the geom, whatever the angles), and a signed distance changes by at most the
    motion of the moving body. So a pair's bound at the reference, less that motion, still
    bounds it from below: the bounds are recomputed only when the base or the object moved,
    a query reaches farther than they were kept for, or a geom moved more than ``_SKIN``.
    """

    __slots__ = ("G", "h", "off", "has_off", "T", "rT", "version", "ref_q", "limit", "cands")

    def __init__(self, m: mujoco.MjModel, geoms: list[int], targets: np.ndarray):
        self.G = np.asarray(geoms, dtype=np.intp)
        aabb = m.geom_aabb[self.G] if len(geoms) else np.zeros((0, 6))
        self.off = np.ascontiguousarray(aabb[:, :3])
        self.h = np.ascontiguousarray(aabb[:, 3:].T)[:, :, None]  # (k, g, 1)
        self.has_off = bool(np.any(self.off != 0.0))
        self.T = np.asarray(targets, dtype=np.intp)
        self.rT = m.geom_rbound[self.T].copy()
        self.version = -1
        self.ref_q: list[float] = []
        self.limit = 0.0
        self.cands: list[tuple[list[float], list[int]]] = []  # per hand geom: sorted bounds, targets


class _Plan:
    """One distance query (a tuple of links, with or without obstacles): its rows (the links'
    geoms), their indices in the shared :class:`_Bounds` and their motion chains."""

    __slots__ = ("n_links", "rows", "row_link", "row_index", "items", "chains", "bounds", "n_pairs", "pairs")

    def __init__(self, sim: MujocoSimulator, links: tuple[str, ...], bounds: _Bounds):
        rows, row_link = [], []
        for k, name in enumerate(links):
            try:
                geoms = sim._link_geoms[name]
            except KeyError:
                raise BackendError(f"{sim.name}: unknown hand link '{name}'") from None
            rows += geoms
            row_link += [k] * len(geoms)
        self.n_links = len(links)
        self.rows = rows
        self.row_link = row_link
        self.row_index = [sim._hand_row[g] for g in rows]
        self.items = list(zip(rows, row_link, self.row_index))  # (geom, link, row in the bounds)
        self.chains = [sim._geom_chain[g] for g in rows]
        self.bounds = bounds
        targets = [int(t) for t in bounds.T]
        self.n_pairs = len(rows) * len(targets)
        self.pairs = [(r, row_link[i], t) for i, r in enumerate(rows) for t in targets]


def _com_pose(qpos7, cx: float, cy: float, cz: float):
    """(centre of mass in W, unit quaternion wxyz) of a free body from its qpos (position,
    quaternion) and its com (cx, cy, cz) in the body frame; None when not finite."""
    x, y, z, w, a, b, c = qpos7
    if not math.isfinite(x + y + z + w + a + b + c):
        return None
    n = math.sqrt(w * w + a * a + b * b + c * c)
    w, a, b, c = w / n, a / n, b / n, c / n
    # com rotated by the quaternion (w, a, b, c): v + 2 w (u x v) + 2 u x (u x v)
    tx, ty, tz = 2.0 * (b * cz - c * cy), 2.0 * (c * cx - a * cz), 2.0 * (a * cy - b * cx)
    return ((x + cx + w * tx + (b * tz - c * ty), y + cy + w * ty + (c * tx - a * tz),
             z + cz + w * tz + (a * ty - b * tx)), (w, a, b, c))


class MujocoSimulator(Simulator):
    """gkb's :class:`~gkb.sim.Simulator` on MuJoCo (headless; see the module docstring)."""

    name = "mujoco"

    def __init__(self, hand: HandModel, options: dict[str, Any] | None = None):
        super().__init__(hand, options)
        self._opts = _options(options)
        _set_log_file(self._opts["log_file"])
        try:
            self._xml = _hand_xml(hand.name)
        except FileNotFoundError as exc:
            raise BackendError(f"{self.name}: {exc}") from None
        self._m: mujoco.MjModel | None = None
        self._d: mujoco.MjData | None = None
        self._closed = False
        self._in_dynamics = False
        self._c = np.zeros(3)  # the object's body frame B in O: its centre of mass
        self._build()
        self.set_hand(self.X_WH, self.q)

    # -- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        for r in getattr(self, "_pools", {}).values():
            r.close()
        self._pools = {}
        self._batch_models, self._batch_data = [], []
        # the views into MjData keep its buffers alive: drop them with the model and the data
        self._qpos = self._qpos_hand = self._obj_qpos = None
        self._mocap_pos = self._mocap_quat = self._gxpos = self._gxmat = None
        self._plans = {}
        self._m = None
        self._d = None
        self._closed = True

    def _model(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._m is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        return self._m, self._d

    # -- building the model ----------------------------------------------------------------
    def _build(self) -> None:
        """(Re)compile the model from the hand, the object and the obstacles."""
        if self._closed:
            raise BackendError(f"{self.name}: the simulator is closed")
        o = self._opts
        hand = self.hand
        try:
            spec = mujoco.MjSpec.from_string(self._xml)
        except Exception as exc:
            raise BackendError(f"{self.name}: cannot parse the MJCF of hand '{hand.name}': {one_line(exc)}") from None
        spec.option.integrator = _INTEGRATORS[o["integrator"]]
        spec.option.cone = _CONES[o["cone"]]
        spec.option.impratio = o["impratio"]
        spec.option.solver = _SOLVERS[o["solver"]]
        spec.option.jacobian = _JACOBIANS[o["jacobian"]]
        spec.option.iterations = o["iterations"]
        spec.option.ls_iterations = o["ls_iterations"]
        spec.option.tolerance = o["tolerance"]
        spec.option.noslip_iterations = o["noslip_iterations"]
        spec.option.gravity = [0.0, 0.0, 0.0]  # gravity is applied as forces (self._weights_W)
        # an unstable step must show as non-finite poses, not be reset silently to qpos0
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        _set_multiccd(spec.option, o["multiccd"])
        base = spec.body(hand.base_link)
        if base is None:
            raise BackendError(f"{self.name}: the MJCF of hand '{hand.name}' has no body '{hand.base_link}'")
        base.mocap = True
        for j in spec.joints:
            j.armature = o["armature"]
            _set_damping(j, o["damping"])
        if o["hand_gravcomp"]:
            for name in hand.link_names:
                b = spec.body(name)
                if b is not None:
                    b.gravcomp = 1.0

        planes: list[tuple[np.ndarray, np.ndarray]] = []
        obj = self.obj
        if obj is not None:
            pieces = dynamics_pieces(obj, self.name)
            # the body frame B is O moved to the centre of mass: a free body whose frame lies far
            # from its mass (a mesh drawn metres from its origin) couples the free joint's
            # rotation and translation so strongly that the step loses accuracy (a box 1 m from
            # its origin moved 3x as far in a hold test as at it, at 10 m it was thrown)
            c = self._c = np.asarray(obj.com, float).copy()
            body = spec.worldbody.add_body(name=_OBJECT_BODY, pos=self._body_pos(self.X_WO).tolist(),
                                           quat=_quat(self.X_WO[:3, :3]).tolist())
            body.explicitinertial = True
            body.mass = float(obj.weight)
            body.ipos = [0.0, 0.0, 0.0]
            w, iq = _principal(object_inertia(obj))
            body.inertia = w.tolist()
            body.iquat = iq.tolist()
            fj = body.add_freejoint(name="gkb_object_free")
            fj.armature = 0.0  # the hand's default class would give the object 5 g m^2 of armature
            _set_damping(fj, 0.0)
            mu = float(obj.friction)
            for k, piece in enumerate(pieces):
                v = np.asarray(piece.vertices, float)  # a solid of finite vertices (gkb.sim.check_load)
                common = dict(condim=4, priority=1, friction=[mu, o["torsional_friction"], 1e-4],
                              solref=o["solref"], solimp=o["solimp"], density=0.0, group=1)
                box = box_pose(piece) if o["primitive_boxes"] else None
                cyl = cylinder_pose(piece) if o["primitive_cylinders"] and box is None else None
                prim = box is not None or cyl is not None
                spec.add_mesh(name=f"gkb_piece{k}", uservert=(v - c).ravel().tolist(),
                              inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
                # the mesh answers the distance queries of the close; in the dynamics a box piece
                # is MuJoCo's box instead (the same solid, analytic box-box contacts) and a
                # cylinder piece MuJoCo's cylinder (the solid its facets approximate)
                body.add_geom(name=f"gkb_piece{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"gkb_piece{k}",
                              contype=0 if prim else 1, conaffinity=0, **common)
                if cyl is not None:
                    X_OC, radius, length = cyl
                    body.add_geom(name=f"{_PRIM_PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                                  size=[radius, 0.5 * length, 0], pos=(X_OC[:3, 3] - c).tolist(),
                                  quat=_quat(X_OC[:3, :3]).tolist(), contype=1, conaffinity=0, **common)
                if box is not None:
                    X_OB, ext = box
                    body.add_geom(name=f"{_PRIM_PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                  size=(0.5 * ext).tolist(), pos=(X_OB[:3, 3] - c).tolist(),
                                  quat=_quat(X_OB[:3, :3]).tolist(), contype=1, conaffinity=0, **common)
                N, off = _planes(piece)
                planes.append((N, off - N @ c))  # in B
        for k, ob in enumerate(self.obstacles):
            X = np.asarray(ob.X_WB, float)
            if ob.extents is not None:
                spec.worldbody.add_geom(name=f"gkb_obstacle{k}_box", type=mujoco.mjtGeom.mjGEOM_BOX,
                                        size=(0.5 * np.asarray(ob.extents, float)).tolist(),
                                        pos=X[:3, 3].tolist(), quat=_quat(X[:3, :3]).tolist(),
                                        contype=1, conaffinity=0, condim=3, group=2)
            for i, piece in enumerate(ob.pieces or []):
                spec.add_mesh(name=f"gkb_obstacle{k}_{i}", uservert=np.asarray(piece.vertices, float).ravel().tolist(),
                              inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
                spec.worldbody.add_geom(name=f"gkb_obstacle{k}_{i}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                        meshname=f"gkb_obstacle{k}_{i}", pos=X[:3, 3].tolist(),
                                        quat=_quat(X[:3, :3]).tolist(), contype=1, conaffinity=0, condim=3, group=2)
        try:
            m = spec.compile()
        except Exception as exc:
            what = f"object '{obj.name}'" if obj is not None else f"hand '{hand.name}'"
            raise BackendError(f"{self.name}: cannot compile the model of {what}: {one_line(exc)}") from None
        m.actuator_gainprm[:, 0] = o["kp"]
        m.actuator_biasprm[:, 1] = -o["kp"]
        m.actuator_biasprm[:, 2] = -o["kv"]
        m.actuator_forcelimited[:] = 1
        d = mujoco.MjData(m)
        self._m, self._d = m, d
        self._index(m, d, planes)

    def _index(self, m: mujoco.MjModel, d: mujoco.MjData, planes) -> None:
        hand = self.hand
        self._link_geoms: dict[str, list[int]] = {}
        hand_geoms = []
        for name in hand.link_names:
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise BackendError(f"{self.name}: the MJCF of hand '{hand.name}' has no body for link '{name}'")
            geoms = [int(g) for g in np.flatnonzero(m.geom_bodyid == bid)]
            self._link_geoms[name] = geoms
            hand_geoms += [(g, name) for g in geoms]
        self._hand_geoms = hand_geoms
        self._geom_chain = self._motion_chains(m, hand_geoms)
        qadr, act = [], []
        for jname in hand.joint_names:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
            if jid < 0:
                raise BackendError(f"{self.name}: the MJCF of hand '{hand.name}' has no joint '{jname}'")
            qadr.append(int(m.jnt_qposadr[jid]))
            a = [i for i in range(m.nu) if m.actuator_trnid[i, 0] == jid
                 and m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT]
            if len(a) != 1:
                raise BackendError(f"{self.name}: the MJCF of hand '{hand.name}' needs one actuator on joint '{jname}'")
            act.append(a[0])
        self._qadr = np.asarray(qadr, dtype=np.intp)
        self._act = np.asarray(act, dtype=np.intp)
        n = len(qadr)
        contiguous = n > 0 and qadr == list(range(qadr[0], qadr[0] + n))
        # views into MjData (valid while d lives): the hot path indexes no attributes
        self._qpos = d.qpos
        self._qpos_hand = d.qpos[qadr[0]:qadr[0] + n] if contiguous else None
        self._mocap_pos = d.mocap_pos[0]
        self._mocap_quat = d.mocap_quat[0]
        self._gxpos = d.geom_xpos
        self._gxmat = d.geom_xmat.reshape(-1, 3, 3)
        self._forcerange0 = m.actuator_forcerange.copy()
        # every body's weight in W at its centre of mass, less its gravity compensation (the
        # hand's links): what opt.gravity would apply, applied through xfrc_applied instead
        self._weights_W = np.zeros((m.nbody, 3))
        self._weights_W[:, 2] = -G * m.body_mass * (1.0 - m.body_gravcomp)
        self._timestep0 = float(m.opt.timestep)
        self._plans: dict = {}
        self._batch_models: list[mujoco.MjModel] = []  # copies of m for hold_many, one per rollout
        self._batch_data: list[mujoco.MjData] = []
        self._pieces = np.zeros(0, dtype=np.intp)
        self._obj_body = -1
        self._obj_qadr = -1
        self._piece_planes = planes
        self._piece_of_geom: dict[int, int] = {}
        if self.obj is not None:
            self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, _OBJECT_BODY)
            jid = int(m.body_jntadr[self._obj_body])
            self._obj_qadr = int(m.jnt_qposadr[jid])
            self._obj_dof = int(m.jnt_dofadr[jid])
            self._pieces = np.array(
                [g for g in np.flatnonzero(m.geom_bodyid == self._obj_body)
                 if not (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or "").startswith(_PRIM_PREFIX)],
                dtype=np.intp)  # the geoms the distance queries measure: one per piece
            self._piece_of_geom = {int(g): k for k, g in enumerate(self._pieces)}
            self._obj_qpos = d.qpos[self._obj_qadr:self._obj_qadr + 7]
            self._com_key = tuple(float(v) for v in self._c)  # the centre of mass in O: B's origin
        self._obstacle_geoms = np.asarray(
            [g for g in range(m.ngeom) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("gkb_obstacle")],
            dtype=np.intp)
        self._targets_all = np.concatenate([self._pieces, self._obstacle_geoms])
        geoms = [g for g, _ in self._hand_geoms]
        self._hand_row = {g: i for i, g in enumerate(geoms)}
        self._bounds_all = _Bounds(m, geoms, self._targets_all)
        self._bounds_obj = _Bounds(m, geoms, self._pieces)
        self._badqacc0 = 0
        self._version = getattr(self, "_version", 0) + 1
        self._X_bytes = b""  # the mocap pose is not set in this data yet
        self._qlist = list(self.q)

    def _motion_chains(self, m: mujoco.MjModel, hand_geoms) -> dict[int, list[tuple[int, float]]]:
        """For every hand geom: (index in q, reach) of each hand joint that moves it, where reach
        bounds the distance from the joint's axis to any point of the geom at any angles."""
        q_of_joint = {int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)): k
                      for k, n in enumerate(self.hand.joint_names)}
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        out = {}
        for g, _link in hand_geoms:
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, m.geom_quat[g])
            corners = (m.geom_aabb[g, :3] + signs * m.geom_aabb[g, 3:]) @ R.reshape(3, 3).T + m.geom_pos[g]
            reach = float(np.linalg.norm(corners, axis=1).max())  # from the geom's body origin
            chain = []
            b = int(m.geom_bodyid[g])
            path = 0.0  # bound on |origin of b - origin of the current body|
            while b > 0:
                for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b]) + int(m.body_jntnum[b])):
                    if j in q_of_joint:
                        chain.append((q_of_joint[j], float(np.linalg.norm(m.jnt_pos[j])) + path + reach))
                path += float(np.linalg.norm(m.body_pos[b]))
                b = int(m.body_parentid[b])
            out[g] = chain
        return out

    # -- scene -----------------------------------------------------------------------------
    def load_object(self, obj, X_WO: np.ndarray | None = None) -> None:
        self._model()
        X_WO = check_load(obj, X_WO)
        prev = (self.obj, self.X_WO)
        self.obj = obj
        self.X_WO = X_WO
        try:
            self._build()
        except BaseException:
            self.obj, self.X_WO = prev  # the simulator goes on with the object it had
            self._build()
            raise
        self._in_dynamics = False
        self.set_object_pose(self.X_WO)
        self.set_hand(self.X_WH, self.q)

    def add_obstacle(self, obstacle: Obstacle) -> None:
        self._model()
        check_obstacle(obstacle)
        self.obstacles.append(obstacle)
        try:
            self._build()
        except BackendError:
            self.obstacles.pop()
            self._build()
            raise
        if self.obj is not None:
            self.set_object_pose(self.X_WO)
        self.set_hand(self.X_WH, self.q)

    def clear_obstacles(self) -> None:
        """Remove every obstacle: the model is recompiled with the hand and the object alone."""
        self._model()
        if not self.obstacles:
            return
        self.obstacles = []
        self._build()
        self._in_dynamics = False  # the new data is at rest
        if self.obj is not None:
            self.set_object_pose(self.X_WO)
        self.set_hand(self.X_WH, self.q)

    # -- kinematic queries -----------------------------------------------------------------
    def set_hand(self, X_WH: np.ndarray, q: np.ndarray) -> None:
        m = self._m
        if m is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        X = np.asarray(X_WH, dtype=float)
        xb = X.tobytes()
        if xb != self._X_bytes:  # the base moved (closing keeps it: skip the quaternion)
            self._X_bytes = xb
            self._version += 1
            self._mocap_pos[:] = X[:3, 3]
            mujoco.mju_mat2Quat(self._mocap_quat, X[:3, :3].ravel())
            self.X_WH = X.copy()
        q = np.array(q, dtype=float)
        if self._qpos_hand is not None:
            self._qpos_hand[:] = q
        else:
            self._qpos[self._qadr] = q
        mujoco.mj_kinematics(m, self._d)
        self.q = q
        self._qlist = q.tolist()

    def _body_pos(self, X_WO: np.ndarray) -> np.ndarray:
        """Where the object's body frame B (O moved to the centre of mass) is in W."""
        X = np.asarray(X_WO, dtype=float)
        return X[:3, :3] @ self._c + X[:3, 3]

    def set_object_pose(self, X_WO: np.ndarray) -> None:
        m, d = self._model()
        X = check_pose(X_WO, "set_object_pose: the object pose X_WO")
        self.X_WO = X
        if self.obj is None:
            return
        qp = self._obj_qpos
        qp[:3] = self._body_pos(X)
        mujoco.mju_mat2Quat(qp[3:7], np.ascontiguousarray(X[:3, :3]).ravel())
        d.qvel[self._obj_dof:self._obj_dof + 6] = 0.0
        mujoco.mj_kinematics(m, d)
        self._version += 1

    def _plan(self, links, obstacles: bool) -> _Plan:
        key = (tuple(links), bool(obstacles))
        plan = self._plans.get(key)
        if plan is None:
            plan = _Plan(self, key[0], self._bounds_all if obstacles else self._bounds_obj)
            self._plans[key] = plan
        return plan

    def _bounds(self, bd: _Bounds) -> np.ndarray:
        """Lower bounds (hand geoms, targets) of the signed distance of every pair: the hand
        geom's bounding box (in its frame) against the target's bounding sphere.

        Coordinates go first (k, geoms, targets) so that every reduction runs over the outer
        axis: numpy is slow at reducing a last axis of length 3, and these arrays are tiny.
        """
        R = self._gxmat[bd.G]  # (g, i, k): columns are the box axes in W
        c = self._gxpos[bd.G]
        if bd.has_off:
            c = c + np.einsum("gik,gk->gi", R, bd.off)
        RT = R.transpose(2, 0, 1)  # (k, g, i)
        loc = RT @ self._gxpos[bd.T].T  # (k, g, t): the targets' centres along the box axes
        loc -= np.matmul(c[:, None, :], R).transpose(2, 0, 1)  # minus the box centre's
        np.abs(loc, out=loc)
        loc -= bd.h
        inside = loc.max(axis=0)  # < 0: the sphere's centre is inside the box, that deep
        np.maximum(loc, 0.0, out=loc)
        loc *= loc
        lb = np.sqrt(loc.sum(axis=0))
        lb -= bd.rT
        np.minimum(inside, 0.0, out=inside)
        lb += inside
        return lb

    def _refresh(self, bd: _Bounds, distmax: float) -> None:
        """Bounds of every pair at the current placement; per hand geom, the targets that can
        come within ``limit`` before a geom moves ``_SKIN``, nearest bound first."""
        limit = max(distmax, _DISTMAX) + _SKIN
        lb = self._bounds(bd)
        ts = bd.T[np.argsort(lb, axis=1)].tolist()
        lbs = np.sort(lb, axis=1).tolist()  # sorting twice is cheaper than take_along_axis here
        cands = []
        for row, tr in zip(lbs, ts):
            n = bisect_left(row, limit)
            cands.append((row[:n], tr[:n]))
        bd.cands = cands
        bd.version = self._version
        bd.ref_q = self._qlist
        bd.limit = limit - _SKIN

    def _current(self, plan: _Plan, distmax: float) -> list[float] | None:
        """Make the plan's bounds valid for ``distmax`` at the current placement; the motion of
        each of its rows since the bounds' reference (None: just refreshed, no motion)."""
        bd = plan.bounds
        if bd.version != self._version or distmax > bd.limit:
            self._refresh(bd, distmax)
            return None
        dq = [abs(a - b) for a, b in zip(self._qlist, bd.ref_q)]
        motion = [sum([dq[j] * r for j, r in chain]) for chain in plan.chains]
        if motion and max(motion) > _SKIN:
            self._refresh(bd, distmax)
            return None
        return motion

    def link_distances(self, links: Sequence[str], distmax: float, obstacles: bool = True) -> np.ndarray:
        m, d = self._m, self._d
        if m is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        check_distmax(self, distmax)
        plan = self._plans.get((tuple(links), obstacles))
        if plan is None:
            plan = self._plan(links, obstacles)
        distmax = float(distmax)
        out = [distmax] * plan.n_links
        gd = mujoco.mj_geomDistance
        if plan.n_pairs <= _DIRECT_PAIRS:
            for g, k, t in plan.pairs:
                best = out[k]
                v = gd(m, d, g, t, best, None)
                if v < best:
                    out[k] = v
            return np.array(out)
        motion = self._current(plan, distmax)
        cands = plan.bounds.cands
        for i, (g, k, r) in enumerate(plan.items):
            best = out[k]
            lbs, ts = cands[r]
            mv = 0.0 if motion is None else motion[i]
            for j, t in enumerate(ts):
                if lbs[j] - mv >= best:  # sorted: no later pair can be nearer
                    break
                v = gd(m, d, g, t, best, None)  # exact when below best, else best
                if v < best:
                    best = v
            out[k] = best
        return np.array(out)

    def contacts(self, margin: float) -> list[Contact]:
        m, d = self._model()
        if self.obj is None or len(self._pieces) == 0:
            return []
        margin = float(margin)
        plan = self._plan(tuple(self.hand.link_names), False)
        motion = self._current(plan, margin)
        cands = plan.bounds.cands
        pairs = []
        for i, g in enumerate(plan.rows):
            lbs, ts = cands[plan.row_index[i]]
            mv = 0.0 if motion is None else motion[i]
            for j, t in enumerate(ts):
                if lbs[j] - mv >= margin:
                    break
                pairs.append((i, g, t))
        ft = np.zeros(6)
        mu = float(self.obj.friction)
        R_WO = d.xmat[self._obj_body].reshape(3, 3).copy()
        p_WO = d.xpos[self._obj_body].copy()
        out: list[Contact] = []
        for i, g, t in pairs:
            dist = mujoco.mj_geomDistance(m, d, g, t, margin, ft)
            if not dist < margin:
                continue
            p_hand, p_obj = ft[:3].copy(), ft[3:].copy()
            seg = p_obj - p_hand
            length = float(np.linalg.norm(seg))
            if length > _ZERO_SEGMENT:
                n = seg / length if dist > 0.0 else -seg / length
            else:  # touching: the direction into the piece's nearest face
                N, off = self._piece_planes[self._piece_of_geom[t]]
                p_O = R_WO.T @ (p_obj - p_WO)
                n = -(R_WO @ N[int(np.argmax(N @ p_O - off))])
            out.append(Contact(point=p_obj, normal=n, link=self.hand.link_names[plan.row_link[i]], mu=mu,
                               distance=float(dist)))
        return out

    # -- dynamics --------------------------------------------------------------------------
    def _restore_kinematic(self, m, d) -> None:
        """Data back to rest: no velocities, forces or warm start; hand and object as placed."""
        mujoco.mj_resetData(m, d)
        self._mocap_pos[:] = self.X_WH[:3, 3]
        mujoco.mju_mat2Quat(self._mocap_quat, np.ascontiguousarray(self.X_WH[:3, :3]).ravel())
        self._qpos[self._qadr] = self.q
        if self.obj is not None:
            qp = self._obj_qpos
            qp[:3] = self._body_pos(self.X_WO)
            mujoco.mju_mat2Quat(qp[3:7], np.ascontiguousarray(self.X_WO[:3, :3]).ravel())
        self._version += 1

    def dynamics_begin(self, q_target: np.ndarray, torque_limits: np.ndarray, timestep: float) -> None:
        m, d = self._model()
        q_target, limits, timestep = check_dynamics(self, q_target, torque_limits, timestep)
        if self.obj is None:
            raise BackendError(f"{self.name}: dynamics_begin needs an object: call load_object first")
        self._restore_kinematic(m, d)
        lo, hi = m.actuator_ctrlrange[self._act, 0], m.actuator_ctrlrange[self._act, 1]
        d.ctrl[self._act] = np.clip(q_target, lo, hi)
        m.actuator_forcerange[self._act, 0] = -limits
        m.actuator_forcerange[self._act, 1] = limits
        m.opt.timestep = timestep
        self._badqacc0 = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._in_dynamics = True

    def dynamics_step(self, steps: int, force_W: np.ndarray, gravity: bool) -> None:
        m, d = self._model()
        if not self._in_dynamics:
            raise BackendError(f"{self.name}: dynamics_step outside dynamics_begin/dynamics_end")
        steps = int(steps)
        if steps <= 0:
            return
        self._load_forces(d.xfrc_applied, force_W, gravity)
        self._version += 1
        mujoco.mj_step(m, d, steps)

    def _load_forces(self, xfrc: np.ndarray, force_W, gravity: bool) -> None:
        """Write the applied forces of a hold-test phase into ``xfrc`` (an ``xfrc_applied``,
        nbody x 6): the bodies' weights when ``gravity``, plus ``force_W`` on the object."""
        xfrc[:] = 0.0
        if gravity:
            xfrc[:, :3] = self._weights_W
        if self._obj_body >= 0:
            xfrc[self._obj_body, :3] += force_W

    def object_pose(self) -> np.ndarray:
        if self._m is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        if self.obj is None:
            return self.X_WO.copy()
        qp = self._obj_qpos
        X = np.eye(4)
        if self._in_dynamics and self._d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > self._badqacc0:
            X[:] = np.nan  # the step went unstable
            return X
        quat = qp[3:7] / np.linalg.norm(qp[3:7])
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, quat)
        X[:3, :3] = R.reshape(3, 3)
        X[:3, 3] = qp[:3] - X[:3, :3] @ self._c
        return X

    def object_com_pose(self, com_O: np.ndarray):
        """In a hold test, straight from the free joint's coordinates (the position of B, the
        centre of mass, and its quaternion), with no 4x4 matrices."""
        if not (self._in_dynamics and self.obj is not None and self._obj_qpos is not None) \
                or tuple(map(float, com_O)) != self._com_key:
            return super().object_com_pose(com_O)
        if self._d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > self._badqacc0:
            return None  # the step went unstable
        x, y, z, w, a, b, c = self._obj_qpos.tolist()
        n = math.sqrt(w * w + a * a + b * b + c * c)
        if not (math.isfinite(x + y + z) and math.isfinite(n) and n > 0.0):
            return None
        return (x, y, z), (w / n, a / n, b / n, c / n)

    def dynamics_end(self) -> None:
        m, d = self._model()
        self._in_dynamics = False
        m.actuator_forcerange[:] = self._forcerange0
        m.opt.timestep = self._timestep0
        self._restore_kinematic(m, d)
        mujoco.mj_kinematics(m, d)

    def hand_joints(self) -> np.ndarray:
        if self._m is None:
            raise BackendError(f"{self.name}: the simulator is closed")
        return self._qpos[self._qadr].copy()

    # -- the hold test ---------------------------------------------------------------------
    def hold(self, outcome: GraspOutcome, forces: np.ndarray, config: HoldConfig | None = None) -> HoldResult:
        """The core's hold test (:func:`gkb.hold.hold_test`) with its pose checks done on the
        free joint's coordinates in plain floats instead of 4x4 matrices: the same phases, steps,
        sampling and thresholds, the same verdicts (``tests/test_contract.py`` compares them)."""
        cfg = hold_config(config)
        self._model()
        check_outcome(self, outcome)
        if outcome.failed:
            return hold_test(self, outcome, forces, cfg)
        stuck = penetrating_start(self, outcome, cfg)
        if stuck is not None:
            return stuck
        m, d = self._m, self._d
        obj = self.obj
        weight_N = obj.weight * G
        cx, cy, cz = 0.0, 0.0, 0.0  # the centre of mass in B
        target, limits = drive_targets(self, outcome, forces, cfg.squeeze)
        self.set_hand(outcome.X_WH, outcome.joints)
        self.dynamics_begin(target, limits, cfg.timestep)
        qp, xfrc = self._obj_qpos, d.xfrc_applied
        warn = d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        bad0 = self._badqacc0

        def pose():
            """(com in W, unit quaternion) of the object, or None when the step went unstable."""
            return None if warn.number > bad0 else _com_pose(qp.tolist(), cx, cy, cz)

        steps = 0
        qpos, qadr = self._qpos, self._qadr
        try:
            xfrc[:] = 0.0
            self._version += 1
            closed = pose()
            if cfg.settle_steps > 0:
                mujoco.mj_step(m, d, cfg.settle_steps)
            steps += cfg.settle_steps
            P0 = pose()
            if P0 is None:
                return finish(HoldJudge.unstable_at_settle(steps), qpos[qadr], closed, P0)
            moved = HoldJudge.settle_failed(cfg, closed, P0, steps)
            if moved is not None:
                return finish(moved, qpos[qadr], closed, P0)
            judge = HoldJudge(cfg, *P0, steps)
            for name, n, direction in cfg.phases():
                self._load_forces(xfrc, direction * cfg.disturbance * weight_N, True)
                failed = judge.run_phase(name, n, lambda k: mujoco.mj_step(m, d, k), pose)
                if failed is not None:
                    return finish(failed, qpos[qadr], closed, P0)
            return finish(judge.held(), qpos[qadr], closed, P0)
        finally:
            self.dynamics_end()

    # -- batched hold tests -----------------------------------------------------------------
    def _pool(self, threads: int):
        """A ``mujoco.rollout.Rollout`` thread pool of ``threads`` threads (none for one thread:
        the caller's), kept until another count is asked for."""
        from mujoco import rollout

        pools = self.__dict__.setdefault("_pools", {})
        if threads not in pools:
            for old in pools.values():
                old.close()
            pools.clear()
            pools[threads] = rollout.Rollout(nthread=threads if threads > 1 else 0)
        return pools[threads]

    def hold_many(self, outcomes: Sequence[GraspOutcome], forces_list, config: HoldConfig | None = None,
                  threads: int = 2) -> list[HoldResult]:
        """The hold tests of several executed grasps on the loaded object as batched rollouts.

        Every grasp's whole test is one open-loop rollout of ``mujoco.rollout`` (``threads``
        threads) from its closed state, as :meth:`hold` starts it (hand joints, object pose,
        no velocities, no warm start), with the controls of every step: the servo targets of
        :func:`gkb.hold.drive_targets` and the hand's mocap pose, constant, and the applied
        forces of each phase (none while the fingers settle; then the weights, plus the
        disturbance on the object). Torque limits are model parameters, so each rollout has
        its own copy of the model (kept between calls) with its grasp's actuator force
        ranges. The rollout steps exactly as :meth:`hold` does, so the figures are the same;
        the judging is :meth:`hold`'s on the object poses every ``sample_every`` steps (same
        phases, thresholds, failed phase, figures), and a failed grasp is judged on the
        samples up to its failure (the steps after it are simulated and ignored). A rollout
        that stopped on a MuJoCo warning (its time stalls; an unstable step among them) and
        any grasp :meth:`hold` would not simulate (failed execution, no object) are run by
        :meth:`hold` instead, so their verdicts are the sequential ones by construction; a
        grasp whose hand starts in penetration fails at the start as in :meth:`hold`. The hand
        is where it was before the call.
        """
        cfg = hold_config(config)
        self._model()
        outcomes = list(outcomes)
        if isinstance(forces_list, (str, bytes)) or not hasattr(forces_list, "__iter__"):
            raise ConfigError(f"{self.name}: hold_many takes a list of forces, one per grasp, not {forces_list!r}")
        forces_list = list(forces_list)
        if len(forces_list) != len(outcomes):
            raise ConfigError(f"{self.name}: hold_many needs one set of forces per grasp ({len(outcomes)}), "
                              f"got {len(forces_list)}")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ConfigError(f"{self.name}: hold_many's threads must be a whole number >= 1, got {threads!r}")
        for o in outcomes:
            check_outcome(self, o)
        results: list[HoldResult | None] = [None] * len(outcomes)
        X_WH0, q0 = self.X_WH.copy(), np.array(self.q, dtype=float)
        moved = False  # the hand placed at a grasp to measure its start
        for i, o in enumerate(outcomes):
            if o.failed:
                results[i] = self.hold(o, forces_list[i], cfg)
            elif not executed_here(self, o):
                results[i], moved = penetrating_start(self, o, cfg), True  # None: to the rollouts
        batch = [i for i, (o, r) in enumerate(zip(outcomes, results)) if r is None and not o.failed]
        if moved:
            self.set_hand(X_WH0, q0)
        if not batch:
            return results  # type: ignore[return-value]
        threads = int(min(threads, len(batch)))  # more threads than rollouts would idle
        timestep = float(cfg.timestep)
        m = self._m
        n_b = len(batch)
        nj = self.hand.n_joints
        lo, hi = m.actuator_ctrlrange[self._act, 0], m.actuator_ctrlrange[self._act, 1]
        while len(self._batch_models) < n_b:
            self._batch_models.append(copy.copy(m))
        models = self._batch_models[:n_b]
        while len(self._batch_data) < threads:
            self._batch_data.append(mujoco.MjData(m))
        datas = self._batch_data[:threads]

        spec_ctrl = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
                        | mujoco.mjtState.mjSTATE_MOCAP_QUAT | mujoco.mjtState.mjSTATE_XFRC_APPLIED)
        full = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        n_state = mujoco.mj_stateSize(m, full)
        n_ctrl = mujoco.mj_stateSize(m, spec_ctrl)
        # offsets in the state vectors (mj_getState's order: the spec's bits, lowest first:
        # time, qpos, ... and ctrl, xfrc_applied, mocap_pos, mocap_quat)
        o_qpos = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_TIME)) + self._obj_qadr
        o_xfrc = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_CTRL))

        # every rollout starts from the reset state with the object where it is, the grasp's
        # hand joints, servo targets and palm pose
        d0 = mujoco.MjData(m)
        qp = d0.qpos[self._obj_qadr:self._obj_qadr + 7]
        qp[:3] = self._body_pos(self.X_WO)
        mujoco.mju_mat2Quat(qp[3:7], np.ascontiguousarray(self.X_WO[:3, :3]).ravel())
        x = np.empty(n_state)
        mujoco.mj_getState(m, d0, x, full)
        x0 = np.tile(x, (n_b, 1))
        ctrl = np.zeros((n_b, n_ctrl))
        o_hand = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_TIME)) + self._qadr
        o_mocap = mujoco.mj_stateSize(m, int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED))
        quat = np.empty(4)
        for r, i in enumerate(batch):
            o = outcomes[i]
            target, limits = drive_targets(self, o, forces_list[i], cfg.squeeze)
            target = np.broadcast_to(np.asarray(target, dtype=float), (nj,))
            limits = np.broadcast_to(np.asarray(limits, dtype=float), (nj,))
            if not (np.all(np.isfinite(target)) and np.all(np.isfinite(limits)) and np.all(limits >= 0)):
                raise ConfigError(f"{self.name}: joint targets must be finite and torque limits finite and >= 0")
            mr = models[r]
            mr.actuator_forcerange[:] = self._forcerange0
            mr.actuator_forcerange[self._act, 0] = -limits
            mr.actuator_forcerange[self._act, 1] = limits
            mr.opt.timestep = timestep
            X_WH = np.asarray(o.X_WH, dtype=float)
            x0[r, o_hand] = o.joints
            ctrl[r, self._act] = np.clip(target, lo, hi)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(X_WH[:3, :3]).ravel())
            ctrl[r, o_mocap:o_mocap + 7] = (*X_WH[:3, 3], *quat)

        # the controls of every step: the grasp's, with each phase's applied forces; one step
        # more than the test's, whose state only tells whether the test's last step warned
        phases = [(n, direction) for _, n, direction in cfg.phases()]
        steps = cfg.settle_steps + sum(n for n, _ in phases) + 1
        controls = np.repeat(ctrl[:, None, :], steps, axis=1)
        forces = np.zeros((m.nbody, 6))
        weight_N = self.obj.weight * G
        k = cfg.settle_steps  # the settling: no applied forces (the closed state's, zero)
        for n, direction in phases:
            self._load_forces(forces, direction * cfg.disturbance * weight_N, True)
            controls[:, k:k + n, o_xfrc:o_xfrc + forces.size] = forces.ravel()
            k += n
        states = self._pool(threads).rollout(models, datas, x0, controls, control_spec=spec_ctrl, nstep=steps)[0]
        settled = states[:, cfg.settle_steps - 1, :] if cfg.settle_steps > 0 else x0
        quiet = self._quiet_phases(cfg, settled, states[:, cfg.settle_steps:], o_qpos, timestep)
        fell_back = False
        for r, i in enumerate(batch):
            res = self._judge(cfg, settled[r], states[r, cfg.settle_steps:], o_qpos, timestep, x0[r], quiet[r])
            if res is None:
                res, fell_back = self.hold(outcomes[i], forces_list[i], cfg), True
            results[i] = res
        if fell_back:  # hold() places the hand at its grasp: put it back where it was
            self.set_hand(X_WH0, q0)
        return results  # type: ignore[return-value]

    def _quiet_phases(self, cfg: HoldConfig, settled: np.ndarray, load: np.ndarray, o_qpos: int, dt: float):
        """Per rollout, each phase's largest displacement and rotation from the settled pose
        over its samples, computed for all rollouts at once with :meth:`hold`'s arithmetic
        (``_com_pose``, ``pose_change``: the same floats); None for a rollout where a sample
        is not finite, stalls in time or comes near a threshold, which
        :meth:`_judged` then judges sample by sample."""
        n_b = len(settled)
        bounds, rows = [0], []
        k0 = 0
        for _name, n, _ in cfg.phases():
            rows += [k0 + a - 1 for a in cfg.samples(n)]
            bounds.append(len(rows))
            k0 += n
        if not rows:
            return [None] * n_b

        def unit(q):  # _com_pose's quaternion (the com is B's origin)
            w, a, b, c = q[..., 3], q[..., 4], q[..., 5], q[..., 6]
            n = np.sqrt(w * w + a * a + b * b + c * c)
            return w / n, a / n, b / n, c / n

        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            q0 = settled[:, o_qpos:o_qpos + 7]
            smp = load[:, rows, :]
            q = smp[..., o_qpos:o_qpos + 7]
            u0, u = unit(q0), unit(q)
            dx, dy, dz = (q[..., j] - q0[:, None, j] for j in range(3))
            dist2 = dx * dx + dy * dy + dz * dz  # pose_change's products
            dot = np.abs(u0[0][:, None] * u[0] + u0[1][:, None] * u[1] + u0[2][:, None] * u[2]
                         + u0[3][:, None] * u[3])
            steps = cfg.settle_steps + 2 + np.asarray(rows)  # the steps done at the step after each sample
            t_want = steps * dt
            t_next = load[:, np.asarray(rows) + 1, 0]  # it stalls when the sampled step warned
            finite = np.isfinite(q.sum(axis=-1)) & np.isfinite(q0.sum(axis=-1))[:, None]
            near = 0.999 * min(cfg.max_displacement, cfg.unstable_distance)
            ok = (finite & (np.abs(t_next - t_want) <= 1e-9 * np.maximum(1.0, t_want))
                  & (dist2 <= near * near) & (2.0 * np.arccos(np.minimum(1.0, dot)) <= 0.999 * np.deg2rad(cfg.max_rotation_deg)))
        out: list = [None] * n_b
        for r in np.flatnonzero(ok.all(axis=1)):
            figures = []
            for lo, hi in zip(bounds[:-1], bounds[1:]):
                if lo == hi:
                    figures.append((0.0, 0.0))
                    continue
                # sqrt and acos are monotonic: the largest of the samples' figures
                figures.append((math.sqrt(float(dist2[r, lo:hi].max())),
                                2.0 * math.acos(min(1.0, float(dot[r, lo:hi].min())))))
            out[r] = figures
        return out

    def _judge(self, cfg: HoldConfig, x_settled: np.ndarray, load: np.ndarray, o_qpos: int, dt: float,
               x_closed: np.ndarray, quiet=None):
        """:meth:`hold`'s verdict on one rollout's states (the closed one, the settled one, then
        one per load step); None when the rollout stopped early on a MuJoCo warning (its time
        stalls). ``quiet``: the phases' figures when :meth:`_quiet_phases` found them."""
        cx, cy, cz = 0.0, 0.0, 0.0  # the centre of mass in B
        o_hand = o_qpos - self._obj_qadr + np.asarray(self._qadr)  # the hand's joints in a state

        def pose(x):
            return _com_pose(x[o_qpos:o_qpos + 7].tolist(), cx, cy, cz)

        closed = pose(x_closed)
        ended = self._judged(cfg, x_settled, load, pose, dt, closed, quiet)
        if ended is None:
            return None
        res, x = ended
        return finish(res, x[o_hand], closed, pose(x_settled))

    def _judged(self, cfg: HoldConfig, x_settled, load, pose, dt: float, closed, quiet=None):
        """:meth:`_judge`'s verdict and the state it ended on (or None)."""

        def stalled(x, steps_done):
            return not abs(float(x[0]) - steps_done * dt) <= 1e-9 * max(1.0, steps_done * dt)

        # the rollout stops stepping after a step that warned (an unstable step among them):
        # the states after it repeat, their time stalls. hold() calls a pose after such a step
        # unstable, so a sample is judged only when the step after it did not stall; the
        # rollout has one step more than the test for the last sample's sake
        steps = cfg.settle_steps
        if cfg.settle_steps > 0 and stalled(load[0], steps + 1):
            return None
        P0 = pose(x_settled)
        if P0 is None:
            return HoldJudge.unstable_at_settle(steps), x_settled
        moved = HoldJudge.settle_failed(cfg, closed, P0, steps)
        if moved is not None:
            return moved, x_settled
        judge = HoldJudge(cfg, *P0, steps)
        if quiet is not None:  # every sample finite and within the thresholds: each phase's figures
            for (name, n, _direction), (d, r) in zip(cfg.phases(), quiet):
                judge.record_phase(name, n, d, r)
            return judge.held(), (load[-2] if len(load) > 1 else x_settled)
        x = x_settled
        k0 = 0  # load steps before the phase
        for name, n, _direction in cfg.phases():
            judge.begin(name)
            for done in cfg.samples(n):
                x = load[k0 + done - 1]
                if stalled(load[k0 + done], judge.steps + done + 1):
                    return None
                verdict = judge.sample(done, pose(x))
                if isinstance(verdict, HoldResult):
                    return verdict, x
                if verdict:
                    break
            k0 += n
            failed = judge.end_phase()
            if failed is not None:
                return failed, x
        return judge.held(), x

    # -- introspection (tests, debugging) --------------------------------------------------
    def link_poses(self) -> dict[str, np.ndarray]:
        """World poses X_WL of every hand link at the current placement (after mj_kinematics)."""
        m, d = self._model()
        out = {}
        for name in self.hand.link_names:
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            X = np.eye(4)
            X[:3, :3] = d.xmat[bid].reshape(3, 3)
            X[:3, 3] = d.xpos[bid]
            out[name] = X
        return out

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MjModel (recompiled by load_object, add_obstacle and clear_obstacles)."""
        return self._model()[0]

    @property
    def data(self) -> mujoco.MjData:
        return self._model()[1]
