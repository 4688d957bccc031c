"""Headless pictures of grasps: PNG files, z-buffer, framing, atomic writes."""

import re
import struct
import zlib

import numpy as np
import pytest

from gkb.errors import ConfigError, MeshError
from gkb.objects import box_mesh, make_object
from gkb.render import (
    BACKGROUND,
    BOX_FACES,
    MATERIAL_COLOURS,
    OBSTACLE,
    SUPPORT,
    Camera,
    RenderError,
    box_item,
    encode_png,
    frame_camera,
    grasp_meshes,
    render_grasp,
    render_image,
    render_scene,
    write_png,
)
from gkb.sim import Obstacle
from gkb.transforms import make_pose

RED, BLUE = (0.9, 0.1, 0.1), (0.1, 0.1, 0.9)


def side_pose(face_x: float, clearance: float) -> np.ndarray:
    """The hand beside a face at x = face_x, palm towards -x of W, its x axis along +z of W."""
    return make_pose(np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), (face_x + clearance, 0.0, 0.0))


def read_png(path) -> np.ndarray:
    """Decode an 8-bit RGB, non-interlaced PNG written without row filters, checking every CRC."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        chunks.append((kind, body))
        pos += 12 + n
    assert chunks[0][0] == b"IHDR" and chunks[-1] == (b"IEND", b"")
    w, h, depth, colour, compression, filtering, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert (depth, colour, compression, filtering, interlace) == (8, 2, 0, 0, 0)
    raw = zlib.decompress(b"".join(body for kind, body in chunks if kind == b"IDAT"))
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(h, 1 + 3 * w)
    assert np.all(rows[:, 0] == 0)
    return rows[:, 1:].reshape(h, w, 3)


def background_u8():
    return np.round(np.asarray(BACKGROUND) * 255.0).astype(np.uint8)


@pytest.fixture(scope="module")
def box(hand):
    return make_object(box_mesh((0.06, 0.06, 0.15)), name="box", material="plastic",
                       max_volume=hand.max_graspable_volume)


def colour_share(pixels: np.ndarray, rgb) -> float:
    """The share of ``pixels`` (k, 3) that are a shade of ``rgb`` (the same direction in RGB)."""
    p = pixels.reshape(-1, 3).astype(float)
    c = np.asarray(rgb) / np.linalg.norm(rgb)
    n = np.linalg.norm(p, axis=1)
    cos = (p @ c) / np.where(n > 0, n, 1.0)
    return float(np.mean((cos > 0.998) & (n > 40)))


def test_grasp_picture_is_a_valid_png_showing_hand_and_object(tmp_path, hand, box):
    X_WH = side_pose(0.03, 0.02)
    q = hand.open_configuration(0.0)
    path = render_grasp(tmp_path / "grasp.png", hand, X_WH, q, box, np.eye(4), support=-0.075,
                        title="box eps=0.123")
    assert path == tmp_path / "grasp.png"
    img = read_png(path)
    assert img.shape == (480, 1280, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20
    blue = MATERIAL_COLOURS["plastic"]
    for view in (img[:, :640], img[:, 640:]):  # the object in the middle of both views
        assert colour_share(view[160:320, 213:427], blue) > 0.2
        # the hand's greys are there too
        grey = view[(np.ptp(view.astype(int), axis=-1) < 12) & (view.max(axis=-1) < 200)]
        assert len(grey) > 2000
    assert img[8:24, 8:100].min() < 80  # the title's ink

    one = read_png(render_grasp(tmp_path / "one.png", hand, X_WH, q, box, views=1, width=320, height=200))
    assert one.shape == (200, 320, 3)


def test_grasp_meshes_poses_every_link_box(hand, box):
    X_WH = side_pose(0.03, 0.02)
    q = hand.open_configuration(0.3)
    items = grasp_meshes(hand, X_WH, q, box, make_pose(p=(0.0, 0.0, 0.1)))
    n_boxes = sum(len(link.boxes) for link in hand.links.values())
    assert len(items) == n_boxes + 1
    poses = hand.fk(q)
    palm = hand.links["palm"].boxes[0].corners_L() @ (X_WH @ poses["palm"])[:3, :3].T + (X_WH @ poses["palm"])[:3, 3]
    assert any(np.allclose(it.vertices, palm) for it in items[:n_boxes])
    assert np.allclose(items[-1].vertices, np.asarray(box.mesh.vertices) + (0.0, 0.0, 0.1))
    assert items[-1].color == MATERIAL_COLOURS["plastic"]
    support = Obstacle("support", make_pose(p=(0.0, 0.0, -0.085)), extents=(0.6, 0.6, 0.02))
    block = Obstacle("block", make_pose(p=(0.2, 0.0, 0.0)), pieces=[box_mesh((0.05, 0.05, 0.05))])
    more = grasp_meshes(hand, X_WH, q, box, obstacles=[support, block], support=-0.2)
    assert [it.color for it in more[-3:]] == [SUPPORT, OBSTACLE, SUPPORT]
    assert np.allclose(more[-2].vertices.mean(axis=0), (0.2, 0.0, 0.0))
    assert np.isclose(more[-1].vertices[:, 2].max(), -0.2)


def test_box_faces_wind_outwards():
    item = box_item((1.0, 2.0, 3.0), np.eye(4), RED)
    tri = item.vertices[BOX_FACES]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("ij,ij->i", normals, tri.mean(axis=1)) > 0)
    assert len({tuple(sorted(f)) for f in BOX_FACES}) == 12


@pytest.mark.parametrize("order", [1, -1])
def test_nearer_box_hides_the_farther_one(order):
    near = box_item((0.1, 0.1, 0.1), make_pose(p=(0.0, -0.2, 0.0)), RED)
    far = box_item((0.3, 0.3, 0.3), make_pose(p=(0.0, 0.2, 0.0)), BLUE)
    camera = Camera(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov=40.0)
    img = render_image([near, far][::order], width=160, height=120, camera=camera, outline=False)
    r, g, b = img[60, 80].astype(int)
    assert r > 2 * b and r > 2 * g  # the overlap: red
    r, g, b = img[60, 80 + 17].astype(int)
    assert b > 2 * r and b > 2 * g  # beside the red box: the blue one
    assert np.all(img[2, 2] == background_u8())


def test_a_see_through_occluder_shows_what_it_hides():
    grasp = box_item((0.1, 0.1, 0.1), make_pose(p=(0.0, 0.2, 0.0)), BLUE)
    wall = box_item((0.6, 0.02, 0.6), make_pose(p=(0.0, -0.2, 0.0)), RED)
    camera = Camera(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov=40.0)
    opaque = render_image([grasp, wall], width=160, height=120, camera=camera, outline=False).astype(int)
    ghost = render_image([grasp, wall], width=160, height=120, camera=camera, outline=False, see_through=1).astype(int)
    r, g, b = opaque[60, 80]
    assert r > 2 * b  # the wall hides the box
    r, g, b = ghost[60, 80]
    assert b > r and b > g  # the box shows through the wall
    assert np.array_equal(ghost[5, 80], opaque[5, 80]) and ghost[5, 80, 0] > 2 * ghost[5, 80, 2]  # the wall elsewhere


def test_up_is_up_in_the_picture():
    low = box_item((0.1, 0.1, 0.1), make_pose(p=(0.0, 0.0, -0.2)), RED)
    high = box_item((0.1, 0.1, 0.1), make_pose(p=(0.0, 0.0, 0.2)), BLUE)
    img = render_image([low, high], width=120, height=160,
                       camera=Camera(eye=(0.0, -1.5, 0.0), target=(0.0, 0.0, 0.0)))
    rows_blue = np.flatnonzero((img[..., 2].astype(int) - img[..., 0] > 60).any(axis=1))
    rows_red = np.flatnonzero((img[..., 0].astype(int) - img[..., 2] > 60).any(axis=1))
    assert rows_blue.max() < rows_red.min()


def test_camera_looking_away_sees_only_background(tmp_path):
    scene = [box_item((0.1, 0.1, 0.1), np.eye(4), RED)]
    away = Camera(eye=(0.0, -1.0, 0.0), target=(0.0, -2.0, 0.0))
    img = read_png(render_scene(scene, tmp_path / "empty.png", width=64, height=48, camera=away))
    assert img.shape == (48, 64, 3) and np.all(img == background_u8())
    aside = Camera(eye=(5.0, -1.0, 0.0), target=(5.0, 0.0, 0.0))
    assert np.all(render_image(scene, width=64, height=48, camera=aside) == background_u8())
    assert np.all(render_image([], width=8, height=8) == background_u8())


def test_framed_camera_sees_every_point():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(200, 3)) * (0.3, 0.1, 0.05) + (1.0, 2.0, 0.5)
    camera = frame_camera(points, (1.0, -1.0, 0.8), aspect=2.0)
    right, up, forward = camera.axes()
    rel = points - camera.eye
    z = rel @ forward
    t = np.tan(np.radians(camera.fov) / 2)
    u, v = rel @ right / z / (2.0 * t), rel @ up / z / t
    assert np.all(z > 0) and np.abs(u).max() <= 1.0 and np.abs(v).max() <= 1.0
    assert max(np.abs(u).max(), np.abs(v).max()) > 0.85  # filled, not lost in the middle


def test_write_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "pic.png"
    old = np.zeros((4, 4, 3), np.uint8)
    write_png(target, old)
    before = target.read_bytes()

    # a bad scene fails before the file is touched
    with pytest.raises(ConfigError, match="color"):
        render_scene([(np.zeros((3, 3)), [[0, 1, 2]], (2.0, 0.0, 0.0))], target)
    with pytest.raises(MeshError, match="vertex outside"):
        render_scene([(np.zeros((3, 3)), [[0, 1, 3]], RED)], target)

    # a write that fails at the end leaves the old file and no temporary one
    def fail(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("gkb.fileio.os.replace", fail)
    with pytest.raises(RenderError, match="No space left"):
        write_png(target, np.full((4, 4, 3), 255, np.uint8))
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pic.png"]

    # a file where a folder should be: a one-line error naming the path, nothing written
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(RenderError, match="cannot write picture '.*blocker/x.png'"):
        write_png(blocker / "x.png", old)
    # missing folders are made, as every gkb writer does
    assert read_png(write_png(tmp_path / "new" / "sub" / "x.png", old)).shape == (4, 4, 3)


def test_bad_input_is_one_line_error(hand, box):
    with pytest.raises(ConfigError, match="views"):
        render_grasp("unused.png", hand, np.eye(4), hand.open_configuration(0.0), box, views=3)
    with pytest.raises(ConfigError, match="width"):
        render_image([], width=0)
    with pytest.raises(ConfigError, match="parallel"):
        render_image([box_item((1, 1, 1), np.eye(4), RED)], camera=Camera((0, 0, 5), (0, 0, 0), up=(0, 0, 1)))
    with pytest.raises(ConfigError, match="uint8"):
        encode_png(np.zeros((4, 4, 3)))


def test_no_cracks_between_triangles_sharing_an_edge():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    item = (np.asarray(sphere.vertices), np.asarray(sphere.faces), BLUE)
    img = render_image([item], width=200, height=200, outline=False,
                       camera=Camera(eye=(0.0, -0.5, 0.0), target=(0.0, 0.0, 0.0), fov=40.0))
    background = np.all(img == background_u8(), axis=-1)
    j, i = np.mgrid[:200, :200]
    radius_px = 100.0 / np.tan(np.radians(20.0)) * 0.1 / np.sqrt(0.5**2 - 0.1**2)
    inside = np.hypot(i + 0.5 - 100.0, j + 0.5 - 100.0) < radius_px * 0.97
    assert inside.sum() > 8000 and not background[inside].any()
    assert background[~(np.hypot(i + 0.5 - 100.0, j + 0.5 - 100.0) < radius_px * 1.03)].all()


@pytest.mark.parametrize("kwargs, needle", [
    ({"X_WH": np.eye(3)}, "render: the hand pose X_WH must be a finite rigid 4x4 transform"),
    ({"X_WH": np.diag([5.0, 5.0, 5.0, 1.0])}, "a scale, shear or mirror"),
    ({"X_WH": np.full((4, 4), np.nan)}, "render: the hand pose X_WH"),
    ({"q": [0.0, 0.1]}, "render: the joints q must be 8 finite angles of hand 'barrett'"),
    ({"obstacles": Obstacle("cube", np.eye(4), extents=(0.1, 0.1, 0.1))}, "obstacles must be a list"),
    ({"support": True}, "support must be an Obstacle, a height (m) or None"),
])
def test_render_grasp_refuses_what_is_no_grasp(tmp_path, kwargs, needle):
    """A scaled pose drew a hand five times its size; a 3x3 pose, short joints, one obstacle
    for a list had been numpy's errors."""
    from gkb.errors import ConfigError
    from gkb.hands import get_hand
    from gkb.render import render_grasp

    hand = get_hand("barrett")
    args = {"X_WH": np.eye(4), "q": hand.open_configuration(0.0), **kwargs}
    with pytest.raises(ConfigError, match=re.escape(needle)):
        render_grasp(tmp_path / "g.png", hand, args["X_WH"], args["q"], obstacles=kwargs.get("obstacles", ()),
                     support=kwargs.get("support"))
    assert not (tmp_path / "g.png").exists()
