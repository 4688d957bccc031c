# Cross-simulator validation in one process: every installed backend (or `sims`) runs the
# grasp set, then the pairwise report goes to crossval.md / crossval.json.
name: crossval
sims: null                      # null: every registered backend
objects: [box, cylinder, mug]
per_object: 8
seed: 0
clearance: 0.01
