# The hold test (gkb/hold.py): settle in the fingers without gravity, then gravity, then
# gravity plus a force of `disturbance` x the object's weight along each direction.
timestep: 0.004          # s
settle_steps: 30         # not judged: contacts take up load, fingers reach their stall torque
gravity_steps: 20
disturbance_steps: 15    # per direction
disturbance: 1.0         # x the object's weight
directions: ["+x", "-x", "+y", "-y", "+z", "-z"]
max_displacement: 0.01   # m, of the centre of mass, against the settled pose
max_rotation_deg: 10.0
squeeze: 0.3             # rad past the closed angle the fingers are driven
sample_every: 5          # steps between pose checks
unstable_distance: 0.5   # m: farther in one phase is a blown-up simulation
max_settle_displacement: null  # m the object may move while it settles (null: reported, not judged)
max_settle_rotation_deg: null  # deg it may turn while it settles (null: reported, not judged)
max_start_penetration: 0.002  # m: a closed hand deeper in the object or an obstacle fails at the start
