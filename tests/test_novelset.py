"""Tests of gkb.novelset: the paper's novel objects, their conf entries, scenes and shipped pieces.

Nothing here runs CoACD: the shipped pieces are read from assets/coacd, and where a test
needs the fall-through to CoACD, a stand-in runner records the call.
"""

from __future__ import annotations

import logging
import shutil

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from gkb import decompose as dec
from gkb import novelset
from gkb.catalog import build_object
from gkb.decompose import CoacdParams, cache_key, inside_pieces, is_convex, repair_mesh, winding_number
from gkb.errors import ConfigError
from gkb.materials import MATERIALS
from gkb.objects import validate_mesh
from gkb.resources import assets_dir, resolve_path
from gkb.transforms import rpy_matrix

#: gkb's bounding box (length, width, height) of each object, mm, and its size, as
#: documented in conf/novel/paper.yaml.
DOCUMENTED = {
    "flask": ((130, 80, 80), 0.75),
    "hammer": ((260, 80, 22), 0.41),
    "icosahedron": ((59, 51, 48), 0.13),
    "mug": ((109, 82, 81), 0.65),
    "phone": ((146, 71, 8), 0.075),
    "wine_glass": ((130, 76, 76), 0.68),
}

#: The objects whose meshes are not convex: they have shipped pieces.
NON_CONVEX = ["flask", "hammer", "mug", "wine_glass"]


@pytest.fixture(scope="module")
def conf():
    return novelset.novel_conf()


@pytest.fixture(scope="module")
def entries(conf):
    return {e["name"]: e for e in conf["objects"]}


@pytest.fixture(scope="module")
def built(entries, hand):
    """Every novel object built from its conf entry as a run builds it, without pieces."""
    return {name: build_object(e, hand, decompose=False) for name, e in entries.items()}


def _no_coacd(monkeypatch):
    """Make running CoACD fail; return the list of calls it was asked for."""
    calls = []

    def refuse(mesh, params, label):
        calls.append(label)
        raise AssertionError(f"CoACD was run on {label}")

    monkeypatch.setattr(dec, "_run_coacd", refuse)
    return calls


def _fake_coacd(monkeypatch):
    """A stand-in for CoACD that returns the mesh's hull and records each call."""
    calls = []

    def hull(mesh, params, label):
        calls.append(label)
        return [mesh.convex_hull]

    monkeypatch.setattr(dec, "_run_coacd", hull)
    return calls


# ---------------------------------------------------------------------------------------
# the builders


@pytest.mark.parametrize("name", sorted(novelset.NOVEL_OBJECTS))
def test_builder_makes_a_closed_solid_resting_on_z0(name):
    mesh = novelset.NOVEL_OBJECTS[name]()
    assert isinstance(mesh, trimesh.Trimesh)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.body_count == 1
    assert mesh.volume > 0.0
    assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-12)
    validate_mesh(mesh, name)


def test_builders_take_their_dimensions_in_metres():
    assert novelset.phone(length=0.12).extents[0] == pytest.approx(0.12)
    assert novelset.flask(height=0.1).extents[2] == pytest.approx(0.1)
    assert novelset.hammer(thickness=0.03).extents[2] == pytest.approx(0.03)
    with pytest.raises(ValueError, match="phone"):
        novelset.phone(width=-0.01)


def test_mug_has_an_open_cavity_and_a_handle_with_a_hole():
    mug = novelset.mug()
    cavity = np.array([[0.0, 0.0, z] for z in np.linspace(0.01, 0.08, 8)])
    wall = np.array([[0.038, 0.0, 0.044], [-0.038, 0.0, 0.044], [0.0, 0.038, 0.03]])
    handle = np.array([[0.070, 0.0, 0.044], [0.044, 0.0, 0.066], [0.044, 0.0, 0.022]])
    hole = np.array([[x, 0.0, 0.044] for x in np.linspace(0.044, 0.062, 7)])
    assert np.all(np.abs(winding_number(mug, cavity)) < 0.5)
    assert np.all(winding_number(mug, wall) > 0.5)
    assert np.all(winding_number(mug, handle) > 0.5)
    assert np.all(np.abs(winding_number(mug, hole)) < 0.5)
    # not pybullet_data's mug, which gkb has as the 'mug' shape
    assert mug.extents[0] == pytest.approx(0.115, abs=1e-3)


def test_hollow_wine_glass_is_open():
    glass = novelset.wine_glass(hollow=True)
    assert glass.is_watertight
    assert np.all(np.abs(winding_number(glass, [[0, 0, 0.1], [0, 0, 0.07]])) < 0.5)
    assert np.all(winding_number(novelset.wine_glass(), [[0, 0, 0.1], [0, 0, 0.07]]) > 0.5)


def test_hammer_weight_and_com_are_the_steel_and_wood_composite(entries):
    weight, com = novelset.hammer_mass_properties()
    assert entries["hammer"]["weight"] == pytest.approx(weight, abs=0.001)
    assert np.allclose(entries["hammer"]["com"], com, atol=5e-4)
    # the head is steel and the handle wood
    steel = MATERIALS["metal"].density * 0.080 * 0.020 * 0.022
    assert weight == pytest.approx(steel + MATERIALS["wood"].density * 0.024 * 0.240 * 0.022)


def test_wine_glass_com_is_the_hollow_glass(entries):
    com = novelset.wine_glass(hollow=True).center_mass
    assert np.allclose(entries["wine_glass"]["com"], com, atol=5e-4)


# ---------------------------------------------------------------------------------------
# the generated files


def test_checked_in_meshes_match_the_builders():
    assert novelset.main(["--check"]) == 0


def test_generator_is_deterministic_and_check_sees_a_change(tmp_path, capsys):
    out = tmp_path / "novel"
    assert novelset.main(["--out", str(out)]) == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(first) == sorted(f"{n}.obj" for n in novelset.NOVEL_OBJECTS)
    assert novelset.main(["--out", str(out)]) == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first
    assert first == {n: (assets_dir() / "objects" / "novel" / n).read_bytes() for n in first}

    (out / "phone.obj").write_text((out / "phone.obj").read_text().replace("v 0.073", "v 0.074", 1))
    (out / "mug.obj").unlink()
    assert novelset.main(["--check", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "phone.obj" in err and "mug.obj" in err and "flask.obj" not in err


def test_shipped_decompositions_are_complete_and_current():
    assert novelset.write_decompositions(check=True) == []
    assert novelset.main(["--check", "--decompositions"]) == 0


# ---------------------------------------------------------------------------------------
# the conf entries


def test_conf_lists_every_novel_object(entries):
    assert sorted(entries) == sorted(novelset.NOVEL_OBJECTS)
    for name, e in entries.items():
        assert e["shape"] == "mesh" and e["mesh"] == f"assets://objects/novel/{name}.obj"
        assert e["material"] in MATERIALS
        assert 0.0 < e["weight"] < 1.0


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_conf_entry_loads_and_fits_the_hand(name, built, entries, hand):
    obj = built[name]
    extents, size = DOCUMENTED[name]
    assert obj.name == name
    assert obj.mesh.is_watertight
    assert obj.weight == entries[name]["weight"] and obj.material.name == entries[name]["material"]
    assert np.allclose(obj.obb.extents * 1000.0, extents, atol=2.0), obj.obb.extents
    assert obj.size == pytest.approx(size, abs=0.01)
    assert 0.05 <= obj.size <= 1.0
    # the two smaller sides fit between the open hand's pads
    opening = min(hand.max_graspable_extents[:2])
    assert obj.obb.extents[1] <= 0.085 < opening
    assert obj.mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)


def test_assets_paths_resolve_in_the_assets_directory(tmp_path, hand):
    path = resolve_path("assets://objects/novel/mug.obj")
    assert path == str((assets_dir() / "objects" / "novel" / "mug.obj").resolve())
    assert resolve_path("~/x.obj").endswith("/x.obj") and not resolve_path("~/x.obj").startswith("~")
    assert resolve_path("meshes/x.obj") == "meshes/x.obj"
    for bad in ("assets://", "assets://../pyproject.toml"):
        with pytest.raises(FileNotFoundError, match="gkb's assets"):
            resolve_path(bad)
    with pytest.raises(ConfigError, match="object 'x'"):
        build_object({"name": "x", "shape": "mesh", "mesh": "assets://../README.md"}, hand, decompose=False)
    # plain paths keep working
    novelset.phone().export(tmp_path / "p.stl")
    obj = build_object({"name": "p", "shape": "mesh", "mesh": str(tmp_path / "p.stl")}, hand, decompose=False)
    assert obj.obb.extents[0] == pytest.approx(0.146)


# ---------------------------------------------------------------------------------------
# the scenes


def _pose(p):
    X = np.eye(4)
    X[:3, :3] = rpy_matrix(np.deg2rad(p["rpy_deg"]))
    X[:3, 3] = p["xyz"]
    return X


def test_scenes_put_a_cube_beside_the_object_level_with_it(conf, built):
    support = {"top_z": 0.0, **conf["support"]}
    assert support["extents"][2] > 0.0 and min(support["extents"][:2]) >= 0.3
    assert sorted(s["name"] for s in conf["scenes"]) == ["mug_cube", "phone_cube"]
    for scene in conf["scenes"]:
        obj = built[scene["object"]]
        X_WO = _pose(scene["pose"])
        p_W = trimesh.transform_points(obj.mesh.vertices, X_WO)
        assert p_W[:, 2].min() == pytest.approx(support["top_z"], abs=1e-9)  # on the table's level
        (cube,) = scene["obstacles"]
        h = np.asarray(cube["extents"]) / 2.0
        assert np.allclose(h, h[0]) and 0.060 <= 2 * h[0] <= 0.070
        X_WC = _pose(cube["pose"])
        assert X_WC[2, 3] - h[2] == pytest.approx(support["top_z"], abs=1e-9)  # on the table too
        # the object's surface, sampled about every mm, in the cube's frame C
        surface = trimesh.sample.sample_surface(obj.mesh, 40000, seed=0)[0]
        p_C = (trimesh.transform_points(surface, X_WO) - X_WC[:3, 3]) @ X_WC[:3, :3]
        gap = np.linalg.norm(np.maximum(np.abs(p_C) - h, 0.0), axis=1).min()
        assert 0.010 <= gap <= 0.020, (scene["name"], gap)


# ---------------------------------------------------------------------------------------
# the shipped decompositions


@pytest.mark.parametrize("name", NON_CONVEX)
def test_shipped_pieces_are_used_without_coacd(name, entries, hand, tmp_path, monkeypatch):
    calls = _no_coacd(monkeypatch)
    obj = build_object(entries[name], hand, cache_dir=tmp_path)
    assert not calls
    assert len(obj.pieces) >= 2 and all(p.is_convex and p.volume > 0 for p in obj.pieces)
    assert (dec.shipped_cache_dir() / f"{cache_key(obj.mesh, CoacdParams())}.npz").is_file()
    assert not list(tmp_path.iterdir())  # the user cache is not written


def test_convex_novel_objects_need_no_shipped_pieces(built):
    for name in ("icosahedron", "phone"):
        assert is_convex(repair_mesh(built[name].mesh))
    for name in NON_CONVEX:
        assert not is_convex(repair_mesh(built[name].mesh))


@pytest.mark.parametrize("name", NON_CONVEX)
def test_shipped_pieces_follow_the_mesh(name, built, tmp_path, monkeypatch):
    """The pieces cover the mesh's skin and reach no more than 4 mm outside it (no lid
    across an opening, no filled cavity)."""
    _no_coacd(monkeypatch)
    mesh = built[name].mesh
    pieces = dec.decompose(mesh, cache_dir=tmp_path)
    surface, face = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    skin = surface - 5e-4 * mesh.face_normals[face]
    assert inside_pieces(pieces, skin, tol=1e-5).mean() > 0.9995  # but for a few on the pieces' seams
    points = np.random.default_rng(0).uniform(*mesh.bounds, size=(6000, 3))
    points = points[inside_pieces(pieces, points)]
    far = points[cKDTree(surface).query(points)[0] > 0.004]  # > 4 mm from the surface
    assert np.all(winding_number(mesh, far, chunk=256) > 0.5)  # so they are inside the mesh


def test_shipped_mug_pieces_keep_the_cavity_and_handle_hole_empty(built, tmp_path, monkeypatch):
    _no_coacd(monkeypatch)
    pieces = dec.decompose(built["mug"].mesh, cache_dir=tmp_path)
    # the cavity: 4 mm walls, a 6 mm base; 3 mm inside them
    cavity = np.array([[r * np.cos(a), r * np.sin(a), z] for r in (0.0, 0.02, 0.033)
                       for a in np.linspace(0, 2 * np.pi, 7) for z in np.linspace(0.009, 0.082, 8)])
    # the handle's hole: inside its 17 mm inner radius about (48, 44) mm and off the wall, by 3 mm
    hole = np.array([[0.048 + r * np.sin(a), 0.0, 0.044 + r * np.cos(a)] for r in (0.0, 0.007, 0.014)
                     for a in np.linspace(0, np.pi, 7)]
                    + [[x, 0.0, z] for x in (0.043, 0.046) for z in np.linspace(0.030, 0.058, 5)])
    for points in (cavity, hole):
        assert np.all(np.abs(winding_number(built["mug"].mesh, points)) < 0.5)
        assert not inside_pieces(pieces, points).any()


def test_other_params_miss_the_shipped_pieces_and_run_coacd(built, tmp_path, monkeypatch):
    calls = _fake_coacd(monkeypatch)
    mesh = built["mug"].mesh
    params = CoacdParams(seed=1)
    pieces = dec.decompose(mesh, params, cache_dir=tmp_path, name="mug")
    assert calls == ["mug"] and len(pieces) == 1
    assert [p.name for p in tmp_path.iterdir()] == [f"{cache_key(mesh, params)}.npz"]  # the user cache
    # a mesh moved by a micrometre misses too
    moved = mesh.copy()
    moved.apply_translation([1e-6, 0.0, 0.0])
    dec.decompose(moved, cache_dir=tmp_path, name="moved")
    assert calls == ["mug", "moved"]


def test_foreign_shipped_file_falls_through_to_coacd(built, tmp_path, monkeypatch, caplog):
    mesh = built["mug"].mesh
    key = cache_key(mesh)
    # the hammer's shipped file under the mug's name: its stored key does not match
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    shutil.copy(dec.shipped_cache_dir() / f"{cache_key(built['hammer'].mesh)}.npz", shipped / f"{key}.npz")
    monkeypatch.setattr(dec, "shipped_cache_dir", lambda: shipped)
    calls = _fake_coacd(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="gkb.decompose"):
        dec.decompose(mesh, cache_dir=tmp_path / "user", name="mug")
    assert calls == ["mug"]
    assert any("unreadable shipped CoACD file" in r.getMessage() for r in caplog.records)
    assert (tmp_path / "user" / f"{key}.npz").is_file()  # the result goes to the user cache


def test_user_cache_comes_first_and_use_cache_false_skips_both(built, tmp_path, monkeypatch):
    calls = _fake_coacd(monkeypatch)
    mesh = built["flask"].mesh
    key = cache_key(mesh)
    dec._save_pieces(tmp_path / f"{key}.npz", key, [mesh.convex_hull])
    assert len(dec.decompose(mesh, cache_dir=tmp_path)) == 1 and not calls
    dec.decompose(mesh, use_cache=False, name="flask")
    dec.decompose(mesh, cache_dir=tmp_path / "empty", use_shipped=False, name="flask")
    assert calls == ["flask", "flask"]
