# Grasp a novel object with the knowledge base at store.path (train it first: gkb task=train):
#   gkb task=grasp object.mesh=PATH [object.weight=0.2] [object.material=glass] [object.scale=0.001]
#   (object.mesh alone implies object=mesh: the default box's other settings do not apply;
#   with another group, object=cylinder object.mesh=PATH, the mesh wins over its shape)
#   gkb task=grasp object=mesh object.mesh=PATH task.weight_known=false   # force from the look-up table
#   gkb task=grasp object=mesh object.mesh=PATH task.support=true \
#       'task.obstacles=[{name: cube, extents: [0.06,0.06,0.06], pose: {xyz: [0,0.09,0.03]}}]'
#   gkb task=grasp object=mesh object.mesh=PATH grasp.learn=true      # and learn from it
# Writes result.json and grasp.png into the run directory; without a good grasp within
# grasp.budget executions they say so and show the best grasp executed (held: null, its hold
# not tested).
# The store is only read (opened read-only: its data is never written; SQLite may leave its -wal and -shm
# side files beside it) unless
# grasp.learn=true; a missing, empty or typeless store is refused, and left as it was.
name: grasp
pose: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}   # the object's mesh frame in the world
support: false       # true: a table under the object (its top at the object's lowest point)
support_extents: [0.6, 0.6, 0.3]   # a deep box: no start below the table top is free
# obstacles: boxes {name, extents, pose} or meshes {name, mesh, scale, pose} (convex-decomposed)
obstacles: []
weight_known: true   # false: the planner is not told the weight (the force comes from the look-up table)
material_known: true # false: nor the material (the type's stands in)
picture: true        # grasp.png: the chosen grasp, rendered headless
