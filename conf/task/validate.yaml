# Cross-simulator validation, one backend per job of a sweep:
#   gkb -m +sim=pybullet,dart,mujoco task=validate
# Each job runs the grasp set and writes validate.json; at the end of the sweep the crossval
# callback compares every pair of backends into crossval.md / crossval.json.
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
objects: [box, cylinder, mug]   # names of conf/object/*.yaml
per_object: 24                  # grasps per object
seed: 0                         # the same seed gives the same set
clearance: 0.001                # m the open hand's links (but the palm) keep from the object at the start
