# pybullet_data's mug (objects/mug.obj), decomposed by CoACD. With object.mesh=PATH as well
# the given mesh wins (a spec with a mesh path is a mesh object), with a warning.
name: mug
shape: mug
material: glass
weight: 0.25
