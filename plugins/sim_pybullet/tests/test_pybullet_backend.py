"""The backend contract on pybullet, plus what is particular to pybullet.

The pybullet-specific cases check what the contract cannot see from outside: the mesh frame
against pybullet's inertial frame with an off-centre centre of mass, the margin correction
against Bullet with zero margins, an object of more than 16 convex pieces (the CoACD mug),
the two worlds staying apart (the hold test leaves the kinematic one untouched and starts
from the same state every time), bad input, and the plugin importing without pybullet.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gkb.catalog import ObjectSpec, build_object
from gkb.errors import BackendError, ConfigError
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import create_simulator
from gkb.sim import Obstacle
from gkb.testing import BOX, BackendContract, side_pose
from gkb.transforms import look_at, make_pose, quat_wxyz, rot_x, rot_z, wxyz_to_xyzw

p = pytest.importorskip("pybullet")


class TestPybulletContract(BackendContract):
    backend = "pybullet"


# -- fixtures ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hand():
    return get_hand("barrett")


@pytest.fixture(scope="module")
def mug(hand):
    return build_object(ObjectSpec(name="mug", shape="mug"), hand)


@pytest.fixture(scope="module")
def box(hand):
    return build_object(BOX, hand)


@pytest.fixture(scope="module")
def offbox(hand):
    # a flat box whose centre of mass is off its centre: off-diagonal inertia, so the principal
    # axes (pybullet's inertial frame) are turned away from the mesh frame
    spec = ObjectSpec(name="offbox", shape="box", extents=[0.08, 0.05, 0.03], com=[0.02, -0.012, 0.006],
                      weight=0.3, material="wood")
    return build_object(spec, hand)


#: the rim of the mug pinched from above: F3 inside the cup, F1 and F2 outside its wall
MUG_RIM = make_pose(np.column_stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), (0.0385, 0.0, 0.14))


def _plane_distance(pieces, point) -> float:
    """Distance from ``point`` to the surface of the union of convex pieces (for a point near it)."""
    best = np.inf
    for pc in pieces:
        n = np.asarray(pc.face_normals)
        v = np.asarray(pc.triangles)[:, 0, :]
        best = min(best, abs(float(np.max(np.einsum("fk,fk->f", point - v, n)))))
    return best


# -- frames --------------------------------------------------------------------------------
def test_mesh_frame_not_inertial_frame(hand, offbox):
    X_WO = make_pose(rot_z(0.7) @ rot_x(0.4), (0.1, -0.05, 0.2))
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(offbox, X_WO)
        np.testing.assert_allclose(sim.object_pose(), X_WO, atol=1e-9)
        w = sim._kin
        dyn = p.getDynamicsInfo(w.obj_id, -1, physicsClientId=w.cid)
        np.testing.assert_allclose(dyn[3], offbox.com, atol=1e-9)  # the inertial frame at the com
        assert abs(abs(dyn[4][3]) - 1.0) > 1e-3, "the test wants principal axes turned off the mesh frame"
        # the palm facing the box's bottom face (z = -0.015 in O) from 30 mm: the mesh frame is where
        # the geometry is
        sim.set_hand(X_WO @ make_pose(p=(0.0, 0.0, -0.015 - 0.03)), hand.open_configuration(0.0))
        assert sim.link_distances(["palm"], distmax=0.1)[0] == pytest.approx(0.03, abs=1e-6)

        # free flight in the dynamic world: mass and com are the object's, the mesh frame follows
        sim.set_hand(make_pose(p=(0.0, 0.0, -1.0)), hand.open_configuration(0.0))
        sim.dynamics_begin(hand.open_configuration(0.0), np.ones(hand.n_joints), 0.004)
        assert sim.object_pose() == pytest.approx(X_WO, abs=1e-9)
        wd = sim._dyn
        assert p.getDynamicsInfo(wd.obj_id, -1, physicsClientId=wd.cid)[0] == pytest.approx(offbox.weight)
        force = np.array([0.3, -0.2, 0.1])  # N, at the centre of mass: no turning
        n, dt = 50, 0.004
        sim.dynamics_step(n, force, gravity=False)
        X = sim.object_pose()
        sim.dynamics_end()
    # semi-implicit Euler: x_n = a dt^2 n (n + 1) / 2
    expected = force / offbox.weight * dt * dt * n * (n + 1) / 2
    np.testing.assert_allclose(X[:3, :3], X_WO[:3, :3], atol=1e-7)
    np.testing.assert_allclose(X[:3, 3] - X_WO[:3, 3], expected, rtol=1e-4, atol=1e-8)


# -- distances -----------------------------------------------------------------------------
def test_margin_correction_matches_zero_margin_bullet(hand, mug):
    """Corrected distances against Bullet's own on exact shapes (boxes and hulls with margin 0)."""
    rng = np.random.default_rng(3)
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(mug)
        cid = sim.client
        exact = []
        for pc in mug.pieces:
            shape = p.createCollisionShape(p.GEOM_MESH, vertices=np.asarray(pc.vertices).tolist(), physicsClientId=cid)
            b = p.createMultiBody(0.0, shape, physicsClientId=cid)
            p.changeDynamics(b, -1, collisionMargin=0.0, physicsClientId=cid)
            exact.append(b)
        boxes = {}
        for name in hand.link_names:
            g = hand.links[name].boxes[0]
            half = (np.asarray(g.size) / 2).tolist()
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            b = p.createMultiBody(0.0, shape, basePosition=[9.0, 9.0, 9.0], physicsClientId=cid)
            p.changeDynamics(b, -1, collisionMargin=0.0, physicsClientId=cid)
            boxes[name] = (b, g)
        lo, hi = mug.mesh.bounds
        c, e = (lo + hi) / 2, (hi - lo) / 2
        errors = []
        for _ in range(60):
            z = rng.normal(size=3)
            z /= np.linalg.norm(z)
            X = make_pose(look_at(z, rng.normal(size=3)), c - z * (np.abs(e) @ np.abs(z) + rng.uniform(-0.01, 0.04)))
            q = hand.open_configuration(rng.uniform(0.0, np.pi / 2))
            for f in hand.fingers:
                q[hand.joint_index(f.proximal_joint)] = rng.uniform(0.0, 1.5)
                q[hand.joint_index(f.distal_joint)] = rng.uniform(0.0, 0.8)
            sim.set_hand(X, q)
            d = sim.link_distances(hand.link_names, 0.02, obstacles=False)
            poses = hand.fk(q)
            for k, name in enumerate(hand.link_names):
                b, g = boxes[name]
                XG = X @ poses[name] @ g.X_LG
                p.resetBasePositionAndOrientation(b, XG[:3, 3].tolist(), wxyz_to_xyzw(quat_wxyz(XG[:3, :3])).tolist(),
                                                  physicsClientId=cid)
                pts = [pt[8] for o in exact for pt in p.getClosestPoints(b, o, 0.02, physicsClientId=cid)]
                p.resetBasePositionAndOrientation(b, [9.0, 9.0, 9.0], [0.0, 0.0, 0.0, 1.0], physicsClientId=cid)
                truth = min(pts, default=0.02)
                if 0.0 < truth < 0.019:
                    errors.append((d[k] - truth, truth))
    errors = np.asarray(errors)
    assert len(errors) > 50
    assert np.median(np.abs(errors[:, 0])) < 1e-6
    assert errors[:, 0].max() < 5e-5, "a corrected distance must not exceed the true one"
    assert errors[:, 0].min() > -2e-4  # edges and corners farther than the exact band: a lower bound
    near = errors[errors[:, 1] < 2e-4, 0]  # where a finger stops: exact
    assert np.all(np.abs(near) < 5e-6), near  # GJK's own precision


def test_obstacle_of_convex_pieces(hand, box):
    cube = build_object(ObjectSpec(name="cube", shape="box", extents=[0.1, 0.1, 0.04]), hand).pieces
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(box)
        free = make_pose(p=(0.3, 0.0, 0.0))
        q = hand.open_configuration(0.0)
        assert not sim.hand_in_collision(free, q)
        sim.add_obstacle(Obstacle("slab", make_pose(p=(0.3, 0.0, -0.03)), pieces=cube))
        assert sim.hand_in_collision(free, q)
        assert not sim.hand_in_collision(free, q, obstacles=False)
        # 10 mm under the slab's bottom face, palm up: the pieces' padding is taken off too
        sim.set_hand(make_pose(p=(0.3, 0.0, -0.05 - 0.01)), q)
        assert sim.link_distances(["palm"], 0.05)[0] == pytest.approx(0.01, abs=1e-6)


# -- the mug: 29 convex pieces -------------------------------------------------------------
def test_mug_pieces_load_and_a_grasp_closes(hand, mug):
    assert len(mug.pieces) > 16  # more than createCollisionShapeArray would keep
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(mug)
        # every piece is in the compound: Bullet reports one closest point per piece
        w = sim._kin
        sim.set_hand(make_pose(p=(0.0, 0.0, -0.2)), hand.open_configuration(0.0))
        pts = p.getClosestPoints(w.hand_id, w.obj_id, 1.0, linkIndexA=-1, physicsClientId=w.cid)
        assert len(pts) == len(mug.pieces)

        out = sim.execute(MUG_RIM, 0.0, np.full(3, 10.0))
        assert not out.failed, out.reason
        assert {c.link.split("_")[0] for c in out.contacts} == {"f1", "f2", "f3"}
        assert out.epsilon > 0.0
        for c in out.contacts:
            assert _plane_distance(mug.pieces, c.point) < 1e-4, "contact points lie on the object's surface"
            assert np.linalg.norm(c.normal) == pytest.approx(1.0)
        res = sim.hold(out, np.full(3, 10.0))
        assert res.held, res
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-9)


# -- the two worlds ------------------------------------------------------------------------
def test_hold_is_reproducible_and_leaves_the_queries_alone(hand, box):
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        before = sim.link_distances(hand.link_names, 0.05)
        a = sim.hold(out, np.full(3, 15.0))
        b = sim.hold(out, np.full(3, 15.0))
        assert a.held and b.held
        assert a.displacement == b.displacement and a.rotation == b.rotation  # bit for bit
        assert a.phases == b.phases
        sim.set_hand(out.X_WH, out.joints)
        np.testing.assert_array_equal(sim.link_distances(hand.link_names, 0.05), before)
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)
        np.testing.assert_allclose(sim.hand_joints(), out.joints)
        # the dynamic world is back at rest where it started
        wd = sim._dyn
        np.testing.assert_allclose(wd.object_pose(), sim.X_WO, atol=1e-9)
        lin, ang = p.getBaseVelocity(wd.obj_id, physicsClientId=wd.cid)
        assert np.allclose(lin, 0.0) and np.allclose(ang, 0.0)


def test_reloading_the_object_follows_into_the_hold(hand, box, offbox):
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(offbox)
        sim.hold(sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0)), np.full(3, 10.0))
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        with create_simulator("pybullet", hand) as fresh:
            fresh.load_object(box)
            ref = fresh.hold(fresh.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0)), np.full(3, 15.0))
        res = sim.hold(out, np.full(3, 15.0))
        assert res.displacement == ref.displacement and res.held == ref.held


def test_obstacles_in_the_dynamic_world(hand, box):
    """The object never touches an obstacle in the dynamic world (a box or convex pieces, added
    before or after the object), the hand's links do; clear_obstacles empties both worlds."""
    import trimesh

    disc = [trimesh.creation.cylinder(radius=0.15, height=0.02, sections=12)]
    with create_simulator("pybullet", hand) as sim:
        sim.add_obstacle(Obstacle("disc", make_pose(p=(0.0, 0.0, -0.06)), pieces=disc))  # before the object
        sim.load_object(box)
        sim.add_obstacle(Obstacle("cube", make_pose(p=(-0.06, 0.0, 0.0)), extents=(0.04, 0.04, 0.04)))
        kin, dyn = sim._kin, sim._dyn
        (disc_id, _), (cube_id, _) = dyn.obstacles
        # the box rests on the disc and the open fingertips reach into the cube
        sim.set_hand(side_pose(0.025, 0.02), hand.open_configuration(0.0))
        sim.dynamics_begin(sim.q, np.zeros(hand.n_joints), 0.004)
        sim.dynamics_step(5, np.zeros(3), gravity=True)
        assert sim.object_pose()[2, 3] < -1e-3, "the box falls through the disc"
        contacts = p.getContactPoints(physicsClientId=dyn.cid)
        pairs = {frozenset((c[1], c[2])) for c in contacts}
        assert frozenset((dyn.obj_id, disc_id)) not in pairs and frozenset((dyn.obj_id, cube_id)) not in pairs
        assert frozenset((dyn.hand_id, cube_id)) in pairs, "the hand meets the obstacles"
        sim.dynamics_end()
        n = [p.getNumBodies(physicsClientId=w.cid) for w in (kin, dyn)]
        sim.clear_obstacles()
        assert [p.getNumBodies(physicsClientId=w.cid) for w in (kin, dyn)] == [k - 2 for k in n]
        assert kin.obstacles == [] and dyn.obstacles == []


def test_many_instances_free_their_clients(hand, box):
    ids = []
    for _ in range(10):
        sim = create_simulator("pybullet", hand)
        sim.load_object(box)
        sim.hold(sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0)), np.full(3, 10.0),
                 HoldConfig(gravity_steps=5, disturbance_steps=0, directions=[]))
        ids += [w.cid for w in (sim._kin, sim._dyn)]
        sim.close()
        sim.close()
    assert not any(p.isConnected(physicsClientId=c) for c in ids)
    with pytest.raises(BackendError):
        sim.link_distances(["palm"], 0.01)


# -- bad input -----------------------------------------------------------------------------
def test_a_flat_piece_is_refused_before_the_engine(hand, box):
    """A piece with no volume (pybullet would refuse it too) is a one-line ConfigError of the
    core's load check, and the simulator stays usable."""
    import copy

    import trimesh

    flat = copy.copy(box)
    flat.pieces = [trimesh.Trimesh(vertices=[[0, 0, 0], [1e-2, 0, 0], [0, 1e-2, 0], [1e-2, 1e-2, 0]],
                                   faces=[[0, 1, 2], [1, 3, 2], [0, 2, 1], [1, 2, 3]], process=False)]
    with create_simulator("pybullet", hand) as sim:
        with pytest.raises(ConfigError) as err:
            sim.load_object(flat)
        assert "\n" not in str(err.value) and "flat" in str(err.value)
        sim.load_object(box)  # still usable


def test_a_failed_start_frees_its_clients(hand):
    import copy

    other = copy.copy(hand)
    other.name = "no_such_hand"
    first = p.connect(p.DIRECT)
    p.disconnect(physicsClientId=first)
    with pytest.raises(BackendError, match="no_such_hand"):
        create_simulator("pybullet", other)
    again = p.connect(p.DIRECT)  # pybullet hands out the lowest free client id
    p.disconnect(physicsClientId=again)
    assert again == first


def test_options_are_checked(hand):
    with pytest.raises(ConfigError, match="unknown"):
        create_simulator("pybullet", hand, {"solver_iterationz": 3})
    with pytest.raises(ConfigError, match="solver_iterations"):
        create_simulator("pybullet", hand, {"solver_iterations": 0})
    create_simulator("pybullet", hand, {"name": "pybullet", "solver_iterations": 30}).close()


def test_config_file_lists_every_option_with_its_default():
    from importlib.resources import files

    import yaml

    from gkb_sim_pybullet.backend import DEFAULTS

    conf = yaml.safe_load((files("gkb_sim_pybullet.conf") / "sim" / "pybullet.yaml").read_text())
    assert conf.pop("name") == "pybullet"
    assert conf == DEFAULTS


def test_plugin_imports_without_pybullet():
    code = textwrap.dedent(
        """
        import sys

        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("pybullet", "pybullet_data", "pybullet_utils"):
                    raise ImportError("No module named " + name)

        sys.meta_path.insert(0, Block())
        import gkb_sim_pybullet.plugin as plugin
        from gkb.errors import BackendError
        from gkb.plugins import get_backend

        assert plugin.gkb_config_search_paths() == ["pkg://gkb_sim_pybullet.conf"]
        assert [s.name for s in plugin.gkb_backends()] == ["pybullet"]
        try:
            get_backend("pybullet")
        except BackendError as exc:
            assert "pip install pybullet" in str(exc), exc
            print("unavailable")
        """
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "unavailable" in run.stdout


def test_a_box_piece_is_a_box_shape_in_the_hold_test_and_holds_as_its_hull(hand, box):
    from gkb.testing import assert_holds_alike, box_grasp_holds

    for prim, kind in ((True, p.GEOM_BOX), (False, p.GEOM_MESH)):
        with create_simulator("pybullet", hand, {"primitive_boxes": prim}) as s:
            s.load_object(box)
            dyn, kin = s._dyn, s._world()
            assert {sh[2] for sh in p.getCollisionShapeData(dyn.obj_id, -1, physicsClientId=dyn.cid)} == {kind}
            # the distance queries keep the hull (their margin correction is for hulls)
            assert {sh[2] for sh in p.getCollisionShapeData(kin.obj_id, -1, physicsClientId=kin.cid)} == {p.GEOM_MESH}
    as_box = box_grasp_holds("pybullet", hand, box, {"primitive_boxes": True})
    as_hull = box_grasp_holds("pybullet", hand, box, {"primitive_boxes": False})
    assert_holds_alike(as_box, as_hull, 0.25 * HoldConfig().max_displacement)


def test_a_flat_faced_hull_is_held_firmly(hand):
    """A box with chamfered corners is a 24-vertex hull, not a box shape: its pads lie flat on
    its faces, and only with polyhedral features does Bullet give them whole contact patches
    (without them one of these six firm grasps slipped out, another moved 7.5 mm)."""
    import trimesh

    from gkb.objects import make_object
    from gkb.testing import box_grasp_holds

    a, c = np.array([0.025, 0.025, 0.05]), 0.004
    pts = [s * a - (s * c) * np.eye(3)[k] for s in (np.array([x, y, z]) for x in (-1, 1) for y in (-1, 1)
                                                    for z in (-1, 1)) for k in range(3)]
    mesh = trimesh.convex.convex_hull(np.array(pts))
    obj = make_object(mesh, name="chamfered", weight=0.2, material="wood", max_volume=hand.max_graspable_volume)
    obj.pieces = [mesh]
    firm = box_grasp_holds("pybullet", hand, obj)[0::2]  # 10 N a finger
    assert all(h for h, _ in firm) and max(d for _, d in firm) < 0.5 * HoldConfig().max_displacement


def test_cone_friction_reaches_the_solver_and_holds_alike(hand, box):
    """Coulomb's circle or two clamped tangent directions: the same grasps hold, by nearly the
    same displacements, and the option does reach Bullet (the trajectories differ)."""
    from gkb.testing import assert_holds_alike, box_grasp_holds

    square = box_grasp_holds("pybullet", hand, box, {"cone_friction": False})
    circle = box_grasp_holds("pybullet", hand, box, {"cone_friction": True})
    assert_holds_alike(square, circle, 0.25 * HoldConfig().max_displacement)
    assert [d for _, d in square] != [d for _, d in circle]
    with pytest.raises(ConfigError, match="cone_friction"):
        create_simulator("pybullet", hand, {"cone_friction": "yes"})


def test_loading_object_after_object_starts_fresh_clients_and_changes_no_result(hand, box, mug, monkeypatch):
    """pybullet keeps a removed object's collision shapes until its client ends; every
    RENEW_EVERY loads both clients are started anew, with the obstacles, and grasps, distances
    and hold tests come out exactly as before."""
    from gkb.testing import cube_behind_box
    from gkb_sim_pybullet import backend

    monkeypatch.setattr(backend, "RENEW_EVERY", 2)
    F = np.full(3, 10.0)
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(box)
        worlds = (sim._kin, sim._dyn)
        ref = sim.execute(side_pose(0.025, 0.02), 0.0, F)
        ref_hold = sim.hold(ref, F)
        assert not ref.failed and ref_hold.held
        d_ref = sim.link_distances(hand.link_names, 0.05)
        sim.add_obstacle(cube_behind_box())
        for obj in (mug, box, mug, box):
            sim.load_object(obj)
        assert sim._kin is not worlds[0] and sim._dyn is not worlds[1] and len(sim.obstacles) == 1
        inside = make_pose(p=cube_behind_box().X_WB[:3, 3])  # the obstacle is still there: a hand in it collides
        sim.set_hand(inside, hand.open_configuration(0.0))
        with_obstacle = sim.link_distances(hand.link_names, 0.05, obstacles=True)
        assert np.any(with_obstacle < sim.link_distances(hand.link_names, 0.05, obstacles=False) - 1e-3)
        sim.clear_obstacles()
        out = sim.execute(side_pose(0.025, 0.02), 0.0, F)
        np.testing.assert_array_equal(out.joints, ref.joints)
        assert out.epsilon == ref.epsilon
        np.testing.assert_equal(sim.hold(out, F).to_dict(), ref_hold.to_dict())
        sim.set_hand(ref.X_WH, ref.joints)
        np.testing.assert_array_equal(sim.link_distances(hand.link_names, 0.05), d_ref)
    with pytest.raises(BackendError, match="closed"):
        sim.load_object(box)


def test_mesh_obstacles_added_again_and_again_start_fresh_clients_too(hand, box, monkeypatch):
    """A mesh obstacle's shapes stay in the clients as an object's do (0.84 MB for the mug's
    29 pieces, added and cleared on one object without end): they count towards RENEW_EVERY,
    and the object is where it was in the fresh clients, with the same grasp."""
    import trimesh

    from gkb.sim import Obstacle
    from gkb_sim_pybullet import backend

    monkeypatch.setattr(backend, "RENEW_EVERY", 2)
    F = np.full(3, 10.0)
    plate = trimesh.creation.box(extents=[0.02, 0.2, 0.2])
    wall = Obstacle("wall", make_pose(p=(-0.2, 0.0, 0.0)), pieces=[plate])
    with create_simulator("pybullet", hand) as sim:
        sim.load_object(box)
        ref = sim.execute(side_pose(0.025, 0.02), 0.0, F)
        first = sim._kin
        for _ in range(3):
            sim.add_obstacle(wall)
            sim.clear_obstacles()
        assert sim._kin is not first and sim.obj is box
        out = sim.execute(side_pose(0.025, 0.02), 0.0, F)
        np.testing.assert_array_equal(out.joints, ref.joints)
        assert out.epsilon == ref.epsilon and sim.hold(out, F).held
