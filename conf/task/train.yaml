# Train the configured training set (the `train` group: conf/train/paper.yaml by default, or
# train.file=my_objects.yaml) into the store at store.path, one transaction per object type:
#   gkb +sim=mujoco task=train
#   gkb +sim=mujoco task=train train.file=my_objects.yaml store.path=my.sqlite
#   gkb -m +sim=mujoco task=train hydra/launcher=joblib hydra.launcher.n_jobs=2 \
#       train.only=type1_plastic_box,type2_wood_box,type3_metal_cylinder,type4_glass_box
# The search is the `search` group (conf/search/default.yaml), the hold test `hold`.
# Writes train.json (per object: good grasps, times, K and M, type id) into the run directory.
name: train
