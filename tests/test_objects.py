"""Tests of gkb.objects and gkb.materials on pybullet_data's meshes and trimesh primitives."""

from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gkb.errors import ConfigError, GkbError, MaterialError, MeshError
from gkb.materials import MATERIALS, Material, get_material, material_names
from gkb.objects import (
    OBB,
    SHAPES,
    GraspObject,
    box_mesh,
    compute_obb,
    cylinder_mesh,
    load_mesh,
    make_object,
    mug_mesh_path,
    size_of,
)

pybullet_data = pytest.importorskip("pybullet_data")
DATA = Path(pybullet_data.getDataPath())

# pybullet_data's URDFs scale these meshes; the same scales put them in metres
DUCK = (DATA / "duck.obj", 0.05)
RANDOM = [(DATA / f"random_urdfs/{i:03d}/{i:03d}.obj", 0.015) for i in (0, 10, 22)]


def _assert_proper_rotation(R):
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)


def _assert_inside_obb(obb, points, tol=1e-6):
    p_B = (np.asarray(points) - obb.center) @ obb.axes
    assert np.all(np.abs(p_B) <= obb.extents / 2 + tol)


# ---------------------------------------------------------------------------------------
# OBB


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("dims", [(0.3, 0.2, 0.1), (0.05, 0.12, 0.08)])
def test_obb_of_rotated_box_recovers_its_dims(seed, dims):
    rot = Rotation.random(random_state=seed).as_matrix()
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = np.random.default_rng(seed).uniform(-0.5, 0.5, 3)
    mesh = box_mesh(dims)
    mesh.apply_transform(T)

    obb = compute_obb(mesh)

    assert np.allclose(obb.extents, sorted(dims, reverse=True), atol=1e-6)
    assert obb.volume == pytest.approx(np.prod(dims), rel=1e-6)
    assert np.allclose(obb.center, T[:3, 3], atol=1e-6)
    _assert_proper_rotation(obb.axes)
    # each box axis is one of the rotated box's axes (up to sign), longest first
    order = np.argsort(dims)[::-1]
    for k in range(3):
        assert abs(obb.axes[:, k] @ rot[:, order[k]]) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(
    "path, scale", [(DATA / "objects/mug.obj", 1.0), DUCK, *RANDOM, (DATA / "l_finger.stl", 1.0)]
)
def test_obb_of_pybullet_meshes_sorted_proper_and_enclosing(path, scale):
    mesh = load_mesh(path, scale=scale)
    obb = compute_obb(mesh)
    assert obb.extents[0] >= obb.extents[1] >= obb.extents[2] > 0
    _assert_proper_rotation(obb.axes)
    _assert_inside_obb(obb, mesh.vertices)
    # never bigger than the axis-aligned box
    assert obb.volume <= np.prod(mesh.extents) * (1 + 1e-6)
    assert obb.X_OB.shape == (4, 4) and np.allclose(obb.X_OB[3], [0, 0, 0, 1])


def test_obb_is_immutable():
    obb = compute_obb(box_mesh((0.1, 0.2, 0.3)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        obb.extents = np.ones(3)
    with pytest.raises(ValueError):
        obb.extents[0] = 1.0


def test_size_is_box_volume_over_max_volume_unclamped():
    obb = compute_obb(box_mesh((0.2, 0.1, 0.05)))
    assert size_of(obb, 0.002) == pytest.approx(0.5)
    assert size_of(obb, 0.0005) == pytest.approx(2.0)  # too big for the hand: said, not hidden
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="max_volume"):
            size_of(obb, bad)


# ---------------------------------------------------------------------------------------
# load_mesh


def test_load_mug_in_metres():
    mesh = load_mesh(mug_mesh_path())
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == 864
    assert 0.05 < mesh.extents.max() < 0.2
    assert mesh.metadata["file_name"] == "mug.obj"


def test_load_scale_multiplies_vertices():
    a = load_mesh(DUCK[0], scale=0.05)
    b = load_mesh(DUCK[0], scale=0.025)
    assert np.allclose(a.extents, 2 * b.extents)


@pytest.mark.parametrize("ext", ["stl", "ply", "off", "glb", "obj"])
def test_load_formats(tmp_path, ext):
    mug = load_mesh(mug_mesh_path())
    path = tmp_path / f"mug.{ext}"
    mug.export(path)
    back = load_mesh(path)
    assert len(back.faces) == len(mug.faces)
    assert back.volume == pytest.approx(mug.volume, rel=1e-5)
    assert np.allclose(back.bounds, mug.bounds, atol=1e-6)


def test_load_scene_is_concatenated(tmp_path):
    mug = load_mesh(mug_mesh_path())
    duck = load_mesh(DUCK[0], scale=DUCK[1])
    scene = trimesh.Scene()
    scene.add_geometry(mug, geom_name="mug")
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.0, 0.0]
    scene.add_geometry(duck, geom_name="duck", transform=T)
    path = tmp_path / "two.glb"
    scene.export(path)
    both = load_mesh(path)
    assert len(both.faces) == len(mug.faces) + len(duck.faces)
    assert both.bounds[1][0] == pytest.approx(0.3 + duck.bounds[1][0], abs=1e-5)


def _mug_lines():
    return Path(mug_mesh_path()).read_text().splitlines()


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="nothere.obj' does not exist"):
        load_mesh(tmp_path / "nothere.obj")


@pytest.mark.parametrize(
    "name, content",
    [
        ("junk.stl", bytes(range(256)) * 2),
        ("junk.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1 2\n"),
        ("junk.glb", b"glTF" + b"\x00" * 40),
    ],
)
def test_unparseable_file(tmp_path, name, content):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshError, match=name) as err:
        load_mesh(path)
    assert "\n" not in str(err.value)


def test_unsupported_format_names_file_and_formats():
    if "dae" in trimesh.available_formats():
        pytest.skip("pycollada is installed: dae is readable")
    with pytest.raises(MeshError, match=r"'duck.dae' cannot be read.*obj.*dae"):
        load_mesh(DATA / "duck.dae")


def test_empty_mesh(tmp_path):
    path = tmp_path / "verts_only.obj"
    path.write_text("\n".join(l for l in _mug_lines() if l.startswith("v ")))
    with pytest.raises(MeshError, match="'verts_only.obj' has no faces"):
        load_mesh(path)


def test_non_finite_vertices(tmp_path):
    lines = _mug_lines()
    i = next(k for k, line in enumerate(lines) if line.startswith("v "))
    lines[i] = "v nan 0 0"
    path = tmp_path / "nan_mug.obj"
    path.write_text("\n".join(lines))
    with pytest.raises(MeshError, match="'nan_mug.obj' has 1 non-finite"):
        load_mesh(path)


@pytest.mark.parametrize("name", ["plane.obj", "cloth_z_up.obj"])
def test_flat_mesh_is_degenerate(name):
    with pytest.raises(MeshError, match=f"'{name}' is degenerate: it is flat"):
        load_mesh(DATA / name)


def test_zero_volume_mesh_is_degenerate(tmp_path):
    # every face of the mug twice, once each way: not flat, but encloses nothing
    mug = load_mesh(mug_mesh_path())
    folded = trimesh.Trimesh(mug.vertices, np.vstack([mug.faces, mug.faces[:, ::-1]]), process=False)
    path = tmp_path / "folded.ply"
    folded.export(path)
    with pytest.raises(MeshError, match="'folded.ply' is degenerate: its volume is zero"):
        load_mesh(path)


def _flip_some_faces(mesh, fraction, seed=0):
    """``mesh`` with a random ``fraction`` of its faces wound the other way (still closed)."""
    faces = np.array(mesh.faces)
    idx = np.random.default_rng(seed).choice(len(faces), max(1, int(fraction * len(faces))), replace=False)
    faces[idx] = faces[idx, ::-1]
    return trimesh.Trimesh(np.array(mesh.vertices), faces, process=False)


@pytest.mark.parametrize("shape", ["sphere", "torus", "duck"])
def test_closed_mesh_with_flipped_faces_has_its_true_weight_and_com(tmp_path, shape):
    # STL exports often wind some facets the wrong way: the mesh is closed, but the flipped
    # faces count negative in its volume and centroid
    true = {"sphere": lambda: trimesh.creation.icosphere(radius=0.04),
            "torus": lambda: trimesh.creation.torus(major_radius=0.04, minor_radius=0.012),
            "duck": lambda: load_mesh(DUCK[0], scale=DUCK[1])}[shape]()
    flipped = _flip_some_faces(true, 0.2)
    assert flipped.is_watertight and not flipped.is_winding_consistent
    path = tmp_path / f"{shape}.stl"
    flipped.export(path)
    density = get_material("plastic").density
    for source in (path, flipped):
        obj = make_object(source, material="plastic", max_volume=1e-3)
        assert obj.weight == pytest.approx(density * true.volume, rel=1e-6)
        assert np.allclose(obj.com, true.center_mass, atol=1e-6)
        assert obj.mesh.is_winding_consistent and obj.mesh.volume == pytest.approx(true.volume, rel=1e-6)


def test_closed_box_with_a_flipped_side_is_not_of_zero_volume(tmp_path):
    box = box_mesh((0.08, 0.05, 0.04))
    faces = np.array(box.faces)
    faces[:4] = faces[:4, ::-1]  # two sides' faces: their volumes cancel the opposite sides'
    path = tmp_path / "box.stl"
    trimesh.Trimesh(box.vertices, faces, process=False).export(path)
    obj = make_object(path, material="wood", max_volume=1e-3)
    assert obj.weight == pytest.approx(get_material("wood").density * 0.08 * 0.05 * 0.04, rel=1e-6)


def test_text_mesh_not_in_utf8_is_read(tmp_path):
    path = tmp_path / "latin1_mug.obj"
    path.write_bytes(b"# mod\xe8le cr\xe9\xe9 par Ren\xe9\n" + Path(mug_mesh_path()).read_bytes())
    mesh = load_mesh(path)
    assert len(mesh.faces) == len(load_mesh(mug_mesh_path()).faces)


@pytest.mark.parametrize("written, named, found", [
    ("stl", "obj", "stl"), ("glb", "stl", "glb"), ("obj", "stl", "obj"), ("obj", "ply", "obj"), ("stl", "", "stl"),
])
def test_a_mesh_with_the_wrong_extension_says_what_it_looks_like(tmp_path, written, named, found):
    source = tmp_path / f"mug.{written}"
    load_mesh(mug_mesh_path()).export(source)
    path = tmp_path / (f"cup.{named}" if named else "cup")
    path.write_bytes(source.read_bytes())
    with pytest.raises(MeshError) as err:
        load_mesh(path)
    msg = str(err.value)
    assert msg.startswith(f"mesh '{path.name}'") and "\n" not in msg
    assert f"look like a .{found} file" in msg
    assert "charset" not in msg and "ModuleNotFound" not in msg


def test_millimetre_mesh_detected_and_scale_fixes_it(tmp_path):
    mug = load_mesh(mug_mesh_path())
    path = tmp_path / "mug.stl"
    mug.copy().apply_scale(1000.0).export(path)
    with pytest.raises(MeshError) as err:
        load_mesh(path)
    msg = str(err.value)
    assert msg.startswith("mesh 'mug.stl' is 115 m long: is it in millimetres?")
    assert "object.scale=0.001" in msg
    fixed = load_mesh(path, scale=0.001)
    assert np.allclose(fixed.extents, mug.extents, atol=1e-6)


def test_centimetre_sized_mesh_hint():
    # random_urdfs meshes are about 8 units long; their URDFs scale them by 0.015
    with pytest.raises(MeshError, match=r"'000.obj' is 7.78 m long: is it in centimetres\? set object.scale=0.01"):
        load_mesh(RANDOM[0][0])


def test_a_mesh_in_other_units_is_told_the_length_each_scale_gives(tmp_path):
    # 15 units: a 15 cm part in centimetres, or a 15 mm part in millimetres; the hint says what
    # each scale makes of it, so following it cannot silently turn a 15 mm part into 15 cm
    path = tmp_path / "clip.stl"
    box_mesh((15.0, 6.0, 4.0)).export(path)
    with pytest.raises(MeshError) as err:
        load_mesh(path)
    msg = str(err.value)
    assert "object.scale=0.01 (it is then 150 mm long" in msg and "0.001 for millimetres: 15 mm" in msg
    big = tmp_path / "panel.stl"
    box_mesh((80.0, 50.0, 4.0)).export(big)
    with pytest.raises(MeshError, match=r"object.scale=0.001 \(it is then 80 mm long; 0.01 for centimetres: 800 mm\)"):
        load_mesh(big)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), "big"])
def test_bad_scale(scale):
    with pytest.raises(MeshError, match="'mug.obj': scale must be"):
        load_mesh(mug_mesh_path(), scale=scale)


def test_mesh_errors_are_gkb_errors_of_one_line(tmp_path):
    with pytest.raises(GkbError) as err:
        load_mesh(tmp_path / "x.stl")
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------------------------
# materials


def test_material_table():
    for name in ("wood", "metal", "plastic", "glass"):
        assert name in MATERIALS
    for name, m in MATERIALS.items():
        assert m.name == name
        assert 0.1 <= m.friction <= 2.0
        assert 100.0 <= m.density <= 20000.0
    # ordering the docstring argues for: rubber grips most, glass least of the rigid ones
    assert MATERIALS["rubber"].friction > MATERIALS["wood"].friction > MATERIALS["glass"].friction
    assert MATERIALS["metal"].density > MATERIALS["glass"].density > MATERIALS["plastic"].density
    assert material_names() == sorted(MATERIALS)


def test_get_material_is_case_insensitive():
    assert get_material("Wood") is MATERIALS["wood"]
    assert get_material("  METAL ") is MATERIALS["metal"]
    m = Material("foam", 0.8, 30.0)
    assert get_material(m) is m


def test_unknown_material_lists_known_ones():
    with pytest.raises(MaterialError) as err:
        get_material("unobtainium")
    assert str(err.value) == "unknown material 'unobtainium'; known: " + ", ".join(
        sorted(MATERIALS)
    )
    assert "glass, metal" in str(err.value)


def test_material_is_frozen_and_checked():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MATERIALS["wood"].friction = 3.0
    with pytest.raises(MaterialError):
        Material("bad", -0.1, 1000.0)
    with pytest.raises(MaterialError):
        Material("bad", 0.5, 0.0)


# ---------------------------------------------------------------------------------------
# make_object

MAX_VOLUME = 0.15**3


def test_object_from_watertight_mesh_defaults():
    duck = load_mesh(DUCK[0], scale=DUCK[1])
    assert duck.is_watertight
    obj = make_object(duck, material="Rubber", max_volume=MAX_VOLUME)
    assert isinstance(obj, GraspObject)
    assert obj.name == "duck"
    assert obj.material is MATERIALS["rubber"]
    assert obj.friction == MATERIALS["rubber"].friction
    assert obj.weight == pytest.approx(MATERIALS["rubber"].density * duck.volume)
    assert np.allclose(obj.com, duck.center_mass)
    assert obj.size == pytest.approx(obj.obb.volume / MAX_VOLUME)
    assert obj.max_radius == pytest.approx(np.linalg.norm(duck.vertices - obj.com, axis=1).max())
    assert obj.pieces == []
    assert obj.source == str(DUCK[0].resolve())
    assert obj.mesh is not duck  # copied


def test_object_from_path_and_open_mug():
    obj = make_object(mug_mesh_path(), material="ceramic", max_volume=MAX_VOLUME)
    assert obj.name == "mug"
    assert obj.source == mug_mesh_path()
    # the mug is open at the handle; capping the two holes closes it, so its volume counts
    assert not obj.mesh.is_watertight
    assert obj.weight == pytest.approx(2400.0 * 2.2735e-4, rel=1e-3)
    # centre of mass on the cup's axis side, shifted towards the handle (+y), below mid-height
    assert obj.com[0] == pytest.approx(0.0, abs=1e-6)
    assert 0.0 < obj.com[1] < 0.01
    assert 0.0 < obj.com[2] < 0.05
    assert obj.obb.contains(obj.com)


def test_object_unclosable_mesh_uses_box():
    # pybullet_data's mug collision mesh has edges shared by four faces: repair cannot close it
    mesh = load_mesh(DATA / "objects/mug_col.obj")
    obj = make_object(mesh, material="plastic", max_volume=MAX_VOLUME)
    assert obj.weight == pytest.approx(1050.0 * obj.obb.volume)
    assert np.allclose(obj.com, obj.obb.center)


def test_object_custom_weight_and_com():
    mesh = box_mesh((0.1, 0.06, 0.04))
    obj = make_object(mesh, name="brick", weight=0.3, com=[0.02, -0.01, 0.005], max_volume=MAX_VOLUME)
    assert obj.name == "brick"
    assert obj.weight == 0.3
    assert np.allclose(obj.com, [0.02, -0.01, 0.005])
    corner = np.array([-0.05, 0.03, -0.02])
    assert obj.max_radius == pytest.approx(np.linalg.norm(corner - obj.com))
    assert obj.material is MATERIALS["plastic"]
    assert obj.source is None


@pytest.mark.parametrize("weight", [0.0, -1.0, float("nan"), float("inf"), "heavy", True])
def test_object_bad_weight(weight):
    with pytest.raises(ConfigError, match="'brick': weight must be"):
        make_object(box_mesh((0.1, 0.1, 0.1)), name="brick", weight=weight, max_volume=1.0)


def test_a_weight_no_solid_could_have_is_a_unit_mistake():
    """A 100 mm cube of 23 kg is denser than osmium: a weight in grams, not a heavy object."""
    cube = box_mesh((0.1, 0.1, 0.1))
    assert make_object(cube, name="brick", weight=22.5, max_volume=1.0).weight == 22.5  # osmium
    with pytest.raises(ConfigError, match=r"'brick': 250 kg in a 100 x 100 x 100 mm box .* grams\? \(weights are in kg\)"):
        make_object(cube, name="brick", weight=250.0, max_volume=1.0)


@pytest.mark.parametrize("com", [[0.2, 0.0, 0.0], [float("nan"), 0, 0], [0, 0], "middle"])
def test_object_bad_com(com):
    with pytest.raises(ConfigError, match="'brick': com"):
        make_object(box_mesh((0.1, 0.1, 0.1)), name="brick", com=com, max_volume=1.0)


def test_object_bad_material_and_max_volume():
    with pytest.raises(MaterialError, match="known: cardboard"):
        make_object(box_mesh((0.1, 0.1, 0.1)), material="jelly", max_volume=1.0)
    with pytest.raises(ConfigError, match="max_volume"):
        make_object(box_mesh((0.1, 0.1, 0.1)), max_volume=0.0)


def test_object_scale_and_mesh_checks():
    duck_raw = load_mesh(DUCK[0], scale=1.0)
    # 1.6 units long, accepted as metres; scale it down as its URDF does
    obj = make_object(duck_raw, scale=0.05, max_volume=MAX_VOLUME)
    assert obj.obb.extents[0] == pytest.approx(0.05 * compute_obb(duck_raw).extents[0])
    with pytest.raises(MeshError, match=r"'duck.obj' is 1655 m long at object.scale=1000: is the scale right\? "
                                        r"\(at object.scale=1 it is 1.65 m long\)"):
        make_object(duck_raw, scale=1000.0, max_volume=MAX_VOLUME)
    with pytest.raises(MeshError, match="scale must be"):
        make_object(duck_raw, scale=-1.0, max_volume=MAX_VOLUME)


# ---------------------------------------------------------------------------------------
# primitives


def test_box_and_cylinder_meshes():
    box = box_mesh((0.1, 0.2, 0.3))
    assert np.allclose(box.extents, [0.1, 0.2, 0.3])
    assert np.allclose(box.bounds.mean(axis=0), 0.0)
    assert box.is_watertight and box.volume == pytest.approx(0.006)

    n = 32
    cyl = cylinder_mesh(0.03, 0.1, sections=n)
    polygon_area = 0.5 * n * 0.03**2 * math.sin(2 * math.pi / n)
    assert cyl.volume == pytest.approx(polygon_area * 0.1, rel=1e-9)
    assert np.allclose(cyl.bounds.mean(axis=0), 0.0, atol=1e-12)
    assert cyl.extents[2] == pytest.approx(0.1)

    for bad in [(0.1, 0.0, 0.1), (0.1, -1, 0.1), (float("nan"), 1, 1)]:
        with pytest.raises(ConfigError):
            box_mesh(bad)
    with pytest.raises(ConfigError):
        cylinder_mesh(0.0, 0.1)
    with pytest.raises(ConfigError):
        cylinder_mesh(0.03, 0.1, sections=2)


def test_shapes_registry():
    assert set(SHAPES) >= {"box", "cylinder", "mug"}
    assert np.allclose(SHAPES["box"]((0.1, 0.06, 0.04)).extents, [0.1, 0.06, 0.04])
    assert SHAPES["cylinder"](0.02, 0.1).is_watertight
    assert len(SHAPES["mug"]().faces) == 864
    assert os.path.isfile(mug_mesh_path()) and mug_mesh_path().endswith(os.path.join("objects", "mug.obj"))


def test_obb_dataclass_direct():
    obb = OBB(X_OB=np.eye(4), extents=[0.3, 0.2, 0.1])
    assert obb.volume == pytest.approx(0.006)
    assert obb.contains([0.149, 0.099, 0.049])
    assert not obb.contains([0.151, 0.0, 0.0])


@pytest.mark.parametrize("scale, words", [(1e300, "is 1.46e+299 m long at object.scale=1e+300: is the scale right?"),
                                          (1e6, "is 146000 m long at object.scale=1e+06: is the scale right?"),
                                          (1e-6, "smaller than any hand can hold, at object.scale=1e-06")])
def test_a_wrong_scale_is_named_as_such(tmp_path, scale, words):
    """Not a flat mesh, not a unit hint that ignores the scale given (a 146 mm part)."""
    path = tmp_path / "part.obj"
    trimesh.creation.box(extents=[0.146, 0.07, 0.01]).export(path)
    with pytest.raises(MeshError, match=re.escape(words)):
        load_mesh(path, scale=scale)


def test_a_weight_from_the_density_of_an_open_mesh_is_said_to_be_a_guess(caplog):
    """An open tube (no ends, no wall thickness) is weighed as the solid its capped holes
    close: a warning says so and names object.weight; a closed mesh, or a weight given, says
    nothing."""
    import logging

    import trimesh

    from gkb.objects import make_object

    tube = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=32)
    tube.update_faces(np.abs(tube.face_normals[:, 2]) < 0.5)  # the ends removed
    tube.remove_unreferenced_vertices()
    with caplog.at_level(logging.WARNING, logger="gkb.objects"):
        obj = make_object(tube, name="tube", material="glass", max_volume=1.0)
    assert "object 'tube': its mesh is open (holes capped)" in caplog.text and "object.weight" in caplog.text
    assert obj.weight == pytest.approx(2500 * np.pi * 0.03 ** 2 * 0.1, rel=0.02)  # the solid's, as said
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="gkb.objects"):
        make_object(tube, name="tube", material="glass", weight=0.2, max_volume=1.0)
        make_object(trimesh.creation.box(extents=[0.05, 0.05, 0.1]), name="box", max_volume=1.0)
    assert "weight" not in caplog.text


def test_an_unnamed_spec_is_named_after_its_mesh_file_or_its_shape(tmp_path):
    """ObjectSpec(mesh=PATH) and a cylinder without a name had been named 'box'."""
    import trimesh

    from gkb.catalog import ObjectSpec, build_object
    from gkb.hands import get_hand

    hand = get_hand("barrett")
    trimesh.creation.box(extents=[0.05, 0.06, 0.1]).export(tmp_path / "brick.stl")
    assert build_object(ObjectSpec(mesh=str(tmp_path / "brick.stl")), hand, decompose=False).name == "brick"
    assert build_object(ObjectSpec(shape="cylinder"), hand, decompose=False).name == "cylinder"
    assert build_object(ObjectSpec(), hand, decompose=False).name == "box"
    assert build_object({"shape": "cylinder", "radius": 0.02}, hand, decompose=False).name == "cylinder"


def test_a_primitive_too_small_to_have_faces_is_a_mesh_error():
    from gkb.catalog import ObjectSpec, build_object
    from gkb.errors import MeshError
    from gkb.hands import get_hand

    with pytest.raises(MeshError, match="mesh 'cylinder' is empty: it has no faces"):
        build_object(ObjectSpec(shape="cylinder", radius=1e-5, height=1e-3), get_hand("barrett"), decompose=False)
