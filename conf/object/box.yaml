# A wooden box standing on its small face
name: box
shape: box
extents: [0.06, 0.06, 0.15]
material: wood
weight: 0.3
