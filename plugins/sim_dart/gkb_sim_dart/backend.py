"""gkb's DART backend: dartpy 6 for the dynamics, compiled convex distances for closing.

The world is a ``dart.simulation.World``, headless, whose contacts come from one collision
detector (``collision_detector``: ODE by default; FCL in PRIMITIVE mode or Bullet on
request), set before any skeleton is added. The hand is the generated Barrett URDF with
its root welded to the world at X_WH (the weld's parent transform is the hand's
placement), joint limits enforced. The object is a skeleton on a free joint whose
collision shapes are its convex pieces, each simplified to at most ``max_hull_vertices``
hull vertices (a box-shaped piece becomes a DART box); dartpy cannot build a MeshShape in
Python, so the pieces go through a small URDF and STL files in a temporary directory. Its
mass is the object's weight at its centre of mass, the friction of every shape pair is the
object's. Obstacles are static skeletons (boxes, or their convex pieces); every (object,
obstacle) pair of body nodes is on the blacklist of the constraint solver's collision filter,
so in the dynamics the object passes through the obstacles (the hold test judges the hand
alone) while the hand's links still meet them.

Kinematic queries (:meth:`link_distances`, :meth:`contacts`) measure the hand's link boxes,
placed where DART's forward kinematics puts them, against the object's full convex pieces
(and the obstacles) with the compiled kernels of :mod:`gkb_sim_dart.convex`: dartpy's own
distance (FCL, within one collision group) clamps at zero in penetration and costs
13-23 us a box-piece pair against 0.5-2 us there (see README.md).

Dynamics: the object becomes mobile, every hand joint is a DART SERVO (a velocity
constraint with a force limit, solved with the contacts) whose command is a clamped
proportional law towards the target, so a blocked finger pushes at exactly its torque
limit and is not pushed back by less.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import tempfile
from collections.abc import Sequence
from typing import Any

import dartpy as dart
import numpy as np

from gkb.decompose import box_pose, cylinder_pose
from gkb.errors import BackendError, ConfigError, finite_number, one_line, whole_number
from gkb.grasp import Contact
from gkb.hand import HandModel
from gkb.resources import hand_asset
from gkb.sim import Obstacle, Simulator, check_distmax, check_dynamics, check_load, check_obstacle, dynamics_pieces
from gkb.transforms import MAX_DISTANCE, check_pose

from gkb_sim_dart import convex

log = logging.getLogger(__name__)

G = 9.81
OBJECT, OBSTACLE = 0, 1

DEFAULTS: dict[str, Any] = {
    "collision_detector": "ode",  # dynamics contacts: ode | fcl (PRIMITIVE shapes) | bullet
    "contact_solver": "dantzig",  # dantzig (DART's boxed LCP, PGS fallback) | matrix_free (DART 6.20's iterative solver)
    "max_hull_vertices": 16,  # each convex piece is simplified to at most this many hull vertices for the dynamics
    "hull_tolerance": 0.0015,  # m: ... and to the fewest (>= 8) whose surface stays this close to the piece
    "primitive_cylinders": True,  # a piece that is a cylinder collides as DART's cylinder in the dynamics
    "kinematic_pieces": "full",  # full | simplified: which pieces the distance queries measure
    "servo_gain": 20.0,  # 1/s: joint velocity command = gain * (target - q), clamped
    "max_joint_velocity": 3.0,  # rad/s of the servos in the hold test; None: the hand's joint velocity limits
    "obstacle_friction": 0.5,
    "hand_friction": None,  # None: the object's friction (DART takes the smaller of a pair)
}


def _check_numbers(opt: dict) -> None:
    """The numeric options: a ConfigError naming the one that is no number of its range."""
    v = opt["max_hull_vertices"]
    if not whole_number(v) or not 4 <= v <= 10000:
        raise ConfigError(f"sim.max_hull_vertices must be a whole number from 4 to 10000, got {v!r}")
    # (key, may be null, must be > 0 rather than >= 0)
    for key, optional, strict in (("hull_tolerance", False, False), ("servo_gain", False, True),
                                  ("max_joint_velocity", True, True), ("obstacle_friction", False, False),
                                  ("hand_friction", True, False)):
        v = opt[key]
        if v is None and optional:
            continue
        if not (finite_number(v) and (v > 0 if strict else v >= 0)):
            raise ConfigError(f"sim.{key} must be a finite number {'> 0' if strict else '>= 0'}"
                              f"{' or null' if optional else ''}, got {v!r}")


def _isometry(X: np.ndarray):
    return dart.math.Isometry3(np.asarray(X, dtype=np.float64))


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    from gkb.transforms import matrix_rpy  # noqa: PLC0415

    r = matrix_rpy(R)
    return float(r[0]), float(r[1]), float(r[2])


def _origin(X: np.ndarray) -> str:
    r, p, y = _rpy(X[:3, :3])
    x = X[:3, 3]
    return f'<origin xyz="{x[0]:.12g} {x[1]:.12g} {x[2]:.12g}" rpy="{r:.12g} {p:.12g} {y:.12g}"/>'


def _inertia_about(pieces, com: np.ndarray, mass: float, mesh=None) -> np.ndarray:
    """Inertia about ``com`` of ``mass`` spread uniformly over the solid (the watertight
    mesh, else the union of the pieces, overlaps counted twice)."""
    solids = [mesh] if (mesh is not None and mesh.is_watertight and mesh.volume > 0) else list(pieces)
    vol = sum(abs(float(s.volume)) for s in solids)
    I = np.zeros((3, 3))
    for s in solids:
        mp = s.mass_properties  # density 1: mass = volume, inertia about its centre of mass
        m = abs(float(mp["mass"]))
        d = np.asarray(mp["center_mass"], dtype=np.float64) - com
        I += np.asarray(mp["inertia"], dtype=np.float64) * np.sign(mp["mass"]) + m * (d @ d * np.eye(3) - np.outer(d, d))
    if vol <= 0:
        return np.eye(3) * 1e-6
    I *= mass / vol
    # keep it symmetric positive definite whatever the mesh
    I = 0.5 * (I + I.T)
    w = np.linalg.eigvalsh(I)
    if w.min() <= 1e-12:
        I += np.eye(3) * (1e-9 - min(0.0, w.min()))
    return I


class DartSimulator(Simulator):
    """gkb's hand and one object in DART (see the module docstring)."""

    name = "dart"

    def __init__(self, hand: HandModel, options: dict[str, Any] | None = None):
        super().__init__(hand, options)
        unknown = set(self.options) - set(DEFAULTS) - {"name"}
        if unknown:
            raise ConfigError(f"sim: unknown dart option(s) {sorted(unknown)}; known: {', '.join(sorted(DEFAULTS))}")
        self.opt = {**DEFAULTS, **{k: v for k, v in self.options.items() if k != "name"}}
        if self.opt["kinematic_pieces"] not in ("full", "simplified"):
            raise ConfigError(f"sim.kinematic_pieces must be full or simplified, got {self.opt['kinematic_pieces']!r}")
        for key, known in (("collision_detector", ("ode", "fcl", "bullet")), ("contact_solver", ("dantzig", "matrix_free"))):
            if str(self.opt[key]).lower() not in known:  # before any DART object or temporary file exists
                raise ConfigError(f"sim.{key} must be {', '.join(known[:-1])} or {known[-1]}, got {self.opt[key]!r}")
        if not isinstance(self.opt["primitive_cylinders"], bool):
            raise ConfigError(f"sim.primitive_cylinders must be true or false, got {self.opt['primitive_cylinders']!r}")
        _check_numbers(self.opt)
        if not convex.HAVE_NUMBA:
            log.warning("gkb-sim-dart: numba is not installed: distance queries run in plain Python (slow)")
        self._closed = False
        self._tmp = tempfile.mkdtemp(prefix="gkb_dart_")
        self.world = dart.simulation.World()
        self.world.setName("gkb")
        self.world.setGravity(np.zeros(3))
        self.world.setTimeStep(0.004)
        self._detector = self._make_detector(self.opt["collision_detector"])
        self.world.setCollisionDetector(self._detector)  # before any skeleton is added
        # getCollisionOption() returns a copy, but of the pointer to the solver's own filter
        self._filter = self.world.getConstraintSolver().getCollisionOption().collisionFilter
        if not hasattr(self._filter, "addBodyNodePairToBlackList"):
            raise BackendError(f"sim dart: the constraint solver's collision filter is a "
                               f"{type(self._filter).__name__}, not a BodyNodeCollisionFilter: the object "
                               "could not ignore the obstacles")
        self._set_contact_solver(self.opt["contact_solver"])
        self._load_hand()
        self.targets = convex.Targets()
        self.object_skel = None
        self.object_body = None
        self._obstacle_skels: list = []
        self._in_dynamics = False
        self._blown_up = False
        self.set_hand(self.X_WH, self.q)

    # -- engine setup ----------------------------------------------------------------------
    @staticmethod
    def _make_detector(kind: str):
        kind = str(kind).lower()
        if kind == "ode":
            return dart.collision.OdeCollisionDetector()
        if kind == "fcl":
            det = dart.collision.FCLCollisionDetector()
            det.setPrimitiveShapeType(dart.collision.FCLCollisionDetector.PRIMITIVE)  # MESH turns boxes into triangles
            return det
        if kind == "bullet":
            return dart.collision.BulletCollisionDetector()
        raise BackendError(f"sim dart: collision_detector must be ode, fcl or bullet, not {kind!r}")

    def _set_contact_solver(self, kind: str) -> None:
        kind = str(kind).lower()
        if kind == "dantzig":
            return  # DART's default: Dantzig's boxed LCP, PGS when Dantzig fails
        if kind != "matrix_free":
            raise BackendError(f"sim dart: contact_solver must be dantzig or matrix_free, not {kind!r}")
        cs = self.world.getConstraintSolver()
        o = cs.getMatrixFreeContactSolverOptions()
        o.mEnabled = True
        o.mMinRows = 0  # by default only problems of 193 rows or more go to it
        cs.setMatrixFreeContactSolverOptions(o)

    def _load_hand(self) -> None:
        hand = self.hand
        loader = dart.utils.DartLoader()
        o = loader.getOptions()
        o.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FIXED  # a weld at X_WH
        loader.setOptions(o)
        path = hand_asset(hand.name, "urdf")
        skel = loader.parseSkeleton(str(path))
        if skel is None:
            raise BackendError(f"{self.name}: cannot load the hand URDF {path}")
        skel.setName(f"hand_{hand.name}")
        self.hand_skel = skel
        self.hand_root = skel.getRootJoint()
        self._dofs = [skel.getDof(n).getIndexInSkeleton() for n in hand.joint_names]
        if sorted(self._dofs) != list(range(skel.getNumDofs())):
            raise BackendError(f"{self.name}: the hand URDF's joints do not match the hand description")
        self._identity_dofs = self._dofs == list(range(skel.getNumDofs()))
        for i in range(skel.getNumJoints()):
            skel.getJoint(i).setLimitEnforcement(True)  # URDF limits are not enforced otherwise
        self._bodies = {hand.link_names[i]: skel.getBodyNode(hand.link_names[i]) for i in range(len(hand.link_names))}
        if any(b is None for b in self._bodies.values()):
            raise BackendError(f"{self.name}: the hand URDF's links do not match the hand description")
        for b in self._bodies.values():
            for k in range(b.getNumShapeNodes()):
                sn = b.getShapeNode(k)
                if sn.hasDynamicsAspect():
                    sn.getDynamicsAspect().setRestitutionCoeff(0.0)
        # the link boxes as the kernels see them: pose in the link frame and half extents
        self._link_slot = {l: i for i, l in enumerate(hand.link_names)}
        self._box_link, self._X_LG, self._half = [], [], []
        for l in hand.link_names:
            for b in hand.links[l].boxes:
                self._box_link.append(self._link_slot[l])
                self._X_LG.append(np.asarray(b.X_LG, dtype=np.float64))
                self._half.append(0.5 * np.asarray(b.size, dtype=np.float64))
        self._box_link = np.asarray(self._box_link, dtype=np.int64)
        self._X_LG = np.asarray(self._X_LG)
        self._half = np.asarray(self._half)
        self._boxes_of = {l: np.flatnonzero(self._box_link == self._link_slot[l]) for l in hand.link_names}
        self._vmax = np.array([hand.joint(n).velocity for n in hand.joint_names], dtype=np.float64)
        if self.opt["max_joint_velocity"] is not None:
            self._vmax[:] = float(self.opt["max_joint_velocity"])
        self.world.addSkeleton(skel)
        self._set_hand_friction(1.0)

    def _set_hand_friction(self, mu: float) -> None:
        mu = float(self.opt["hand_friction"]) if self.opt["hand_friction"] is not None else float(mu)
        for b in self._bodies.values():
            for k in range(b.getNumShapeNodes()):
                sn = b.getShapeNode(k)
                if sn.hasDynamicsAspect():
                    sn.getDynamicsAspect().setFrictionCoeff(mu)

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError(f"{self.name}: the simulator is closed")

    # -- lifetime --------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.world.removeAllSkeletons()
        finally:
            self.world = None
            self.hand_skel = self.hand_root = None
            self.object_skel = self.object_body = None
            self._obstacle_skels = []
            self._bodies = {}
            self._detector = self._filter = None
            shutil.rmtree(self._tmp, ignore_errors=True)

    def __del__(self):  # a forgotten close() must not leave its folder of URDFs in the temp dir
        try:
            self.close()
        except Exception:  # interpreter shutdown, or a simulator whose __init__ failed early
            pass

    # -- scene -----------------------------------------------------------------------------
    def _write_urdf(self, name: str, pieces, mass: float | None, com=None, inertia=None) -> str:
        """A URDF of one link whose collisions are the pieces (boxes, cylinders or simplified hulls)."""
        d = tempfile.mkdtemp(prefix=f"{name}_", dir=self._tmp)
        cols = []
        for i, piece in enumerate(pieces):
            box = box_pose(piece)
            if box is not None:
                T, ext = box
                cols.append(f'<collision>{_origin(T)}<geometry><box size="{ext[0]:.12g} {ext[1]:.12g} '
                            f'{ext[2]:.12g}"/></geometry></collision>')
                continue
            cyl = cylinder_pose(piece) if self.opt["primitive_cylinders"] else None
            if cyl is not None:  # ODE's cylinder: the solid the piece's facets approximate
                T, radius, length = cyl
                cols.append(f'<collision>{_origin(T)}<geometry><cylinder radius="{radius:.12g}" '
                            f'length="{length:.12g}"/></geometry></collision>')
                continue
            hull = self._dynamics_hull(piece)
            fn = os.path.join(d, f"piece_{i}.stl")
            hull.export(fn)
            cols.append(f'<collision><geometry><mesh filename="{fn}"/></geometry></collision>')
        if mass is not None:
            I = inertia
            inertial = (f'<inertial>{_origin(np.block([[np.eye(3), np.asarray(com).reshape(3, 1)], [np.zeros((1, 3)), 1]]))}'
                        f'<mass value="{mass:.12g}"/><inertia ixx="{I[0, 0]:.12g}" ixy="{I[0, 1]:.12g}" '
                        f'ixz="{I[0, 2]:.12g}" iyy="{I[1, 1]:.12g}" iyz="{I[1, 2]:.12g}" izz="{I[2, 2]:.12g}"/></inertial>')
        else:
            inertial = ('<inertial><mass value="1"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" '
                        'izz="1e-3"/></inertial>')
        urdf = f'<?xml version="1.0"?><robot name="{name}"><link name="{name}">{inertial}{"".join(cols)}</link></robot>'
        path = os.path.join(d, f"{name}.urdf")
        with open(path, "w") as f:
            f.write(urdf)
        return path

    def _dynamics_hull(self, piece):
        """The piece simplified for the contacts of the dynamics: ODE makes about one contact a
        triangle a link touches, and the constraint solver's cost follows the contacts, so each
        piece gets the fewest hull vertices (from 8 up to ``max_hull_vertices``) whose surface
        lies within ``hull_tolerance`` of the piece's."""
        from gkb.decompose import simplify_hull, surface_error  # noqa: PLC0415

        top = max(4, int(self.opt["max_hull_vertices"]))
        tol = float(self.opt["hull_tolerance"])
        if tol <= 0 or len(piece.vertices) <= 8:
            return simplify_hull(piece, top)
        for n in range(min(8, top), top, 2):
            hull = simplify_hull(piece, n)
            if surface_error(piece, hull) <= tol:
                return hull
        return simplify_hull(piece, top)

    def _load_skeleton(self, path: str, root: str):
        loader = dart.utils.DartLoader()
        o = loader.getOptions()
        o.mDefaultRootJointType = getattr(dart.utils.DartLoaderRootJointType, root)
        loader.setOptions(o)
        skel = loader.parseSkeleton(path)
        if skel is None:
            raise BackendError(f"{self.name}: cannot load {path}")
        return skel

    @staticmethod
    def _set_shape_friction(body, mu: float) -> None:
        for k in range(body.getNumShapeNodes()):
            sn = body.getShapeNode(k)
            if sn.hasDynamicsAspect():
                sn.getDynamicsAspect().setFrictionCoeff(float(mu))
                sn.getDynamicsAspect().setRestitutionCoeff(0.0)

    def load_object(self, obj, X_WO: np.ndarray | None = None) -> None:
        self._check_open()
        X_WO = check_load(obj, X_WO)
        if self._in_dynamics:  # an episode under way ends with its object, as on the other backends
            self.dynamics_end()
        pieces = dynamics_pieces(obj, self.name)
        com = np.asarray(obj.com, dtype=np.float64)
        # the new object is built before the old one leaves: a failed load keeps the old one
        try:
            I = _inertia_about(pieces, com, float(obj.weight), obj.mesh)
            path = self._write_urdf("object", pieces, float(obj.weight), com, I)
            skel = self._load_skeleton(path, "FLOATING")
        except BackendError:
            raise
        except Exception as exc:
            raise BackendError(f"{self.name}: cannot load object '{obj.name}': {one_line(exc)}") from exc
        body = skel.getBodyNode(0)
        if body.getNumShapeNodes() != len(pieces):
            raise BackendError(f"{self.name}: loaded {body.getNumShapeNodes()} of the {len(pieces)} pieces of '{obj.name}'")
        if self.object_skel is not None:
            self._object_meets_obstacles(self._obstacle_skels, False)
            self.world.removeSkeleton(self.object_skel)
            self.object_skel = self.object_body = None
        self.targets.remove_kind(OBJECT)
        skel.setName("object")
        self._set_shape_friction(body, obj.friction)
        self._set_hand_friction(obj.friction)
        skel.setMobile(False)
        self.world.addSkeleton(skel)
        self.object_skel, self.object_body = skel, body
        self._object_meets_obstacles(self._obstacle_skels, True)
        self.obj = obj
        self._com_key = tuple(float(v) for v in obj.com)  # the centre of mass the URDF's inertial frame has
        X = X_WO
        for i, piece in enumerate(pieces):
            v = np.asarray(piece.vertices, dtype=np.float64)
            if self.opt["kinematic_pieces"] == "simplified" and box_pose(piece) is None:
                v = np.asarray(self._dynamics_hull(piece).vertices)
            self.targets.add(v, X, OBJECT, i)
        self.set_object_pose(X)

    def add_obstacle(self, obstacle: Obstacle) -> None:
        self._check_open()
        check_obstacle(obstacle)
        import trimesh  # noqa: PLC0415

        if obstacle.extents is not None:  # a box, or its convex pieces (gkb.sim.check_obstacle)
            pieces = [trimesh.creation.box(extents=[float(e) for e in obstacle.extents])]
        else:
            pieces = list(obstacle.pieces)
        path = self._write_urdf(f"obstacle{len(self._obstacle_skels)}", pieces, None)
        skel = self._load_skeleton(path, "FIXED")
        skel.setName(f"obstacle_{obstacle.name}_{len(self._obstacle_skels)}")
        skel.getRootJoint().setTransformFromParentBodyNode(_isometry(obstacle.X_WB))
        self._set_shape_friction(skel.getBodyNode(0), float(self.opt["obstacle_friction"]))
        skel.setMobile(False)
        self.world.addSkeleton(skel)
        self._obstacle_skels.append(skel)
        self._object_meets_obstacles([skel], True)
        idx = len(self.obstacles)
        self.obstacles.append(obstacle)
        for piece in pieces:
            self.targets.add(np.asarray(piece.vertices, dtype=np.float64), obstacle.X_WB, OBSTACLE, idx)

    def clear_obstacles(self) -> None:
        """Remove every obstacle skeleton from the world, its blacklist pairs and its distance
        targets."""
        self._check_open()
        self._object_meets_obstacles(self._obstacle_skels, False)
        for skel in self._obstacle_skels:
            self.world.removeSkeleton(skel)
        self._obstacle_skels = []
        self.targets.remove_kind(OBSTACLE)
        self.obstacles = []

    def _object_meets_obstacles(self, skels, ignore: bool) -> None:
        """Put the (object, obstacle) body-node pairs on the collision filter's blacklist
        (``ignore``) or take them off (before either skeleton leaves the world: the blacklist
        keeps plain pointers)."""
        if self.object_skel is None:
            return
        for skel in skels:
            for i in range(skel.getNumBodyNodes()):
                for k in range(self.object_skel.getNumBodyNodes()):
                    a, b = self.object_skel.getBodyNode(k), skel.getBodyNode(i)
                    if ignore:
                        self._filter.addBodyNodePairToBlackList(a, b)
                    else:
                        self._filter.removeBodyNodePairFromBlackList(a, b)

    # -- kinematic queries -----------------------------------------------------------------
    def _positions(self, q: np.ndarray) -> np.ndarray:
        if self._identity_dofs:
            return q
        full = np.zeros(self.hand_skel.getNumDofs())
        full[self._dofs] = q
        return full

    def set_hand(self, X_WH: np.ndarray, q: np.ndarray) -> None:
        self._check_open()
        self.X_WH = np.array(X_WH, dtype=np.float64)
        self.q = np.array(q, dtype=np.float64)
        self.hand_root.setTransformFromParentBodyNode(_isometry(self.X_WH))
        self.hand_skel.setPositions(self._positions(self.q))
        self.hand_skel.setVelocities(np.zeros(self.hand_skel.getNumDofs()))

    def set_object_pose(self, X_WO: np.ndarray) -> None:
        self._check_open()
        self.X_WO = check_pose(X_WO, "set_object_pose: the object pose X_WO")  # ODE aborts on far poses
        self.targets.set_pose(OBJECT, self.X_WO)
        if self.object_skel is not None:
            self.object_skel.getRootJoint().setTransform(_isometry(self.X_WO))
            self.object_skel.setVelocities(np.zeros(6))

    def link_poses(self, links: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """World poses of the hand's links as DART places them."""
        links = self.hand.link_names if links is None else links
        return {l: self._bodies[l].getWorldTransform().matrix() for l in links}

    def _boxes(self, links: Sequence[str]):
        """World poses (K, 4, 4) and half extents of the boxes of ``links``, and for each box
        the position of its link in ``links``."""
        idx, owner, X_WL = [], [], []
        for i, l in enumerate(links):
            body = self._bodies.get(l)
            if body is None:
                raise BackendError(f"{self.name}: unknown hand link '{l}'")
            X = body.getWorldTransform().matrix()
            for b in self._boxes_of[l]:
                idx.append(b)
                owner.append(i)
                X_WL.append(X)
        idx = np.asarray(idx, dtype=np.int64)
        bT = np.matmul(np.asarray(X_WL), self._X_LG[idx])
        return bT, self._half[idx], np.asarray(owner, dtype=np.int64)

    def link_distances(self, links: Sequence[str], distmax: float, obstacles: bool = True) -> np.ndarray:
        self._check_open()
        check_distmax(self, distmax)
        links = list(links)
        if len(self.targets) == 0:
            return np.full(len(links), np.inf)
        V, vo, N, no, E, eo, sc, sr, kind = self.targets.packed()
        mask = np.ones(len(kind), dtype=np.bool_) if obstacles else (kind == OBJECT)
        bT, bh, bl = self._boxes(links)
        out = convex.link_distances(bT, bh, bl, len(links), V, vo, N, no, E, eo, sc, sr, mask, float(distmax))
        out[out >= 1e299] = np.inf
        return out

    def contacts(self, margin: float) -> list[Contact]:
        self._check_open()
        if self.obj is None or len(self.targets) == 0:
            return []
        V, vo, N, no, E, eo, sc, sr, kind = self.targets.packed()
        mask = kind == OBJECT
        links = self.hand.link_names
        bT, bh, bl = self._boxes(links)
        rows = convex.pair_contacts(bT, bh, V, vo, N, no, E, eo, sc, sr, mask, float(margin))
        best: dict[tuple[int, int], np.ndarray] = {}
        for r in rows:
            key = (int(bl[int(r[0])]), int(self.targets.owner[int(r[1])]))
            if key not in best or r[2] < best[key][2]:
                best[key] = r
        mu = float(self.obj.friction)
        out = []
        for (li, _piece), r in sorted(best.items()):
            n = r[6:9] / np.linalg.norm(r[6:9])
            out.append(Contact(point=r[3:6].copy(), normal=n, link=links[li], mu=mu, distance=float(r[2])))
        return out

    # -- dynamics --------------------------------------------------------------------------
    def dynamics_begin(self, q_target: np.ndarray, torque_limits: np.ndarray, timestep: float) -> None:
        self._check_open()
        q_target, torque_limits, timestep = check_dynamics(self, q_target, torque_limits, timestep)
        if self.object_skel is None:
            raise BackendError(f"{self.name}: dynamics_begin needs an object: call load_object first")
        self.world.setTimeStep(timestep)
        self.world.setGravity(np.zeros(3))
        self.world.setTime(0.0)
        # the object free at its current pose, at rest
        self.object_skel.setMobile(True)
        self.object_skel.getRootJoint().setTransform(_isometry(self.X_WO))
        self.object_skel.setVelocities(np.zeros(6))
        self.object_skel.clearExternalForces()
        # the hand at its kinematic joints, every joint a force-limited velocity servo
        skel = self.hand_skel
        self.hand_root.setTransformFromParentBodyNode(_isometry(self.X_WH))
        skel.setPositions(self._positions(self.q))
        skel.setVelocities(np.zeros(skel.getNumDofs()))
        lim = np.abs(np.broadcast_to(np.asarray(torque_limits, dtype=np.float64), (self.hand.n_joints,)))
        self._target = np.asarray(q_target, dtype=np.float64).copy()
        for i in range(skel.getNumJoints()):
            j = skel.getJoint(i)
            if j.getNumDofs():
                j.setActuatorType(dart.dynamics.ActuatorType.SERVO)
        skel.setForceUpperLimits(self._positions(lim))
        skel.setForceLowerLimits(self._positions(-lim))
        # DART's servo (and limit enforcement) clamps the command to the velocity limits
        skel.setVelocityUpperLimits(self._positions(self._vmax))
        skel.setVelocityLowerLimits(self._positions(-self._vmax))
        skel.resetCommands()
        self._gain = float(self.opt["servo_gain"])
        self._force = np.zeros(3)
        self._blown_up = False
        self._in_dynamics = True

    def dynamics_step(self, steps: int, force_W: np.ndarray, gravity: bool) -> None:
        self._check_open()
        if not self._in_dynamics:
            raise BackendError(f"{self.name}: dynamics_step outside dynamics_begin/dynamics_end")
        self.world.setGravity(np.array([0.0, 0.0, -G]) if gravity else np.zeros(3))
        f = np.asarray(force_W, dtype=np.float64).reshape(3)
        body, skel, world = self.object_body, self.hand_skel, self.world
        com = np.asarray(self.obj.com, dtype=np.float64)
        push = bool(np.any(f != 0.0))
        gain, vmax, target = self._gain, self._vmax, self._target
        ident = self._identity_dofs
        dofs = self._dofs
        lo, hi = -vmax, vmax
        getq, setc, step, where = skel.getPositions, skel.setCommands, world.step, body.getCOM
        far = MAX_DISTANCE
        for _ in range(int(steps)):
            if self._blown_up:
                return
            q = getq()
            if not ident:
                q = q[dofs]
            cmd = np.minimum(np.maximum(gain * (target - q), lo), hi)
            setc(cmd if ident else self._positions(cmd))
            if push:  # world frame force at the centre of mass (the offset is in the body frame)
                body.setExtForce(f, com, False, True)
            step()  # clears the commands and the external force after the step
            # a blown-up step: stop before ODE meets the object (ODE aborts the process on
            # bounds beyond ~1e9 m or non-finite ones); the poses read non-finite from here on
            x, y, z = where()
            if not (-far < x < far and -far < y < far and -far < z < far):
                self._blown_up = True

    def object_pose(self) -> np.ndarray:
        self._check_open()
        if self.object_body is None:
            return self.X_WO.copy()
        if self._in_dynamics and self._blown_up:
            return np.full((4, 4), np.nan)
        return self.object_body.getWorldTransform().matrix()

    def object_com_pose(self, com_O: np.ndarray):
        """In a hold test, DART's centre of mass of the object body and the orientation of its
        free joint (a rotation vector, turned into a quaternion here): two cheap reads instead
        of the body's 4x4 world transform."""
        body = self.object_body
        if self._in_dynamics and self._blown_up:
            return None
        if not self._in_dynamics or body is None or tuple(map(float, com_O)) != self._com_key:
            return super().object_com_pose(com_O)
        x, y, z = (float(v) for v in body.getCOM())
        rx, ry, rz = (float(v) for v in self.object_skel.getPositions()[:3])
        if not all(map(math.isfinite, (x, y, z, rx, ry, rz))):
            return None
        angle = math.sqrt(rx * rx + ry * ry + rz * rz)
        s = 0.5 if angle < 1e-12 else math.sin(0.5 * angle) / angle
        return (x, y, z), (math.cos(0.5 * angle), s * rx, s * ry, s * rz)

    def dynamics_end(self) -> None:
        if self._closed:
            return
        self._in_dynamics = False
        skel = self.hand_skel
        for i in range(skel.getNumJoints()):
            j = skel.getJoint(i)
            if j.getNumDofs():
                j.setActuatorType(dart.dynamics.ActuatorType.FORCE)
        skel.resetCommands()
        skel.clearExternalForces()
        eff = np.array([self.hand.joint(n).effort for n in self.hand.joint_names])
        skel.setForceUpperLimits(self._positions(eff))
        skel.setForceLowerLimits(self._positions(-eff))
        self.world.setGravity(np.zeros(3))
        if self.object_skel is not None:
            self.object_skel.clearExternalForces()
            self.object_skel.setMobile(False)
        self.set_object_pose(self.X_WO)
        self.set_hand(self.X_WH, self.q)

    def hand_joints(self) -> np.ndarray:
        self._check_open()
        q = np.asarray(self.hand_skel.getPositions(), dtype=np.float64)
        return q.copy() if self._identity_dofs else q[self._dofs].copy()
