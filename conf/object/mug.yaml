# pybullet_data's mug (objects/mug.obj), decomposed by CoACD
name: mug
shape: mug
material: glass
weight: 0.25
