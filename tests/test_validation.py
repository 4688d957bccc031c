"""The cross-simulator grasp set: seeded, built from the objects' geometry alone, and the
same grasps wherever it runs (every backend sees the palm touching, the fingers clear)."""

import numpy as np
import pytest

from gkb.approach import standoff_pose
from gkb.hold import G
from gkb.plugins import available_backends, create_simulator
from gkb.search import SearchConfig, approach_lines, palm_contact_pose
from gkb.sim import CloseSettings
from gkb.validation import (DEFAULT_OBJECTS, GraspSetConfig, ObjectGeometry, build_objects, compare,
                            default_grasp_set, palm_support_margin, palm_touching_pose)

TOL = CloseSettings().tolerance
CLEARANCE = 0.001


@pytest.fixture(scope="module")
def objects(hand):
    return build_objects(DEFAULT_OBJECTS, hand)


def same(a, b):
    return [(c.id, c.object, c.kind, c.line, c.spread, c.force, c.retreat) for c in a] == \
        [(c.id, c.object, c.kind, c.line, c.spread, c.force, c.retreat) for c in b] and \
        all(np.array_equal(x.X_OH, y.X_OH) for x, y in zip(a, b))


def test_the_same_seed_gives_the_same_set_and_another_seed_another(objects, hand):
    a = default_grasp_set(objects, 6, seed=0, clearance=CLEARANCE, hand=hand)
    assert same(a, default_grasp_set(objects, 6, seed=0, clearance=CLEARANCE, hand=hand))
    assert not same(a, default_grasp_set(objects, 6, seed=1, clearance=CLEARANCE, hand=hand))
    for obj in objects:  # half the grasps start with the palm touching, half backed off
        kinds = [c.kind for c in a if c.object == obj.name]
        assert kinds.count("palm") == 3 and kinds.count("retreat") == 3
    assert len({c.spread for c in a if c.kind == "palm"}) >= 3  # the spreads are mixed
    # an object's grasps do not depend on the other objects of the set
    assert same([c for c in a if c.object == "mug"], default_grasp_set(objects[2:], 6, seed=0, clearance=CLEARANCE,
                                                                       hand=hand))


def test_the_set_is_built_without_any_backend(objects, hand, monkeypatch):
    import gkb.plugins

    def refuse(*a, **k):
        raise AssertionError("the grasp set must not consult a backend")

    monkeypatch.setattr(gkb.plugins, "create_simulator", refuse)
    monkeypatch.setattr(gkb.plugins, "backends", refuse)
    assert len(default_grasp_set(objects, 4, seed=3, hand=hand)) == 12


def test_the_margins_of_the_set(objects, hand):
    cfg = GraspSetConfig()
    cases = default_grasp_set(objects, 8, seed=2, clearance=CLEARANCE, hand=hand)
    by = {o.name: o for o in objects}
    for c in cases:
        obj = by[c.object]
        assert 2.0 * obj.weight * G - 1e-9 <= c.force <= cfg.force_range[1]
        if c.kind == "palm":
            assert c.retreat == 0.0
            assert palm_support_margin(ObjectGeometry(obj), hand, c.X_OH, obj.com) >= cfg.min_support
        else:
            assert c.retreat > 0.0


def test_the_palm_supports_the_box_on_a_face_not_on_an_end_edge(objects, hand):
    box = objects[0]
    geom = ObjectGeometry(box)
    lines = {label: (d, p) for d, p, label in approach_lines(box, SearchConfig(face_positions=1))}

    def margin(label):
        d, p = lines[label]
        X = palm_touching_pose(geom, hand, standoff_pose(box.mesh.vertices, d, 0.0, 0.0, through_O=p), 0.0)
        return palm_support_margin(geom, hand, X, box.com)

    assert margin("face+w(0,0)") > 0.02  # flat on a 60 x 150 mm face, the centre of mass over it
    assert margin("edgelw(+1,+1)") < -0.02  # on an edge of the end face: it pivots about the edge
    assert margin("edgewh(+1,+1)") >= 0.0  # on a long edge: the centre of mass right above it


@pytest.mark.parametrize("backend", available_backends())
def test_every_backend_sees_the_palm_touching_and_the_fingers_clear(objects, hand, backend):
    """The starts are where the set says in every backend: a palm grasp's palm is within the
    close's stop tolerance of the object, every other link of the open hand clear of it, so
    no backend backs the hand off; and the palm pose from numpy is the search's own."""
    cases = default_grasp_set(objects, 4, seed=0, clearance=CLEARANCE, hand=hand)
    others = [n for n in hand.link_names if n != hand.base_link]
    sim = create_simulator(backend, hand)
    with sim:
        for obj in objects:
            sim.load_object(obj)
            for c in (c for c in cases if c.object == obj.name):
                X_WH = sim.X_WO @ c.X_OH
                assert not sim.hand_in_collision(X_WH, hand.open_configuration(c.spread))
                sim.set_hand(X_WH, hand.open_configuration(c.spread))
                assert sim.link_distances(others, distmax=0.01, obstacles=False).min() >= CLEARANCE - 1e-6
                palm = float(sim.link_distances([hand.base_link], distmax=1.0, obstacles=False)[0])
                if c.kind == "palm":
                    assert 0.0 <= palm < TOL, (c.id, palm)
                    X = palm_contact_pose(sim, X_WH)
                    assert X is not None
                    assert abs((X[:3, 3] - X_WH[:3, 3]) @ X_WH[:3, 2]) < TOL
                else:
                    assert palm >= c.retreat - TOL


def test_compare_reports_agreement_held_fractions_and_time(hand):
    def run(sim, held, t):
        grasps = [{"id": f"g{i}", "kind": k, "start": np.eye(4).tolist(), "held": h, "joints": [0.0] * 8,
                   "epsilon": 0.1, "displacement": 0.001, "centroids": {"palm": [0.0, 0.0, 0.0]}}
                  for i, (k, h) in enumerate(zip(["palm", "palm", "retreat", "retreat"], held))]
        return {"sim": sim, "available": True, "reason": "", "grasps": grasps, "time_s": t}

    report = compare([run("a", [True, True, False, False], 1.0), run("b", [True, True, True, False], 2.0)], hand)
    p = report["pairs"]["a-b"]
    assert p["agreement"] == 0.75 and p["agreement_by_kind"] == {"palm": 1.0, "retreat": 0.5}
    assert p["disagreements"] == ["g2"]
    assert report["held"]["b"]["fraction"] == 0.75 and report["held"]["b"]["by_kind"]["retreat"] == [1, 2]
    assert report["time_s"] == {"a": 1.0, "b": 2.0}


def test_held_fractions_are_of_the_grasps_simulated_and_instability_is_named(hand):
    """A grasp a backend could not simulate is no dropped grasp; hold tests that went unstable
    are the engine's failure, which the report's warnings say."""
    from gkb.validation import _warnings

    def g(i, held, **kw):
        return {"id": f"g{i}", "kind": "palm", "start": np.eye(4).tolist(), "held": held, "joints": [0.0] * 8,
                "epsilon": 0.1, "displacement": 0.001, "centroids": {"palm": [0.0, 0.0, 0.0]}, **kw}

    a = [g(0, True), g(1, True), g(2, False), g(3, False)]
    b = [g(0, True), g(1, False, failed=True, failed_phase="simulate", reason="RuntimeError: boom"),
         g(2, False, failed_phase="settle", reason="simulation unstable (non-finite pose)"), g(3, False)]
    report = compare([{"sim": s, "available": True, "reason": "", "grasps": gs, "time_s": 1.0}
                      for s, gs in (("a", a), ("b", b))], hand)
    h = report["held"]["b"]
    assert (h["held"], h["simulated"], h["not_simulated"], h["unstable"]) == (1, 3, 1, 1)
    assert h["fraction"] == pytest.approx(1 / 3)
    warnings = "\n".join(_warnings(report))
    assert "b could not simulate 1 of its 4 grasps" in warnings
    assert "b: the simulation went unstable (non-finite or thrown object) in 1 of its 3 hold tests" in warnings


def test_the_clearance_test_stays_a_lower_bound_on_a_piece_of_thousands_of_vertices():
    """On a round piece of 10,242 vertices only some separating axes are tried: the gap it
    gives never exceeds the true distance, and it comes near it."""
    import trimesh

    from gkb.validation import MAX_AXES, _box_piece_gap

    R_s = 0.05
    ball = trimesh.creation.icosphere(subdivisions=5, radius=R_s)
    piece = {"V": np.asarray(ball.vertices), "N": np.asarray(ball.face_normals),
             "D": np.asarray(ball.vertices[ball.edges_unique[:, 1]] - ball.vertices[ball.edges_unique[:, 0]]),
             "c": np.zeros(3)}
    assert len(piece["N"]) > 100 * MAX_AXES
    depth = R_s - float(np.min(np.einsum("ij,ij->i", ball.face_normals, ball.triangles[:, 0])))  # facets inside
    rng = np.random.default_rng(0)
    h = np.array([0.01, 0.02, 0.005])
    for _ in range(40):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        c = rng.normal(size=3)
        c *= rng.uniform(0.05, 0.09) / np.linalg.norm(c)
        # the box's distance to the sphere; to the polyhedron it is at most ``depth`` more
        q = R @ np.clip(R.T @ (-c), -h, h) + c  # the box's point nearest the centre
        true = np.linalg.norm(q) - R_s
        got = _box_piece_gap(c, R, h, piece)
        assert got <= true + depth + 1e-12
        if true > 0.002:
            assert got > true - 0.003, (got, true)


def test_an_open_round_mesh_gets_a_grasp_set(hand, tmp_path):
    """CoACD's manifold preprocessing makes one 'convex' piece of 12,000 vertices of an
    icosphere with a hole; the piece is cut down and the grasp set is built from it."""
    import trimesh

    from gkb.catalog import ObjectSpec, build_object
    from gkb.decompose import MAX_PIECE_VERTICES

    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    ball.update_faces(np.arange(len(ball.faces)) >= 20)  # a hole: not watertight
    path = tmp_path / "open_ball.stl"
    ball.export(path)
    obj = build_object(ObjectSpec(name="open_ball", shape="mesh", mesh=str(path), material="plastic"), hand,
                       cache_dir=tmp_path / "cache")
    assert obj.pieces and all(len(p.vertices) <= MAX_PIECE_VERTICES for p in obj.pieces)
    cases = default_grasp_set([obj], per_object=4, hand=hand)
    assert 1 <= len(cases) <= 4


def test_a_heavy_object_gets_the_largest_force_and_a_warning(hand, caplog):
    from gkb.catalog import ObjectSpec, build_object

    heavy = build_object(ObjectSpec(name="ingot", shape="box", extents=[0.06, 0.06, 0.15], material="metal",
                                    weight=2.0), hand)
    with caplog.at_level("WARNING", logger="gkb.validation"):
        cases = default_grasp_set([heavy], per_object=4, hand=hand)
    assert cases and all(c.force == 20.0 for c in cases)
    assert any("ingot (2 kg) would need 39.2 N a finger" in r.getMessage() for r in caplog.records), caplog.text


def test_a_grasp_set_short_of_what_was_asked_says_so():
    """An object with fewer candidates than task.per_object makes a smaller set: the report's
    description of the set gives the grasps it has, not only the number asked for."""
    from gkb.validation import _describe_set

    short = _describe_set({"objects": ["box", "lego"], "per_object": 24, "seed": 0, "grasps": 36})
    assert "24 grasps an object" in short and "36 grasps in all" in short
    assert "in all" not in _describe_set({"objects": ["box", "lego"], "per_object": 24, "seed": 0, "grasps": 48})
