"""The search's nearest pose has the palm touching the object, and small objects need it.

The close holds the object still, so when the fingers close over an object shorter than
they are, all their contacts press it towards the palm: force closure needs the palm's
contact, which only the pose where the palm touches the object gives. On the analytic
sphere backend first, then on MuJoCo with a rod 20 mm across.
"""

import re

import numpy as np
import pytest
import trimesh

from fakes import SphereSim

from gkb.catalog import ObjectSpec, build_object
from gkb.objects import make_object
from gkb.plugins import available_backends
from gkb.search import SearchConfig, palm_contact_pose, search
from gkb.sim import CloseSettings
from gkb.transforms import make_pose, rot_x

R = 0.0255  # a ball of 51 mm: shorter than the fingers (125 mm), it sits inside the closed hand
TOL = CloseSettings().tolerance


@pytest.fixture()
def ball(hand):
    s = SphereSim(hand, {"radius": R})
    obj = make_object(trimesh.creation.icosphere(subdivisions=3, radius=R), name="ball", weight=0.072,
                      material="plastic", max_volume=hand.max_graspable_volume)
    s.load_object(obj)
    return s


def palm_distance(sim, X_WH):
    sim.set_hand(X_WH, sim.hand.open_configuration(0.0))
    return float(sim.link_distances([sim.hand.base_link], distmax=1.0)[0])


def top_down(z):
    return make_pose(rot_x(np.pi), (0.0, 0.0, z))


@pytest.mark.parametrize("clearance", [0.02, 0.0, -0.003])
def test_palm_contact_pose_touches_along_the_approach(ball, clearance):
    X0 = top_down(R + clearance)
    X = palm_contact_pose(ball, X0)
    assert X is not None
    assert 0.0 <= palm_distance(ball, X) < TOL
    # on the same line, same orientation: only moved along the approach (z of H)
    np.testing.assert_allclose(X[:3, :3], X0[:3, :3])
    np.testing.assert_allclose(X[:2, 3], X0[:2, 3], atol=1e-12)
    assert X[2, 3] == pytest.approx(R, abs=TOL)


def test_palm_contact_pose_is_none_when_the_palm_passes_beside(ball):
    assert palm_contact_pose(ball, make_pose(rot_x(np.pi), (0.3, 0.0, R + 0.01))) is None


def test_nearest_search_pose_has_the_palm_touching(ball):
    cfg = SearchConfig(face_positions=1, edges=False, rolls_deg=[0.0], max_steps=1, spread_step_deg=45.0)
    seen = []
    execute = ball.execute

    def recording(X_WH, spread, forces, settings=None):
        seen.append(palm_distance(ball, X_WH))
        return execute(X_WH, spread, forces, settings)

    ball.execute = recording
    search(ball, ball.obj, cfg)
    assert seen and all(0.0 <= d < TOL for d in seen)


def test_a_small_ball_is_grasped_only_with_the_palm(ball):
    base = dict(face_positions=1, edges=False, rolls_deg=[0.0], max_steps=3, spread_step_deg=45.0)
    touching = search(ball, ball.obj, SearchConfig(**base))
    assert len(touching.grasps) > 0
    for g in touching.grasps:
        out = ball.execute(ball.X_WO @ g.X_OH, g.spread, g.forces)
        assert "palm" in {c.link for c in out.contacts}
    # the same search with the nearest pose a retreat step away: the fingers wrap the ball
    # over the top and press it towards a palm that is not there
    apart = search(ball, ball.obj, SearchConfig(**base, start_clearance=0.005))
    assert apart.executed > 0 and max(apart.epsilons) == 0.0 and not apart.grasps


def test_start_clearance_must_not_be_negative():
    from gkb.errors import ConfigError

    with pytest.raises(ConfigError, match="start_clearance"):
        SearchConfig(start_clearance=-0.001).validate()


@pytest.mark.parametrize("kwargs, needle", [
    ({"spread_step_deg": float("nan")}, "search.spread_step_deg must be a finite number"),
    ({"force_max": float("inf")}, "search.force_max must be a finite number"),
    ({"retreat_step": float("nan")}, "search.retreat_step must be a finite number"),
    ({"max_steps": 2.5}, "search.max_steps must be a whole number >= 1"),
    ({"rolls_deg": 0.0}, "search.rolls_deg must be a non-empty list"),
    ({"rolls_deg": []}, "search.rolls_deg must be a non-empty list"),
    ({"rolls_deg": [float("nan")]}, "search.rolls_deg must be a non-empty list"),
    ({"epsilon_threshold": -1.0}, "search.epsilon_threshold must be >= 0"),
    ({"epsilon_threshold": float("nan")}, "search.epsilon_threshold must be a finite number"),
    ({"edges": "yes"}, "search.edges must be true or false"),
    ({"force_step": 1e-9}, "the force grid from 1 to 20 in steps of 1e-09 has more than 10000 values"),
])
def test_search_settings_no_search_can_run_are_one_line_errors(kwargs, needle):
    """They had surfaced mid-search as numpy's errors, or run a search of no execution."""
    from gkb.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(needle)):
        SearchConfig(**kwargs).validate()


def test_a_search_spread_beyond_the_hands_is_refused_before_it_runs(ball):
    from gkb.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape("search.spread_max_deg (720 deg)")):
        search(ball, ball.obj, SearchConfig(spread_max_deg=720.0))


@pytest.mark.skipif("mujoco" not in available_backends(), reason="needs the MuJoCo backend")
def test_thin_rod_gets_good_grasps_on_mujoco(hand):
    from gkb.plugins import create_simulator

    rod = build_object(ObjectSpec(name="rod", shape="cylinder", radius=0.01, height=0.15, material="plastic",
                                  weight=0.05), hand)
    cfg = SearchConfig(face_positions=1, edges=False, rolls_deg=[0.0, 90.0], max_steps=1, spread_step_deg=30.0)
    with create_simulator("mujoco", hand, {}) as sim:
        sim.load_object(rod)
        r = search(sim, rod, cfg)
        assert r.grasps, f"no good grasp of {r.executed} executed (epsilon max {max(r.epsilons, default=0):.3f})"
        for g in r.grasps:
            out = sim.execute(sim.X_WO @ g.X_OH, g.spread, g.forces)
            assert "palm" in {c.link for c in out.contacts}
