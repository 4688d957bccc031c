"""The backend contract kit: the assertions every simulator backend must pass.

A backend plugin (first- or third-party) runs them on itself with one import::

    from gkb.testing import BackendContract

    class TestMySimContract(BackendContract):
        backend = "mysim"

The cases load the Barrett hand, a box, a cylinder and obstacles; they check the backend's
registration and its Hydra config (``sim/<name>.yaml``), distances against geometry known by
hand, closing, contacts, quality, the hold test's verdicts, obstacles (seen by the hand,
never by the object, removable), reset, determinism, bad input (an unknown option) and
teardown. They take a few seconds on a fast engine; a case that runs longer than
:attr:`BackendContract.time_limit` seconds (a close or a hold test that never ends) fails
with the backend's name and what it was doing, where it would otherwise hang (on POSIX, by
SIGALRM in the main thread: a loop in Python is stopped, a call stuck inside an engine's
compiled code only when it returns; pytest-timeout, when installed, is left in charge).
"""

from __future__ import annotations

import copy
import re
import signal
import threading

import numpy as np
import pytest
import trimesh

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


def slanted_can(hand, directory) -> tuple:
    """A user's can: a 48-sided cylinder mesh (r 30 mm, 120 mm long) written to an OBJ file in
    ``directory``, lying along a slanted axis off the origin, and loaded as a mesh object.
    Returns the object and the can's pose in its frame (z along the can's axis), for tests
    that check a backend gives such a piece its engine's cylinder in the right place."""
    import trimesh

    X_OC = trimesh.geometry.align_vectors([0, 0, 1], np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
    X_OC[:3, 3] = [0.01, -0.02, 0.03]
    can = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)
    can.apply_transform(X_OC)
    path = f"{directory}/can.obj"
    can.export(path)
    obj = build_object(ObjectSpec(name="can", shape="mesh", mesh=path, material="metal", weight=0.2), hand)
    return obj, X_OC


def cube_behind_box() -> Obstacle:
    """A 40 mm cube 15 mm behind the box (on the far side from :func:`side_pose`'s hand): the
    open hand's distal links reach 6-9 mm into it at ``side_pose(0.025, 0.02)``."""
    return Obstacle("cube", make_pose(p=(-0.06, 0.0, 0.0)), extents=(0.04, 0.04, 0.04))


def plate_beside_box() -> Obstacle:
    """A 10 mm plate 5 mm off the box's -y face, in the way of the finger that closes from -y
    at ``side_pose(0.025, 0.02)`` (its proximal link meets it), clear of the open hand."""
    return Obstacle("plate", make_pose(p=(0.005, -0.035, 0.0)), extents=(0.05, 0.01, 0.06))


def support_under_box() -> Obstacle:
    """A 400 x 400 x 20 mm table whose top touches the box's bottom face (z = -0.05); the palm
    of a side grasp is 5 mm above it."""
    return Obstacle("table", make_pose(p=(0.0, 0.0, -0.06)), extents=(0.4, 0.4, 0.02))


def box_grasp_holds(backend: str, hand, obj, options: dict | None = None) -> list[tuple[bool, float]]:
    """(held, displacement) of a fixed set of side grasps of a box or an upright cylinder,
    one fresh simulator of ``backend`` with ``options``: firm and weak, at three spreads and
    two heights. For tests that compare two settings of a backend on the same grasps."""
    from gkb.plugins import create_simulator

    face_x = float(np.max(obj.mesh.vertices[:, 0]))  # the side the hand comes from (+x of W)
    out = []
    with create_simulator(backend, hand, options) as s:
        s.load_object(obj)
        for spread in (0.0, 0.3, 0.6):
            for dz in (0.0, 0.02):
                for force in (10.0, 0.3):
                    X_WH = side_pose(face_x, 0.02) @ make_pose(p=(dz, 0.0, 0.0))
                    res = s.hold(s.execute(X_WH, spread, np.full(3, force)), np.full(3, force), HoldConfig())
                    out.append((bool(res.held), float(res.displacement)))
    return out


def assert_holds_alike(a: list[tuple[bool, float]], b: list[tuple[bool, float]], tolerance: float) -> None:
    """Two runs of :func:`box_grasp_holds` (two settings of a backend) agree: the same verdicts,
    some grasps held and some not, and the held ones moved alike (within ``tolerance`` m)."""
    assert [h for h, _ in a] == [h for h, _ in b]
    assert any(h for h, _ in a) and not all(h for h, _ in a)
    assert max(abs(da - db) for (h, da), (_, db) in zip(a, b) if h) < tolerance


class BackendContract:
    """Subclass with ``backend = "<name>"`` (and optionally ``options``, the backend's options as
    its ``sim`` config gives them, and ``time_limit``, seconds a case may take) to run the
    contract."""

    backend: str = ""
    options: dict | None = None
    time_limit: float = 300.0

    # -- a case that never ends fails instead of hanging -----------------------------------
    @pytest.fixture(autouse=True)
    def _time_limit(self, request):
        usable = (hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
                  and self.time_limit and not request.config.pluginmanager.hasplugin("timeout"))
        if not usable:  # pytest-timeout, where installed, is in charge
            yield
            return

        def expired(signum, frame):
            pytest.fail(f"backend '{self.backend}': {request.node.name} took more than {self.time_limit:g} s "
                        f"(BackendContract.time_limit); interrupted in {frame.f_code.co_qualname} "
                        f"({frame.f_code.co_filename}:{frame.f_lineno}): a close or a hold test that never ends?",
                        pytrace=True)

        previous = signal.signal(signal.SIGALRM, expired)
        signal.setitimer(signal.ITIMER_REAL, float(self.time_limit))
        try:
            yield
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, previous)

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
        try:
            s.load_object(box)
            assert s.obj is box, (f"after load_object the simulator's obj must be the object loaded (the base class's "
                                  f"obj, kept current), got {s.obj!r}")
            np.testing.assert_allclose(s.X_WO, np.eye(4), atol=1e-12, err_msg="after load_object(obj) X_WO is the identity")
            yield s
        finally:
            s.close()

    # -- registration ----------------------------------------------------------------------
    def test_registered_and_available(self):
        from gkb.plugins import backends, get_backend

        assert self.backend, f"{type(self).__name__}.backend must name the backend under test"
        if self.backend not in backends():
            try:
                get_backend(self.backend)
            except BackendError as exc:  # why: not installed, its plugin broken or disabled
                pytest.fail(f"backend '{self.backend}' is not registered through gkb_backends: {exc}")
        info = get_backend(self.backend)
        assert issubclass(info.cls, Simulator)
        assert info.cls.name == self.backend, (f"{info.cls.__qualname__}.name is {info.cls.name!r}, not the "
                                               f"backend's name '{self.backend}'")

    def test_sim_config_selects_the_backend(self):
        """``gkb +sim=<backend>`` finds the backend's ``sim/<backend>.yaml`` (through its
        ``gkb_config_search_paths`` hook), named after it, and the backend takes its options."""
        from hydra import compose, initialize_config_dir
        from hydra.errors import MissingConfigException
        from omegaconf import OmegaConf

        from gkb.config import register_schema
        from gkb.plugins import backends, create_simulator
        from gkb.resources import conf_dir
        from gkb.searchpath import register as register_search_path

        register_schema()
        register_search_path()
        try:
            with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
                cfg = compose(config_name="config", overrides=[f"+sim={self.backend}"])
        except MissingConfigException:
            plugin = backends()[self.backend].plugin if self.backend in backends() else "?"
            pytest.fail(f"gkb +sim={self.backend}: no sim/{self.backend}.yaml on gkb's config search path; "
                        f"plugin '{plugin}' must return the package or directory holding it from its "
                        "gkb_config_search_paths hook, and ship the yaml file (as package data)")
        options = OmegaConf.to_container(cfg.sim, resolve=True)
        assert options.pop("name", None) == self.backend, (
            f"sim/{self.backend}.yaml must say 'name: {self.backend}' (it says {cfg.sim.get('name')!r})")
        with create_simulator(self.backend, get_hand("barrett"), options):
            pass

    def test_an_unknown_option_is_a_one_line_error(self):
        """A misspelt option in ``sim`` is bad input: a :class:`gkb.errors.GkbError` naming it,
        not silently ignored."""
        from gkb.errors import GkbError
        from gkb.plugins import create_simulator

        bad = {**(self.options or {}), "no_such_option_xyz": 1}
        try:
            create_simulator(self.backend, get_hand("barrett"), bad).close()
        except GkbError as exc:
            msg = str(exc)
        else:
            pytest.fail(f"backend '{self.backend}' took the unknown option no_such_option_xyz: its simulator must "
                        "raise gkb.errors.ConfigError naming an option it does not have (a misspelt sim.* override)")
        assert "no_such_option_xyz" in msg and "\n" not in msg, f"the error must name the option on one line: {msg!r}"

    # -- distances -------------------------------------------------------------------------
    def test_palm_distance_matches_geometry(self, sim, hand):
        # palm facing up under the box: the palm surface is 30 mm below the box's bottom face
        X_WH = make_pose(p=(0.0, 0.0, -0.05 - 0.03))
        sim.set_hand(X_WH, hand.open_configuration(0.0))
        d = sim.link_distances(["palm"], distmax=0.1)
        assert d[0] == pytest.approx(0.03, abs=1e-3)

    def test_a_distmax_below_zero_is_a_config_error(self, sim, hand):
        """A negative one read as penetration on one engine, as 0 on another."""
        from gkb.errors import ConfigError

        sim.set_hand(side_pose(0.025, 0.02), hand.open_configuration(0.0))
        for bad in (-0.01, float("nan"), "0.05", True):
            with pytest.raises(ConfigError, match="link_distances' distmax must be a number >= 0 m"):
                sim.link_distances(["palm"], bad)
        assert sim.link_distances(["palm"], 0.0)[0] >= 0.0

    def test_distance_is_negative_in_penetration(self, sim, hand):
        X_WH = make_pose(p=(0.0, 0.0, -0.05 + 0.004))  # the palm 4 mm into the box
        sim.set_hand(X_WH, hand.open_configuration(0.0))
        d = sim.link_distances(["palm"], distmax=0.01)
        assert d[0] < -0.002
        assert sim.hand_in_collision(X_WH, hand.open_configuration(0.0))
        assert not sim.hand_in_collision(make_pose(p=(0.0, 0.0, -0.3)), hand.open_configuration(0.0))

    def test_the_deepest_of_several_pieces_gives_the_penetration(self, hand, box):
        """A slab 15 mm into the palm and a small cube 45 mm deep in it: the palm's distance,
        the collision check and the contacts all see the cube's depth (a bound that stopped at
        the slab had reported 15 mm)."""
        from gkb.plugins import create_simulator

        slab = trimesh.creation.box(extents=[0.2, 0.2, 0.02])
        slab.apply_translation([0.0, 0.0, -0.005])
        cube = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
        cube.apply_translation([0.0, 0.0, -0.04])
        two = copy.copy(box)
        two.pieces = [slab, cube]
        q = hand.lower()
        with create_simulator(self.backend, hand, self.options) as s:
            s.load_object(two)
            s.set_hand(np.eye(4), q)
            assert s.link_distances(["palm"], 0.05)[0] == pytest.approx(-0.045, abs=1e-4)
            assert s.hand_in_collision(np.eye(4), q, tolerance=0.03)
            assert [(c.link, round(c.distance, 4)) for c in s.contacts(-0.03)] == [("palm", -0.045)]

    def test_obstacle_counts_for_collision(self, sim, hand):
        free = make_pose(p=(0.3, 0.0, 0.0))
        q = hand.open_configuration(0.0)
        assert not sim.hand_in_collision(free, q)
        sim.add_obstacle(Obstacle("block", make_pose(p=(0.3, 0.0, -0.03)), extents=(0.1, 0.1, 0.04)))
        assert sim.hand_in_collision(free, q)
        assert not sim.hand_in_collision(free, q, obstacles=False)

    def test_obstacle_in_an_open_hand_pose_collides(self, sim, hand):
        X_WH, q = side_pose(0.025, 0.02), hand.open_configuration(0.0)
        tips = [l for f in hand.fingers for l in f.distal_links]
        assert not sim.hand_in_collision(X_WH, q), "the open hand beside the box touches nothing"
        sim.add_obstacle(cube_behind_box())
        assert sim.hand_in_collision(X_WH, q)
        assert not sim.hand_in_collision(X_WH, q, obstacles=False)
        sim.set_hand(X_WH, q)
        assert np.all(sim.link_distances(tips, distmax=0.05) < -3e-3), "the fingertips are 6-9 mm inside the cube"
        assert np.all(sim.link_distances(tips, distmax=0.05, obstacles=False) > 0.01)

    def test_distances_see_an_obstacle_only_when_asked(self, sim, hand):
        # the palm 30 mm under the box (as in test_palm_distance_matches_geometry), a plate
        # between them whose bottom face is 10 mm above the palm
        sim.add_obstacle(Obstacle("plate", make_pose(p=(0.0, 0.0, -0.065)), extents=(0.03, 0.03, 0.01)))
        sim.set_hand(make_pose(p=(0.0, 0.0, -0.05 - 0.03)), hand.open_configuration(0.0))
        assert sim.link_distances(["palm"], distmax=0.1)[0] == pytest.approx(0.01, abs=1e-3)
        assert sim.link_distances(["palm"], distmax=0.1, obstacles=False)[0] == pytest.approx(0.03, abs=1e-3)

    def test_close_stops_a_finger_at_an_obstacle(self, sim, hand):
        free = self._grasp_box(sim)
        sim.add_obstacle(plate_beside_box())
        out = self._grasp_box(sim)
        assert not out.failed, out.reason
        f = next(f for f in hand.fingers if f.proximal_joint == "f3_proximal")  # the finger closing from -y
        ip = hand.joint_index(f.proximal_joint)
        assert out.joints[ip] < free.joints[ip] - 0.1, "the plate stops the proximal link early"
        others = [hand.joint_index(g.proximal_joint) for g in hand.fingers if g is not f]
        np.testing.assert_allclose(out.joints[others], free.joints[others], atol=1e-3)
        sim.set_hand(out.X_WH, out.joints)
        prox = list(f.proximal_links)
        assert np.all(sim.link_distances(prox, distmax=0.05) < 5e-4), "stopped at the plate"
        assert np.all(sim.link_distances(prox, distmax=0.05, obstacles=False) > 5e-3), "... short of the box"
        assert sim.link_distances(hand.link_names, distmax=0.01).min() > -1e-3, "no link inside the plate"
        # contacts are with the object only: none at the plate
        assert not {c.link for c in out.contacts} & set(prox), out.links_in_contact()
        for c in out.contacts:
            assert np.max(np.abs(c.point) - np.array([0.025, 0.025, 0.05])) < 2e-3, c

    def test_object_does_not_rest_on_an_obstacle_in_the_hold_test(self, sim, hand, box):
        grasp = self._grasp_box(sim)
        away = sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0))  # no contact at all
        cases = [(grasp, 15.0), (grasp, 0.05), (away, 10.0)]  # held; too weak; nothing holds it
        alone = [sim.hold(out, np.full(3, f)) for out, f in cases]
        assert [r.held for r in alone] == [True, False, False], alone
        assert alone[2].failed_phase == "gravity", "without a hand the object falls at once"
        sim.add_obstacle(support_under_box())
        for out in (grasp, away):  # the table is no nearer than 4 mm to any link: it touches the object only
            sim.set_hand(out.X_WH, out.joints)
            np.testing.assert_allclose(np.minimum(sim.link_distances(hand.link_names, 4e-3), 4e-3),
                                       np.minimum(sim.link_distances(hand.link_names, 4e-3, obstacles=False), 4e-3))

        def same(got, want):
            assert (got.held, got.failed_phase) == (want.held, want.failed_phase), (
                f"the hand alone must hold the object: on the table held={got.held} "
                f"(failed phase '{got.failed_phase}'), without it held={want.held} ('{want.failed_phase}')")
            assert got.displacement == pytest.approx(want.displacement, abs=1e-3)
            np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-9, err_msg="dynamics_end must restore")

        for (out, f), want in zip(cases, alone):
            same(sim.hold(out, np.full(3, f)), want)
        sim.load_object(box)  # an object loaded after the obstacles ignores them too
        same(sim.hold(away, np.full(3, 10.0)), alone[2])

    def test_a_bad_obstacle_is_a_config_error_and_changes_nothing(self, sim, hand):
        """An obstacle a billion metres away aborted DART's process (ODE); a 3x3 or scaled pose,
        negative or missing extents, a flat piece: one-line ConfigErrors, the scene as it was."""
        from gkb.errors import ConfigError

        X_WH, q = side_pose(0.025, 0.02), hand.open_configuration(0.0)
        sim.add_obstacle(cube_behind_box())
        flat = trimesh.Trimesh(vertices=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]],
                               faces=[[0, 1, 2], [1, 3, 2]], process=False)
        bad = [(Obstacle("far", make_pose(p=[1e9, 0.0, 0.0]), extents=(0.1, 0.1, 0.1)), "from the world origin"),
               (Obstacle("flat3", np.eye(3), extents=(0.1, 0.1, 0.1)), "must be a finite rigid 4x4 transform"),
               (Obstacle("scaled", np.diag([2.0, 2.0, 2.0, 1.0]), extents=(0.1, 0.1, 0.1)), "a scale, shear or mirror"),
               (Obstacle("negative", np.eye(4), extents=(0.1, -0.1, 0.1)), "three finite lengths > 0 m"),
               (Obstacle("text", np.eye(4), extents="0.1"), "three finite lengths > 0 m"),
               (Obstacle("none", np.eye(4)), "give it extents (a box) or a list of convex pieces"),
               (Obstacle("plate", np.eye(4), pieces=[flat]), "convex piece 0"),
               ("a box", "must be a gkb.sim.Obstacle")]
        for ob, needle in bad:
            with pytest.raises(ConfigError, match=re.escape(needle)) as err:
                sim.add_obstacle(ob)
            assert "\n" not in str(err.value)
        assert len(sim.obstacles) == 1 and sim.hand_in_collision(X_WH, q)
        sim.clear_obstacles()
        assert self._grasp_box(sim).contacts

    def test_a_bad_object_pose_is_a_config_error_and_changes_nothing(self, sim):
        """set_object_pose a billion metres away aborted DART's process (ODE) at the next hold;
        a NaN pose was held on DART, a scaled one scaled the object in its queries."""
        from gkb.errors import ConfigError

        before = self._grasp_box(sim)
        for X, needle in ((make_pose(p=(1e9, 0.0, 0.0)), "from the world origin"),
                          (np.full((4, 4), np.nan), "non-finite values"),
                          (np.diag([2.0, 2.0, 2.0, 1.0]), "a scale, shear or mirror"),
                          (np.eye(3), "shape (3, 3)")):
            with pytest.raises(ConfigError, match=re.escape(needle)):
                sim.set_object_pose(X)
            np.testing.assert_allclose(sim.X_WO, np.eye(4), atol=1e-12)
        after = self._grasp_box(sim)
        np.testing.assert_allclose(after.joints, before.joints, atol=1e-9)
        assert sim.hold(after, np.full(3, 10.0)).held == sim.hold(before, np.full(3, 10.0)).held

    def test_dynamics_begin_refuses_what_no_episode_can_run(self, sim, hand):
        """DART took a timestep of 0 (and kept the last), pybullet NaN targets and negative
        limits: one rule on every backend, a ConfigError, and the next hold as before."""
        from gkb.errors import ConfigError

        q, lim = hand.open_configuration(0.0), np.ones(hand.n_joints)
        for args, needle in (((q, lim, 0.0), "the timestep must be a finite number > 0 s"),
                             ((q, lim, float("nan")), "the timestep must be a finite number > 0 s"),
                             ((q, lim, True), "the timestep must be a finite number > 0 s"),
                             ((np.full(hand.n_joints, np.nan), lim, 0.004), "the joint targets must be"),
                             ((q[:3], lim, 0.004), "the joint targets must be"),
                             ((q, -lim, 0.004), "the torque limits must be >= 0 N m")):
            with pytest.raises(ConfigError, match=re.escape(needle)):
                sim.dynamics_begin(*args)
        out = self._grasp_box(sim)
        assert sim.hold(out, np.full(3, 15.0)).held

    def test_a_load_during_an_episode_ends_it(self, sim, hand, box):
        """DART had kept the episode (and its servos) going with the new object."""
        from gkb.errors import BackendError

        q = hand.open_configuration(0.0)
        sim.dynamics_begin(q, np.ones(hand.n_joints), 0.004)
        sim.load_object(box)
        with pytest.raises(BackendError, match="dynamics_step outside dynamics_begin"):
            sim.dynamics_step(1, np.zeros(3), True)
        assert self._grasp_box(sim).contacts

    def test_reset_during_an_episode_ends_it(self, sim, hand):
        """pybullet's object stayed where the episode had thrown it, its joints the simulated ones."""
        from gkb.hold import G

        q = hand.open_configuration(0.0)
        sim.set_hand(side_pose(0.025, 0.02), q)
        sim.dynamics_begin(q, np.ones(hand.n_joints), 0.004)
        sim.dynamics_step(50, np.array([0.0, 0.0, -5.0 * G * sim.obj.weight]), True)
        sim.reset()
        np.testing.assert_allclose(sim.object_pose(), np.eye(4), atol=1e-9)
        np.testing.assert_allclose(sim.hand_joints(), hand.open_configuration(hand.spread_limits[0]), atol=1e-9)
        assert self._grasp_box(sim).contacts

    def test_clear_obstacles(self, sim, hand):
        X_WH, q = side_pose(0.025, 0.02), hand.open_configuration(0.0)
        sim.clear_obstacles()  # none yet: nothing to do
        sim.set_hand(X_WH, q)
        d0 = sim.link_distances(hand.link_names, distmax=0.05)
        free = self._grasp_box(sim)
        sim.add_obstacle(cube_behind_box())
        sim.add_obstacle(plate_beside_box())
        assert len(sim.obstacles) == 2 and sim.hand_in_collision(X_WH, q)
        sim.clear_obstacles()
        assert sim.obstacles == []
        assert not sim.hand_in_collision(X_WH, q)
        sim.set_hand(X_WH, q)
        np.testing.assert_allclose(sim.link_distances(hand.link_names, distmax=0.05), d0, atol=1e-7,
                                   err_msg="without obstacles the distances are the object's again")
        out = self._grasp_box(sim)  # the object stayed, where it was
        np.testing.assert_allclose(out.joints, free.joints, atol=1e-7)
        assert sim.hold(out, np.full(3, 15.0)).held
        sim.add_obstacle(cube_behind_box())  # the scene takes obstacles again
        assert len(sim.obstacles) == 1 and sim.hand_in_collision(X_WH, q)
        sim.clear_obstacles()
        assert not sim.hand_in_collision(X_WH, q)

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
            seen = f"contact of {c.link} at {np.round(c.point, 4).tolist()}, normal {np.round(c.normal, 3).tolist()}"
            assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-6), f"{seen}: the normal must be a unit vector"
            assert np.dot(c.normal, com_W - c.point) > 0.0, f"{seen}: contact normals must point into the object"
            assert np.max(np.abs(c.point) - np.array([0.025, 0.025, 0.05])) < 2e-3, (
                f"{seen}: the point must lie on the box's surface (half extents 25, 25, 50 mm)")
            assert 0.0 < c.mu < 3.0, f"{seen}: friction {c.mu} out of (0, 3)"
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

    def test_a_hold_whose_hand_starts_in_the_object_fails(self, sim, box):
        """A closed grasp moved 15 mm sideways into the box (an outcome of another object or pose) is
        not held: it fails at the start, the engine never pushes the object out of the hand;
        the simulator then grasps as before."""
        import dataclasses

        out = self._grasp_box(sim)
        assert not out.failed, out.reason
        X = np.array(out.X_WH, dtype=float)
        X[1, 3] += 0.015  # sideways, across the fingers' closing: the thumb's proximal link 14 mm inside
        res = sim.hold(dataclasses.replace(out, X_WH=X), np.full(3, 10.0))
        assert not res.held and res.failed_phase == "start" and "penetration" in res.reason, res
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)
        out.X_WH[:] = X  # the executed grasp itself, changed in place after its execution
        res = sim.hold(out, np.full(3, 10.0))
        assert not res.held and res.failed_phase == "start", res
        again = self._grasp_box(sim)
        np.testing.assert_allclose(again.joints, out.joints, atol=1e-9)
        assert sim.hold(again, np.full(3, 10.0)).held
        # an executed grasp held on another object: a box 40 mm wider round the same centre
        sim.load_object(build_object(ObjectSpec(name="wider", shape="box", extents=[0.09, 0.09, 0.1],
                                                material="wood", weight=0.3), sim.hand))
        res = sim.hold(again, np.full(3, 10.0))
        assert not res.held and res.failed_phase == "start", res
        sim.load_object(box)
        assert sim.hold(self._grasp_box(sim), np.full(3, 10.0)).held

    def test_calls_it_cannot_answer_are_backend_errors(self, sim, hand):
        """An unknown link and the dynamics without an object are BackendErrors naming the
        problem, not an engine's or Python's own error."""
        from gkb.errors import BackendError
        from gkb.plugins import create_simulator

        with pytest.raises(BackendError, match="unknown hand link 'no_such_link'"):
            sim.link_distances(["palm", "no_such_link"], 0.05)
        with create_simulator(self.backend, hand, self.options) as empty:
            with pytest.raises(BackendError, match="load_object"):
                empty.dynamics_begin(hand.open_configuration(0.0), np.ones(hand.n_joints), 0.004)
            # not decomposed: a convex mesh loads as its hull, a concave one is refused
            box = build_object(BOX, hand, decompose=False)
            empty.load_object(box)
            assert empty.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0)).contacts
            mug = build_object(ObjectSpec(name="mug", shape="mug", material="ceramic", weight=0.25), hand,
                               decompose=False)
            with pytest.raises(BackendError, match=f"{self.backend}: object 'mug' has no convex pieces"):
                empty.load_object(mug)

    def test_a_blown_up_hold_is_unstable_and_the_simulator_goes_on(self, sim):
        """A push of 1e12 times the object's weight throws it to infinity: the hold test reports
        an unstable simulation (never a crash, never held) and the next grasp is as before."""
        out = self._grasp_box(sim)
        res = sim.hold(out, np.full(3, 10.0), HoldConfig(disturbance=1e12))
        assert not res.held and ("unstable" in res.reason or "thrown" in res.reason), res
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)
        again = self._grasp_box(sim)
        np.testing.assert_allclose(again.joints, out.joints, atol=1e-9)
        assert sim.hold(again, np.full(3, 10.0)).held

    def test_bad_input_is_a_config_error_and_changes_nothing(self, sim, hand, box):
        """A hand pose, spread, finger forces, object or object pose that is no such thing is
        refused with a ConfigError naming it, before the engine sees it; so are hold
        settings that cannot run; the simulator then grasps exactly as before."""
        from gkb.errors import ConfigError

        good = self._grasp_box(sim)
        X, F = good.X_WH, np.full(3, 10.0)
        scaled = X.copy()
        scaled[:3, :3] *= 2.0
        bad_execute = [
            ((np.full((4, 4), np.nan), 0.0, F), "X_WH"), ((scaled, 0.0, F), "X_WH"), ((X[:3], 0.0, F), "X_WH"),
            ((X, float("nan"), F), "spread"), ((X, 10.0, F), "spread"),
            ((X, 0.0, np.full(3, np.nan)), "forces"), ((X, 0.0, np.full(3, -1.0)), "forces"),
            ((X, 0.0, np.full(2, 10.0)), "forces"),
        ]
        for args, named in bad_execute:
            with pytest.raises(ConfigError, match=named):
                sim.execute(*args)
        for forces in (np.full(3, np.nan), np.full(3, np.inf), -F, np.full(4, 10.0)):
            with pytest.raises(ConfigError, match="forces"):
                sim.hold(good, forces)
        for setting in ({"sample_every": 0}, {"max_displacement": float("nan")}, {"gravity_steps": -5},
                        {"directions": ["up"]}, {"timestep": 0.0}, {"settle_steps": 2.5}):
            with pytest.raises(ConfigError, match=f"hold.{next(iter(setting))}"):
                sim.hold(good, F, HoldConfig(**setting))
        nan_pose = np.eye(4)
        nan_pose[0, 3] = np.nan
        far = np.eye(4)
        far[0, 3] = 1e9  # a wrong unit, say: ODE (DART's detector) aborts the process there
        with pytest.raises(ConfigError, match="X_WH .* from the world origin"):
            sim.execute(far @ X, 0.0, F)

        def broken(**change):
            obj = copy.copy(box)
            for k, v in change.items():
                setattr(obj, k, v)
            return obj

        flat = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0.05, 0.05, 0], [0, 0.05, 0], [0.025, 0.025, 0]],
                               [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], process=False)  # a square, no volume
        for obj, X_WO, named in ((box, nan_pose, "X_WO"), (box, 2.0 * np.eye(4), "X_WO"), ("box", None, "GraspObject"),
                                 (box, far, "X_WO .* from the world origin"),
                                 (broken(weight=-1.0), None, "weight"), (broken(weight=0.0), None, "weight"),
                                 (broken(weight=float("nan")), None, "weight"),
                                 (broken(com=np.full(3, np.nan)), None, "centre of mass"),
                                 (broken(pieces=None), None, "pieces"),
                                 (broken(pieces=[flat]), None, "convex piece 0 is flat"),
                                 (broken(pieces=[box.pieces[0], trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0]], [[0, 1, 1]],
                                                                                process=False)]),
                                  None, "convex piece 1 is degenerate")):
            with pytest.raises(ConfigError, match=named):
                sim.load_object(obj, X_WO)
        again = self._grasp_box(sim)
        assert not again.failed, again.reason
        np.testing.assert_allclose(again.joints, good.joints, atol=1e-9)
        assert again.epsilon == pytest.approx(good.epsilon, rel=1e-9, abs=1e-12)
        assert sim.hold(again, F).held == sim.hold(good, F).held

    def test_cylinder_grasp(self, hand, cylinder):
        from gkb.plugins import create_simulator

        with create_simulator(self.backend, hand, self.options) as s:
            s.load_object(cylinder)
            out = s.execute(side_pose(0.03, 0.02), 0.0, np.full(3, 10.0))
            assert not out.failed, out.reason
            assert len({c.link for c in out.contacts}) >= 3
            assert out.epsilon > 0.0

    # -- the hold test ---------------------------------------------------------------------
    def test_object_com_pose_agrees_with_object_pose(self, sim, box):
        """A backend's own answer to what the hold test samples (its centre of mass and its
        orientation) is the one :meth:`object_pose` implies: the same point, and the same turn
        between two moments (its quaternion may be of another frame fixed in the object)."""
        from gkb.hold import com_pose, drive_targets

        out = self._grasp_box(sim)
        target, limits = drive_targets(sim, out, np.full(3, 10.0), 0.3)
        sim.set_hand(out.X_WH, out.joints)
        com = np.asarray(box.com, float)
        sim.dynamics_begin(target, limits, 0.004)
        try:
            seen = []
            for force in ((0.0, 0.0, 0.0), (30.0, 0.0, 0.0)):  # the second pushes the box off
                sim.dynamics_step(25, np.array(force), gravity=True)
                fast, ref = sim.object_com_pose(com), com_pose(sim.object_pose(), com)
                np.testing.assert_allclose(fast[0], ref[0], atol=1e-9)
                seen.append((np.array(fast[1]), np.array(ref[1])))
            (f0, r0), (f1, r1) = seen
            assert abs(np.dot(f0, f1)) == pytest.approx(abs(np.dot(r0, r1)), abs=1e-9)
            assert abs(np.dot(r0, r1)) < 1.0 - 1e-9, "the push must have turned the box"
        finally:
            sim.dynamics_end()

    def test_execute_and_hold_agree_with_the_core(self, sim):
        """A backend may override ``execute`` and ``hold`` (to run them faster); they must give
        what the core's kinematic close and hold test give on its primitives."""
        from gkb.closing import close_hand
        from gkb.hold import hold_test

        for spread, force in ((0.0, 10.0), (0.3, 0.3)):  # a firm grasp and a weak one
            forces = np.full(3, force)
            X_WH = side_pose(0.025, 0.02)
            mine, core = sim.execute(X_WH, spread, forces), close_hand(sim, X_WH, spread, forces)
            np.testing.assert_allclose(mine.joints, core.joints, atol=1e-9)
            assert mine.epsilon == pytest.approx(core.epsilon, rel=1e-6, abs=1e-12)
            a, b = sim.hold(core, forces, HoldConfig()), hold_test(sim, core, forces, HoldConfig())
            assert (a.held, a.failed_phase, a.steps) == (b.held, b.failed_phase, b.steps)
            assert a.displacement == pytest.approx(b.displacement, abs=1e-6)

    def test_firm_grasp_holds(self, sim):
        out = self._grasp_box(sim)
        res = sim.hold(out, np.full(3, 15.0), HoldConfig())
        assert res.held, res
        assert res.displacement < HoldConfig().max_displacement
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-9, err_msg="dynamics_end must restore")
        # what the fingers did: the simulated joints at the end, squeezed past the closed ones
        # (the fingers pressed in), within the hand's limits; the settling figures are finite
        q = np.asarray(res.joints)
        assert q.shape == out.joints.shape and np.all(np.isfinite(q))
        assert np.all(q >= sim.hand.lower() - 0.02) and np.all(q <= sim.hand.upper() + 0.02), q
        assert not np.allclose(q, out.joints, atol=1e-6), "hold().joints must be the simulated ones, not the closed"
        assert 0.0 <= res.settle_displacement < 0.05 and 0.0 <= res.settle_rotation < 1.0, res

    def test_hold_is_reproducible_in_any_order(self, hand, cylinder):
        """A hold test depends on its grasp only: the same grasp held twice in a row, or after
        others, gives the very same figures (the search holds one grasp at several forces,
        one test after the other, and must not carry an engine's contact cache from one
        test into the next). Side grasps of the cylinder from four sides at two spreads: in
        pybullet two of them once moved differently the second time."""
        from gkb.approach import back_off, standoff_pose
        from gkb.plugins import create_simulator

        forces, cfg = np.full(3, 10.0), HoldConfig()
        with create_simulator(self.backend, hand, self.options) as s:
            s.load_object(cylinder)

            def figures(out):
                r = s.hold(out, forces, cfg)
                return r.held, r.displacement, r.rotation, r.steps, r.failed_phase

            outs, seen = [], []
            for side in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)):
                for spread in (0.0, 0.5):
                    X = back_off(s, standoff_pose(cylinder.mesh.vertices, side, 0.002, np.pi / 2), spread,
                                 step=0.002)
                    outs.append(s.execute(X, spread, forces))
                    first = figures(outs[-1])
                    assert figures(outs[-1]) == first, f"held twice in a row from {side} at spread {spread}"
                    seen.append(first)
            assert figures(outs[0]) == seen[0], "held again after other grasps"
            assert any(held for held, *_ in seen)

    def test_a_search_unit_is_the_same_after_other_work(self, hand, box, cylinder):
        """A unit of the grasp search (an approach and a roll: its closes, epsilons and hold
        tests) gives the very same result in a fresh simulator and in one that searched another
        object before: the jobs of a sweep run each other's units (gkb.share) and the owner
        combines them as if it had run them itself."""
        import json

        from gkb.plugins import create_simulator
        from gkb.search import SearchConfig, run_unit, search_units

        cfg, hold = SearchConfig(retreat_step=0.01, max_steps=13, spread_step_deg=30.0), HoldConfig()

        def figures(r):
            return json.dumps({**r.to_dict(), "time_s": 0.0, "first_good": r.first_good and r.first_good[0]})

        units = search_units(box, cfg)
        with create_simulator(self.backend, hand, self.options) as fresh:
            fresh.load_object(box)
            found = []
            for u in units:  # the first two units that keep a grasp
                r = run_unit(fresh, box, cfg, hold, u, volumes=False)
                if r.grasps:
                    found.append((u, figures(r)))
                    if len(found) == 2:
                        break
        assert found, "no unit of the box's search found a good grasp"
        with create_simulator(self.backend, hand, self.options) as used:
            used.load_object(cylinder)
            for u in search_units(cylinder, cfg)[:4]:
                run_unit(used, cylinder, cfg, hold, u, volumes=False)
            used.load_object(box)
            for u, want in reversed(found):
                assert figures(run_unit(used, box, cfg, hold, u, volumes=False)) == want, (
                    f"unit {u.index} of the box's search gave another result after other work")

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
