# Print the store at store.path as the paper's Tables I-III (types with their shape, size,
# weight, material, number of good grasps and one representative grasp's finger forces) and
# the force look-up table; show.json in the run directory has the same rows.
#   gkb task=show [store.path=FILE]
name: show
