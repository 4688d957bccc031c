# Any mesh trimesh reads: gkb object=mesh object.mesh=PATH [object.scale=0.001]. object.mesh=PATH
# alone means this group too (gkb.tasks.common.object_spec), for every task: the default box's
# name, weight and material do not apply, only the object.* values given.
name: null        # the file name without its extension
shape: mesh
mesh: ???
material: plastic
weight: null
