# Cross-simulator validation in one process: every installed backend (or `sims`) runs the
# grasp set, then the pairwise report goes to crossval.md / crossval.json. The grasp set is
# task=validate's (conf/task/validate.yaml, gkb.validation.default_grasp_set).
name: crossval
sims: null                      # null: every registered backend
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
