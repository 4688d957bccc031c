"""The backend contract kit: the assertions every simulator backend must pass.

A backend plugin (first- or third-party) runs them on itself with one import::

    from gkb.testing import BackendContract

    class TestMySimContract(BackendContract):
        backend = "mysim"

The cases load the Barrett hand, a box, a cylinder and an obstacle; they check distances
against geometry known by hand, closing, contacts, quality, the hold test's verdicts,
reset, determinism, bad input and teardown. They take a few seconds on a fast engine.
"""

from __future__ import annotations

import numpy as np
import pytest

from gkb.catalog import ObjectSpec, build_object
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.sim import Obstacle, Simulator
from gkb.transforms import make_pose, rot_x

BOX = ObjectSpec(name="box", shape="box", extents=[0.05, 0.05, 0.10], material="wood", weight=0.2)
CYLINDER = ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.12, material="plastic", weight=0.15)


def top_down_pose(top_z: float, clearance: float) -> np.ndarray:
    """The hand above the object, palm facing down (-z of W), the palm ``clearance`` above ``top_z``."""
    return make_pose(rot_x(np.pi), (0.0, 0.0, top_z + clearance))


def side_pose(face_x: float, clearance: float) -> np.ndarray:
    """The hand beside the object, palm facing -x of W, the palm ``clearance`` from the face at
    ``x = face_x``; the fingers close along y of W (the hand's x axis is +z of W).

    The grasps below come from the side, not from above: the open Barrett's distal links (42 deg
    rest bend) reach 37 mm inwards 95-125 mm below the palm, inside the box and the cylinder when
    they stand below it. From the side they are 50-60 mm deep and the fingers close around them;
    at a clearance of 20 mm the knuckles (20 mm tall) touch the face.
    """
    return make_pose(np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), (face_x + clearance, 0.0, 0.0))


class BackendContract:
    """Subclass with ``backend = "<name>"`` (and optionally ``options``) to run the contract."""

    backend: str = ""
    options: dict | None = None

    # -- fixtures --------------------------------------------------------------------------
    @pytest.fixture(scope="class")
    @classmethod
    def hand(cls):
        return get_hand("barrett")

    @pytest.fixture(scope="class")
    @classmethod
    def box(cls, hand):
        return build_object(BOX, hand)

    @pytest.fixture(scope="class")
    @classmethod
    def cylinder(cls, hand):
        return build_object(CYLINDER, hand)

    @pytest.fixture()
    def sim(self, hand, box) -> Simulator:
        from gkb.plugins import create_simulator

        s = create_simulator(self.backend, hand, self.options)
        s.load_object(box)
        yield s
        s.close()

    # -- registration ----------------------------------------------------------------------
    def test_registered_and_available(self):
        from gkb.plugins import backends, get_backend

        assert self.backend in backends(), f"backend '{self.backend}' is not registered through gkb_backends"
        info = get_backend(self.backend)
        assert issubclass(info.cls, Simulator)
        assert info.cls.name == self.backend

    # -- distances -------------------------------------------------------------------------
    def test_palm_distance_matches_geometry(self, sim, hand):
        # palm facing up under the box: the palm surface is 30 mm below the box's bottom face
        X_WH = make_pose(p=(0.0, 0.0, -0.05 - 0.03))
        sim.set_hand(X_WH, hand.open_configuration(0.0))
        d = sim.link_distances(["palm"], distmax=0.1)
        assert d[0] == pytest.approx(0.03, abs=1e-3)

    def test_distance_is_negative_in_penetration(self, sim, hand):
        X_WH = make_pose(p=(0.0, 0.0, -0.05 + 0.004))  # the palm 4 mm into the box
        sim.set_hand(X_WH, hand.open_configuration(0.0))
        d = sim.link_distances(["palm"], distmax=0.01)
        assert d[0] < -0.002
        assert sim.hand_in_collision(X_WH, hand.open_configuration(0.0))
        assert not sim.hand_in_collision(make_pose(p=(0.0, 0.0, -0.3)), hand.open_configuration(0.0))

    def test_obstacle_counts_for_collision(self, sim, hand):
        free = make_pose(p=(0.3, 0.0, 0.0))
        q = hand.open_configuration(0.0)
        assert not sim.hand_in_collision(free, q)
        sim.add_obstacle(Obstacle("block", make_pose(p=(0.3, 0.0, -0.03)), extents=(0.1, 0.1, 0.04)))
        assert sim.hand_in_collision(free, q)
        assert not sim.hand_in_collision(free, q, obstacles=False)

    # -- executing a grasp -----------------------------------------------------------------
    def _grasp_box(self, sim, spread=0.0, forces=(10.0, 10.0, 10.0)):
        X_WH = side_pose(0.025, 0.02)
        return sim.execute(X_WH, spread, np.asarray(forces, float))

    def test_execute_closes_on_the_box(self, sim, hand, box):
        out = self._grasp_box(sim)
        assert not out.failed, out.reason
        lo, hi = hand.lower(), hand.upper()
        assert np.all(out.joints >= lo - 1e-9) and np.all(out.joints <= hi + 1e-9)
        fingers_touching = {c.link.split("_")[0] for c in out.contacts if not c.link.startswith("palm")}
        assert fingers_touching == {"f1", "f2", "f3"}, out.links_in_contact()
        for f in hand.fingers:  # every finger stopped on the box, well before its limit
            assert out.joints[hand.joint_index(f.proximal_joint)] < hand.joint(f.proximal_joint).upper - 0.1
        com_W = box.com
        for c in out.contacts:
            assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-6)
            assert np.dot(c.normal, com_W - c.point) > 0.0, "contact normals must point into the object"
            # the point lies on the box surface (within the contact margin)
            assert np.max(np.abs(c.point) - np.array([0.025, 0.025, 0.05])) < 2e-3
            assert 0.0 < c.mu < 3.0
        assert out.epsilon > 0.0, "a three-finger grasp around a box is force closure"
        sim.set_hand(out.X_WH, out.joints)
        d = sim.link_distances(hand.link_names, distmax=0.01)
        assert d.min() > -1e-3, "closing must not drive a link into the object"

    def test_execute_is_deterministic_and_resets(self, sim):
        a = self._grasp_box(sim, spread=0.3)
        sim.reset()
        b = self._grasp_box(sim, spread=0.3)
        np.testing.assert_allclose(a.joints, b.joints, atol=1e-9)
        assert a.epsilon == pytest.approx(b.epsilon, rel=1e-9, abs=1e-12)

    def test_start_in_penetration_fails(self, sim):
        X_WH = top_down_pose(0.05, -0.01)  # palm 10 mm inside the box
        out = sim.execute(X_WH, 0.0, np.full(3, 10.0))
        assert out.failed and "penetration" in out.reason
        assert not sim.hold(out, np.full(3, 10.0)).held

    def test_cylinder_grasp(self, hand, cylinder):
        from gkb.plugins import create_simulator

        with create_simulator(self.backend, hand, self.options) as s:
            s.load_object(cylinder)
            out = s.execute(side_pose(0.03, 0.02), 0.0, np.full(3, 10.0))
            assert not out.failed, out.reason
            assert len({c.link for c in out.contacts}) >= 3
            assert out.epsilon > 0.0

    # -- the hold test ---------------------------------------------------------------------
    def test_firm_grasp_holds(self, sim):
        out = self._grasp_box(sim)
        res = sim.hold(out, np.full(3, 15.0), HoldConfig())
        assert res.held, res
        assert res.displacement < HoldConfig().max_displacement
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-9, err_msg="dynamics_end must restore")

    def test_no_grasp_does_not_hold(self, sim, hand):
        # the hand far from the object: nothing holds it and gravity takes it
        out = sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0))
        assert not out.contacts
        res = sim.hold(out, np.full(3, 10.0))
        assert not res.held and res.failed_phase == "gravity"
        assert res.displacement > HoldConfig().max_displacement

    def test_weak_grasp_does_not_hold(self, sim):
        out = self._grasp_box(sim)
        res = sim.hold(out, np.full(3, 0.05))
        assert not res.held

    # -- lifetime --------------------------------------------------------------------------
    def test_teardown_is_complete(self, hand, box):
        from gkb.plugins import create_simulator

        for _ in range(3):  # a reused worker builds and frees the engine many times
            with create_simulator(self.backend, hand, self.options) as s:
                s.load_object(box)
                assert not self._grasp_box(s).failed
            s.close()  # idempotent

    def test_stability_open_hand_and_held_object(self, sim):
        """Simulating a grasped object for a while: nothing explodes, nothing drifts."""
        out = self._grasp_box(sim)
        res = sim.hold(out, np.full(3, 15.0), HoldConfig(gravity_steps=250, disturbance_steps=0, directions=[]))
        assert res.held and res.rotation < np.deg2rad(10)
