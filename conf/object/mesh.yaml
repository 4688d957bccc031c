# Any mesh trimesh reads: gkb object=mesh object.mesh=PATH [object.scale=0.001]
name: null        # the file name without its extension
shape: mesh
mesh: ???
material: plastic
weight: null
