# A metal cylinder along z. With object.mesh=PATH as well the mesh wins (a spec with a mesh
# path is a mesh object; a warning says the shape is ignored): radius and height do not apply.
name: cylinder
shape: cylinder
radius: 0.03
height: 0.15
material: metal
weight: 0.15
