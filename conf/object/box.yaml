# A wooden box standing on its small face. The default object; object.mesh=PATH makes any
# object a mesh (gkb.catalog: a spec with a mesh path is a mesh object), and without
# object=GROUP it means object=mesh: this box's name, weight and material do not apply.
name: box
shape: box
extents: [0.06, 0.06, 0.15]
material: wood
weight: 0.3
