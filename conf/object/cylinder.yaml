# A metal cylinder along z
name: cylinder
shape: cylinder
radius: 0.03
height: 0.15
material: metal
weight: 0.15
