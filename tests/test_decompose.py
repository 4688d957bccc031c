"""Tests of gkb.decompose: repair, CoACD decomposition, its disk cache, hull simplification.

CoACD runs here only on small meshes (about 2 s each on the 2-core machine).
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gkb import decompose as dec
from gkb.decompose import (
    CoacdParams,
    cache_key,
    coverage,
    decompose,
    default_cache_dir,
    inside_pieces,
    is_convex,
    is_manifold,
    repair_mesh,
    simplify_hull,
    surface_error,
    winding_number,
)
from gkb.errors import DecompositionError, MeshError
from gkb.objects import box_mesh, cylinder_mesh, load_mesh, mug_mesh_path

pybullet_data = pytest.importorskip("pybullet_data")
DATA = Path(pybullet_data.getDataPath())


@pytest.fixture(scope="module")
def mug():
    return load_mesh(mug_mesh_path())


@pytest.fixture(scope="module")
def mug_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("coacd_cache")


@pytest.fixture(scope="module")
def mug_run(mug, mug_cache):
    """The mug decomposed once with an empty cache: (pieces, seconds)."""
    pytest.importorskip("coacd")
    t0 = time.perf_counter()
    pieces = decompose(mug, cache_dir=mug_cache)
    return pieces, time.perf_counter() - t0


@pytest.fixture(scope="module")
def random_object():
    # a non-convex pybullet_data object (volume a third of its hull's), in metres as its URDF;
    # made of closed convex parts, which are its decomposition
    return load_mesh(DATA / "random_urdfs/010/010.obj", scale=0.015)


@pytest.fixture(scope="module")
def ring_file(tmp_path_factory, small_object):
    path = tmp_path_factory.mktemp("ring") / "ring.obj"
    small_object.export(path)
    return path


@pytest.fixture(scope="module")
def small_object():
    # a quick one for the cache tests: a thick ring of 8 sides, a few pieces in about a second
    # (pybullet_data's random objects are made of convex parts: no CoACD for them)
    return trimesh.creation.annulus(r_min=0.02, r_max=0.03, height=0.03, sections=8)


def _no_coacd(monkeypatch):
    """Make ``import coacd`` fail for the duration of a test."""
    monkeypatch.setitem(sys.modules, "coacd", None)


# ---------------------------------------------------------------------------------------
# manifold check and repair


def test_is_manifold():
    assert is_manifold(box_mesh((0.1, 0.2, 0.3)))
    assert not is_manifold(load_mesh(mug_mesh_path()))  # two holes
    # pybullet_data's mug collision mesh has edges shared by four faces
    assert not is_manifold(load_mesh(DATA / "objects/mug_col.obj"))
    assert not is_manifold(trimesh.Trimesh())


def test_repair_closes_the_mug(mug):
    before = mug.copy()
    loops = dec._boundary_loops(mug)
    assert sorted(len(loop) for loop in loops) == [12, 12]

    repaired = repair_mesh(mug)

    assert not mug.is_watertight and np.array_equal(mug.vertices, before.vertices)
    assert repaired.is_watertight and repaired.is_winding_consistent
    assert is_manifold(repaired)
    assert repaired.volume > 0
    assert repaired.volume == pytest.approx(abs(mug.volume), rel=1e-3)
    assert len(repaired.faces) == len(mug.faces) + 24  # one fan triangle per boundary edge


def test_repair_merges_the_ducks_texture_seams():
    # the duck's obj repeats vertices along texture seams: open edges until they are merged
    scene = trimesh.load_scene(DATA / "duck.obj", process=False)
    (raw,) = scene.geometry.values()
    raw = trimesh.Trimesh(raw.vertices, raw.faces, process=False)
    assert not raw.is_watertight
    repaired = repair_mesh(raw)
    assert is_manifold(repaired) and repaired.is_watertight
    assert len(repaired.faces) == len(raw.faces)  # closed by merging alone, no cap needed


def test_repair_caps_a_hole_in_a_box_and_fixes_winding():
    box = box_mesh((0.1, 0.2, 0.3))
    faces = box.faces[1:].copy()  # one triangle missing
    faces[:3] = faces[:3, ::-1]  # and three faces wound the wrong way
    broken = trimesh.Trimesh(box.vertices, faces, process=False)
    repaired = repair_mesh(broken)
    assert repaired.is_watertight and repaired.is_winding_consistent
    assert repaired.volume == pytest.approx(0.006, rel=1e-9)


def test_repair_merges_duplicates_and_drops_degenerate_faces():
    box = box_mesh((0.1, 0.1, 0.1))
    # unmerged copy: every face with its own three vertices, plus a duplicate and a sliver
    v = box.vertices[box.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    f = np.vstack([f, f[:1], [[0, 0, 1]]])
    messy = trimesh.Trimesh(v, f, process=False)
    repaired = repair_mesh(messy)
    assert len(repaired.vertices) == 8 and len(repaired.faces) == 12
    assert repaired.is_watertight


# ---------------------------------------------------------------------------------------
# convex input


def test_convex_box_is_one_piece_without_coacd(monkeypatch, tmp_path):
    _no_coacd(monkeypatch)
    box = box_mesh((0.1, 0.06, 0.04))
    box.apply_transform(trimesh.transformations.random_rotation_matrix(np.random.default_rng(1).random(3)))
    pieces = decompose(box, cache_dir=tmp_path)
    assert len(pieces) == 1
    assert pieces[0].volume == pytest.approx(box.volume, rel=1e-9)
    assert list(tmp_path.iterdir()) == []  # nothing cached for a convex mesh


def test_a_mesh_of_convex_parts_is_its_own_decomposition(monkeypatch, tmp_path):
    """Two boxes that overlap, exported as one mesh: closed, but it intersects itself (CoACD
    ran into its time limit on it). Each part is convex: its own piece, no CoACD at all; so
    are the convex parts of pybullet_data's random objects."""
    _no_coacd(monkeypatch)
    a, b = box_mesh((0.04, 0.04, 0.04)), box_mesh((0.04, 0.04, 0.04))
    b.apply_translation([0.02, 0.01, 0.0])
    both = trimesh.util.concatenate([a, b])
    assert both.is_watertight and not is_convex(both)
    pieces = decompose(both, cache_dir=tmp_path, name="two_boxes")
    assert len(pieces) == 2 and all(dec.box_pose(p) is not None for p in pieces)
    assert sorted(tuple(np.round(p.bounds[0], 6)) for p in pieces) == [(-0.02, -0.02, -0.02), (0.0, -0.01, -0.02)]
    random_parts = load_mesh(DATA / "random_urdfs/010/010.obj", scale=0.015)
    pieces = decompose(random_parts, cache_dir=tmp_path)
    assert len(pieces) == 11 and sum(p.volume for p in pieces) >= random_parts.volume * (1 - 1e-9)
    assert list(tmp_path.iterdir()) == []  # nothing to cache


def test_convex_parts_written_with_rounded_coordinates_are_their_own_decomposition(monkeypatch, tmp_path):
    """pybullet_data's teddy is V-HACD's 15 hulls in one OBJ, written with six significant
    digits: rounding leaves two of them a little short of their own hull (2e-6). They are
    still its convex pieces, at once, not a CoACD run of tens of seconds."""
    _no_coacd(monkeypatch)
    teddy = load_mesh(DATA / "teddy2_VHACD_CHs.obj", scale=0.1)
    parts = teddy.split(only_watertight=False)
    assert not all((p.convex_hull.volume - p.volume) <= 1e-6 * p.convex_hull.volume for p in parts)
    t0 = time.perf_counter()
    pieces = decompose(teddy, cache_dir=tmp_path)
    assert time.perf_counter() - t0 < 2.0
    assert len(pieces) == len(parts) == 15
    assert sum(p.volume for p in pieces) == pytest.approx(sum(p.volume for p in parts), rel=1e-5)
    assert list(tmp_path.iterdir()) == []  # nothing to cache
    # a dent is still a dent: a box with one face pushed in 2 % of its depth needs CoACD
    box = box_mesh((0.04, 0.04, 0.04)).subdivide()
    v = np.array(box.vertices)
    v[np.isclose(v[:, 2], 0.02) & np.all(np.isclose(v[:, :2], 0.0), axis=1), 2] -= 0.0008
    assert not is_convex(trimesh.Trimesh(v, box.faces, process=False))


def test_coacd_says_when_it_starts(tmp_path, small_object, caplog):
    pytest.importorskip("coacd")
    with caplog.at_level(logging.INFO, logger="gkb.decompose"):
        decompose(small_object, cache_dir=tmp_path, name="ring")
    assert f"decomposing ring into convex pieces with CoACD (once: they are cached in {tmp_path}" in caplog.text


def test_convex_pybullet_meshes_are_one_piece(monkeypatch, tmp_path):
    _no_coacd(monkeypatch)
    for name in ("cube.obj", "sphere_smooth.obj"):
        mesh = load_mesh(DATA / name, scale=0.05)
        assert is_convex(mesh)
        assert len(decompose(mesh, cache_dir=tmp_path)) == 1
    assert not is_convex(load_mesh(mug_mesh_path()))


def test_missing_coacd_is_a_decomposition_error(monkeypatch, tmp_path, ring_file):
    _no_coacd(monkeypatch)
    with pytest.raises(DecompositionError, match="cannot decompose ring.obj: CoACD is not installed"):
        decompose(load_mesh(ring_file), cache_dir=tmp_path)


def test_bad_meshes_are_mesh_errors(tmp_path):
    with pytest.raises(MeshError, match="no faces"):
        decompose(trimesh.Trimesh(), cache_dir=tmp_path)
    box = box_mesh((0.1, 0.1, 0.1))
    v = box.vertices.copy()
    v[0, 0] = np.inf
    with pytest.raises(MeshError, match="cannot decompose thing: it has non-finite vertices"):
        decompose(trimesh.Trimesh(v, box.faces, process=False), cache_dir=tmp_path, name="thing")


def test_params_are_frozen_and_checked():
    p = CoacdParams()
    assert (p.threshold, p.mcts_iterations, p.mcts_max_depth, p.mcts_nodes) == (0.05, 30, 2, 10)
    assert (p.preprocess_mode, p.preprocess_resolution, p.max_convex_hull) == ("off", 30, -1)
    assert (p.resolution, p.seed, p.decimate) == (2000, 0, False)
    with pytest.raises(Exception):
        p.threshold = 0.2
    with pytest.raises(DecompositionError, match="preprocess_mode"):
        CoacdParams(preprocess_mode="sometimes")
    with pytest.raises(DecompositionError, match="threshold"):
        CoacdParams(threshold=0.0)


# ---------------------------------------------------------------------------------------
# CoACD on non-convex meshes


def test_random_object_decomposes_into_convex_pieces(random_object, tmp_path):
    pytest.importorskip("coacd")
    pieces = decompose(random_object, cache_dir=tmp_path)
    assert len(pieces) >= 3
    for p in pieces:
        assert p.is_watertight and p.is_convex and p.volume > 0
    stats = coverage(random_object, pieces, samples=6000)
    # union of pieces within a few % of the mesh: little missed, little added
    assert stats["missed"] < 0.02
    assert stats["spill"] < 0.05
    assert abs(stats["excess"]) < 0.05


def test_mug_decomposition_keeps_cavity_and_handle_hole_empty(mug, mug_run):
    pieces, seconds = mug_run
    assert len(pieces) >= 10
    assert all(p.is_convex for p in pieces)
    solid = repair_mesh(mug)
    # the cup's cavity: its axis is z through the origin, the bottom at z=0, 1 dm tall
    cavity = np.array([[0.0, 0.0, z] for z in np.linspace(0.02, 0.095, 8)])
    assert np.all(np.abs(winding_number(solid, cavity)) < 0.5)
    assert not inside_pieces(pieces, cavity).any()
    # the handle's hole: on the +y side, between the cup's wall and the handle
    line = np.array([[0.0, y, 0.05] for y in np.linspace(0.045, 0.08, 36)])
    outside = np.abs(winding_number(solid, line)) < 0.5
    inner = line[1:-1][outside[:-2] & outside[1:-1] & outside[2:]]  # 1 mm from the mesh
    hole = inner[(inner[:, 1] > 0.045) & (inner[:, 1] < 0.07)]
    assert len(hole) >= 20
    # empty but for the pieces' 1-2 mm overshoot along the handle's curved inner side
    assert inside_pieces(pieces, hole).mean() < 0.1
    assert not inside_pieces(pieces, hole[2:-3]).any()
    stats = coverage(mug, pieces, samples=6000)
    assert stats["missed"] < 0.01
    assert stats["excess"] < 0.15


def test_non_manifold_mesh_falls_back_to_preprocessing(monkeypatch, tmp_path, small_object):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    seen = []
    real = coacd_worker.run

    def spy(vertices, faces, kwargs, label, **kw):
        seen.append(dict(kwargs))
        return real(vertices, faces, kwargs, label, **kw)

    monkeypatch.setattr(coacd_worker, "run", spy)
    mesh = load_mesh(DATA / "objects/mug_col.obj")
    pieces = decompose(mesh, cache_dir=tmp_path)
    assert seen and seen[0]["preprocess_mode"] == "on"
    assert seen[0]["preprocess_resolution"] == 30
    assert len(pieces) >= 2

    seen.clear()
    decompose(small_object, cache_dir=tmp_path)
    assert seen[0]["preprocess_mode"] == "off"  # manifold after repair: no remeshing


def test_coacd_failure_is_a_decomposition_error(monkeypatch, tmp_path, small_object):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    m = repair_mesh(small_object)
    # the child's own failure, reported with its last line
    with pytest.raises(DecompositionError, match="CoACD failed on ring.obj: TypeError: .*no_such_setting"):
        coacd_worker.run(m.vertices, m.faces, {**CoacdParams().as_dict(), "no_such_setting": 1}, "ring.obj")
    monkeypatch.setattr(coacd_worker, "run", lambda *a, **kw: [])
    with pytest.raises(DecompositionError, match="no convex piece for my object"):
        decompose(small_object, cache_dir=tmp_path, name="my object")


# ---------------------------------------------------------------------------------------
# cache


def test_cache_hit_is_fast_and_identical(mug, mug_run, mug_cache):
    pieces, first = mug_run
    files = list(mug_cache.glob("*.npz"))
    assert [f.name for f in files] == [cache_key(mug, CoacdParams()) + ".npz"]

    t0 = time.perf_counter()
    again = decompose(mug, cache_dir=mug_cache)
    second = time.perf_counter() - t0

    assert second < first / 10
    assert len(again) == len(pieces)
    for a, b in zip(pieces, again):
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    # no pickle in the cache file
    with np.load(files[0], allow_pickle=False) as data:
        assert {"vertices", "faces", "vertex_counts", "face_counts", "key"} <= set(data.files)
    assert not list(mug_cache.glob("*.tmp"))


def test_cache_key_follows_the_raw_mesh_and_params(mug):
    key = cache_key(mug)
    assert len(key) == 64 and int(key, 16) >= 0
    assert cache_key(mug.copy()) == key

    rotated = mug.copy()
    rotated.apply_transform(_rot4(90))
    assert cache_key(rotated) != key
    # trimesh's own identifier does not see the rotation; the cache key must
    assert rotated.identifier_hash == mug.identifier_hash
    moved = mug.copy().apply_translation([0.01, 0, 0])
    assert cache_key(moved) != key
    assert cache_key(mug, CoacdParams(threshold=0.04)) != key
    assert cache_key(mug, CoacdParams(seed=1)) != key
    # the dtype of the faces does not matter, only their values
    same = trimesh.Trimesh(mug.vertices.astype(np.float64), mug.faces.astype(np.int32), process=False)
    assert cache_key(same) == key


def _rot4(degrees):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    return T


def test_corrupt_cache_file_is_recomputed(small_object, tmp_path, caplog):
    pytest.importorskip("coacd")
    first = decompose(small_object, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.npz")
    for garbage in (b"not an npz file", path.read_bytes()[:200]):
        path.write_bytes(garbage)
        with caplog.at_level(logging.WARNING, logger="gkb.decompose"):
            caplog.clear()
            again = decompose(small_object, cache_dir=tmp_path)
        assert any("unreadable CoACD cache file" in r.getMessage() for r in caplog.records)
        assert len(again) == len(first)
        for a, b in zip(first, again):
            assert np.allclose(a.vertices, b.vertices)
        # rewritten: the next call reads it without a warning
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="gkb.decompose"):
            decompose(small_object, cache_dir=tmp_path)
        assert not caplog.records


def test_use_cache_false_and_default_dir(monkeypatch, tmp_path, small_object):
    pytest.importorskip("coacd")
    monkeypatch.setenv("GKB_CACHE_DIR", str(tmp_path / "envcache"))
    assert default_cache_dir() == tmp_path / "envcache"
    decompose(small_object, use_cache=False)
    assert not (tmp_path / "envcache").exists()
    decompose(small_object)
    assert len(list((tmp_path / "envcache").glob("*.npz"))) == 1
    monkeypatch.delenv("GKB_CACHE_DIR")
    assert default_cache_dir() == Path.home() / ".cache" / "gkb" / "coacd"


# ---------------------------------------------------------------------------------------
# simplify_hull


def test_simplify_hull_of_mug_pieces(mug_run):
    pieces, _ = mug_run
    total = kept = 0.0
    for p in pieces:
        s = simplify_hull(p, max_vertices=16)
        assert len(s.vertices) <= 16
        assert s.is_convex and s.is_watertight
        # inside the piece: every chosen vertex is one of the piece's
        d = np.linalg.norm(s.vertices[:, None, :] - p.vertices[None, :, :], axis=2).min(axis=1)
        assert d.max() < 1e-12
        assert s.volume <= p.volume * (1 + 1e-9)
        assert surface_error(p, s) < 0.003  # metres, on a 12 cm mug
        total += p.volume
        kept += s.volume
    assert kept / total > 0.95


@pytest.mark.parametrize(
    "mesh, min_kept",
    [
        (cylinder_mesh(0.03, 0.1, sections=64), 0.88),
        (trimesh.creation.icosphere(subdivisions=3, radius=0.04), 0.6),
    ],
)
def test_simplify_hull_of_smooth_convex_shapes(mesh, min_kept):
    for n in (4, 8, 16, 32):
        s = simplify_hull(mesh, max_vertices=n)
        assert len(s.vertices) <= n and s.is_convex
    s = simplify_hull(mesh, 16)
    assert s.volume / mesh.volume > min_kept
    small = box_mesh((0.1, 0.1, 0.1))
    assert len(simplify_hull(small, 16).vertices) == 8  # already small enough
    with pytest.raises(MeshError):
        simplify_hull(small, 3)


def test_box_pose_finds_a_turned_box_and_nothing_else():
    R = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, [0.01, -0.02, 0.03]
    box = box_mesh([0.05, 0.02, 0.08])
    box.apply_transform(X)
    found = dec.box_pose(box)
    assert found is not None
    X_OB, ext = found
    assert sorted(ext) == pytest.approx([0.02, 0.05, 0.08], abs=1e-9)
    assert np.linalg.det(X_OB[:3, :3]) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(X_OB[:3, 3], X[:3, 3], atol=1e-9)
    # the box the pose and extents describe has the mesh's corners
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * 0.5 * ext
    placed = corners @ X_OB[:3, :3].T + X_OB[:3, 3]
    d = np.linalg.norm(placed[:, None, :] - box.vertices[None, :, :], axis=2)
    assert d.min(axis=1).max() < 1e-9
    # eight vertices that are not a box: a frustum; fewer or more: a tetrahedron, a cylinder
    square = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    frustum = trimesh.convex.convex_hull(np.vstack([0.02 * square + [0, 0, -0.02], 0.01 * square + [0, 0, 0.02]]))
    assert len(frustum.vertices) == 8 and dec.box_pose(frustum) is None
    assert dec.box_pose(trimesh.convex.convex_hull(np.eye(3).tolist() + [[0, 0, 0]])) is None
    assert dec.box_pose(cylinder_mesh(0.03, 0.1)) is None


def _prism(radius, length, sides, top_scale=1.0, phase=None):
    a = np.arange(sides) * 2 * np.pi / sides if phase is None else phase
    ring = np.c_[np.cos(a), np.sin(a)]
    v = np.vstack([np.c_[radius * ring, np.full(sides, -0.5 * length)],
                   np.c_[top_scale * radius * ring, np.full(sides, 0.5 * length)]])
    return trimesh.convex.convex_hull(v)


def test_cylinder_pose_finds_a_turned_cylinder_of_the_pieces_volume():
    R = Rotation.from_euler("xyz", [0.4, 1.2, -0.3]).as_matrix()
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, [0.02, 0.01, -0.05]
    for sides in (32, 64):
        piece = trimesh.convex.convex_hull(cylinder_mesh(0.03, 0.12, sections=sides).vertices)
        piece.apply_transform(X)
        found = dec.cylinder_pose(piece)
        assert found is not None, sides
        X_OC, radius, length = found
        assert length == pytest.approx(0.12, abs=1e-9)
        assert np.pi * radius ** 2 * length == pytest.approx(piece.volume, rel=1e-9)  # the same solid volume
        assert 0.03 * np.cos(np.pi / sides) < radius < 0.03
        assert np.linalg.det(X_OC[:3, :3]) == pytest.approx(1.0, abs=1e-9)
        assert abs(X_OC[:3, 2] @ R[:, 2]) == pytest.approx(1.0, abs=1e-9)  # along the axis
        np.testing.assert_allclose(X_OC[:3, 3], X[:3, 3], atol=1e-9)
        # every vertex of the piece on the cylinder's rim, within the deviation
        local = (piece.vertices - X_OC[:3, 3]) @ X_OC[:3, :3]
        np.testing.assert_allclose(np.abs(local[:, 2]), 0.5 * length, atol=1e-9)
        assert np.abs(np.linalg.norm(local[:, :2], axis=1) - radius).max() <= 0.005 * radius


def test_cylinder_pose_survives_rounded_corners():
    """A can stored in float32 (STL) or with 8 digits (OBJ), its axis slanted: its caps'
    triangulation has slivers whose normals are far off the axis, and it is still found."""
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    X = trimesh.geometry.align_vectors([0, 0, 1], axis)
    X[:3, 3] = [0.2, -0.1, 0.05]
    piece = trimesh.convex.convex_hull(cylinder_mesh(0.025, 0.11, sections=64).vertices)
    piece.apply_transform(X)
    for rounded in (piece.vertices.astype(np.float32).astype(np.float64), np.round(piece.vertices, 8)):
        found = dec.cylinder_pose(trimesh.Trimesh(rounded, piece.faces, process=False))
        assert found is not None
        X_OC, radius, length = found
        assert abs(X_OC[:3, 2] @ axis) == pytest.approx(1.0, abs=1e-6)
        assert length == pytest.approx(0.11, abs=1e-6) and 0.025 * np.cos(np.pi / 64) < radius < 0.025


def test_cylinder_pose_rejects_what_is_not_a_fine_right_cylinder():
    assert dec.cylinder_pose(_prism(0.03, 0.1, 26)) is not None
    assert dec.cylinder_pose(_prism(0.03, 0.1, 16)) is None  # too coarse: 1.3 % off the circle
    assert dec.cylinder_pose(_prism(0.03, 0.1, 32, top_scale=0.9)) is None  # a frustum
    uneven = np.arange(32) * 2 * np.pi / 32 + 0.02 * np.sin(np.arange(32))
    assert dec.cylinder_pose(_prism(0.03, 0.1, 32, phase=uneven)) is None  # not a regular polygon
    twisted = _prism(0.03, 0.1, 32).vertices.copy()
    top = twisted[:, 2] > 0
    c, s = np.cos(0.05), np.sin(0.05)
    twisted[top, :2] = twisted[top, :2] @ np.array([[c, s], [-s, c]])
    assert dec.cylinder_pose(trimesh.convex.convex_hull(twisted)) is None  # caps turned: not a right prism
    assert dec.cylinder_pose(box_mesh([0.05, 0.05, 0.05])) is None
    assert dec.cylinder_pose(trimesh.creation.icosphere(subdivisions=2, radius=0.03)) is None


# ---------------------------------------------------------------------------------------
# CoACD in a capped child process


def test_a_thread_the_memory_cap_kept_from_starting_is_out_of_memory(monkeypatch):
    """Under a tight cap the child may fail first on a thread's stack (C++'s pthread_create),
    not on an allocation: that is the cap too, and the error says to allow more memory."""
    import subprocess

    from gkb import coacd_worker

    died = subprocess.CompletedProcess([], -6, b"", b"terminate called after throwing an instance of "
                                       b"'std::system_error'\n  what():  pthread_create has failed: Resource "
                                       b"temporarily unavailable\n")
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: died)
    with pytest.raises(DecompositionError, match="CoACD ran out of memory on torus") as err:
        coacd_worker.run(np.zeros((4, 3)), np.zeros((4, 3), dtype=int), {}, "torus", budget=1 << 20)
    _what_to_do_is_what_a_user_can_do(str(err.value), "decompose.memory_gib")


def test_coacd_runs_out_of_memory_as_an_error_not_a_crash(small_object):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    m = repair_mesh(small_object)
    with pytest.raises(DecompositionError, match=r"ran out of memory on tiny \(limit 0.000977 GiB") as err:
        coacd_worker.run(m.vertices, m.faces, CoacdParams().as_dict(), "tiny", budget=1 << 20)
    _what_to_do_is_what_a_user_can_do(str(err.value), "decompose.memory_gib")
    parts = coacd_worker.run(m.vertices, m.faces, CoacdParams().as_dict(), "tiny")  # and with room it works
    assert len(parts) >= 2 and all(len(v) >= 4 for v, _ in parts)


def test_coacd_time_limit(small_object):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    m = repair_mesh(small_object)
    with pytest.raises(DecompositionError, match=r"did not finish tiny within 0.01 s") as err:
        coacd_worker.run(m.vertices, m.faces, CoacdParams().as_dict(), "tiny", timeout=0.01)
    _what_to_do_is_what_a_user_can_do(str(err.value), "decompose.timeout_s")


def _what_to_do_is_what_a_user_can_do(msg, setting):
    # the settings named are ones gkb has (no CoACD parameter is a setting), and so is the way out
    assert setting in msg and "coarser settings" not in msg and "\n" not in msg
    assert "closed convex parts" in msg


@pytest.mark.parametrize("var,value", [("GKB_COACD_MEMORY", "lots"), ("GKB_COACD_MEMORY", "-1"),
                                       ("GKB_COACD_TIMEOUT", "soon"), ("GKB_COACD_TIMEOUT", "0")])
def test_coacd_limits_from_the_environment_are_checked(monkeypatch, var, value):
    from gkb import coacd_worker

    monkeypatch.setenv(var, value)
    with pytest.raises(DecompositionError, match=var):
        coacd_worker.memory_budget() if "MEMORY" in var else coacd_worker.time_limit()


def test_a_failed_decomposition_is_tried_again_with_preprocessing(monkeypatch, small_object, tmp_path):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    real, modes = coacd_worker.run, []

    def once_out_of_memory(vertices, faces, kwargs, label, **kw):
        modes.append(kwargs["preprocess_mode"])
        if kwargs["preprocess_mode"] == "off":
            raise DecompositionError(f"CoACD ran out of memory on {label}")
        return real(vertices, faces, kwargs, label, **kw)

    monkeypatch.setattr(coacd_worker, "run", once_out_of_memory)
    pieces = decompose(small_object, cache_dir=tmp_path)
    assert modes == ["off", "on"] and len(pieces) >= 1


@pytest.mark.slow
def test_self_intersecting_hulls_decompose_after_preprocessing(tmp_path):
    """pybullet_data's teddy is V-HACD's hulls in one OBJ: closed, but its hulls overlap. CoACD
    as such allocated until the machine had no memory left; now the capped child fails and the
    manifold preprocessing decomposes it."""
    pytest.importorskip("coacd")
    teddy = load_mesh(DATA / "teddy2_VHACD_CHs.obj", scale=0.1)
    # decompose() takes the teddy's hulls as its pieces: CoACD on the whole, as for a
    # self-intersecting mesh whose parts are not convex
    pieces = dec._run_coacd(repair_mesh(teddy), CoacdParams(), "teddy")
    assert len(pieces) >= 2
    assert sum(p.volume for p in pieces) == pytest.approx(teddy.convex_hull.volume, rel=0.6)


def test_a_timeout_is_not_tried_again(monkeypatch, small_object, tmp_path):
    pytest.importorskip("coacd")
    from gkb import coacd_worker

    modes = []

    def too_slow(vertices, faces, kwargs, label, **kw):
        modes.append(kwargs["preprocess_mode"])
        raise coacd_worker.CoacdTimeout(f"CoACD did not finish {label}")

    monkeypatch.setattr(coacd_worker, "run", too_slow)
    with pytest.raises(DecompositionError, match="did not finish"):
        decompose(small_object, cache_dir=tmp_path)
    assert modes == ["off"]


def test_cli_decompose_limits(tmp_path):
    pytest.importorskip("coacd")
    from clihelp import gkb, one_line_error

    mesh = DATA / "duck.obj"
    common = ["task=execute", "object=mesh", f"object.mesh={mesh}", "object.scale=0.05",
              f"cache_dir={tmp_path / 'cache'}"]
    one_line_error(gkb(*common, "decompose.timeout_s=0.01", cwd=tmp_path),
                   "CoACD did not finish duck within 0.01 s: allow it longer (decompose.timeout_s")
    one_line_error(gkb(*common, "decompose.memory_gib=0", cwd=tmp_path), "decompose.memory_gib must be a number > 0")
    assert not list((tmp_path / "cache").glob("*.npz"))  # nothing half-decomposed was cached


def test_fewer_vertices_keeps_a_round_piece_inside_itself_and_nearly_whole():
    from gkb.decompose import fewer_vertices

    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.05)  # 10,242 vertices
    small = fewer_vertices(ball, 512)
    assert 4 <= len(small.vertices) <= 512
    assert small.is_convex and small.volume > 0.97 * ball.volume
    assert small.volume <= ball.volume * (1 + 1e-9)
    own = {tuple(v) for v in np.round(ball.vertices, 12)}
    assert all(tuple(v) in own for v in np.round(small.vertices, 12)), "its vertices are the ball's own"
    assert fewer_vertices(small, 512) is small  # few enough already
