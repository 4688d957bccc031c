"""The Barrett BH8-280 hand, described once; its URDF and MJCF are generated from this.

Three fingers and four degrees of freedom. Fingers F1 and F2 spread symmetrically about the
palm normal (one spread DoF, 0-180 deg), F3 (the thumb) does not spread. Each finger has a
proximal link (70 mm, 0-140 deg) and a distal link (55 mm) coupled at 1/3 of the proximal
angle on top of a 42 deg rest bend (0-48 deg); the TorqueSwitch lets the distal joint break
away and keep closing when the proximal link is stopped. The drive is a worm gear, not
back-drivable. Figures: GraspIt!'s Barrett model, jhu-lcsr/barrett_model, the Barrett wiki.

Hand frame H: origin at the centre of the palm surface, z the palm normal (the approach
direction), y from F3 towards F1/F2. F1/F2 spread axes at x = +-25 mm, y = 0; their proximal
joints sit 50 mm out along the knuckle (at spread 0: y = +50 mm); F3's proximal joint at
y = -50 mm. At spread 0 F1 and F2 close towards -y, facing F3; at 90 deg they face each other
along x; the spread turns F1 by -spread and F2 by +spread about z.

Geometry is boxes (palm, knuckles, links), which every engine collides exactly and fast. The
spread mechanism lies inside the palm: of each F1/F2 knuckle only the housing of the proximal
joint stands on the palm surface (12 mm).

The largest graspable box (the paper's size denominator): the opening between opposed finger
pads of the open hand (100 mm between the joint lines less two pad offsets of 3 mm) squared,
times the finger length (125 mm): 94 x 94 x 125 mm = 1.1 l.
"""

from __future__ import annotations

import numpy as np

from gkb.hand import BoxGeom, Finger, HandModel, Joint, Link
from gkb.transforms import make_pose, rot_x, rot_z

# dimensions in metres, masses in kg
PALM_SIZE = (0.09, 0.12, 0.08)  # x, y, z; the surface at z = 0, the wrist at z = -0.08
SPREAD_AXIS_X = 0.025  # F1 at +x, F2 at -x
KNUCKLE_ARM = 0.050  # spread axis to proximal joint
F3_Y = -0.050
JOINT_HEIGHT = 0.010  # proximal joints above the palm surface
PROXIMAL_LENGTH = 0.070
DISTAL_LENGTH = 0.055
PROXIMAL_BOX = (0.025, 0.020, PROXIMAL_LENGTH)  # width (x), thickness (y, the pad side +y), length
DISTAL_BOX = (0.022, 0.016, DISTAL_LENGTH)
KNUCKLE_BOX = (0.025, 0.025, 0.012)  # the proximal joint housing, on the palm
DISTAL_REST_BEND = np.deg2rad(42.0)
PROXIMAL_RANGE = (0.0, np.deg2rad(140.0))
DISTAL_RANGE = (0.0, np.deg2rad(48.0))
SPREAD_RANGE = (0.0, np.pi)
COUPLING = 1.0 / 3.0
MASS_PALM, MASS_KNUCKLE, MASS_PROXIMAL, MASS_DISTAL = 0.50, 0.14, 0.06, 0.04
FINGER_FORCE_LIMIT = 20.0  # N at the pads: +-1 N m fingertip torque at ~5 cm
PROXIMAL_EFFORT = 2.5  # N m, 20 N at the fingertip of a straight finger
DISTAL_EFFORT = 1.1
JOINT_VELOCITY = 1.0  # rad/s

# y faces towards the closing direction: the pad is the +y face of each finger link, 3 mm
# inside the joint line (the links' bulk lies outwards, as on the real fingers)
PAD_OFFSET = 0.003
OPENING = 2.0 * KNUCKLE_ARM - 2.0 * PAD_OFFSET


def _finger(prefix: str, parent: str, X_parent_base: np.ndarray, spread_axis_sign: float | None):
    """Links and joints of one finger. ``X_parent_base`` places the finger's base frame (on the
    spread axis for F1/F2, at the proximal joint's foot for F3): y towards the closing side."""
    links: list[Link] = []
    joints: list[Joint] = []
    if spread_axis_sign is not None:
        knuckle = f"{prefix}_knuckle"
        links.append(
            Link(
                knuckle,
                MASS_KNUCKLE,
                (BoxGeom(KNUCKLE_BOX, make_pose(p=(0.0, -KNUCKLE_ARM, KNUCKLE_BOX[2] / 2.0))),),
                com=(0.0, -KNUCKLE_ARM / 2.0, 0.0),
            )
        )
        joints.append(
            Joint(
                f"{prefix}_spread", parent, knuckle, (0.0, 0.0, spread_axis_sign), X_parent_base,
                SPREAD_RANGE[0], SPREAD_RANGE[1], PROXIMAL_EFFORT, JOINT_VELOCITY,
            )
        )
        base, X_base_prox = knuckle, make_pose(p=(0.0, -KNUCKLE_ARM, JOINT_HEIGHT))
    else:
        base, X_base_prox = parent, X_parent_base @ make_pose(p=(0.0, 0.0, JOINT_HEIGHT))
    prox, dist = f"{prefix}_proximal", f"{prefix}_distal"
    links.append(
        Link(prox, MASS_PROXIMAL, (BoxGeom(PROXIMAL_BOX, make_pose(p=(0.0, PAD_OFFSET - PROXIMAL_BOX[1] / 2, PROXIMAL_LENGTH / 2))),),
             com=(0.0, PAD_OFFSET - PROXIMAL_BOX[1] / 2, PROXIMAL_LENGTH / 2))
    )
    links.append(
        Link(dist, MASS_DISTAL, (BoxGeom(DISTAL_BOX, make_pose(p=(0.0, PAD_OFFSET - DISTAL_BOX[1] / 2, DISTAL_LENGTH / 2))),),
             com=(0.0, PAD_OFFSET - DISTAL_BOX[1] / 2, DISTAL_LENGTH / 2))
    )
    # closing turns z (the finger's length) towards +y: a rotation about -x
    joints.append(
        Joint(f"{prefix}_proximal", base, prox, (-1.0, 0.0, 0.0), X_base_prox,
              PROXIMAL_RANGE[0], PROXIMAL_RANGE[1], PROXIMAL_EFFORT, JOINT_VELOCITY)
    )
    joints.append(
        Joint(f"{prefix}_distal", prox, dist, (-1.0, 0.0, 0.0),
              make_pose(rot_x(-DISTAL_REST_BEND), (0.0, 0.0, PROXIMAL_LENGTH)),
              DISTAL_RANGE[0], DISTAL_RANGE[1], DISTAL_EFFORT, JOINT_VELOCITY)
    )
    finger = Finger(prefix, f"{prefix}_proximal", f"{prefix}_distal", (prox,), (dist,), COUPLING,
                    FINGER_FORCE_LIMIT)
    return links, joints, finger


def barrett_bh8_280() -> HandModel:
    """The Barrett BH8-280 as a :class:`~gkb.hand.HandModel`."""
    palm = Link("palm", MASS_PALM, (BoxGeom(PALM_SIZE, make_pose(p=(0.0, 0.0, -PALM_SIZE[2] / 2))),),
                com=(0.0, 0.0, -PALM_SIZE[2] / 2))
    links, joints, fingers = [palm], [], []
    # F1 at +x and F2 at -x face -y at spread 0 (yaw pi); the spread turns F1 by -s, F2 by +s
    for prefix, x, sign in (("f1", SPREAD_AXIS_X, -1.0), ("f2", -SPREAD_AXIS_X, 1.0)):
        l, j, f = _finger(prefix, "palm", make_pose(rot_z(np.pi), (x, 0.0, 0.0)), sign)
        links += l
        joints += j
        fingers.append(f)
    l, j, f = _finger("f3", "palm", make_pose(p=(0.0, F3_Y, 0.0)), None)
    links += l
    joints += j
    fingers.append(f)
    return HandModel(
        name="barrett",
        base_link="palm",
        links=links,
        joints=joints,
        fingers=fingers,
        spread_joints={"f1_spread": 1.0, "f2_spread": 1.0},
        spread_limits=SPREAD_RANGE,
        max_graspable_extents=(OPENING, OPENING, PROXIMAL_LENGTH + DISTAL_LENGTH),
        description="Barrett BH8-280: 3 fingers, 4 DoF, worm-driven, distal breakaway",
    )
