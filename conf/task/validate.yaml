# Cross-simulator validation, one backend per job of a sweep:
#   gkb -m +sim=pybullet,dart,mujoco task=validate
# Each job runs the grasp set and writes validate.json; at the end of the sweep the crossval
# callback compares every pair of backends into crossval.md / crossval.json.
name: validate
objects: [box, cylinder, mug]   # names of conf/object/*.yaml
per_object: 8                   # grasps per object
seed: 0
clearance: 0.01                 # m between the palm and the object at the start
