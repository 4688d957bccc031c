# Execute one grasp: the hand approaches along `approach` (object frame), its palm
# `clearance` from the object, opens at `spread`, closes until every finger stalls; then
# the hold test with `force` N per finger. The object is the `object` group: object=mug, or
# a mesh file: object.mesh=PATH (object=mesh implied) [object.scale=0.001] [object.weight=0.2]
name: execute
approach: [-1.0, 0.0, 0.0]   # from the side (+x of the object), towards -x
clearance: 0.003   # m between the palm and the object; backed off further until the open hand is free
roll: 1.5707963    # rad about the approach: the fingers close along y of the object
spread: 0.0        # rad
force: 10.0        # N per finger
hold: true
