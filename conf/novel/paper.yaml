# The paper's novel test objects (Curtis and Xiao, VII.B, Fig. 4) and its two scenes with an
# obstacle (Fig. 5, Fig. 6). The paper shows the objects but gives no dimensions; the meshes
# are procedural (gkb/novelset.py), checked in as assets/objects/novel/*.obj
# (python -m gkb.novelset; --check tells when they differ from the builders), with their
# CoACD pieces in assets/coacd/ (python -m gkb.novelset --decompositions).
#
# Entries have the format of conf/train/paper.yaml's (gkb.catalog.ObjectSpec); `mesh:
# assets://REL` is REL in gkb's assets directory (gkb.resources.resolve_path), wherever gkb
# is installed. Dimensions are metres, weights kilograms. Each mesh's frame has z up and the
# object resting on z = 0; revolved objects have their axis on z, the others are centred in
# x and y. "Box" is gkb's bounding box (length x width x height, as trimesh fits it); the
# size is its volume over the Barrett hand's largest graspable box (94 x 94 x 125 mm =
# 1.1045 l). Every object fits the open hand: its two smaller box sides are at most 82 mm,
# under the 94 mm between opposed pads.
#
# Weights follow the paper's Table IV novel objects (S 0.4 W 121 g plastic; S 0.9 W 360 g
# wood; S 0.8 W 180 g metal; S 0.5 W 250 g glass) and Table V's new types (type 5,
# the icosahedron: 2 x 2 x 2 in, 72 g; type 6, the wine glass: 3 x 3 x 4 in, 131 g), mapped
# onto these objects where their materials agree, and are plausible for the real objects.
name: paper
objects:
  # Erlenmeyer flask, 250 ml: 80 mm across the base, 130 mm tall, 30 mm neck, 34 mm lip;
  # box 130 x 80 x 80 mm, size 0.75. Table IV's glass object, 250 g: a heavy-walled 250 ml
  # flask (130-150 g) with a glass stopper and some water in it; the mesh is the closed
  # outside (281 cm^3), so the weight is given, not taken from the volume.
  - {name: flask, shape: mesh, mesh: assets://objects/novel/flask.obj, material: glass, weight: 0.250}
  # Small hammer lying flat: a 24 mm handle and an 80 x 20 mm head, 260 mm long, 22 mm thick;
  # box 260 x 80 x 22 mm, size 0.41. Table IV's wood object (360 g): a steel head (276 g) on
  # a wooden handle (89 g) is 365 g (gkb.novelset.hammer_mass_properties). One material per
  # object: wood, the handle's, where the hand holds it; the centre of mass is the
  # composite's, 88 mm from the middle towards the head (the mesh's centroid would be 18 mm).
  - {name: hammer, shape: mesh, mesh: assets://objects/novel/hammer.obj, material: wood, weight: 0.365,
     com: [0.0, 0.0884, 0.011]}
  # Regular icosahedron on a face, 31.5 mm edges: 51 mm across opposite edges (Table V type
  # 5's 2 in), 60 mm across opposite vertices; box 59 x 51 x 48 mm (trimesh fits it to a
  # face, not the 51 mm cube through the edges), size 0.13 (Table V says 0.2). Table V
  # type 5's 72 g: solid ABS, 68 cm^3 x 1.05 g/cm^3 = 72 g.
  - {name: icosahedron, shape: mesh, mesh: assets://objects/novel/icosahedron.obj, material: plastic, weight: 0.072}
  # Mug: a cup 80 mm across, 82 mm tall with 4 mm walls and a 6 mm base (a 300 ml brim
  # volume), a C-shaped handle 16 x 10 mm on +x reaching 75 mm from the axis (a 25 x 34 mm
  # opening); 115 x 80 x 82 mm overall, box 109 x 82 x 81 mm (turned about z), size 0.65.
  # Not pybullet_data's mug (the 'mug' shape): closed, thicker, and a different handle.
  # Stoneware, 275 g: the mesh's 115 cm^3 at 2.4 g/cm^3 (Table IV's metal 180 g object
  # would be a thin steel mug; a ceramic one of this size weighs 250-350 g).
  - {name: mug, shape: mesh, mesh: assets://objects/novel/mug.obj, material: ceramic, weight: 0.275}
  # Phone lying flat: 146 x 71 x 8 mm with 9 mm rounded corners (a 5.7 in phone), box the
  # same, size 0.075. Table IV's plastic object is 121 g; phones this size weigh 140-170 g
  # (glass, metal and a battery inside a plastic case): 150 g; the material is the case's.
  - {name: phone, shape: mesh, mesh: assets://objects/novel/phone.obj, material: plastic, weight: 0.150}
  # Wine glass: 130 mm tall, a tulip bowl 76 mm across at its widest (a 68 mm rim), an 8 mm
  # stem, a 70 mm foot; box 130 x 76 x 76 mm, size 0.68 (Table V type 6: 3 x 3 x 4 in, size
  # 0.5). The bowl is closed at the rim (gkb.novelset.wine_glass: the hollow glass's CoACD
  # pieces put lids across the mouth); the centre of mass is the hollow glass's (2 mm walls,
  # 60 mm up; the solid's would be 88 mm). Table V type 6's 131 g, a glass of this size.
  - {name: wine_glass, shape: mesh, mesh: assets://objects/novel/wine_glass.obj, material: glass, weight: 0.131,
     com: [0.0, 0.0, 0.0601]}

# A scene may stand on a table (`support: true`): a deep box under the object, its top at the
# object's lowest point (gkb.scene.support_for), `support.extents` wide and deep. The paper's
# two scenes are GraspIt! scenes without a table, and so are these: with the Barrett's
# 90 x 120 mm palm and its distal links resting at 42 deg, a table leaves this hand almost no
# grasp of these objects (Algorithm 1 with the table in place finds 1 good grasp of the mug
# and none of the phone lying flat, against 69 and 126 without it: benchmarks/README.md).
support: {extents: [0.6, 0.6, 0.3]}

# A scene is an object (a name of `objects`) and box obstacles, each placed by a pose in W:
# xyz (m) and rpy_deg (URDF roll, pitch, yaw in degrees: fixed axes x, then y, then z;
# gkb.transforms.rpy_matrix). A box's pose is its centre's. The cube is a 65 mm wooden
# block (a child's building block) 15 mm from the object: a finger (16-20 mm thick) cannot
# pass between them, so the approaches from its side are blocked.
scenes:
  # Fig. 5: the phone lying flat, its length along x, the cube beside its long side (+y):
  # 35.5 mm (the phone's half width) + 15 mm gap + 32.5 mm (the cube's half side) = 83 mm.
  - name: phone_cube
    object: phone
    support: false
    pose: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
    obstacles:
      - {name: cube, extents: [0.065, 0.065, 0.065], pose: {xyz: [0.0, 0.083, 0.0325], rpy_deg: [0.0, 0.0, 0.0]}}
  # Fig. 6: the mug upright, its handle towards +x, the cube beside the cup on -y:
  # 40 mm (the cup's radius) + 15 mm gap + 32.5 mm = 87.5 mm; the handle side stays free.
  - name: mug_cube
    object: mug
    support: false
    pose: {xyz: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
    obstacles:
      - {name: cube, extents: [0.065, 0.065, 0.065], pose: {xyz: [0.0, -0.0875, 0.0325], rpy_deg: [0.0, 0.0, 0.0]}}
