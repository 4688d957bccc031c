# Grasping a novel object with the knowledge base (gkb/novel.py): classification, the
# pregrasps that obstacles do not block, the force from weight and material, and the local
# adjustment (hill climb) when the first grasp is not good.
budget: 300              # grasp executions before giving up (the result then says so)
epsilon_threshold: null  # null: search.epsilon_threshold (a grasp is good at or above it and holding)
symmetric: true          # also try each pregrasp half-turned about its box's axes (the box frame's symmetry)
approach_check: 0.10     # m behind the start that must be clear of obstacles
obstacle_margin: 0.002   # m the open hand keeps from obstacles
spread_step_deg: 10.0    # adjustment steps: spread
shift: 0.005             # m, along and across the approach
tilt_deg: 8.0            # the approach tilted about the object's box centre
roll_deg: 15.0           # the hand turned about its approach
force_step: 2.0          # N: grid of more force for a grasp of good epsilon that does not hold (bisected)
force_safety: 1.5        # times the force scaled from the pregrasp's least holding force
snap_travel: 0.05        # m along the approach the palm may move to touch the object (Algorithm 1's nearest pose)
backoff_step: 0.005      # m: a start where the open hand touches something is moved along the approach by this
backoff_max: 0.03        # m at most back or forth along the approach to start clear of the object
obstacle_backoff: null   # m at most to start clear of obstacles; null: the open hand's reach to its distal joints (80 mm)
probe: 8                # pregrasps executed as they are before climbing from the most promising
neighbour_types: 3       # the nearest type's pregrasps, then those of the next types by shape distance
repair_shifts: [0.01, 0.02, 0.03]  # m: a blocked pregrasp moved across its approach, tried last
shape_margin: 1.0        # classification: types this close in shape (Mahalanobis units) are told apart by size
min_length: 0.015        # m: an object whose longest side is shorter cannot be held
learn: false             # update the knowledge base with the object (the main job: true)
thresholds: null         # join thresholds (null: train.thresholds)
