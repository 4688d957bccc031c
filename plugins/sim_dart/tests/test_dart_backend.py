"""The backend contract on DART, plus what is particular to this backend."""

from __future__ import annotations

import subprocess
import sys
from importlib import resources

import numpy as np
import pytest

from gkb.catalog import ObjectSpec, build_object
from gkb.errors import BackendError, ConfigError
from gkb.testing import BackendContract, side_pose
from gkb.transforms import axis_angle, make_pose


class TestDartContract(BackendContract):
    backend = "dart"


# -- DART-specific ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hand():
    from gkb.hands import get_hand

    return get_hand("barrett")


@pytest.fixture(scope="module")
def mug(hand):
    return build_object(ObjectSpec(name="mug", shape="mug"), hand)


def _sim(hand, options=None):
    from gkb.plugins import create_simulator

    return create_simulator("dart", hand, options)


def test_plugin_module_imports_without_dartpy():
    code = ("import sys; sys.modules['dartpy'] = None\n"
            "import gkb_sim_dart.plugin as p\n"
            "(spec,) = p.gkb_backends(); assert spec.name == 'dart'\n"
            "assert p.gkb_config_search_paths() == ['pkg://gkb_sim_dart.conf']\n"
            "try:\n    spec.load()\nexcept ImportError:\n    pass\nelse:\n    raise SystemExit('loaded without dartpy')\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_config_lists_every_option():
    import yaml

    from gkb_sim_dart.backend import DEFAULTS

    text = resources.files("gkb_sim_dart.conf").joinpath("sim/dart.yaml").read_text()
    conf = yaml.safe_load(text)
    assert conf.pop("name") == "dart"
    assert conf == DEFAULTS


def test_unknown_option_is_an_error(hand):
    with pytest.raises(ConfigError, match=r"sim: unknown dart option\(s\) \['colision_detector'\]"):
        _sim(hand, {"colision_detector": "ode"})
    with pytest.raises(ConfigError, match="sim.kinematic_pieces must be full or simplified"):
        _sim(hand, {"kinematic_pieces": "some"})
    with pytest.raises(ConfigError, match="sim.collision_detector must be ode, fcl or bullet, got 'nope'"):
        _sim(hand, {"collision_detector": "nope"})
    with pytest.raises(ConfigError, match="sim.contact_solver must be dantzig or matrix_free"):
        _sim(hand, {"contact_solver": "pgs"})


def test_link_poses_match_forward_kinematics(hand):
    rng = np.random.default_rng(3)
    lo, hi = hand.lower(), hand.upper()
    with _sim(hand) as sim:
        for _ in range(5):
            X_WH = make_pose(axis_angle(rng.normal(size=3), rng.uniform(0, np.pi)), rng.normal(size=3) * 0.2)
            q = rng.uniform(lo, hi)
            sim.set_hand(X_WH, q)
            poses = sim.link_poses()
            for link, X_HL in hand.fk(q).items():
                # the generated URDF writes 9 significant digits (rpy 3.14159265): ~4e-9 rad
                np.testing.assert_allclose(poses[link], X_WH @ X_HL, rtol=0, atol=1e-7, err_msg=link)
            np.testing.assert_allclose(sim.hand_joints(), q, atol=1e-12)


def test_object_mass_and_centre_of_mass(hand, mug):
    with _sim(hand) as sim:
        X_WO = make_pose(axis_angle((0, 0, 1), 0.7), (0.1, -0.2, 0.3))
        sim.load_object(mug, X_WO)
        body = sim.object_body
        assert body.getMass() == pytest.approx(mug.weight, rel=1e-9)
        np.testing.assert_allclose(body.getCOM(), X_WO[:3, :3] @ mug.com + X_WO[:3, 3], atol=1e-9)
        np.testing.assert_allclose(sim.object_pose(), X_WO, atol=1e-12)
        assert body.getNumShapeNodes() == len(mug.pieces)
        for k in range(body.getNumShapeNodes()):
            assert body.getShapeNode(k).getDynamicsAspect().getFrictionCoeff() == pytest.approx(mug.friction)


def test_distances_agree_with_dart_fcl(hand, mug):
    """The compiled distances against dartpy's own (FCL, one pair per collision group)."""
    import dartpy as dart

    from gkb_sim_dart.backend import DartSimulator

    with DartSimulator(hand, {"kinematic_pieces": "simplified"}) as sim:
        sim.load_object(mug)
        fcl = dart.collision.FCLCollisionDetector()
        fcl.setPrimitiveShapeType(dart.collision.FCLCollisionDetector.PRIMITIVE)
        body = sim.object_body
        pieces = [body.getShapeNode(k) for k in range(body.getNumShapeNodes())]
        rng = np.random.default_rng(5)
        checked = 0
        option = dart.collision.DistanceOption(True, 0.0)
        for _ in range(6):
            X_WH = make_pose(axis_angle(rng.normal(size=3), rng.uniform(0, np.pi)),
                             mug.obb.center + rng.normal(size=3) * 0.06)
            sim.set_hand(X_WH, rng.uniform(hand.lower(), hand.upper()))
            ours = sim.link_distances(hand.link_names, distmax=1.0, obstacles=False)
            for link, d in zip(hand.link_names, ours):
                b = sim._bodies[link]
                link_shape = next(b.getShapeNode(k) for k in range(b.getNumShapeNodes())
                                  if b.getShapeNode(k).hasCollisionAspect())
                ref = np.inf
                for sn in pieces:
                    g = fcl.createCollisionGroup()
                    g.addShapeFrame(link_shape)
                    g.addShapeFrame(sn)
                    ref = min(ref, g.distance(option, dart.collision.DistanceResult()))
                if ref > 1e-4:  # FCL clamps penetration at 0: compare where they are apart
                    assert d == pytest.approx(ref, abs=2e-6), link
                    checked += 1
                else:
                    assert d < 1e-4, link
        assert checked >= 20


def test_mug_pieces_load_and_a_grasp_closes(hand, mug):
    assert len(mug.pieces) > 5
    X_WH = make_pose(np.column_stack([(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]), (0.0, -0.061, 0.05))
    with _sim(hand) as sim:
        sim.load_object(mug)
        out = sim.execute(X_WH, 0.0, np.full(3, 15.0))
        assert not out.failed, out.reason
        fingers = {c.link.split("_")[0] for c in out.contacts}
        assert fingers == {"f1", "f2", "f3"}, out.links_in_contact()
        for c in out.contacts:
            assert 0.0 <= c.distance < 5e-4
            assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-9)
        sim.set_hand(out.X_WH, out.joints)
        assert sim.link_distances(hand.link_names, 0.01).min() > -1e-6
        res = sim.hold(out, np.full(3, 15.0))
        assert res.held, res
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-9)


def test_hold_leaves_the_kinematic_state(hand):
    from gkb.testing import BOX

    box = build_object(BOX, hand)
    with _sim(hand) as sim:
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        before = sim.link_distances(hand.link_names, 0.05)
        sim.hold(out, np.full(3, 10.0))
        np.testing.assert_allclose(sim.hand_joints(), out.joints, atol=1e-12)
        np.testing.assert_allclose(sim.link_distances(hand.link_names, 0.05), before, atol=1e-12)
        again = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        np.testing.assert_allclose(again.joints, out.joints, atol=1e-12)


def test_obstacles_in_the_dynamics(hand):
    """The object never touches an obstacle in the dynamics (a box or convex pieces, added
    before or after the object), the hand's links do; clear_obstacles removes the skeletons."""
    import trimesh

    from gkb.sim import Obstacle
    from gkb.testing import BOX
    from gkb_sim_dart.backend import OBJECT

    box = build_object(BOX, hand)
    disc = [trimesh.creation.cylinder(radius=0.15, height=0.02, sections=12)]  # not a box: a mesh
    with _sim(hand) as sim:
        n0 = sim.world.getNumSkeletons()
        sim.add_obstacle(Obstacle("disc", make_pose(p=(0.0, 0.0, -0.06)), pieces=disc))  # before the object
        sim.load_object(box)
        sim.add_obstacle(Obstacle("cube", make_pose(p=(-0.06, 0.0, 0.0)), extents=(0.04, 0.04, 0.04)))
        disc_skel, cube_skel = sim._obstacle_skels
        # the box rests on the disc and the open fingertips reach into the cube
        sim.set_hand(side_pose(0.025, 0.02), sim.hand.open_configuration(0.0))
        sim.dynamics_begin(sim.q, np.zeros(hand.n_joints), 0.004)
        sim.dynamics_step(5, np.zeros(3), gravity=True)
        assert sim.object_pose()[2, 3] < -1e-3, "the box falls through the disc"
        touching = {b.getSkeleton().getName() for b in sim.world.getLastCollisionResult().getCollidingBodyNodes()}
        assert "object" not in touching and disc_skel.getName() not in touching
        assert cube_skel.getName() in touching, "the hand meets the obstacles"
        sim.dynamics_end()
        sim.clear_obstacles()
        assert sim.world.getNumSkeletons() == n0 + 1 and sim._obstacle_skels == []
        assert sim.targets.kind == [OBJECT] * len(box.pieces)


def test_close_is_idempotent_and_final(hand):
    sim = _sim(hand)
    sim.close()
    sim.close()
    with pytest.raises(BackendError):
        sim.set_hand(np.eye(4), hand.open_configuration(0.0))


def test_a_cylinder_piece_is_a_cylinder_in_the_dynamics_that_holds_as_its_hull(hand):
    from gkb.hold import HoldConfig
    from gkb.testing import assert_holds_alike, box_grasp_holds

    can = build_object(ObjectSpec(name="can", shape="cylinder", radius=0.03, height=0.15, material="metal",
                                  weight=0.15), hand)
    for prim, kind in ((True, "CylinderShape"), (False, "MeshShape")):
        with _sim(hand, {"primitive_cylinders": prim}) as sim:
            sim.load_object(can)
            body = sim.object_body
            assert [body.getShapeNode(k).getShape().getType() for k in range(body.getNumShapeNodes())] == [kind]
            if prim:  # the piece's volume
                assert body.getShapeNode(0).getShape().getVolume() == pytest.approx(can.pieces[0].volume, rel=1e-9)
    as_cyl = box_grasp_holds("dart", hand, can, {"primitive_cylinders": True})
    as_hull = box_grasp_holds("dart", hand, can, {"primitive_cylinders": False})
    # the same verdicts; the displacements differ more than MuJoCo's box and mesh do: the hull
    # is an 8-sided prism, 2.3 mm inside the cylinder at its corners, and ODE's cylinder
    # contacts let one firm grasp turn the can 5 deg (and stay so)
    assert_holds_alike(as_cyl, as_hull, 0.6 * HoldConfig().max_displacement)
    with pytest.raises(ConfigError, match="sim.primitive_cylinders must be true or false"):
        _sim(hand, {"primitive_cylinders": "yes"})


def test_a_cylinder_piece_on_its_side_gets_its_pose(hand, tmp_path):
    """A user's can mesh lying along a slanted axis, off the origin: DART's cylinder has the
    piece's axis, centre, radius and length (DART's cylinders lie along their z)."""
    from gkb.testing import slanted_can

    obj, X_OC = slanted_can(hand, tmp_path)
    with _sim(hand) as sim:
        sim.load_object(obj)
        node = sim.object_body.getShapeNode(0)
        shape = node.getShape()
        assert shape.getType() == "CylinderShape"
        T = node.getRelativeTransform().matrix()
        assert abs(T[:3, 2] @ X_OC[:3, 2]) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(T[:3, 3], X_OC[:3, 3], atol=1e-6)
        assert shape.getHeight() == pytest.approx(0.12, abs=1e-6)
        assert 0.03 * np.cos(np.pi / 48) < shape.getRadius() < 0.03


@pytest.mark.parametrize("depth", [0.0, 1e-6, 2e-4])
def test_a_face_pressed_on_a_vertex_touches_at_the_vertex(depth):
    """A box face (a palm) resting on, or pressed into, the tip of a piece (an octahedron's
    vertex): the contact lies at the tip, not at a corner of the face (which lies beside the
    piece altogether: it gave a capsule's palm grasps an epsilon of 0)."""
    from gkb_sim_dart import convex

    tip = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, -0.02], [0.02, 0.0, 0.0], [-0.02, 0.0, 0.0],
                    [0.0, 0.02, 0.0], [0.0, -0.02, 0.0]])
    targets = convex.Targets()
    targets.add(tip, np.eye(4), 0, 0)
    V, vo, N, no, E, eo, sc, sr, _kind = targets.packed()
    h = np.array([0.045, 0.06, 0.01])  # a palm 90 x 120 mm, its face at z = 0.02 - depth
    X = make_pose(p=(0.01, -0.005, 0.02 + h[2] - depth))
    rows = convex.pair_contacts(X[None], h[None], V, vo, N, no, E, eo, sc, sr, np.ones(1, dtype=np.bool_), 1e-3)
    assert len(rows) == 1
    d, point, normal = rows[0, 2], rows[0, 3:6], rows[0, 6:9]
    assert d == pytest.approx(-depth, abs=1e-9)
    assert np.allclose(point, [0.0, 0.0, 0.02], atol=1e-6), point  # on the piece: its tip
    assert np.allclose(normal, [0.0, 0.0, -1.0], atol=1e-9)


def test_a_simulator_dropped_without_close_removes_its_temporary_files(hand):
    import gc
    import os

    from gkb.plugins import create_simulator

    sim = create_simulator("dart", hand)
    tmp = sim._tmp
    assert os.path.isdir(tmp)
    del sim
    gc.collect()
    assert not os.path.exists(tmp)
