# The MuJoCo backend (gkb-sim-mujoco). Select it with `gkb +sim=mujoco`; every key below
# is an option of gkb_sim_mujoco.backend.MujocoSimulator (an unknown key is an error).
# The dynamics timestep is not set here: the hold test passes hold.timestep (4 ms by
# default) to every backend, so all engines step alike.
name: mujoco

# -- solver (mjOption) --------------------------------------------------------------------
integrator: implicitfast   # euler | implicit | implicitfast | rk4; implicitfast is stable with stiff servos
cone: elliptic             # elliptic | pyramidal; pyramidal let objects creep under steady load
impratio: 10               # frictional-to-normal impedance ratio: > 1 makes friction harder (less slip)
solver: newton             # newton | cg | pgs
jacobian: dense            # dense | sparse | auto (MuJoCo's auto picks dense here): with MuJoCo 4.2
                           # dense steps the mug 10 % faster than sparse, with the same results
                           # (sparse was the faster one with MuJoCo 4.0)
iterations: 50             # constraint solver iterations per step (MuJoCo's default 100)
ls_iterations: 20          # line-search iterations per solver iteration (MuJoCo's default 50)
tolerance: 1.0e-8          # solver tolerance: the solver stops early when it has converged
noslip_iterations: 0       # extra no-slip iterations (0: off); costly, rarely needed with impratio
multiccd: true             # several contact points per convex pair (a finger pad flat on a face gets
                           # a patch, not a point); false is 10-30 % cheaper a step but changed
                           # 10-15 % of the hold verdicts on box and cylinder grasps
primitive_cylinders: true  # a piece that is a cylinder (a prism of 26 or more sides, within 0.5 % of
                           # the circle) collides as a cylinder geom, the solid its facets
                           # approximate; the close keeps its mesh
primitive_boxes: true      # in the hold test, an object piece that is a box (8 vertices filling
                           # its bounding box) collides as a box geom: the same solid, analytic
                           # box-box contacts; the close's distance queries keep its mesh

# -- the hand -------------------------------------------------------------------------------
armature: 0.0005           # kg m^2 added to every hand joint: light finger links oscillate without it;
                           # more makes a finger at a small grasp force close slowly (0.005 let
                           # objects slide out of low-force grasps that pybullet and DART hold)
damping: 0.05              # N m s/rad at every hand joint
kp: 20.0                   # position servo gain (N m/rad); with the hold test's 0.3 rad squeeze a
                           # finger pushes at its torque limit (kp * squeeze > every joint effort)
kv: 0.5                    # position servo damping (N m s/rad)
hand_gravcomp: true        # the hand's links do not sag under gravity (a worm drive holds them), so
                           # a finger presses with exactly the hold test's torque

# -- contacts hand-object (the object's parameters win: its geoms have priority 1) ---------
torsional_friction: 0.005  # m: torsional friction (condim 4) = a contact patch of about 5 mm
solref: [0.008, 1.0]       # contact time constant (s, >= 2 timesteps) and damping ratio
solimp: [0.9, 0.95, 0.001, 0.5, 2.0]  # contact impedance (MuJoCo's default)

# -- MuJoCo's log ---------------------------------------------------------------------------
log_file: null             # where MuJoCo appends its warnings (a setting of the whole process,
                           # MuJoCo >= 4): null writes none, not MUJOCO_LOG.TXT in the working
                           # folder; MuJoCo still prints them and a hold result says "unstable"
