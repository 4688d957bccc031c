# The exhaustive grasp search (the paper's Algorithm 1, gkb/search.py): approach lines from the
# object's bounding box (Fig. 1), on each the open hand at every retreat step from the
# farthest start towards the object, and at every spread; each collision-free pose is closed
# once (epsilon does not depend on the force) and a grasp whose epsilon passes the threshold
# is kept if it holds the object in the hold test, with the least force that holds it.
# The nearest pose on each approach has the palm touching the object, found with the backend's
# distances: the close holds the object still, so grasps that wrap an object smaller than the
# fingers press it towards the palm and are force closure only with the palm's contact.
# Poses x spreads: (6 faces x face_positions + 12 edges) x rolls x max_steps x spreads;
# with these values 42 x 2 x 25 x 7 = 14700 poses, of which the open hand is free at
# 800-6500 (the open fingertips curl inwards: only poses where the object sits in the
# cage between palm and fingertips are closed). Figures: benchmarks/README.md, Training.
face_positions: 5          # per face: 1 (centre), 5 (centre and 4 points at +-1/3 of the half sides) or 9 (3x3)
edges: true                # also through the middle of each of the 12 edges, along the bisector
rolls_deg: [0.0, 90.0]     # rolls of the hand about each approach
spread_min_deg: 0.0
spread_max_deg: 90.0       # 90: F1 and F2 face each other; beyond they turn back towards F3
spread_step_deg: 15.0      # 7 spreads (30 deg finds about half the grasps)
retreat_step: 0.005        # m between palm positions along an approach (the paper steps "+10 units", 10 mm in GraspIt!)
max_steps: 25              # palm positions: from 12 cm out to start_clearance from the object
start_clearance: 0.0       # m between the palm and the object at the nearest position: 0, touching
                           # (within the close's 0.03 mm stop tolerance, so the palm is a contact)
force_min: 1.0             # N per finger: the grid the least holding force is found on
force_max: 20.0            # the Barrett's 20 N at the pads
force_step: 1.0
epsilon_threshold: 0.03    # Ferrari-Canny L1 (gkb/quality.py); calibrated on the training set so
                           # that >= 95 % of the grasps past it hold: benchmarks/README.md, Training
                           # (the paper's 0.4 belongs to GraspIt!'s metric and friction)
hold_check: true           # keep a grasp only if it holds, with its least holding force
hold_warm_start: true      # start each least-force search at the answer of the previous good grasp on the same
                           # approach; each approach starts at the lowest force (approaches are independent)
