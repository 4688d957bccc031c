"""Grasping novel objects with the knowledge base and learning from them (gkb.novel,
gkb.scene, task=grasp, the main job): the geometry alone, then the real MuJoCo backend on
meshes gkb did not make (pybullet_data's mug) and on generated ones, bad input, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
import yaml

from gkb.catalog import ObjectSpec, build_object
from gkb.errors import ConfigError
from gkb.gkbtypes import ForceTable, ObjectType
from gkb.grasp import Grasp
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.novel import (
    Candidate,
    GraspSettings,
    _box_entry,
    candidates_for,
    check_graspable,
    grasp_novel,
    learn,
    planner_force,
    transfer_grasp,
)
from gkb.plugins import available_backends, create_simulator
from gkb.scene import Scene, boxes_overlap, hand_boxes, support_for
from gkb.search import SearchConfig
from gkb.sim import Obstacle
from gkb.store import GraspStore
from gkb.train import ClusterConfig, train_object
from gkb.transforms import look_at, make_pose, rot_x, rot_z

from clihelp import gkb, one_line_error

HAND = get_hand("barrett")
needs_mujoco = pytest.mark.skipif("mujoco" not in available_backends(), reason="needs the MuJoCo backend")
QUICK = SearchConfig(retreat_step=0.01, max_steps=13, spread_step_deg=30.0)


# ----------------------------------------------------------------------------------------
# Geometry


def test_box_entry_and_transfer_keep_the_palm_gap():
    half = np.array([0.05, 0.03, 0.02])
    assert _box_entry(np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, -1.0]), half) == pytest.approx(0.08)
    assert _box_entry(np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 1.0]), half) is None  # pointing away
    assert _box_entry(np.array([0.2, 0.0, 0.1]), np.array([0.0, 0.0, -1.0]), half) is None  # passing by
    # a top-down grasp 5 mm above a 40 mm tall box, carried to a box twice as tall
    X = make_pose(look_at([0.0, 0.0, -1.0]), [0.01, 0.0, 0.025])
    Y = transfer_grasp(X, [0.1, 0.06, 0.04], [0.1, 0.06, 0.08])
    assert np.allclose(Y[:3, :3], X[:3, :3])
    assert Y[2, 3] == pytest.approx(0.045) and Y[0, 3] == pytest.approx(0.01)  # 5 mm above the new top
    assert np.allclose(transfer_grasp(X, [0.1, 0.06, 0.04], [0.1, 0.06, 0.04]), X)
    # scaled across: a point at 1/3 of the face stays at 1/3
    Z = transfer_grasp(X, [0.1, 0.06, 0.04], [0.2, 0.06, 0.04])
    assert Z[0, 3] == pytest.approx(0.02)


def _type_with(grasps, extents=(0.1, 0.06, 0.04), material="wood", weight=0.2) -> ObjectType:
    return ObjectType.from_training_object(
        {"length": extents[0], "width": extents[1], "height": extents[2], "size": 0.3, "weight": weight},
        material=material, pregrasps=grasps, rng=0, name="t")


def test_candidates_are_the_pregrasps_and_their_half_turns_best_first():
    g1 = Grasp(make_pose(look_at([0.0, 0.0, -1.0]), [0.0, 0.0, 0.03]), 0.1, np.full(3, 4.0), epsilon=0.1)
    g2 = Grasp(make_pose(look_at([-1.0, 0.0, 0.0]), [0.06, 0.0, 0.0]), 0.2, np.full(3, 6.0), epsilon=0.2)
    t = _type_with([g1, g2])
    obj = build_object(ObjectSpec(name="b", shape="box", extents=[0.06, 0.1, 0.04]), HAND, decompose=False)
    cs = candidates_for(t, obj)
    assert len(cs) == 8 and [c.index for c in cs[:4]] == [1, 1, 1, 1] and cs[0].flip == 0  # 4 symmetries
    assert cs[0].least_force == 6.0 and cs[0].stored_epsilon == 0.2
    # every candidate's approach points at the object's box, from outside it
    for c in cs:
        X_BH = np.linalg.inv(obj.obb.X_OB) @ c.X_OH
        gap = _box_entry(X_BH[:3, 3], X_BH[:3, 2], obj.obb.extents / 2)
        assert gap is not None and gap == pytest.approx(0.01, abs=1e-6)  # as on the type's box
        assert np.linalg.det(c.X_OH[:3, :3]) == pytest.approx(1.0)
    assert len(candidates_for(t, obj, symmetric=False)) == 2


def test_box_symmetries_map_the_box_onto_itself():
    from gkb.novel import box_symmetries

    for extents, n in (([0.1, 0.06, 0.04], 4), ([0.109, 0.082, 0.081], 8), ([0.07, 0.07, 0.07], 24)):
        syms = box_symmetries(extents)
        assert len(syms) == n and np.allclose(syms[0], np.eye(4))
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.array(extents) / 2
        for F in syms:
            assert np.linalg.det(F[:3, :3]) == pytest.approx(1.0)
            moved = corners @ F[:3, :3].T
            # every moved corner lands on a corner (within the tolerance of the near-equal sides)
            d = np.min(np.linalg.norm(moved[:, None, :] - corners[None], axis=2), axis=1)
            assert d.max() <= 0.1 * max(extents)


def test_boxes_overlap_agrees_with_sampling():
    rng = np.random.default_rng(1)
    for _ in range(200):
        Xa = make_pose(rot_z(rng.uniform(0, 6)) @ rot_x(rng.uniform(0, 6)), rng.uniform(-1, 1, 3) * 0.08)
        Xb = make_pose(rot_x(rng.uniform(0, 6)), rng.uniform(-1, 1, 3) * 0.08)
        ha, hb = rng.uniform(0.01, 0.05, 3), rng.uniform(0.01, 0.05, 3)
        sat = bool(boxes_overlap(Xa[None], ha[None], Xb[None], hb[None])[0, 0])
        pts = (rng.uniform(-1, 1, (20000, 3)) * ha) @ Xa[:3, :3].T + Xa[:3, 3]
        inside = np.all(np.abs((pts - Xb[:3, 3]) @ Xb[:3, :3]) <= hb, axis=1)
        if inside.any():
            assert sat  # a sampled common point: they overlap
    # far apart and touching
    I = np.eye(4)[None]
    assert not boxes_overlap(I, np.full((1, 3), 0.01), make_pose(p=[0.1, 0, 0])[None], np.full((1, 3), 0.01))[0, 0]
    assert boxes_overlap(I, np.full((1, 3), 0.01), make_pose(p=[0.019, 0, 0])[None], np.full((1, 3), 0.01))[0, 0]


def test_boxes_overlap_in_batches_as_pair_by_pair():
    rng = np.random.default_rng(2)
    Xa = np.asarray([make_pose(rot_z(rng.uniform(0, 6)) @ rot_x(rng.uniform(0, 6)), rng.uniform(-1, 1, 3) * 0.1)
                     for _ in range(60)])
    Xb = np.asarray([make_pose(rot_x(rng.uniform(0, 6)), rng.uniform(-1, 1, 3) * 0.1) for _ in range(7)])
    ha, hb = rng.uniform(0.005, 0.05, (60, 3)), rng.uniform(0.005, 0.08, (7, 3))
    for margin in (0.0, 0.01, -0.002):
        batch = boxes_overlap(Xa, ha, Xb, hb, margin)
        pairs = [[bool(boxes_overlap(Xa[i:i + 1], ha[i:i + 1], Xb[j:j + 1], hb[j:j + 1], margin)[0, 0])
                  for j in range(7)] for i in range(60)]
        assert batch.tolist() == pairs and 0 < batch.sum() < batch.size
    # two thin bars crossed at 45 deg whose world-aligned boxes overlap, their own faces apart
    bar = np.array([[0.05, 0.005, 0.005]])
    a, b = make_pose(rot_z(np.pi / 4), [0.0, 0.0, 0.0]), make_pose(rot_z(np.pi / 4), [0.02, -0.02, 0.0])
    assert not boxes_overlap(a[None], bar, b[None], bar)[0, 0]
    assert boxes_overlap(a[None], bar, make_pose(rot_z(-np.pi / 4), [0.02, -0.02, 0.0])[None], bar)[0, 0]


def test_free_start_backs_off_from_a_table_and_reports_a_blocked_approach():
    obj = build_object(ObjectSpec(name="b", shape="box", extents=[0.05, 0.05, 0.06]), HAND, decompose=False)
    X_WO = make_pose(p=[0.0, 0.0, 0.03])  # resting on z = 0
    table = support_for(np.asarray(obj.mesh.vertices) + [0, 0, 0.03])
    assert table.X_WB[2, 3] + 0.5 * table.extents[2] == pytest.approx(0.0)
    scene = Scene(X_WO, [table])
    q = HAND.open_configuration(0.0)
    top = make_pose(look_at([0.0, 0.0, -1.0]), [0.0, 0.0, 0.065])  # palm 5 mm above the top
    assert Scene(X_WO).free_start(HAND, top, q) == 0.0
    d = scene.free_start(HAND, top, q)
    assert d is not None and d > 0.0  # the open fingers reach past the 60 mm box into the table
    Xh, hh = hand_boxes(HAND, _back(top, d), q)
    assert not boxes_overlap(Xh, hh, *scene.boxes).any()
    from_below = make_pose(look_at([0.0, 0.0, 1.0]), [0.0, 0.0, -0.005])
    assert scene.free_start(HAND, from_below, q) is None  # through the table


def _back(X, d):
    Y = X.copy()
    Y[:3, 3] -= Y[:3, 2] * d
    return Y


def test_object_inside_an_obstacle_and_objects_the_hand_cannot_grasp_are_refused():
    obj = build_object(ObjectSpec(name="b", shape="box", extents=[0.05, 0.05, 0.06]), HAND, decompose=False)
    cube = Obstacle("cube", make_pose(p=[0.04, 0.0, 0.0]), extents=(0.05, 0.05, 0.05))
    with pytest.raises(ConfigError, match="obstacle 'cube'.*reaches"):
        Scene(np.eye(4), [cube]).check_object(obj)
    Scene(make_pose(p=[0.2, 0, 0]), [cube]).check_object(obj)  # clear of it
    big = build_object(ObjectSpec(name="crate", shape="box", extents=[0.3, 0.2, 0.2]), HAND, decompose=False)
    with pytest.raises(ConfigError, match="larger than the barrett hand can grasp"):
        check_graspable(big, HAND)
    tiny = build_object(ObjectSpec(name="bead", shape="box", extents=[0.008, 0.006, 0.005]), HAND, decompose=False)
    with pytest.raises(ConfigError, match="shorter than"):
        check_graspable(tiny, HAND)
    check_graspable(obj, HAND)


def test_a_wrong_scale_is_told_the_scales_that_fit(tmp_path):
    """The hint names the object.scale of each unit the mesh may be drawn in at which it fits
    the hand, whatever scale was given (a 60 x 50 x 40 mm box drawn in mm)."""
    mesh = tmp_path / "block_mm.stl"
    trimesh.creation.box(extents=[60.0, 50.0, 40.0]).export(mesh)
    msgs = {}
    for scale in (0.01, 0.005, 1e-5):  # (at scale 1 the mesh is refused when read: 60 m long)
        obj = build_object(ObjectSpec(name="block", shape="mesh", mesh=str(mesh), scale=scale), HAND, decompose=False)
        with pytest.raises(ConfigError) as err:
            check_graspable(obj, HAND)
        msgs[scale] = str(err.value)
    assert "object.scale=0.001 if it is in mm" in msgs[0.005] and "object.scale is 0.005 now" in msgs[0.005]
    assert "object.scale=0.001 if it is in mm" in msgs[0.01] and "object.scale is 0.01 now" in msgs[0.01]
    assert "object.scale=0.001 if it is in mm" in msgs[1e-5] and "shorter than" in msgs[1e-5]
    for m in msgs.values():  # at 10x or 25x its size in mm it does not fit
        assert "in cm" not in m and "in inches" not in m


def test_objects_wider_than_the_hand_but_graspable_by_a_part_or_across_are_not_refused(caplog):
    import logging

    mug = build_object(ObjectSpec(name="mug", shape="mug"), HAND, decompose=False)  # 115 x 100 x 82 mm, a handle
    with caplog.at_level(logging.WARNING, logger="gkb.novel"):
        check_graspable(mug, HAND)
    assert "wider than the 94 mm" in caplog.text and "'mug'" in caplog.text
    caplog.clear()
    bottle = build_object(ObjectSpec(name="bottle", shape="cylinder", radius=0.04, height=0.3), HAND, decompose=False)
    assert bottle.size > 1  # a bigger box than the hand encloses, held across its body
    with caplog.at_level(logging.WARNING, logger="gkb.novel"):
        check_graspable(bottle, HAND)
    assert caplog.text == ""
    in_cm = build_object(ObjectSpec(name="box_cm", shape="box", extents=[0.6, 0.5, 0.5]), HAND, decompose=False)
    with pytest.raises(ConfigError, match=r"box_cm.*more than 2 x the 94 mm.*a mesh in other units\? object.scale="):
        check_graspable(in_cm, HAND)


def test_the_force_follows_weight_and_friction_or_the_look_up_table():
    t = _type_with([], material="wood", weight=0.2)
    c = Candidate(np.eye(4), 0.0, None, 0.1, 4.0, 0, 0)
    s = GraspSettings(force_safety=1.0)
    heavy = build_object(ObjectSpec(name="h", shape="box", extents=[0.05, 0.05, 0.06], weight=0.4, material="wood"),
                         HAND, decompose=False)
    f, how = planner_force(t, c, heavy, weight_known=True, material_known=True, table=None, settings=s, hand=HAND)
    assert f == pytest.approx(8.0) and how == "weight and material"  # twice the weight, twice the force
    slippery = build_object(ObjectSpec(name="g", shape="box", extents=[0.05, 0.05, 0.06], weight=0.2,
                                       material="glass"), HAND, decompose=False)
    f2, _ = planner_force(t, c, slippery, weight_known=True, material_known=True, table=None, settings=s, hand=HAND)
    assert f2 > 4.0  # less friction, more force
    table = ForceTable()
    table.add(0.15, "wood", 7.0)
    f3, how3 = planner_force(t, c, heavy, weight_known=False, material_known=True, table=table, settings=s, hand=HAND)
    assert f3 == pytest.approx(7.0) and how3.startswith("look-up table")
    f4, _ = planner_force(t, c, heavy, weight_known=True, material_known=True, table=None,
                          settings=GraspSettings(force_safety=100.0), hand=HAND)
    assert f4 == max(f.force_limit for f in HAND.fingers)  # capped at the hand's limit


def test_an_empty_base_is_refused():
    obj = build_object(ObjectSpec(name="b", shape="box", extents=[0.05, 0.05, 0.06]), HAND, decompose=False)

    class NoSim:
        hand = HAND
        X_WO = np.eye(4)

    with pytest.raises(ConfigError, match="train first"):
        grasp_novel(NoSim(), obj, [], Scene())


@needs_mujoco
def test_the_planners_refuse_an_object_the_simulator_does_not_hold(base):
    """A box loaded and a cylinder asked for: grasp_novel had grasped the box and said "good";
    with no object the search ran all its executions and the planner its whole budget."""
    from gkb.search import search

    box = build_object(ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], weight=0.3), HAND)
    cyl = build_object(ObjectSpec(name="can", shape="cylinder", radius=0.03, height=0.15, weight=0.2), HAND)
    with GraspStore(base, readonly=True) as st:
        types = st.types()
    with create_simulator("mujoco", HAND) as sim:
        with pytest.raises(ConfigError, match="grasp_novel: the simulator has no object: sim.load_object"):
            grasp_novel(sim, cyl, types)
        with pytest.raises(ConfigError, match="search: the simulator has no object"):
            search(sim, cyl, QUICK)
        sim.load_object(box)
        with pytest.raises(ConfigError, match="grasp_novel: the simulator holds object 'box', not 'can'"):
            grasp_novel(sim, cyl, types)
        with pytest.raises(ConfigError, match="search: the simulator holds object 'box', not 'can'"):
            search(sim, cyl, QUICK)


# ----------------------------------------------------------------------------------------
# On MuJoCo


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A store with one type trained on a 70 mm wood cube (a quick search), and its sim."""
    if "mujoco" not in available_backends():
        pytest.skip("needs the MuJoCo backend")
    path = tmp_path_factory.mktemp("kb") / "kb.sqlite"
    cube = build_object(ObjectSpec(name="cube", shape="box", extents=[0.07, 0.07, 0.07], weight=0.3,
                                   material="wood"), HAND)
    with create_simulator("mujoco", HAND) as sim:
        sim.load_object(cube)
        res = train_object(sim, cube, QUICK, HoldConfig(), ClusterConfig(), rng=0)
    assert res.type is not None
    with GraspStore(path) as st:
        res.type.id = st.save_type(res.type, force_sample=(0.3, "wood", res.force))
    return path


@pytest.fixture
def kb(base, tmp_path):
    """A copy of the trained base that a test may change."""
    path = tmp_path / "kb.sqlite"
    path.write_bytes(base.read_bytes())
    return path


@needs_mujoco
def test_a_similar_box_is_grasped_in_a_few_steps_and_joins_the_type(kb):
    path = kb
    block = build_object(ObjectSpec(name="block", shape="box", extents=[0.075, 0.068, 0.066], weight=0.32,
                                    material="wood"), HAND)
    with GraspStore(path) as st:
        types = st.types()
        with create_simulator("mujoco", HAND) as sim:
            sim.load_object(block)
            r = grasp_novel(sim, block, types, settings=GraspSettings(), hold=HoldConfig(),
                            force_table=st.force_table())
            assert r.good and r.held and r.epsilon >= 0.03 and r.type["name"] == "cube"
            assert r.adjustment_steps <= 20 and r.evaluations == r.adjustment_steps + 1
            # the grasp as reported is the grasp: executed again it is as good and holds
            out = sim.execute(sim.X_WO @ r.grasp.X_OH, r.grasp.spread, r.grasp.forces)
            assert out.epsilon == pytest.approx(r.epsilon, rel=1e-6)
            assert sim.hold(out, r.grasp.forces, HoldConfig()).held
        summary = learn(st, r, block, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                        settings=GraspSettings(), search_cfg=QUICK)
        assert summary["action"] == "joined" and summary["new_type"] is None
        t = st.get_type(types[0].id)
        assert t.n_objects == 2 and t.stats["absorbed"] == ["block"] and st.count_types() == 1
        assert 10 <= len(t.pregrasps) <= 15
        assert t.shape_mean[0] == pytest.approx((0.07 + 0.075) / 2, abs=1e-3)
        # what it taught is kept as least forces: the planner's safety factor comes off, so the
        # next object is not given it twice (nor once more for each object learned)
        f_used = float(np.max(r.grasp.forces))
        taught = [v for vals in st.force_table().cells().values() for v in vals]
        assert any(v == pytest.approx(f_used / GraspSettings().force_safety) for v in taught), (f_used, taught)
        assert not any(v == pytest.approx(f_used) for v in taught)
        # the type's own grasps were carried from its old mean box to the new one: each keeps
        # its palm's gap to the type's box (the box the next object's candidates are read in)
        carried = {tuple(np.round(transfer_grasp(g.X_OH, types[0].shape_mean, t.shape_mean).ravel(), 9)): g
                   for g in types[0].pregrasps}
        kept_old = 0
        for g in t.pregrasps:
            was = carried.get(tuple(np.round(g.X_OH.ravel(), 9)))
            if was is None:  # one of the block's grasps
                assert np.max(g.forces) == pytest.approx(f_used * (t.weight_mean / 0.32) / GraspSettings().force_safety)
                continue
            kept_old += 1
            p, a = g.X_OH[:3, 3], g.X_OH[:3, 2]
            p0, a0 = was.X_OH[:3, 3], was.X_OH[:3, 2]
            gap0, gap1 = _box_entry(p0, a0, 0.5 * types[0].shape_mean), _box_entry(p, a, 0.5 * t.shape_mean)
            assert (gap0 is None) == (gap1 is None) and (gap0 is None or gap1 == pytest.approx(gap0, abs=1e-9))
        assert kept_old > 0 and summary["kept_new_grasps"] == len(t.pregrasps) - kept_old
        # another process that read the base before this join joins the same object: both
        # joins are kept (it absorbs into the type as stored, not as it read it)
        again = learn(st, r, block, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                      settings=GraspSettings(), search_cfg=QUICK)
        t = st.get_type(types[0].id)
        assert again["action"] == "joined" and again["n_objects"] == 3
        assert t.n_objects == 3 and t.stats["absorbed"] == ["block", "block"] and st.count_types() == 1


def _grasped(st, obj):
    """The store's types, and ``obj`` grasped with them on MuJoCo."""
    types = st.types()
    with create_simulator("mujoco", HAND) as sim:
        sim.load_object(obj)
        return types, grasp_novel(sim, obj, types, settings=GraspSettings(), hold=HoldConfig(),
                                  force_table=st.force_table())


@needs_mujoco
def test_a_join_into_a_type_that_changed_meanwhile_learns_nothing(kb):
    """The types were read, the object grasped, and meanwhile another process (an import with
    task.replace=true) gave the type's id to another type: the object does not join that one."""
    from gkb.store import StoreError

    block = build_object(ObjectSpec(name="block", shape="box", extents=[0.075, 0.068, 0.066], weight=0.32,
                                    material="wood"), HAND)
    with GraspStore(kb) as st:
        types, r = _grasped(st, block)
        assert r.good
        other = ObjectType.from_dict(types[0].to_dict())
        other.name, other.material = "steel can", "metal"
        st.replace_type(other)
        before = st.get_type(types[0].id).to_dict()
        cube = build_object(ObjectSpec(name="cube", shape="box", extents=[0.07, 0.07, 0.07], weight=0.3,
                                       material="wood"), HAND)
        with pytest.raises(ConfigError, match="learn: the result is of object 'block', not of 'cube'"):
            learn(st, r, cube, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                  settings=GraspSettings(), search_cfg=QUICK)
        with pytest.raises(StoreError, match=f"object type {types[0].id} changed while 'block' was grasped "
                                             r"\(it is 'steel can' now, and the object does not join it\)"):
            learn(st, r, block, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                  settings=GraspSettings(), search_cfg=QUICK)
        assert st.get_type(types[0].id).to_dict() == before and st.count_types() == 1


@needs_mujoco
def test_a_join_condenses_with_the_cluster_weights_and_grasps_imported_without_joints(kb, monkeypatch):
    """Joining re-clusters the type's grasps as training clustered them (train.cluster.weights),
    and a type whose grasps came without joints (task=import allows it) still takes the new
    object's grasps: the set clusters on pose and spread."""
    import gkb.cluster

    from dataclasses import replace

    seen = []
    condense = gkb.cluster.condense_grasps

    def spy(grasps, *a, **k):
        seen.append((k.get("weights"), [g.joints is None for g in grasps]))
        return condense(grasps, *a, **k)

    monkeypatch.setattr(gkb.cluster, "condense_grasps", spy)
    block = build_object(ObjectSpec(name="block", shape="box", extents=[0.075, 0.068, 0.066], weight=0.32,
                                    material="wood"), HAND)
    with GraspStore(kb) as st:
        tid = st.types()[0].id

        def bare(t):
            t.pregrasps = [replace(g, joints=None) for g in t.pregrasps]
            return t

        st.modify_type(tid, bare)
        types = st.types()
        with create_simulator("mujoco", HAND) as sim:
            sim.load_object(block)
            r = grasp_novel(sim, block, types, settings=GraspSettings(), hold=HoldConfig(),
                            force_table=st.force_table())
        assert r.good
        weights = {"approach": 3.0, "joints": 0.0}
        summary = learn(st, r, block, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                        settings=GraspSettings(), search_cfg=QUICK, cluster=ClusterConfig(weights=weights))
        assert summary["action"] == "joined", summary
        assert seen and seen[-1][0] == weights and all(seen[-1][1])
        t = st.get_type(tid)
        assert t.n_objects == 2 and 1 <= len(t.pregrasps) <= 15
        assert any(g.joints is None for g in t.pregrasps) or summary["kept_new_grasps"] == len(t.pregrasps)


def test_types_founded_by_grasp_runs_draw_their_own_seed_samples():
    """task=grasp grasp.learn=true seeds a type it founds from the run's seed, the base's size
    and the object: two objects learned one after the other do not share their seed draws
    (their deviations relative to their means), and a run repeated on the same base does."""
    from gkb.tasks.grasp import _learning_rng

    a = build_object(ObjectSpec(name="a", shape="box", extents=[0.06, 0.05, 0.12], weight=0.3, material="wood"), HAND)
    b = build_object(ObjectSpec(name="b", shape="box", extents=[0.08, 0.07, 0.1], weight=0.5, material="wood"), HAND)

    def relative(obj, n_types, seed=0):
        t = ObjectType.from_training_object(obj, rng=_learning_rng(seed, [None] * n_types, obj))
        return np.array([t.size_std / t.size_mean, t.weight_std / t.weight_mean])

    assert not np.allclose(relative(a, 1), relative(b, 1))  # two objects, one base
    assert not np.allclose(relative(a, 1), relative(a, 2))  # one object name, a base that grew
    assert not np.allclose(relative(a, 1), relative(a, 1, seed=1))
    np.testing.assert_array_equal(relative(a, 1), relative(a, 1))


@needs_mujoco
def test_other_material_founds_a_new_type_and_an_obstacle_blocks_its_side(kb):
    path = kb
    mug = build_object(ObjectSpec(name="mug", shape="mug", weight=0.25, material="ceramic"), HAND)  # pybullet_data's
    X_WO = make_pose(p=[0.0, 0.0, 0.0])
    wall = Obstacle("wall", make_pose(p=[0.0, 0.0, -0.12]), extents=(0.4, 0.4, 0.02))  # below, clear of the mug
    scene = Scene(X_WO, [wall])
    scene.check_object(mug)
    with GraspStore(path) as st:
        types = st.types()
        with create_simulator("mujoco", HAND) as sim:
            sim.load_object(mug, X_WO)
            sim.add_obstacle(wall)
            r = grasp_novel(sim, mug, types, scene, settings=GraspSettings(budget=60), hold=HoldConfig())
        assert r.blocked > 0  # approaches from below pass through the wall
        if r.outcome is not None:
            Xh, hh = hand_boxes(HAND, r.outcome.X_WH, HAND.open_configuration(r.outcome.spread))
            assert not boxes_overlap(Xh, hh, *scene.boxes).any()
        before = st.count_types()
        summary = learn(st, r, mug, types, hand=HAND, train_sim=lambda: create_simulator("mujoco", HAND),
                        settings=GraspSettings(), search_cfg=QUICK, rng=0,
                        run={"task": "grasp", "backend": "mujoco", "hand": HAND.name, "config": {"grasp": {"budget": 60}}})
        assert summary["action"] == "new type" and summary["new_type"] == "mug"
        assert st.count_types() == before + 1
        new = st.get_type(summary["type_id"])
        assert new.material == "ceramic" and new.stats["created_from"] == "novel object" and new.pregrasps
        # the run that made it: what it was, where the object came from, finished with it
        run_id = st.con.execute("SELECT run_id FROM types WHERE id = ?", (summary["type_id"],)).fetchone()[0]
        run = next(x for x in st.runs() if x["id"] == run_id)
        assert run["task"] == "grasp" and run["backend"] == "mujoco" and run["finished"] is not None
        assert run["source"] == str(mug.source) and run["config"] == {"grasp": {"budget": 60}}


@needs_mujoco
@pytest.mark.parametrize("mesh,scale,material", [("duck.obj", 0.05, "plastic"), ("soccerball.obj", 0.08, "plastic"),
                                                 ("teddy2_VHACD_CHs.obj", 0.1, "wood")])
def test_meshes_gkb_did_not_make_are_grasped_from_the_base(base, mesh, scale, material, monkeypatch, tmp_path):
    """pybullet_data's duck (texture seams), soccer ball (many faces) and teddy (V-HACD's
    overlapping hulls in one file), at hand size: decomposed, classified to the cube, and a
    carried pregrasp holds."""
    data = pytest.importorskip("pybullet_data")
    monkeypatch.setenv("GKB_CACHE_DIR", str(tmp_path))  # decomposed here, whatever the user's cache holds
    monkeypatch.setenv("GKB_COACD_MEMORY", "1")  # the teddy's first attempt fails sooner (the others need < 0.1 GiB)
    obj = build_object(ObjectSpec(name=mesh.split(".")[0], shape="mesh", mesh=f"{data.getDataPath()}/{mesh}",
                                  scale=scale, material=material), HAND)
    assert len(obj.pieces) >= 1
    with GraspStore(base, readonly=True) as st:
        with create_simulator("mujoco", HAND) as sim:
            sim.load_object(obj)
            r = grasp_novel(sim, obj, st.types(), settings=GraspSettings(), hold=HoldConfig(),
                            force_table=st.force_table())
            assert r.good and r.held, r.reason
            out = sim.execute(sim.X_WO @ r.grasp.X_OH, r.grasp.spread, r.grasp.forces)
            assert out.epsilon == pytest.approx(r.epsilon, rel=1e-6) and sim.hold(out, r.grasp.forces, HoldConfig()).held


@needs_mujoco
def test_a_failing_learning_leaves_the_store_as_it_was(kb):
    path = kb
    block = build_object(ObjectSpec(name="block", shape="box", extents=[0.06, 0.06, 0.07], weight=0.3,
                                    material="wood"), HAND)
    with GraspStore(path) as st:
        types = st.types()
        before = st.to_dict()["types"]

        class Broken:
            def __enter__(self):
                raise RuntimeError("engine lost")

            def __exit__(self, *a):
                return False

        from gkb.novel import NovelResult

        r = NovelResult({}, {"id": types[0].id}, [], False, None, None, None, 0.0, False, 0, 0, 0, 0.0, 0, 0, "")
        with pytest.raises(RuntimeError):
            learn(st, r, block, types, hand=HAND, train_sim=Broken, settings=GraspSettings())
        assert st.to_dict()["types"] == before


# ----------------------------------------------------------------------------------------
# The CLI


@needs_mujoco
def test_cli_grasp_writes_result_and_picture_and_refuses_bad_input(base, tmp_path):
    mesh = tmp_path / "block.stl"
    trimesh.creation.box(extents=[72.0, 68.0, 66.0]).export(mesh)  # millimetres
    store = tmp_path / "kb.sqlite"
    store.write_bytes(base.read_bytes())
    common = [f"store.path={store}", "object=mesh", f"object.mesh={mesh}", "object.material=wood",
              "hydra.run.dir=out"]
    r = gkb("task=grasp", *common, "object.scale=0.001", "object.weight=0.3", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "out" / "result.json").read_text())
    for key in ("object", "sim", "type", "new_type", "epsilon", "held", "adjustment_steps", "evaluations", "time_s",
                "decompose_s", "grasp"):
        assert key in doc
    assert doc["sim"] == "mujoco" and doc["type"]["name"] == "cube" and doc["held"] is True
    assert np.asarray(doc["grasp"]["X_OH"]).shape == (4, 4) and len(doc["grasp"]["forces"]) == 3
    assert (tmp_path / "out" / "grasp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "time to the first good grasp" in r.stdout
    # object.mesh alone means the mesh group: the default box's name, shape and weight do not apply
    r = gkb("task=grasp", f"store.path={store}", f"object.mesh={mesh}", "object.scale=0.001",
            "object.material=wood", "hydra.run.dir=out2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc2 = json.loads((tmp_path / "out2" / "result.json").read_text())
    assert doc2["object"]["name"] == "block" and doc2["object"]["weight"] != 0.3
    # bad input: one line, exit 2, the store untouched
    before = store.read_bytes()
    one_line_error(gkb("task=grasp", *common, "object.scale=0.005", cwd=tmp_path),
                   "larger than the barrett hand can grasp")
    one_line_error(gkb("task=grasp", *common, "object.scale=0.001",
                       "task.obstacles=[{name: cube, extents: [0.05, 0.05, 0.05], pose: {xyz: [0.0, 0.0, 0.0]}}]",
                       cwd=tmp_path), "obstacle 'cube'")
    one_line_error(gkb("task=grasp", *common[1:], f"store.path={tmp_path / 'none.sqlite'}", "object.scale=0.001",
                       cwd=tmp_path), "train first")
    assert not (tmp_path / "none.sqlite").exists()
    assert store.read_bytes() == before


@needs_mujoco
def test_main_job_end_to_end_on_a_small_set(tmp_path):
    novel = {
        "objects": [{"name": "block", "shape": "box", "extents": [0.075, 0.068, 0.066], "weight": 0.32,
                     "material": "wood"}],
        "support": {"extents": [0.6, 0.6, 0.3]},
        "scenes": [{"name": "block_wall", "object": "block", "pose": {"xyz": [0, 0, 0.033]},
                    "obstacles": [{"name": "cube", "extents": [0.05, 0.05, 0.05],
                                   "pose": {"xyz": [0.0, 0.09, 0.025]}}]}],
    }
    (tmp_path / "novel.yaml").write_text(yaml.safe_dump(novel))
    r = gkb("train.only=[fig3_wood_cube]", "search.retreat_step=0.01", "search.max_steps=13",
            "search.spread_step_deg=30", f"task.novel={tmp_path / 'novel.yaml'}", "hydra.run.dir=run",
            cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert [t["name"] for t in rep["training"]] == ["fig3_wood_cube"] and rep["training"][0]["train_s"] > 0
    n = rep["novel"][0]
    assert n["type"]["name"] == "fig3_wood_cube" and n["held"] and n["grasp_source"] == "knowledge base"
    assert n["scratch_evaluations"] >= 1 and rep["scenes"][0]["scene"] == "block_wall"
    assert rep["summary"]["objects_seen"] == 1 and rep["summary"]["types_before"] == 1
    assert (tmp_path / "run" / "report.md").read_text().startswith("# gkb main job on mujoco")
    assert (tmp_path / "run" / "block.png").exists()
    # the trained base is in store.path; what the run learned is in the run's copy
    with GraspStore(tmp_path / "gkb.mujoco.sqlite") as st:
        assert st.count_types() == 1 and st.types()[0].n_objects == 1
    with GraspStore(tmp_path / "run" / "gkb.sqlite") as st:
        assert st.types()[0].n_objects == 2


def test_an_object_refused_by_its_class_joins_the_nearest_type_of_its_material(tmp_path):
    from gkb.novel import NovelResult

    def grasps(n):
        rng = np.random.default_rng(n)
        return [Grasp(make_pose(look_at(rng.normal(size=3)), rng.uniform(-0.05, 0.05, 3)), float(rng.uniform(0, 1)),
                      np.full(3, 5.0), HAND.open_configuration(0.0), epsilon=float(rng.uniform(0.03, 0.2)))
                for _ in range(12)]

    def no_sim():
        raise AssertionError("joining needs no search")

    obj = build_object(ObjectSpec(name="bar", shape="box", extents=[0.1, 0.06, 0.04], weight=0.2, material="plastic"),
                       HAND, decompose=False)
    with GraspStore(tmp_path / "kb.sqlite") as st:
        wood = _type_with(grasps(1), extents=(0.1, 0.06, 0.04), material="wood", weight=0.2)
        plastic = _type_with(grasps(2), extents=(0.105, 0.062, 0.041), material="plastic", weight=0.2)
        wood.id, plastic.id = st.save_type(wood), st.save_type(plastic)
        types = st.types()
        g = Grasp(np.eye(4), 0.0, np.full(3, 6.0), HAND.open_configuration(0.0), epsilon=0.1)
        r = NovelResult({}, {"id": wood.id}, [], True, g, None, None, 0.1, True, 0, 1, 1, 0.01, 48, 0, "", [g])
        summary = learn(st, r, obj, types, hand=HAND, train_sim=no_sim, settings=GraspSettings())
        assert summary["action"] == "joined" and summary["type_id"] == plastic.id
        assert st.get_type(plastic.id).n_objects == 2 and st.get_type(wood.id).n_objects == 1
        # and without a type of its material that takes it, a new type would be trained
        r2 = replace_type_id(r, wood.id)
        with pytest.raises(AssertionError, match="no search"):
            learn(st, r2, build_object(ObjectSpec(name="glass bar", shape="box", extents=[0.1, 0.06, 0.04],
                                                  weight=0.2, material="glass"), HAND, decompose=False),
                  st.types(), hand=HAND, train_sim=no_sim, settings=GraspSettings())


def replace_type_id(r, tid):
    from dataclasses import replace

    return replace(r, type={"id": tid})


@needs_mujoco
@pytest.mark.slow
def test_main_job_on_the_paper_sets(tmp_path):
    """Plain `gkb`: the paper's training set trained, every novel object grasped and held, both
    scenes held, the report and a picture of every chosen grasp written (about 2 minutes)."""
    r = gkb("train.progress=none", "hydra.run.dir=run", cwd=tmp_path, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert len(rep["training"]) == 8 and all(t["train_s"] for t in rep["training"])
    names = [n["object"]["name"] for n in rep["novel"]]
    assert names == ["flask", "hammer", "icosahedron", "mug", "phone", "wine_glass"]
    assert all(n["held"] for n in rep["novel"]) and rep["summary"]["novel_good_from_kb"] >= 4
    assert all(sc["held"] for sc in rep["scenes"]) and len(rep["scenes"]) == 2
    for n in rep["novel"]:
        assert (tmp_path / "run" / n["picture"]).read_bytes()[:4] == b"\x89PNG"
    assert rep["summary"]["types_after"] > rep["summary"]["types_before"]


@needs_mujoco
def test_grasp_novel_refuses_what_task_grasp_refuses(base):
    """Through the API too: a 10 mm cube (the CLI refuses it) had been called well grasped, an
    object inside an obstacle ran the whole budget, bad settings and thresholds were taken."""
    cube = build_object(ObjectSpec(name="tiny", shape="box", extents=[0.01, 0.01, 0.01], weight=0.01), HAND)
    box = build_object(ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], weight=0.3), HAND)
    inside = Scene(obstacles=[Obstacle("slab", np.eye(4), extents=(0.02, 0.2, 0.2))])
    with GraspStore(base, readonly=True) as st:
        types = st.types()
    with create_simulator("mujoco", HAND) as sim:
        sim.load_object(cube)
        with pytest.raises(ConfigError, match="its longest side is 10.0 mm"):
            grasp_novel(sim, cube, types)
        sim.load_object(box)
        with pytest.raises(ConfigError, match="obstacle 'slab'"):
            grasp_novel(sim, box, types, inside)
        with pytest.raises(ConfigError, match="the scene's object pose X_WO must be a finite rigid 4x4"):
            grasp_novel(sim, box, types, Scene(X_WO=np.eye(3)))
        for kwargs, needle in (({"settings": {"budget": 5}}, "settings must be a gkb.novel.GraspSettings"),
                               ({"settings": GraspSettings(budget=2.5)}, "grasp.budget must be a whole number"),
                               ({"epsilon_threshold": float("nan")}, "epsilon_threshold must be a finite number"),
                               ({"epsilon_threshold": -1.0}, "epsilon_threshold must be a finite number >= 0")):
            with pytest.raises(ConfigError, match=needle):
                grasp_novel(sim, box, types, **kwargs)
        with pytest.raises(ConfigError, match="types must be a list of gkb.gkbtypes.ObjectType"):
            grasp_novel(sim, box, [t.to_dict() for t in types])
