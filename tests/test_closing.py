"""The core's kinematic close and hold protocol, on an analytic sphere backend."""

import numpy as np
import pytest
import trimesh

from fakes import SphereSim

from gkb.hold import HoldConfig, drive_targets, hold_test
from gkb.objects import make_object
from gkb.sim import CloseSettings
from gkb.transforms import make_pose, rot_x

R = 0.03

@pytest.fixture()
def sim(hand):
    s = SphereSim(hand, {"radius": R})
    obj = make_object(trimesh.creation.icosphere(subdivisions=3, radius=R), name="ball", weight=0.1,
                      material="plastic", max_volume=hand.max_graspable_volume)
    s.load_object(obj)
    return s

def top_down(clearance):
    return make_pose(rot_x(np.pi), (0.0, 0.0, R + clearance))

def test_fingers_close_until_they_touch(sim, hand):
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    assert not out.failed
    sim.set_hand(out.X_WH, out.joints)
    d = sim.link_distances(hand.link_names, distmax=1.0)
    # every finger stopped touching the sphere: some link of it within the tolerance, none inside
    for f in hand.fingers:
        links = list(f.proximal_links + f.distal_links)
        dd = [d[hand.link_names.index(l)] for l in links]
        assert min(dd) < CloseSettings().tolerance + 1e-9
    assert d.min() > -1e-9
    assert out.epsilon > 0.0
    assert {c.link.split("_")[0] for c in out.contacts} >= {"f1", "f2", "f3"}

def test_distal_follows_the_coupling_until_breakaway(sim, hand):
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    for f in hand.fingers:
        qp = out.joints[hand.joint_index(f.proximal_joint)]
        qd = out.joints[hand.joint_index(f.distal_joint)]
        stopped_prox = any(l in out.stopped_links for l in f.proximal_links)
        if stopped_prox:  # broke away: the distal closed further than the coupling says
            assert qd >= f.coupling * qp - 1e-9
        else:
            assert qd == pytest.approx(f.coupling * qp, abs=1e-9)

def test_spread_does_not_move_while_closing(sim, hand):
    out = sim.execute(top_down(0.02), 0.7, np.full(3, 10.0))
    assert hand.spread_of(out.joints) == pytest.approx(0.7)

def test_nothing_to_touch_closes_to_the_limits(sim, hand):
    out = sim.execute(make_pose(p=(0, 0, -1.0)), 0.0, np.full(3, 10.0))
    assert not out.contacts and out.epsilon == 0.0
    for f in hand.fingers:
        assert out.joints[hand.joint_index(f.distal_joint)] == pytest.approx(hand.joint(f.distal_joint).upper)

def test_start_in_penetration_is_a_failed_grasp(sim):
    out = sim.execute(top_down(-0.01), 0.0, np.full(3, 10.0))
    assert out.failed and "penetration" in out.reason
    res = hold_test(sim, out, np.full(3, 10.0))
    assert not res.held and res.failed_phase == "execute"

def test_drive_targets_push_at_the_grasp_force(sim, hand):
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    target, limits = drive_targets(sim, out, np.full(3, 4.0), squeeze=0.3)
    for f in hand.fingers:
        i = hand.joint_index(f.proximal_joint)
        assert target[i] == pytest.approx(min(out.joints[i] + 0.3, hand.joint(f.proximal_joint).upper))
        # the torque is the force times a lever between 1 cm and the finger's length
        assert 4.0 * 0.01 <= limits[i] <= 4.0 * 0.14
    # twice the force, twice the torque (below the joints' effort limits)
    _, limits2 = drive_targets(sim, out, np.full(3, 8.0), squeeze=0.3)
    i = hand.joint_index("f3_proximal")
    assert limits2[i] == pytest.approx(2 * limits[i])

def test_a_force_past_a_joints_effort_pushes_with_the_effort_and_says_so_once(sim, hand, caplog):
    import gkb.hold

    gkb.hold._CAPPED.clear()
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    efforts = np.array([hand.joint(n).effort for n in hand.joint_names])
    with caplog.at_level("WARNING", logger="gkb.hold"):
        _, limits = drive_targets(sim, out, np.full(3, 1e6), squeeze=0.3)
        drive_targets(sim, out, np.full(3, 1e6), squeeze=0.3)
    moved = [hand.joint_index(n) for f in hand.fingers for n in (f.proximal_joint, f.distal_joint)]
    np.testing.assert_array_equal(limits[moved], efforts[moved])
    said = [r for r in caplog.records if "needs more torque" in r.getMessage()]
    assert len(said) == len(moved), said  # once a joint, not once a hold test
    assert all(r.levelname == "WARNING" and "beyond the finger's rated 20 N" in r.getMessage() for r in said)


def test_hold_settings_are_checked_before_a_step(sim):
    from gkb.errors import ConfigError

    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    with pytest.raises(ConfigError, match="hold.sample_every must be a whole number of steps >= 1, got 0"):
        hold_test(sim, out, np.full(3, 10.0), HoldConfig(sample_every=0))
    with pytest.raises(ConfigError, match="hold.max_rotation_deg must be a finite number > 0, got nan"):
        hold_test(sim, out, np.full(3, 10.0), HoldConfig(max_rotation_deg=float("nan")))


def _scripted(sim, fn):
    sim.script = lambda t: fn(t)

def test_hold_protocol_held_when_the_object_stays(sim):
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    res = hold_test(sim, out, np.full(3, 10.0), HoldConfig())
    cfg = HoldConfig()
    assert res.held and res.failed_phase == ""
    assert [p["phase"] for p in res.phases] == ["gravity"] + [f"force {d}" for d in cfg.directions]
    assert res.steps == cfg.settle_steps + cfg.gravity_steps + len(cfg.directions) * cfg.disturbance_steps

def test_hold_protocol_ignores_settling_and_names_the_failed_phase(sim):
    cfg = HoldConfig()
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    start_load = cfg.settle_steps + cfg.gravity_steps  # the object slips once the +x force starts

    def pose(t):
        settle = min(t, cfg.settle_steps) * 0.0005  # 15 mm while settling: not judged
        slip = max(0, t - start_load) * 0.002
        return make_pose(p=(slip, 0.0, -settle))

    _scripted(sim, pose)
    res = hold_test(sim, out, np.full(3, 10.0), cfg)
    assert not res.held and res.failed_phase == "force +x"
    assert res.displacement > cfg.max_displacement
    assert res.settle_displacement == pytest.approx(0.015) and res.settle_rotation == pytest.approx(0.0, abs=1e-7)
    # judged where asked: the grasp that would hold is not the one executed
    strict = HoldConfig(max_settle_displacement=0.01)
    res = hold_test(sim, out, np.full(3, 10.0), strict)
    assert (res.held, res.failed_phase, res.reason) == (False, "settle", "object moved 15.0 mm while the fingers settled")
    assert res.steps == cfg.settle_steps and res.joints is not None
    res = hold_test(sim, out, np.full(3, 10.0), HoldConfig(max_settle_displacement=0.02, max_settle_rotation_deg=5.0))
    assert res.failed_phase == "force +x"

def test_hold_protocol_reports_rotation_and_instability(sim):
    out = sim.execute(top_down(0.02), 0.0, np.full(3, 10.0))
    _scripted(sim, lambda t: make_pose(rot_x(0.0 if t <= 30 else 0.5)))
    res = hold_test(sim, out, np.full(3, 10.0))
    assert not res.held and "turned" in res.reason and res.failed_phase == "gravity"
    _scripted(sim, lambda t: np.full((4, 4), np.nan) if t > 40 else np.eye(4))
    res = hold_test(sim, out, np.full(3, 10.0))
    assert not res.held and "unstable" in res.reason
