# The paper's training set (Curtis and Xiao, VII.A): the four object types of Table II and
# the four example objects of Fig. 3, one object type each. Train it with
#   gkb +sim=mujoco task=train                      (every object, into store.path)
#   gkb +sim=mujoco task=train train.only=[type1_plastic_box]
#   gkb -m +sim=mujoco task=train hydra/launcher=joblib hydra.launcher.n_jobs=2 \
#       train.only=type1_plastic_box,type2_wood_box,type3_metal_cylinder,type4_glass_box
# Your own objects: a YAML file with an `objects:` list (format: gkb/train.py docstring):
#   gkb task=train train.file=my_objects.yaml
#
# Dimensions are metres, weights kilograms; the boxes' and cylinders' meshes are generated at
# run time (gkb.objects.box_mesh, cylinder_mesh; 32-sided cylinders). Table II gives inches
# (converted at 25.4 mm);
# shapes follow Fig. 3 by material: the plastic type is a flat bar (box), the wood and glass
# types are blocks (boxes), the metal type is a can (cylinder, diameter x diameter x height).
# Every object fits the open Barrett hand: its two smaller sides are under the 94 mm opening
# between opposed pads, so the fingers can close around it from the side. The Fig. 3 objects'
# dimensions are not in the paper; they are chosen to match their weights with plausible
# (hollow or solid) objects of the hand's scale.
name: paper
file: null          # a YAML file whose `objects:` (and optionally ranges, thresholds) replace these
only: null          # a list of object names to train (null: all of them); one per job in a sweep
objects:
  # Table II, type 1: 2 x 1 x 5 in, plastic, 152 g (a solid ABS bar would weigh 172 g)
  - {name: type1_plastic_box, shape: box, extents: [0.0508, 0.0254, 0.127], material: plastic, weight: 0.152}
  # Table II, type 2: 2 x 2 x 7 in, wood, 407 g (pine-like density: 0.89 g/cm^3 solid)
  - {name: type2_wood_box, shape: box, extents: [0.0508, 0.0508, 0.1778], material: wood, weight: 0.407}
  # Table II, type 3: 3 x 3 x 4 in, metal, 190 g: a can 76.2 mm across, 101.6 mm tall (hollow)
  - {name: type3_metal_cylinder, shape: cylinder, radius: 0.0381, height: 0.1016, material: metal, weight: 0.190}
  # Table II, type 4: 2 x 2 x 3 in, glass, 260 g (hollow: solid glass would be 492 g)
  - {name: type4_glass_box, shape: box, extents: [0.0508, 0.0508, 0.0762], material: glass, weight: 0.260}
  # Fig. 3: metal cylinder, 150 g: a can 60 mm across, 120 mm tall
  - {name: fig3_metal_cylinder, shape: cylinder, radius: 0.030, height: 0.120, material: metal, weight: 0.150}
  # Fig. 3: wood cube, 300 g: 70 mm sides (0.87 g/cm^3)
  - {name: fig3_wood_cube, shape: box, extents: [0.070, 0.070, 0.070], material: wood, weight: 0.300}
  # Fig. 3: glass box, 600 g: 80 x 60 x 50 mm, solid (2.5 g/cm^3)
  - {name: fig3_glass_box, shape: box, extents: [0.080, 0.060, 0.050], material: glass, weight: 0.600}
  # Fig. 3: plastic rod, 50 g: 20 mm across, 150 mm long (solid ABS: 49 g)
  - {name: fig3_plastic_rod, shape: cylinder, radius: 0.010, height: 0.150, material: plastic, weight: 0.050}

# Seeding (paper VII.A): each feature's deviation is the sample deviation of 10 values
# drawn uniformly in mean +- half-width; a number is relative to the training object's value
# ({absolute: a} is in the feature's unit: m, the size's unit 1, kg). 20 % of every feature
# gives deviations of about 11.5 % of the mean; the paper's Table II has 10-40 % on the sides
# (0.7 or 0.4 inch whatever the side: not proportional to the mean, as its text says they
# are), 9-16 % on the size and 5.2-12.9 % on the weight. Its sizes (0.5, 0.8, 0.9, 0.6) are
# not its boxes' volumes over one hand volume either (they would not keep the order of the
# volumes); gkb computes the size by the definition (README, "The size of an object"):
# 0.15, 0.42, 0.53 and 0.18 for Table II's four types.
ranges: {length: 0.2, width: 0.2, height: 0.2, size: 0.2, weight: 0.2}
# The largest deviation a type may have after taking in a new object (paper VI), relative to
# the updated mean. Must sit above the seeding level (about range / sqrt(3) = 0.115); see
# gkb.gkbtypes.DEFAULT_THRESHOLDS. Change both together.
thresholds: {length: 0.18, width: 0.18, height: 0.18, size: 0.18, weight: 0.18}

# Clustering and condensing the good grasps (paper IV.B.ii, gkb/cluster.py)
cluster:
  ks: [2, 3, 4, 5, 6]   # the values of K tried
  tol: 0.1              # partitions within 10 % on both indices are equally good: the smaller K wins
  target: [10, 15]      # K * M, the size of the pregrasp set
  method: pam           # pam (Kaufman-Rousseeuw) | alternate (the centre nearest the cluster mean)
  weights: null         # per-block weights of the grasp distance (null: all 1)
  seed: 0               # K-medoids' seed (it only orders ties)

# The force look-up table (weight bin x material -> finger force, paper V.B): bin edges in kg
# (null: +inf). Each trained object adds the median of its good grasps' least holding forces.
force_edges: [0.0, 0.05, 0.1, 0.2, 0.4, 0.8, null]
# An object whose name the store already has: skip (not trained again) | add (another type)
existing: skip
seed: 0             # the seeding draws of an object are seeded by (seed, its index in `objects`)
# Progress of a long training: auto (a bar on stderr when it is a terminal and not a sweep,
# else log lines) | bar | log | none; log lines come every log_every_s seconds of a search
progress: auto
log_every_s: 10.0
# Jobs of a sweep training into one store share their grasp searches (gkb/share.py): a job
# whose own objects are done runs units (approach x roll) of the searches still running, so
# no worker idles while another trains a long type. The types are the same as trained alone.
# auto: in a sweep (-m) whose launcher runs jobs side by side (joblib with 2 or more workers,
# submitit, ...; not the basic launcher) | true | false
share: auto
