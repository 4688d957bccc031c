# The pybullet backend (gkb-sim-pybullet). Select it with `gkb +sim=pybullet`.
name: pybullet

# --- the hold test (the dynamic world) -------------------------------------------------------

# Constraint-solver iterations per step (pybullet's default is 50). On 120 sampled grasps of a
# box, a cylinder and the mug, 20 (with friction anchors) gave the verdicts of 50 on 98 %.
solver_iterations: 20

# Error reduction per step of contact penetration and of friction drift (pybullet's
# contactERP and frictionERP, 0..1).
contact_erp: 0.2
friction_erp: 0.2

# Distance (m) within which Bullet keeps contact points in its manifolds (pybullet's
# default 0.02). The hold test's motions are below 1 mm a step.
contact_breaking_threshold: 0.005

# Polyhedral features on the hand's boxes and the object's pieces: a face resting on a face
# gets its whole contact patch (clipped faces) in one step instead of one GJK point a step.
# Off, a box squeezed into the palm kept sliding and turning (the contract's firm grasp failed).
polyhedral_features: true

# Find the contact normal by SAT (separating-axis test over faces and edge pairs) instead of
# by GJK/EPA: the same verdicts on 98 % of the sampled grasps, 2x slower on the mug's pieces.
enable_sat: false

# In the hold test, an object piece that is a box (8 vertices filling its bounding box) is
# Bullet's box shape: the same solid, with Bullet's analytic box-box contacts instead of
# clipped polyhedra (a hold test on a box about 1.5x faster). The distance queries keep hulls.
primitive_boxes: true

# Friction anchors (Bullet's frictionAnchor) on the hand's links and the object: a contact's
# friction holds on to where it started instead of being solved afresh every step. Without
# them, at 20 iterations, a box held by edge contacts crept 17 deg in 250 steps (0.2 deg with
# 50 iterations; 0.65 deg with anchors at 20).
friction_anchor: true

# Bullet's implicit cone friction: true clamps a contact's friction impulse to Coulomb's
# circle (mu times the normal impulse); false (the default) clamps two tangent directions
# each to mu, as DART's solver does (the first along the sliding velocity, so a sliding
# contact gets mu exactly). A hold test costs 9-11 % less with false; on 864 validation
# grasps (seeds 0-7) the verdicts agree with MuJoCo and DART as often either way (see
# the plugin's README).
cone_friction: false

# Linear and angular damping of the free object (pybullet's default is 0.04).
object_linear_damping: 0.0
object_angular_damping: 0.0

# Gains of the joint position servos (pybullet's positionGain and velocityGain). Whatever
# the gains, a joint applies at most the hold test's torque limit.
position_gain: 0.1
velocity_gain: 1.0

# Cap (rad/s) on the servos' joint speed; null: none.
max_joint_velocity: null

# --- distance queries (the kinematic world) --------------------------------------------------

# Cap (m) on the distances asked of Bullet. null: exact distances up to what the caller asks
# (the contract). A number reports links farther than it as exactly the cap: a lower bound,
# so the close stays safe but takes more iterations (cheaper ones).
distance_cutoff: null

# Correct Bullet's collision margins (1 mm padding of hull pieces, 1 mm rounded box edges) in
# distances and contact points. Off: raw getClosestPoints results (0.3-1.0 mm short).
correct_margins: true
