# Any mesh trimesh reads: gkb object=mesh object.mesh=PATH [object.scale=0.001]
name: mesh
shape: mesh
mesh: ???
material: plastic
weight: null
