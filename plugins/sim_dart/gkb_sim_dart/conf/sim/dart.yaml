# The DART backend (gkb-sim-dart). Select it with `gkb +sim=dart`.
name: dart
# detector of the dynamics' contacts: ode (fastest with convex pieces of <= 16 vertices),
# fcl (FCL in PRIMITIVE mode, ~1.6x slower on meshes) or bullet (GImpact meshes, ~25x slower)
collision_detector: ode
# solver of the contact constraints: dantzig (DART's boxed LCP, PGS as its fallback) or
# matrix_free (DART 6.20's iterative solver; see README.md for when it pays)
contact_solver: dantzig
# every convex piece is simplified for the dynamics to at most this many hull vertices ...
max_hull_vertices: 16
# ... and to the fewest (from 8) whose surface stays within this many metres of the piece
# (ODE makes about one contact a touched triangle; the solver's cost follows the contacts)
hull_tolerance: 0.0015
# a piece that is a cylinder (a prism of 26 or more sides, within 0.5 % of the circle) is
# ODE's cylinder in the dynamics, the solid its facets approximate, instead of a hull of
# max_hull_vertices (an 8-sided prism)
primitive_cylinders: true
# which pieces the kinematic distance and contact queries measure: full (the object's
# convex pieces as they are) or simplified (the same hulls as the dynamics)
kinematic_pieces: full
# joint servo: velocity command = servo_gain * (target - q), clamped to the joint's speed
servo_gain: 20.0
# rad/s of the joint servos in the hold test; null: the hand's velocity limits (1 rad/s on the
# Barrett, too slow for the object to settle in the 30 settle steps)
max_joint_velocity: 3.0
# Coulomb friction of obstacles
obstacle_friction: 0.5
# friction of the hand's links; null: the object's (DART takes the smaller of a pair)
hand_friction: null
