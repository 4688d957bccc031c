# Execute one grasp: the hand approaches along `approach` (object frame), its palm
# `clearance` from the object, opens at `spread`, closes until every finger stalls; then
# the hold test with `force` N per finger.
name: execute
approach: [0.0, 0.0, -1.0]
clearance: 0.02    # m between the palm and the object's extreme point along the approach
roll: 0.0          # rad about the approach
spread: 0.0        # rad
force: 10.0        # N per finger
hold: true
