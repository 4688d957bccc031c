# Cross-simulator validation in one process: every installed backend (or `sims`) runs the
# grasp set, then the pairwise report goes to crossval.md / crossval.json. The grasp set is
# task=validate's (conf/task/validate.yaml, gkb.validation.default_grasp_set).
name: crossval
sims: null                      # null: every registered backend
objects: [box, cylinder, mug]   # names of conf/object/*.yaml
per_object: 24                  # grasps per object
seed: 0                         # the same seed gives the same set
clearance: 0.001                # m the open hand's links (but the palm) keep from the object at the start
