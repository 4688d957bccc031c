# Cross-simulator validation, one backend per job of a sweep:
#   gkb -m +sim=pybullet,dart,mujoco task=validate
# Each job runs the grasp set and writes validate.json (with the set's fingerprint and the
# backend's options); at the end of the sweep the crossval callback compares every pair of
# jobs that ran the same grasp set into crossval.md / crossval.json. A job is named by its
# backend, and where several jobs ran one backend, by the overrides that tell them apart:
# `gkb -m +sim=pybullet,mujoco task=validate task.seed=0,1` compares "mujoco (task.seed=0)"
# with "pybullet (task.seed=0)" and the seed 1 jobs with each other, never a seed 0 job with a
# seed 1 job.
#
# The grasp set (gkb.validation.default_grasp_set) is computed from the objects' convex
# pieces alone, the same for every backend: the search's approach lines (OBB faces and
# edges) x rolls 0/45/90 deg x spreads 0-90 deg; on each line the palm touches the object
# (Algorithm 1's nearest pose) or, where the open fingers would meet the object there, the
# hand steps back 5 mm at a time until they clear it. Half of each object's grasps are of
# the first kind (power grasps with the object's centre of mass over the palm's support),
# half of the second (fingertip grasps); the finger force is drawn from [2 x the object's
# weight, 20 N]. The other settings are gkb.validation.GraspSetConfig's.
name: validate
objects: [box, cylinder, mug]   # object configs (conf/object/ or hydra.searchpath), mesh paths, mappings
                                # of object settings, or `object` (the command line's; given alone, it
                                # replaces this list)
per_object: 24                  # grasps per object (>= 1)
seed: 0                         # the same seed gives the same set (an integer >= 0)
clearance: 0.001                # m the open hand's links (but the palm) keep from the object at the start
# how the set is built (gkb.validation.GraspSetConfig), e.g. task.set.palm_fraction=0.75
set:
  face_positions: 5       # approach lines through each OBB face (1, 5 or 9), as search.face_positions
  edges: true             # and through the middle of each OBB edge
  rolls_deg: [0.0, 45.0, 90.0]
  spreads_deg: [0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0]
  retreat_step: 0.005     # m between starts along an approach
  max_steps: 25           # starts along an approach
  palm_fraction: 0.5      # of each object's grasps, those whose palm touches at the start
  force_range: [1.0, 20.0]   # N per finger, drawn uniformly...
  min_force_weights: 2.0  # ...from at least this many times the object's weight
  min_support: 0.0        # m the centre of mass lies inside the palm's support, for a palm grasp
  support_depth: 0.001    # m: the object's part this near the palm is what the palm supports
