"""The MuJoCo backend: gkb's backend contract, plus what is particular to MuJoCo."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import trimesh

from gkb.catalog import ObjectSpec, build_object
from gkb.errors import BackendError, ConfigError
from gkb.hands import get_hand
from gkb.hold import HoldConfig, hold_test
from gkb.plugins import create_simulator
from gkb.sim import Obstacle
from gkb.testing import BOX, BackendContract, side_pose
from gkb.transforms import axis_angle, make_pose

mujoco = pytest.importorskip("mujoco")


class TestMujocoContract(BackendContract):
    backend = "mujoco"


# -- fixtures ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hand():
    return get_hand("barrett")


@pytest.fixture(scope="module")
def box(hand):
    return build_object(BOX, hand)


@pytest.fixture(scope="module")
def mug(hand):
    pytest.importorskip("pybullet_data")  # the mug's mesh ships with pybullet
    return build_object(ObjectSpec(name="mug", shape="mug", material="ceramic", weight=0.25), hand)


@pytest.fixture()
def mug_sim(hand, mug):
    with create_simulator("mujoco", hand) as s:
        s.load_object(mug)
        yield s


def _random_pose(rng, radius=0.15):
    a = rng.normal(size=3)
    return make_pose(axis_angle(a, rng.uniform(0, np.pi)), rng.uniform(-radius, radius, 3))


def _brute_force(sim, links, distmax, obstacles=True):
    """The minimum of mj_geomDistance over every (link geom, target geom) pair."""
    m, d = sim.model, sim.data
    targets = list(sim._pieces) + (list(sim._obstacle_geoms) if obstacles else [])
    out = []
    for link in links:
        v = distmax
        for g in sim._link_geoms[link]:
            for t in targets:
                v = min(v, mujoco.mj_geomDistance(m, d, g, int(t), distmax, None))
        out.append(v)
    return np.array(out)


# -- the model ------------------------------------------------------------------------------


def test_model_hand_matches_the_hand_kinematics(hand, box):
    """Link poses from mj_kinematics equal gkb's forward kinematics composed with X_WH."""
    rng = np.random.default_rng(3)
    with create_simulator("mujoco", hand) as sim:
        sim.load_object(box)
        lo, hi = hand.lower(), hand.upper()
        for _ in range(25):
            X_WH = _random_pose(rng)
            q = rng.uniform(lo, hi)
            sim.set_hand(X_WH, q)
            poses = sim.link_poses()
            for name, X_HL in hand.fk(q).items():
                np.testing.assert_allclose(poses[name], X_WH @ X_HL, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(sim.hand_joints(), q, atol=1e-12)


def test_object_body_carries_the_objects_mass_properties(hand, mug):
    with create_simulator("mujoco", hand) as sim:
        X_WO = make_pose(axis_angle([0, 0, 1], 0.3), (0.1, 0.0, 0.2))
        sim.load_object(mug, X_WO)
        m = sim.model
        b = sim._obj_body
        assert m.body_mass[b] == pytest.approx(mug.weight)
        np.testing.assert_allclose(m.body_ipos[b], 0.0, atol=1e-12)  # the body frame is O moved to the com
        np.testing.assert_allclose(sim.data.xpos[b], X_WO[:3, :3] @ mug.com + X_WO[:3, 3], atol=1e-12)
        assert len(sim._pieces) == len(mug.pieces)  # one geom per convex piece
        dof = slice(sim._obj_dof, sim._obj_dof + 6)
        assert np.all(m.dof_armature[dof] == 0.0) and np.all(m.dof_damping[dof] == 0.0)
        np.testing.assert_allclose(sim.object_pose(), X_WO, atol=1e-12)
        assert all(m.geom_friction[g, 0] == pytest.approx(mug.friction) for g in sim._pieces)
        assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == pytest.approx(10.0)


def test_hand_links_never_collide_with_each_other(hand, box):
    with create_simulator("mujoco", hand) as sim:
        sim.load_object(box)
        m = sim.model
        hand_geoms = [g for g, _ in sim._hand_geoms]
        for i in hand_geoms:
            for j in hand_geoms:
                assert not (m.geom_contype[i] & m.geom_conaffinity[j])
            obj = [t for t in range(m.ngeom) if m.geom_bodyid[t] == m.body("gkb_object").id and m.geom_contype[t]]
            assert len(obj) == len(sim._pieces)  # each piece collides through one geom (its box or its mesh)
            for t in obj:
                assert (m.geom_contype[i] & m.geom_conaffinity[t]) or (m.geom_contype[t] & m.geom_conaffinity[i])


def test_options_are_applied_and_checked(hand):
    with create_simulator("mujoco", hand, {"name": "mujoco", "impratio": 5, "cone": "pyramidal",
                                           "armature": 0.01}) as sim:
        m = sim.model
        assert m.opt.impratio == pytest.approx(5.0)
        assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
        assert np.all(m.dof_armature[sim._qadr] == pytest.approx(0.01))
    with pytest.raises(ConfigError, match="impration"):
        create_simulator("mujoco", hand, {"impration": 5})
    with pytest.raises(ConfigError, match="cone"):
        create_simulator("mujoco", hand, {"cone": "round"})


def test_closed_simulator_raises(hand):
    sim = create_simulator("mujoco", hand)
    sim.close()
    sim.close()
    with pytest.raises(BackendError, match="closed"):
        sim.link_distances(["palm"], 0.01)


def test_plugin_module_imports_without_mujoco():
    code = (
        "import sys; sys.modules['mujoco'] = None\n"
        "import gkb_sim_mujoco.plugin as p\n"
        "spec, = p.gkb_backends()\n"
        "assert spec.name == 'mujoco' and 'mujoco' in spec.install_hint\n"
        "try:\n    spec.load()\nexcept ImportError:\n    print('unavailable')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "unavailable"


# -- distances ------------------------------------------------------------------------------


def test_link_distances_are_the_exact_minimum_over_pairs(hand, mug_sim):
    """The bounded, cached query gives what calling mj_geomDistance on every pair gives, over
    closing-like sequences (small joint steps at a fixed base) and jumps of the base."""
    sim = mug_sim
    sim.add_obstacle(Obstacle("table", make_pose(p=(0.0, 0.0, -0.01)), extents=(0.4, 0.4, 0.02)))
    rng = np.random.default_rng(7)
    fingers = [l for f in hand.fingers for l in f.proximal_links + f.distal_links]
    lo, hi = hand.lower(), hand.upper()
    for _ in range(12):
        X_WH = make_pose(axis_angle(rng.normal(size=3), rng.uniform(0, np.pi)), rng.uniform(-0.08, 0.08, 3)
                         + np.array([0.0, 0.02, 0.05]))
        q = hand.open_configuration(rng.uniform(0, np.pi))
        for step in range(15):
            sim.set_hand(X_WH, q)
            for links, distmax, obstacles in ((fingers, 0.05, True), (hand.link_names, 1e-3, True),
                                              (fingers[::2], 0.05, False), (hand.link_names, 0.0, False)):
                got = sim.link_distances(links, distmax, obstacles)
                want = _brute_force(sim, links, distmax, obstacles)
                np.testing.assert_allclose(np.minimum(got, distmax), want, atol=1e-9, rtol=0)
            if step % 3:  # closing-like: every finger joint forwards, a small or a large step
                q = np.clip(q + rng.uniform(0, 0.15 if step % 5 else 0.6, len(q)), lo, hi)
            else:  # any joint, either way, the spread too
                q = np.clip(q + rng.normal(0, 0.1, len(q)), lo, hi)


def test_distances_follow_the_object_when_it_moves(hand, mug_sim):
    sim = mug_sim
    links = ["palm", "f1_proximal", "f1_distal", "f3_proximal", "f3_distal"]
    sim.set_hand(make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, -0.04, 0.16)), hand.open_configuration(0.0))
    d0 = sim.link_distances(links, 0.1)
    sim.set_object_pose(make_pose(p=(0.0, 0.0, 0.01)))  # 1 cm up, towards the palm
    d1 = sim.link_distances(links, 0.1)
    assert d1[0] == pytest.approx(d0[0] - 0.01, abs=1e-6)
    np.testing.assert_allclose(d1, _brute_force(sim, links, 0.1), atol=1e-9)


# -- grasps ---------------------------------------------------------------------------------


def _mug_grasp(sim):
    """Thumb inside the cup, two fingers outside the wall (a rim grasp from above)."""
    X_WH = make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, -0.04, 0.145))
    return sim.execute(X_WH, 0.0, np.full(3, 10.0))


def test_mug_grasp_closes_and_holds(mug_sim, mug):
    out = _mug_grasp(mug_sim)
    assert not out.failed, out.reason
    assert {c.link.split("_")[0] for c in out.contacts} >= {"f1", "f2", "f3"}, out.links_in_contact()
    for c in out.contacts:
        assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-9)
        assert c.distance < 5e-4
        # the point lies on the mug's surface (its CoACD pieces hull the mesh to a few mm)
        tri = mug.mesh.triangles
        nearest = trimesh.triangles.closest_point(tri, np.repeat([c.point], len(tri), axis=0))
        assert np.min(np.linalg.norm(nearest - c.point, axis=1)) < 4e-3
    res = mug_sim.hold(out, np.full(3, 10.0))
    assert res.held, res
    assert not mug_sim.hold(out, np.full(3, 0.02)).held


def _depth(sim, p_W):
    """How deep a point lies in the object's pieces (> 0 inside one, from their face planes)."""
    p_O = sim.X_WO[:3, :3].T @ (np.asarray(p_W) - sim.X_WO[:3, 3])
    return max(float(np.min(off - N @ p_O)) for N, off in sim._piece_planes)


def test_contact_normals_point_into_the_object(mug_sim):
    """A contact point moved a little along its normal goes deeper into the pieces."""
    out = _mug_grasp(mug_sim)
    assert out.contacts
    for c in out.contacts:
        assert _depth(mug_sim, c.point + 1e-3 * c.normal) > _depth(mug_sim, c.point - 1e-3 * c.normal), c


def test_touching_and_penetrating_contacts_keep_their_normal(hand, box):
    """At zero distance and in penetration the normal still points into the object."""
    with create_simulator("mujoco", hand) as sim:
        sim.load_object(box)
        q = hand.open_configuration(0.0)
        for gap in (0.0, -0.002):  # the palm flat on the box's top face, then 2 mm into it
            sim.set_hand(make_pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.05 + gap)), q)
            palm = [c for c in sim.contacts(5e-4) if c.link == "palm"]
            assert palm, gap
            for c in palm:
                np.testing.assert_allclose(c.normal, [0.0, 0.0, -1.0], atol=1e-6)
                assert c.distance == pytest.approx(gap, abs=1e-6)


def _same_result(fast, ref):
    assert (fast.held, fast.failed_phase, fast.reason, fast.steps) == (ref.held, ref.failed_phase, ref.reason, ref.steps)
    assert fast.displacement == pytest.approx(ref.displacement, rel=1e-9, abs=1e-12)
    assert fast.rotation == pytest.approx(ref.rotation, rel=1e-6, abs=1e-7)
    assert [p["phase"] for p in fast.phases] == [p["phase"] for p in ref.phases]


def test_hold_override_keeps_the_core_protocol(mug_sim, hand, box):
    """The backend's hold() gives the core's hold_test verdicts, phases and figures."""
    cfgs = (HoldConfig(), HoldConfig(settle_steps=0, sample_every=3, directions=["+z", "-y"], disturbance=2.0),
            HoldConfig(max_settle_displacement=0.001, max_settle_rotation_deg=2.0))
    with create_simulator("mujoco", hand) as box_sim:
        box_sim.load_object(box)
        cases = [(mug_sim, _mug_grasp(mug_sim)), (box_sim, box_sim.execute(side_pose(0.025, 0.02), 0.3, np.full(3, 10.0))),
                 (box_sim, box_sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0)))]
        for sim, out in cases:
            for forces in (10.0, 0.3, 0.02):
                for cfg in cfgs:
                    _same_result(sim.hold(out, np.full(3, forces), cfg), hold_test(sim, out, np.full(3, forces), cfg))


def test_obstacle_does_not_hold_the_object_up(hand, box):
    """The hold test judges the hand: an object resting on an obstacle still falls."""
    with create_simulator("mujoco", hand) as sim:
        sim.load_object(box)
        sim.add_obstacle(Obstacle("table", make_pose(p=(0.0, 0.0, -0.06)), extents=(0.4, 0.4, 0.02)))
        out = sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0))
        res = sim.hold(out, np.full(3, 10.0))
        assert not res.held and res.failed_phase == "gravity"
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)


_DIVERGING = {"kp": 1e6, "kv": 0.0, "armature": 0.0, "damping": 0.0, "integrator": "euler"}


def test_a_diverging_simulation_is_reported_unstable(hand, box, tmp_path, monkeypatch):
    """MuJoCo's automatic reset is off: a blown-up step shows as unstable, never as held; and
    MuJoCo's warning leaves no MUJOCO_LOG.TXT in the working folder (MuJoCo >= 4)."""
    monkeypatch.chdir(tmp_path)
    with create_simulator("mujoco", hand, _DIVERGING) as sim:
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        cfg = HoldConfig(timestep=0.05)
        for res in (sim.hold(out, np.full(3, 1e4), cfg), hold_test(sim, out, np.full(3, 1e4), cfg)):
            assert not res.held and "unstable" in res.reason
        np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)
        assert not sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0)).failed  # usable afterwards
    if hasattr(mujoco, "MjLogConfig"):
        assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not hasattr(mujoco, "MjLogConfig"), reason="MuJoCo 3 has no log setting")
def test_log_file_keeps_mujocos_warnings(hand, box, tmp_path, monkeypatch):
    """``log_file`` appends MuJoCo's warnings to the file named; null (the default) to none."""
    monkeypatch.chdir(tmp_path)
    log = tmp_path / "logs" / "mujoco.txt"
    log.parent.mkdir()
    try:
        with create_simulator("mujoco", hand, {**_DIVERGING, "log_file": str(log)}) as sim:
            sim.load_object(box)
            out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
            assert not sim.hold(out, np.full(3, 1e4), HoldConfig(timestep=0.05)).held
        assert "unstable" in log.read_text()
    finally:
        create_simulator("mujoco", hand).close()  # back to the default: no log file
    assert mujoco.MjLogConfig.get().logto_file is False
    for bad in ("", 3):
        with pytest.raises(ConfigError, match="sim.log_file must be a file path or null"):
            create_simulator("mujoco", hand, {"log_file": bad})


def test_the_shipped_config_holds_the_defaults():
    """conf/sim/mujoco.yaml (the Hydra ``sim`` node) lists every option with the code's default."""
    from importlib.resources import files

    import yaml

    from gkb_sim_mujoco.backend import DEFAULT_OPTIONS

    cfg = yaml.safe_load(files("gkb_sim_mujoco.conf").joinpath("sim/mujoco.yaml").read_text())
    assert cfg.pop("name") == "mujoco"
    assert cfg.keys() == DEFAULT_OPTIONS.keys()
    for k, v in DEFAULT_OPTIONS.items():
        assert cfg[k] == (pytest.approx(v) if not isinstance(v, (str, bool)) else v), k


def _grasp_set(sim, kind):
    """Executed grasps (and the finger forces to hold them with) of varied poses and forces."""
    out = []
    if kind == "box":
        for dz, spread, f in ((0.0, 0.3, 10.0), (0.01, 0.3, 0.3), (-0.01, 0.0, 10.0), (0.02, 0.5, 0.02),
                              (0.0, 0.0, 3.0), (0.015, 1.0, 10.0), (-0.02, 0.3, 1.0)):
            X = side_pose(0.025, 0.02)
            X[2, 3] += dz
            out.append((sim.execute(X, spread, np.full(3, 10.0)), np.full(3, f)))
        out.append((sim.execute(make_pose(p=(0.0, 0.0, -0.4)), 0.0, np.full(3, 10.0)), np.full(3, 10.0)))
    else:
        for dx, dy, f in ((0.0, 0.0, 10.0), (0.0, 0.0, 0.02), (0.004, 0.0, 10.0), (0.0, -0.004, 5.0),
                          (-0.004, 0.003, 10.0), (0.0, 0.0, 1.0)):
            X_WH = make_pose(np.diag([1.0, -1.0, -1.0]), (dx, -0.04 + dy, 0.145))
            out.append((sim.execute(X_WH, 0.0, np.full(3, 10.0)), np.array([f, f, 0.8 * f])))
    return out


def test_hold_many_gives_the_sequential_verdicts(hand, box, mug):
    """hold_many (one rollout a grasp, on 1 and 2 threads) steps as hold() does: the very
    verdicts, figures and final joints, to the bit."""
    cfgs = (HoldConfig(), HoldConfig(settle_steps=0, sample_every=3, directions=["+z", "-y"], disturbance=2.0))
    n = 0
    for obj, kind in ((box, "box"), (mug, "mug")):
        with create_simulator("mujoco", hand) as sim:
            sim.load_object(obj)
            cases = _grasp_set(sim, kind)
            if kind == "box":  # and a grasp moved 15 mm sideways into the box: it fails at the start
                o, f = cases[0]
                X = np.array(o.X_WH)
                X[1, 3] += 0.015
                cases.insert(1, (dataclasses.replace(o, X_WH=X), f))
                assert sim.hold(*cases[1]).failed_phase == "start"
            outs, forces = [o for o, _ in cases], [f for _, f in cases]
            held: list[bool] = []
            for cfg in cfgs:
                ref = [sim.hold(o, f, cfg) for o, f in cases]
                held = held or [r.held for r in ref]  # under the default config
                for threads in (1, 2):
                    sim.set_hand(make_pose(p=(0.0, 0.0, -0.4)), hand.open_configuration(0.0))
                    got = sim.hold_many(outs, forces, cfg, threads=threads)
                    np.testing.assert_array_equal(sim.X_WH, make_pose(p=(0.0, 0.0, -0.4)))  # the hand as it was
                    assert len(got) == len(ref)
                    for g, r in zip(got, ref):
                        np.testing.assert_equal(dataclasses.asdict(g), dataclasses.asdict(r))  # NaN == NaN here
                np.testing.assert_allclose(sim.object_pose(), sim.X_WO, atol=1e-12)  # nothing moved
                if cfg.max_settle_displacement is not None:
                    assert any(r.failed_phase == "settle" for r in ref) and any(r.held for r in ref), (
                        kind, [r.failed_phase for r in ref])
            with pytest.raises(ConfigError, match="hold.sample_every"):  # it would never end
                sim.hold_many(outs, forces, HoldConfig(sample_every=0))
            with pytest.raises(ConfigError, match="forces"):
                sim.hold_many(outs, [np.full(3, np.nan)] * len(outs))
            n += len(cases)
            assert any(held) and not all(held), (kind, held)
    assert n >= 12


def test_hold_many_falls_back_to_hold_on_a_diverging_rollout(hand, box, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo 3 appends its warnings to ./MUJOCO_LOG.TXT
    opts = dict(_DIVERGING)
    with create_simulator("mujoco", hand, opts) as sim:
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        cfg = HoldConfig(timestep=0.05)
        got, = sim.hold_many([out], [np.full(3, 1e4)], cfg)
        ref = sim.hold(out, np.full(3, 1e4), cfg)
        assert not got.held and "unstable" in got.reason
        assert (got.failed_phase, got.reason, got.steps) == (ref.failed_phase, ref.reason, ref.steps)


@pytest.mark.parametrize("option,geom", [("primitive_boxes", "mjGEOM_BOX"), ("primitive_cylinders", "mjGEOM_CYLINDER")])
def test_a_box_or_cylinder_piece_is_its_geom_and_holds_as_its_mesh(hand, box, option, geom):
    """What collides in the dynamics is the primitive; the mesh stays for the distance
    queries; the primitive has the piece's volume and holds as the mesh does."""
    from gkb.testing import assert_holds_alike, box_grasp_holds

    obj = box if option == "primitive_boxes" else build_object(
        ObjectSpec(name="can", shape="cylinder", radius=0.03, height=0.15, material="metal", weight=0.15), hand)
    prim_t, mesh_t = int(getattr(mujoco.mjtGeom, geom)), int(mujoco.mjtGeom.mjGEOM_MESH)
    for on, colliding in ((True, prim_t), (False, mesh_t)):
        with create_simulator("mujoco", hand, {option: on}) as s:
            s.load_object(obj)
            m = s.model
            mine = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("gkb_object").id]
            assert {int(m.geom_type[g]) for g in mine if m.geom_contype[g]} == {colliding}
            assert [int(m.geom_type[g]) for g in s._pieces] == [mesh_t]  # the close measures the mesh
            if on:
                g = next(g for g in mine if m.geom_type[g] == prim_t)
                size = m.geom_size[g]
                volume = 8 * np.prod(size) if option == "primitive_boxes" else np.pi * size[0] ** 2 * 2 * size[1]
                assert volume == pytest.approx(obj.pieces[0].volume)
    as_prim = box_grasp_holds("mujoco", hand, obj, {option: True})
    as_mesh = box_grasp_holds("mujoco", hand, obj, {option: False})
    assert_holds_alike(as_prim, as_mesh, 0.25 * HoldConfig().max_displacement)


def test_a_cylinder_piece_on_its_side_gets_its_pose(hand, tmp_path):
    """A user's can mesh lying along a slanted axis, off the origin: the cylinder geom has
    the piece's axis, centre, radius and length."""
    from gkb.testing import slanted_can

    obj, X_OC = slanted_can(hand, tmp_path)
    with create_simulator("mujoco", hand) as s:
        s.load_object(obj)
        m = s.model
        g = next(g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, m.geom_quat[g])
        assert abs(R.reshape(3, 3)[:, 2] @ X_OC[:3, 2]) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(m.geom_pos[g], X_OC[:3, 3] - obj.com, atol=1e-6)  # in the body frame
        assert m.geom_size[g][1] == pytest.approx(0.06, abs=1e-6)
        assert 0.03 * np.cos(np.pi / 48) < m.geom_size[g][0] < 0.03


@pytest.mark.parametrize("offset", [1.0, 10.0])
def test_a_mesh_drawn_far_from_its_origin_holds_as_at_it(hand, box, offset):
    """A user's mesh metres from its own origin (an assembly's coordinates): the body frame is
    at the centre of mass, so the hold test moves it as it moves the same box at the origin
    (with the body frame at O, 1 m away moved it 3x as far and 10 m threw it)."""
    from gkb.objects import make_object
    from gkb.testing import assert_holds_alike, box_grasp_holds

    shift = [offset, 0.0, 0.0]
    far = make_object(box.mesh.copy().apply_translation(shift), name="far", weight=box.weight,
                      material=box.material.name, max_volume=hand.max_graspable_volume)
    far.pieces = [p.copy().apply_translation(shift) for p in box.pieces]
    np.testing.assert_allclose(far.com, np.asarray(box.com) + shift, atol=1e-9)
    assert_holds_alike(box_grasp_holds("mujoco", hand, box), box_grasp_holds("mujoco", hand, far), 1e-4)


def test_hold_many_judges_a_step_that_warned_as_hold_does(hand, tmp_path, monkeypatch):
    """A step on which MuJoCo warns (here: an unstable servo) is an unstable pose to hold()
    even where its state is finite; hold_many's rollouts record that step as any other, so
    they must see the warning from the step after it, the test's last step included. The
    hand is where it was afterwards, whichever way each grasp was judged."""
    monkeypatch.chdir(tmp_path)  # MuJoCo 3 appends its warnings to ./MUJOCO_LOG.TXT
    box = build_object(ObjectSpec(name="box", shape="box", extents=[0.05, 0.05, 0.1], material="wood", weight=0.2),
                       hand)
    X_WH = np.array([[-0.3406579299511778, 0.762980855102635, 0.5493745439208394, -0.02828825054516149],
                     [0.22397573269596013, -0.5016445561067499, 0.8355762146517633, -0.04302527223222164],
                     [0.913119403979943, 0.4076922295988896, 0.0, -0.004042152551712769], [0.0, 0.0, 0.0, 1.0]])
    opts = {"kp": 1e6, "kv": 0.0, "armature": 0.0, "damping": 0.0, "integrator": "euler"}
    F = np.full(3, 10.0)
    with create_simulator("mujoco", hand, opts) as sim:
        sim.load_object(box)
        out = sim.execute(X_WH, 0.6, F)
        sim.set_hand(make_pose(p=(0.0, 0.0, -0.5)), np.zeros(hand.n_joints))
        X0, q0 = sim.X_WH.copy(), sim.q.copy()
        for cfg in (HoldConfig(timestep=0.05, settle_steps=0),
                    HoldConfig(timestep=0.05, settle_steps=0, gravity_steps=5, directions=[], max_displacement=0.45),
                    HoldConfig(timestep=0.05)):
            got, = sim.hold_many([out], [F], cfg, threads=1)
            np.testing.assert_array_equal(sim.X_WH, X0)
            np.testing.assert_array_equal(sim.q, q0)
            ref = sim.hold(out, F, cfg)
            sim.set_hand(X0, q0)
            assert not ref.held and "unstable" in ref.reason
            np.testing.assert_equal(dataclasses.asdict(got), dataclasses.asdict(ref))


def test_hold_many_refuses_what_it_cannot_run(hand, box):
    with create_simulator("mujoco", hand) as sim:
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        with pytest.raises(BackendError, match="a hold test needs an object: call load_object first"):
            sim.hold_many([out], [np.full(3, 10.0)])
        sim.load_object(box)
        out = sim.execute(side_pose(0.025, 0.02), 0.0, np.full(3, 10.0))
        for threads in (0, None, float("nan"), 1.5):
            with pytest.raises(ConfigError, match="threads must be a whole number >= 1"):
                sim.hold_many([out], [np.full(3, 10.0)], threads=threads)
        with pytest.raises(ConfigError, match="a list of forces, one per grasp"):
            sim.hold_many([out], 10.0)
        with pytest.raises(ConfigError, match="takes the GraspOutcome of an execute, not NoneType"):
            sim.hold_many([None], [np.full(3, 10.0)])
        with pytest.raises(ConfigError, match="hold: unknown setting"):
            sim.hold_many([out], [np.full(3, 10.0)], {"settle_step": 3})
        res, = sim.hold_many([out], [np.full(3, 10.0)], {"settle_steps": 3})  # a mapping of settings works
        assert res.steps == sim.hold(out, np.full(3, 10.0), HoldConfig(settle_steps=3)).steps


def test_a_subclass_under_another_name_speaks_as_itself(hand):
    """A third-party backend built on this one (registered as its own name) passes the
    contract kit's messages: they name the backend running, not 'mujoco'."""
    from gkb_sim_mujoco.backend import MujocoSimulator

    class Wrapped(MujocoSimulator):
        name = "wrapped"

    with Wrapped(hand) as sim:
        with pytest.raises(BackendError, match=r"^wrapped: dynamics_begin needs an object"):
            sim.dynamics_begin(np.zeros(hand.n_joints), np.ones(hand.n_joints), 0.004)
        with pytest.raises(BackendError, match=r"^wrapped: unknown hand link 'nope'"):
            sim.link_distances(["nope"], 0.05)
