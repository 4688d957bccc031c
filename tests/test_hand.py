"""The Barrett description, its forward kinematics and the generated URDF/MJCF."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from gkb.hands import get_hand
from gkb.hands.generate import generated_files
from gkb.resources import hand_asset


def test_generated_assets_match_the_description(hand):
    for fname, text in generated_files(hand).items():
        kind = "urdf" if fname.endswith(".urdf") else "mjcf"
        on_disk = hand_asset(hand.name, kind).read_text()
        assert on_disk == text, f"{fname} drifted from the description: run python -m gkb.hands.generate"


def test_urdf_lists_every_link_and_joint_with_limits(hand):
    root = ET.fromstring(generated_files(hand)["barrett.urdf"])
    assert {l.get("name") for l in root.iter("link")} == set(hand.link_names)
    joints = {j.get("name"): j for j in root.iter("joint")}
    assert set(joints) == set(hand.joint_names)
    for name in hand.joint_names:
        lim = joints[name].find("limit")
        assert float(lim.get("lower")) == pytest.approx(hand.joint(name).lower)
        assert float(lim.get("upper")) == pytest.approx(hand.joint(name).upper)
    total = sum(float(l.find("inertial/mass").get("value")) for l in root.iter("link"))
    assert 1.0 < total < 1.3  # the BH8-280 weighs about 1.1-1.2 kg


def test_barrett_figures(hand):
    deg = np.rad2deg
    assert deg(hand.joint("f1_proximal").upper) == pytest.approx(140)
    assert deg(hand.joint("f1_distal").upper) == pytest.approx(48)
    assert deg(hand.spread_limits[1]) == pytest.approx(180)
    assert all(f.coupling == pytest.approx(1 / 3) for f in hand.fingers)
    assert [f.name for f in hand.fingers] == ["f1", "f2", "f3"]
    assert hand.max_graspable_volume == pytest.approx(np.prod(hand.max_graspable_extents))


def test_fk_places_the_fingers_where_the_description_says(hand):
    X = hand.fk(hand.open_configuration(0.0))
    np.testing.assert_allclose(X["f1_proximal"][:3, 3], [0.025, 0.05, 0.01], atol=1e-12)
    np.testing.assert_allclose(X["f2_proximal"][:3, 3], [-0.025, 0.05, 0.01], atol=1e-12)
    np.testing.assert_allclose(X["f3_proximal"][:3, 3], [0.0, -0.05, 0.01], atol=1e-12)
    # open fingers point along the palm normal; the distal links rest bent 42 deg inwards
    assert X["f3_distal"][:3, 2] @ [0, 0, 1] == pytest.approx(np.cos(np.deg2rad(42)))
    assert X["f3_distal"][:3, 2][1] > 0 and X["f1_distal"][:3, 2][1] < 0


def test_spread_turns_f1_and_f2_to_face_each_other(hand):
    X = hand.fk(hand.open_configuration(np.pi / 2))
    np.testing.assert_allclose(X["f1_proximal"][:3, 3], [0.075, 0.0, 0.01], atol=1e-12)
    np.testing.assert_allclose(X["f2_proximal"][:3, 3], [-0.075, 0.0, 0.01], atol=1e-12)
    # closing direction (+y of each finger frame) of F1 points to -x, F2 to +x
    np.testing.assert_allclose(X["f1_proximal"][:3, 1], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(X["f2_proximal"][:3, 1], [1, 0, 0], atol=1e-12)


def test_closing_a_finger_moves_its_tip_towards_the_palm_centre(hand):
    q = hand.open_configuration(0.0)
    tip0 = hand.fk(q)["f3_distal"][:3, 3]
    q[hand.joint_index("f3_proximal")] = 1.0
    tip1 = hand.fk(q)["f3_distal"][:3, 3]
    assert tip1[1] > tip0[1]  # F3 sits at -y and closes towards +y


def test_open_configuration_rejects_a_spread_outside_the_limits(hand):
    with pytest.raises(ValueError, match="spread"):
        hand.open_configuration(4.0)


def test_unknown_hand_is_a_one_line_error():
    from gkb.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown hand 'nope'; known: barrett"):
        get_hand("nope")


def test_mjcf_parses_with_the_same_tree(hand):
    root = ET.fromstring(generated_files(hand)["barrett.xml"])
    bodies = [b.get("name") for b in root.iter("body")]
    assert bodies == hand.link_names
    assert [j.get("name") for j in root.find("worldbody").iter("joint")] == hand.joint_names
    assert [a.get("joint") for a in root.find("actuator")] == hand.joint_names


def test_forces_and_spreads_are_numbers_not_text_or_truth_values():
    """'10' and True had passed as a force, '0' as a spread; a column of forces is the forces."""
    from gkb.errors import ConfigError
    from gkb.hands import get_hand

    hand = get_hand("barrett")
    for bad in ("10", [True, 1.0, 1.0], ["1", "2", "3"], np.array([True, False, True])):
        with pytest.raises(ConfigError, match="forces must be numbers"):
            hand.finger_forces(bad)
    for bad in ("0", True):
        with pytest.raises(ConfigError, match="spread must be a number"):
            hand.check_spread(bad)
    np.testing.assert_array_equal(hand.finger_forces(np.array([[1.0], [2.0], [3.0]])), [1.0, 2.0, 3.0])
