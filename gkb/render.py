"""Pictures of grasps as PNG files, drawn on the CPU: no display, no OpenGL, no imaging library.

A scene is a list of triangle meshes in the world frame W, each with one colour
(:class:`MeshItem`). :func:`render_image` rasterises them with a z-buffer and flat shading
(ambient plus Lambert from a light just above and left of the camera, both faces of a
triangle lit alike) and darkens the pixels along silhouettes and creases; :func:`write_png`
stores the image with ``zlib``. :func:`grasp_meshes` turns a hand at ``X_WH`` with joints
``q``, an object at ``X_WO``, obstacles and a support into such a scene, and
:func:`render_grasp` writes one picture of it from one or two viewpoints, optionally with a
title line.

The rasteriser works on all triangles at once in numpy: every triangle is cut into the pixel
rows its bounding box spans, each row into the run of pixel centres inside the triangle, and
the runs are expanded into fragments whose nearest one per pixel wins (``1/z`` interpolates
linearly across the screen, so depth is exact under perspective). The work grows with the
pixels covered, not with the triangles' bounding boxes. A triangle with a vertex behind the
camera's near plane is dropped, not clipped: the framed default cameras never need clipping.

Camera: a look-at camera (:class:`Camera`); image x runs right and y down, the camera's
``up`` points up in the picture. :func:`frame_camera` places one so that given points fill
the picture from a given direction.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from gkb.errors import ConfigError, GkbError, MeshError
from gkb.fileio import atomic_write

if TYPE_CHECKING:  # pragma: no cover
    from gkb.hand import HandModel
    from gkb.objects import GraspObject
    from gkb.sim import Obstacle

__all__ = [
    "BACKGROUND",
    "BOX_FACES",
    "Camera",
    "MeshItem",
    "RenderError",
    "box_item",
    "encode_png",
    "frame_camera",
    "grasp_meshes",
    "render_grasp",
    "render_image",
    "render_scene",
    "stamp_text",
    "write_png",
]


class RenderError(GkbError):
    """A picture cannot be written (the folder is not writable, the path is a folder, ...)."""


# ----------------------------------------------------------------------------------------
# Colours (linear RGB in [0, 1])

BACKGROUND = (0.96, 0.96, 0.97)
PALM = (0.30, 0.32, 0.36)
KNUCKLE = (0.46, 0.48, 0.52)
PROXIMAL = (0.63, 0.65, 0.69)
DISTAL = (0.76, 0.77, 0.80)
OBSTACLE = (0.72, 0.34, 0.30)
SUPPORT = (0.86, 0.84, 0.78)
OBJECT = (0.90, 0.56, 0.20)
#: Object colours by material name; other materials get :data:`OBJECT`.
MATERIAL_COLOURS = {
    "wood": (0.72, 0.52, 0.32),
    "cardboard": (0.78, 0.63, 0.42),
    "plastic": (0.20, 0.52, 0.86),
    "metal": (0.45, 0.58, 0.74),
    "ceramic": (0.88, 0.80, 0.66),
    "glass": (0.50, 0.80, 0.80),
    "rubber": (0.36, 0.30, 0.28),
}
TEXT = (0.12, 0.12, 0.14)

AMBIENT, DIFFUSE = 0.38, 0.62
EDGE_DARKEN = 0.45  # factor on silhouette and crease pixels
OCCLUDER_OPACITY = 0.3  # an obstacle in front of the grasp, over it (render_image's see_through)
CREASE_COS = math.cos(math.radians(35.0))  # neighbouring faces bent more than this: a crease
DEPTH_JUMP = 0.03  # relative depth step between neighbouring pixels that counts as an edge
MAX_SIDE = 8192  # pixels
SLAB = 0.005  # m: thickness of a support given by its height
NEAR = 1e-4  # m: a triangle with a vertex nearer to the camera's plane is not drawn


class MeshItem(NamedTuple):
    """One mesh of a scene: vertices in W (n, 3), triangles (m, 3) of vertex indices, an RGB
    colour in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[float, float, float]


#: Triangles of a box's eight corners ordered as :meth:`gkb.hand.BoxGeom.corners_L` orders
#: them (index ``4 ix + 2 iy + iz`` for the signs of x, y, z), wound outwards.
BOX_FACES = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 7, 5], [4, 6, 7],  # -x, +x
     [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # -y, +y
     [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],  # -z, +z
    dtype=np.int64,
)


def _box_corners(extents) -> np.ndarray:
    h = 0.5 * np.asarray(extents, dtype=np.float64).reshape(3)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return signs * h


def _apply(X: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(p, dtype=np.float64) @ X[:3, :3].T + X[:3, 3]


def box_item(extents, X_WB: np.ndarray, color) -> MeshItem:
    """A box of full side lengths ``extents`` centred at the origin of a frame B placed at X_WB."""
    return MeshItem(_apply(np.asarray(X_WB, float), _box_corners(extents)), BOX_FACES, tuple(color))


# ----------------------------------------------------------------------------------------
# Camera


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if not (n > 0.0 and math.isfinite(n)):
        raise ConfigError(f"camera: a direction must be a finite non-zero vector, not {v.tolist()}")
    return v / n


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at ``eye`` looking at ``target``; ``up`` is up in the picture (it need
    not be orthogonal to the view direction); ``fov`` is the vertical field of view in degrees."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 35.0

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit right, up and forward vectors of the image in W."""
        eye, target = np.asarray(self.eye, float), np.asarray(self.target, float)
        if not (np.all(np.isfinite(eye)) and np.all(np.isfinite(target))):
            raise ConfigError(f"camera: eye and target must be finite, not {self}")
        if not (0.0 < float(self.fov) < 180.0):
            raise ConfigError(f"camera: fov must lie in (0, 180) degrees, not {self.fov!r}")
        forward = _unit(target - eye)
        up = _unit(self.up)
        right = np.cross(forward, up)
        if np.linalg.norm(right) < 1e-6:
            raise ConfigError(f"camera: up {list(self.up)} is parallel to the view direction")
        right = right / np.linalg.norm(right)
        return right, np.cross(right, forward), forward


def frame_camera(points, direction=(1.0, -1.0, 0.8), *, up=(0.0, 0.0, 1.0), fov: float = 35.0,
                 aspect: float = 4.0 / 3.0, margin: float = 0.08) -> Camera:
    """A camera looking from ``direction`` (from the scene towards the eye) at which every one
    of ``points`` (k, 3) lies in the picture, with ``margin`` of the picture's half-size to
    spare, the points' extent centred. No points: a view of the unit box at the origin."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        p = _box_corners((1.0, 1.0, 1.0))
    d = _unit(direction)
    up = np.asarray(up, dtype=np.float64)
    if abs(float(np.dot(_unit(up), d))) > 0.999:
        raise ConfigError(f"camera: up {up.tolist()} is parallel to the view direction {d.tolist()}")
    lo, hi = p.min(axis=0), p.max(axis=0)
    target = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    tv = math.tan(math.radians(fov) / 2.0) * (1.0 - margin)
    th = tv * aspect
    forward = -d
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    dist = 0.0
    for _ in range(3):  # fit the distance, then re-centre the points' extent and fit again
        r = p - target
        x, y, z = r @ right, r @ cam_up, r @ forward
        dist = max(float(np.max(np.maximum(np.abs(x) / th, np.abs(y) / tv) - z)),
                   float(np.max(-z)) + 0.2 * radius)
        depth = dist + z
        u, v = x / depth, y / depth
        du, dv = 0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())
        if abs(du) < 1e-3 * th and abs(dv) < 1e-3 * tv:
            break
        target = target + dist * (du * right + dv * cam_up)
    eye = target + dist * d
    return Camera(tuple(eye.tolist()), tuple(target.tolist()), tuple(up.tolist()), float(fov))


# ----------------------------------------------------------------------------------------
# Rasterising


def _check_items(meshes: Iterable) -> list[MeshItem]:
    items = []
    for i, item in enumerate(meshes):
        try:
            vertices, faces, color = item
        except (TypeError, ValueError):
            raise ConfigError(f"scene item {i}: expected (vertices, faces, color), not {type(item).__name__}") from None
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        c = np.asarray(color, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise MeshError(f"scene item {i}: vertices must be finite (n, 3), not shape {v.shape}")
        if f.size == 0:
            continue
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise MeshError(f"scene item {i}: faces must be integer (m, 3), not {f.dtype} {f.shape}")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError(f"scene item {i}: a face refers to a vertex outside 0..{len(v) - 1}")
        if c.shape != (3,) or not np.all((c >= 0.0) & (c <= 1.0)):
            raise ConfigError(f"scene item {i}: color must be 3 numbers in [0, 1], not {color!r}")
        items.append(MeshItem(v, f.astype(np.int64), tuple(c.tolist())))
    return items


def _check_size(width, height) -> tuple[int, int]:
    for what, n in (("width", width), ("height", height)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_SIDE:
            raise ConfigError(f"image {what} must be an integer in 1..{MAX_SIDE}, not {n!r}")
    return int(width), int(height)


def _rasterize(sx: np.ndarray, sy: np.ndarray, iz: np.ndarray, width: int, height: int):
    """Nearest triangle per pixel: screen coordinates ``sx, sy`` (T, 3) in pixels (pixel
    ``(i, j)`` has its centre at ``(i + 0.5, j + 0.5)``), ``iz`` (T, 3) inverse depths.
    Returns the triangle index per pixel (-1: none) and the inverse depth, both (H * W,)."""
    ids = np.full(width * height, -1, dtype=np.int64)
    zbuf = np.full(width * height, -np.inf)
    x0 = np.maximum(np.ceil(sx.min(axis=1) - 0.5), 0.0)
    x1 = np.minimum(np.floor(sx.max(axis=1) - 0.5), width - 1.0)
    y0 = np.maximum(np.ceil(sy.min(axis=1) - 0.5), 0.0)
    y1 = np.minimum(np.floor(sy.max(axis=1) - 0.5), height - 1.0)
    area = (sx[:, 1] - sx[:, 0]) * (sy[:, 2] - sy[:, 0]) - (sx[:, 2] - sx[:, 0]) * (sy[:, 1] - sy[:, 0])
    keep = np.flatnonzero((x1 >= x0) & (y1 >= y0) & (np.abs(area) > 1e-12))
    if len(keep) == 0:
        return ids, zbuf
    sx, sy, iz, area = sx[keep], sy[keep], iz[keep], area[keep]
    x0, x1, y0 = x0[keep], x1[keep], y0[keep].astype(np.int64)
    # barycentric weight of vertex k, linear in the pixel: w_k = A_k x + B_k y + C_k, the
    # edge opposite k running from vertex a to vertex b; w_k >= 0 inside for either winding
    a, b = [1, 2, 0], [2, 0, 1]
    xa, ya, xb, yb = sx[:, a], sy[:, a], sx[:, b], sy[:, b]
    A = -(yb - ya) / area[:, None]
    B = (xb - xa) / area[:, None]
    C = ((yb - ya) * xa - (xb - xa) * ya) / area[:, None]
    Az, Bz, Cz = (A * iz).sum(1), (B * iz).sum(1), (C * iz).sum(1)
    # one run per triangle and pixel row
    nrows = y1[keep].astype(np.int64) - y0 + 1
    t = np.repeat(np.arange(len(keep)), nrows)
    first = np.cumsum(nrows) - nrows
    y = y0[t] + np.arange(len(t)) - first[t]
    yc = y + 0.5
    ea = A[t]
    eb = B[t] * yc[:, None] + C[t]
    bound = -eb / np.where(ea == 0.0, 1.0, ea)  # w_k >= 0  <=>  x >= bound (A > 0), x <= bound (A < 0)
    lo = np.where(ea > 0.0, bound, -np.inf).max(axis=1)
    hi = np.where(ea < 0.0, bound, np.inf).min(axis=1)
    # a hair of slack: a pixel centre on an edge shared by two triangles goes to both, not neither
    xl = np.maximum(np.ceil(lo - 0.5 - 1e-7), x0[t])
    xr = np.minimum(np.floor(hi - 0.5 + 1e-7), x1[t])
    length = np.where(np.any((ea == 0.0) & (eb < 0.0), axis=1), 0, np.maximum(xr - xl + 1.0, 0.0)).astype(np.int64)
    run = np.flatnonzero(length)
    if len(run) == 0:
        return ids, zbuf
    t, y, yc, xl, length = t[run], y[run], yc[run], xl[run].astype(np.int64), length[run]
    r = np.repeat(np.arange(len(run)), length)
    start = np.cumsum(length) - length
    x = xl[r] + np.arange(len(r)) - start[r]
    tri = t[r]
    depth = Az[tri] * (x + 0.5) + (Bz[t] * yc + Cz[t])[r]
    pix = y[r] * width + x
    np.maximum.at(zbuf, pix, depth)
    win = depth >= zbuf[pix]
    ids[pix[win]] = keep[tri[win]]
    return ids, zbuf


def _edges(ids: np.ndarray, zbuf: np.ndarray, tri_item: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Pixels on a silhouette or crease: a neighbour (right or below) shows another item, the
    background, a face bent by more than 35 degrees, or lies much deeper; the nearer pixel of
    such a pair is marked."""
    fg = ids >= 0
    safe = np.where(fg, ids, 0)
    item = np.where(fg, tri_item[safe], -1)
    n = normals[safe]
    with np.errstate(divide="ignore"):
        depth = np.where(fg, 1.0 / np.where(fg, zbuf, 1.0), np.inf)
    mark = np.zeros(ids.shape, dtype=bool)
    for axis in (0, 1):
        p = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        q = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        dp, dq = depth[p], depth[q]
        with np.errstate(invalid="ignore"):
            jump = np.abs(dp - dq) > DEPTH_JUMP * np.minimum(dp, dq)
        bent = np.abs((n[p] * n[q]).sum(axis=-1)) < CREASE_COS
        edge = (ids[p] != ids[q]) & (fg[p] | fg[q]) & ((item[p] != item[q]) | bent | jump)
        near_p = dp <= dq
        mark[p] |= edge & near_p
        mark[q] |= edge & ~near_p
    return mark


def render_image(meshes: Iterable, *, width: int = 640, height: int = 480, camera: Camera | None = None,
                 background=BACKGROUND, outline: bool = True, see_through: int | None = None) -> np.ndarray:
    """Draw ``meshes`` (items ``(vertices_W, faces, rgb)``, see :class:`MeshItem`) as an
    (height, width, 3) uint8 RGB image. ``camera``: default :func:`frame_camera` on every
    vertex from a three-quarter view above. ``outline`` darkens silhouettes and creases.

    ``see_through=k``: the items from the k-th on are see-through where they hide one of the
    first k (a wall between the camera and a grasp is drawn over it at
    :data:`OCCLUDER_OPACITY`, the grasp showing through), opaque elsewhere."""
    width, height = _check_size(width, height)
    bg = np.asarray(background, dtype=np.float64)
    if bg.shape != (3,) or not np.all((bg >= 0.0) & (bg <= 1.0)):
        raise ConfigError(f"background must be 3 numbers in [0, 1], not {background!r}")
    items = _check_items(meshes)
    if camera is None:
        pts = np.vstack([it.vertices for it in items]) if items else np.zeros((0, 3))
        camera = frame_camera(pts, aspect=width / height)
    image, owner = _draw(items, width, height, camera, bg, outline)
    if see_through is not None and 0 < int(see_through) < len(items):
        k = int(see_through)
        behind, behind_owner = _draw(items[:k], width, height, camera, bg, outline)
        hidden = (owner >= k) & (behind_owner >= 0)
        image[hidden] = OCCLUDER_OPACITY * image[hidden] + (1.0 - OCCLUDER_OPACITY) * behind[hidden]
    return np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8).reshape(height, width, 3)


def _draw(items: list[MeshItem], width: int, height: int, camera: Camera, bg: np.ndarray,
          outline: bool) -> tuple[np.ndarray, np.ndarray]:
    """The picture of ``items`` as (height * width, 3) floats, and per pixel the index of the
    item drawn there (-1: background)."""
    right, up, forward = camera.axes()
    image = np.empty((height * width, 3))
    image[:] = bg
    owner = np.full(height * width, -1, dtype=np.int64)
    if items:
        offsets = np.cumsum([0] + [len(it.vertices) for it in items])
        V = np.vstack([it.vertices for it in items])
        F = np.vstack([it.faces + o for it, o in zip(items, offsets[:-1])])
        item_of = np.repeat(np.arange(len(items)), [len(it.faces) for it in items])
        colours = np.array([it.color for it in items])[item_of]
        tri = V[F]  # (T, 3, 3) in W
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(normals, axis=1)
        normals = normals / np.where(norm > 0.0, norm, 1.0)[:, None]
        light = -forward + 0.5 * up - 0.3 * right
        light /= np.linalg.norm(light)
        shade = AMBIENT + DIFFUSE * np.abs(normals @ light)
        rel = tri - np.asarray(camera.eye, dtype=np.float64)
        xc, yc, zc = rel @ right, rel @ up, rel @ forward
        f = 0.5 * height / math.tan(math.radians(camera.fov) / 2.0)
        front = np.flatnonzero(np.all(zc > NEAR, axis=1) & (norm > 0.0))
        xc, yc, zc = xc[front], yc[front], zc[front]
        ids, zbuf = _rasterize(0.5 * width + f * xc / zc, 0.5 * height - f * yc / zc, 1.0 / zc, width, height)
        fg = ids >= 0
        ids[fg] = front[ids[fg]]
        image[fg] = colours[ids[fg]] * shade[ids[fg], None]
        owner[fg] = item_of[ids[fg]]
        if outline:
            mark = _edges(ids.reshape(height, width), zbuf.reshape(height, width), item_of, normals)
            image[mark.ravel()] *= EDGE_DARKEN
    return image, owner


# ----------------------------------------------------------------------------------------
# Text: a 5x7 font, each glyph seven rows of five bits (the high bit on the left)

_GLYPHS = {entry[0]: entry[1:] for entry in (
    "00E11131519110E 1040C040404040E 20E11010204081F 31F02040201110E 402060A121F0202 "
    "51F101E0101110E 60608101E11110E 71F010204080808 80E11110E11110E 90E11110F01020C "
    "A0E11111F111111 B1E11111E11111E C0E11101010110E D1C12111111121C E1F10101E10101F "
    "F1F10101E101010 G0E11101711110F H1111111F111111 I0E04040404040E J0702020202120C "
    "K11121418141211 L1010101010101F M111B1515111111 N11111915131111 O0E11111111110E "
    "P1E11111E101010 Q0E11111115120D R1E11111E141211 S0F10100E01011E T1F040404040404 "
    "U1111111111110E V11111111110A04 W1111111515150A X11110A040A1111 Y1111110A040404 "
    "Z1F01020408101F .00000000000C0C ,000000000C0408 -0000001F000000 _0000000000001F "
    "=00001F001F0000 :000C0C000C0C00 ;000C0C000C0408 /00010204081000 (02040808080402 "
    ")08040202020408 +0004041F040400 %18190204081303 #0A0A1F0A1F0A0A ?0E110102040004"
).split()}
_GLYPHS[" "] = "00" * 7


def stamp_text(image: np.ndarray, text: str, xy=(8, 8), *, scale: int = 2, color=TEXT) -> np.ndarray:
    """Write one line of ``text`` into ``image`` (H, W, 3 uint8, in place) with its top left
    at pixel ``xy``, on a lightened band; letters are upper case, unknown characters '?'."""
    h, w = image.shape[:2]
    x0, y0 = int(xy[0]), int(xy[1])
    cw, pad = 6 * scale, scale
    x1, y1 = min(w, x0 + cw * len(text) + pad), min(h, y0 + 8 * scale + pad)
    if x1 <= max(x0 - pad, 0) or y1 <= max(y0 - pad, 0):
        return image
    band = image[max(y0 - pad, 0):y1, max(x0 - pad, 0):x1]
    band[:] = (0.3 * band + 0.7 * 255.0).astype(np.uint8)
    ink = np.clip(np.asarray(color, float) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    for i, ch in enumerate(text.upper()):
        rows = np.frombuffer(bytes.fromhex(_GLYPHS.get(ch, _GLYPHS["?"])), dtype=np.uint8)
        bits = (rows[:, None] >> np.arange(4, -1, -1)) & 1
        mask = np.kron(bits, np.ones((scale, scale), dtype=np.uint8)).astype(bool)
        gx, gy = x0 + i * cw, y0
        sub = mask[: max(0, min(mask.shape[0], h - gy)), : max(0, min(mask.shape[1], w - gx))]
        if gx >= 0 and gy >= 0 and sub.size:
            image[gy:gy + sub.shape[0], gx:gx + sub.shape[1]][sub] = ink
    return image


# ----------------------------------------------------------------------------------------
# PNG


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(image: np.ndarray) -> bytes:
    """The bytes of an 8-bit RGB PNG of ``image`` (H, W, 3 uint8)."""
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ConfigError(f"a PNG image must be (H, W, 3) uint8, not {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    rows = np.empty((h, 1 + 3 * w), dtype=np.uint8)
    rows[:, 0] = 0  # filter type: none
    rows[:, 1:] = img.reshape(h, 3 * w)
    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)  # 8 bits, truecolour, no interlace
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header)
            + _chunk(b"IDAT", zlib.compress(rows.tobytes(), 6)) + _chunk(b"IEND", b""))


def write_png(path, image: np.ndarray) -> Path:
    """Write ``image`` (H, W, 3 uint8) to ``path`` as a PNG, atomically: a reader sees the old
    file or the whole new one, and a failed write leaves nothing behind. Missing folders are
    made (as :func:`gkb.fileio.atomic_write` does).

    Raises:
        RenderError: the file cannot be written (a file where a folder should be, no
            permission, a full disk, ...).
    """
    data = encode_png(image)
    target = Path(path)
    try:
        with atomic_write(target, "wb") as f:
            f.write(data)
    except OSError as exc:
        raise RenderError(f"cannot write picture '{target}': {exc.strerror or exc}") from exc
    return target


def render_scene(meshes: Iterable, path, *, width: int = 640, height: int = 480, camera: Camera | None = None,
                 background=BACKGROUND, outline: bool = True) -> Path:
    """Draw ``meshes`` (see :func:`render_image`) and write the picture to ``path`` (PNG, see
    :func:`write_png`). Returns the path."""
    image = render_image(meshes, width=width, height=height, camera=camera, background=background, outline=outline)
    return write_png(path, image)


# ----------------------------------------------------------------------------------------
# Grasps


def _link_colour(hand: "HandModel", name: str) -> tuple[float, float, float]:
    if name == hand.base_link:
        return PALM
    for finger in hand.fingers:
        if name in finger.distal_links:
            return DISTAL
        if name in finger.proximal_links:
            return PROXIMAL
    return KNUCKLE


def _obstacle_items(obstacle: "Obstacle", color) -> list[MeshItem]:
    X_WB = np.asarray(obstacle.X_WB, dtype=np.float64)
    if obstacle.extents is not None:
        return [box_item(obstacle.extents, X_WB, color)]
    return [MeshItem(_apply(X_WB, np.asarray(piece.vertices)), np.asarray(piece.faces, dtype=np.int64), color)
            for piece in (obstacle.pieces or [])]


def _grasp_scene(hand: "HandModel", X_WH, q, obj, X_WO, obstacles, support) -> tuple[list[MeshItem], int]:
    """The items of :func:`grasp_meshes`, and how many of the first ones are the hand and the
    object (what a picture of the grasp frames). A pose that is no rigid transform, joints
    that are not the hand's, obstacles that are not a list of Obstacles: a ConfigError."""
    from gkb.sim import Obstacle
    from gkb.transforms import check_pose

    X_WH = check_pose(X_WH, "render: the hand pose X_WH")
    if X_WO is not None:
        X_WO = check_pose(X_WO, "render: the object pose X_WO")
    try:
        q_arr = np.asarray(q, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        q_arr = None
    if q_arr is None or len(q_arr) != hand.n_joints or not np.all(np.isfinite(q_arr)):
        raise ConfigError(f"render: the joints q must be {hand.n_joints} finite angles of hand '{hand.name}', got {q!r}")
    if isinstance(obstacles, Obstacle) or not all(isinstance(o, Obstacle) for o in obstacles):
        raise ConfigError("render: obstacles must be a list of gkb.sim.Obstacle")
    if support is not None and not isinstance(support, Obstacle) and (
            isinstance(support, bool) or not isinstance(support, (int, float, np.integer, np.floating))):
        raise ConfigError(f"render: support must be an Obstacle, a height (m) or None, got {support!r}")
    items = []
    for name, X_HL in hand.fk(q_arr).items():
        X_WL = X_WH @ X_HL
        colour = _link_colour(hand, name)
        for box in hand.links[name].boxes:
            items.append(MeshItem(_apply(X_WL, box.corners_L()), BOX_FACES, colour))
    if obj is not None:
        X = np.eye(4) if X_WO is None else np.asarray(X_WO, dtype=np.float64)
        colour = MATERIAL_COLOURS.get(obj.material.name, OBJECT)
        items.append(MeshItem(_apply(X, np.asarray(obj.mesh.vertices)), np.asarray(obj.mesh.faces, dtype=np.int64), colour))
    n_focus = len(items)
    for obstacle in obstacles:
        items += _obstacle_items(obstacle, SUPPORT if obstacle.name == "support" else OBSTACLE)
    if isinstance(support, (int, float, np.integer, np.floating)) and not isinstance(support, bool):
        pts = np.vstack([it.vertices for it in items])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        side = 1.6 * float(np.max(hi[:2] - lo[:2]))
        X_WS = np.eye(4)
        X_WS[:3, 3] = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), float(support) - SLAB / 2.0)
        items.append(box_item((side, side, SLAB), X_WS, SUPPORT))
    elif support is not None:
        items += _obstacle_items(support, SUPPORT)
    return items, n_focus


def grasp_meshes(hand: "HandModel", X_WH: np.ndarray, q: np.ndarray, obj: "GraspObject | None" = None,
                 X_WO: np.ndarray | None = None, obstacles: Sequence["Obstacle"] = (),
                 support: "Obstacle | float | None" = None) -> list[MeshItem]:
    """The scene of a grasp: the hand's link boxes at X_WH with joints ``q`` (posed by
    :meth:`~gkb.hand.HandModel.fk`; greys, the palm darkest, the fingertips lightest), the
    object's mesh at X_WO (default identity; coloured by its material), the obstacles (boxes
    or convex pieces, brick red; one named ``support`` light) and the support (light): an
    :class:`~gkb.sim.Obstacle`, or the height z of a horizontal surface, drawn as a thin slab
    under the rest of the scene."""
    return _grasp_scene(hand, X_WH, q, obj, X_WO, obstacles, support)[0]


def _grasp_views(X_WH: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """(direction, up) of the two views of a grasp: a three-quarter view from 30 degrees above,
    its azimuth 35 degrees from square to the approach on the object's side (any azimuth for
    a vertical approach), and a view along the hand's x axis (square to the fingers' closing
    plane on a Barrett at spread 0), from above where it can. Up is world up, or against the
    approach when a view is vertical."""
    x, y, a = X_WH[:3, 0], X_WH[:3, 1], X_WH[:3, 2]
    z = np.array([0.0, 0.0, 1.0])
    a_h = a - (a @ z) * z
    if np.linalg.norm(a_h) > 0.2:
        a_h = a_h / np.linalg.norm(a_h)
        square = np.cross(z, a_h)
        h = math.cos(math.radians(35.0)) * square + math.sin(math.radians(35.0)) * a_h
    else:
        h = x + 0.9 * y
        h = h - (h @ z) * z
    h = h / np.linalg.norm(h)
    side = x if x @ z >= -1e-9 else -x
    views = []
    for d in (math.cos(math.radians(30.0)) * h + 0.5 * z, side + 0.25 * z):
        d = d / np.linalg.norm(d)
        up = z if abs(d @ z) < 0.97 else -a
        views.append((d, up))
    return views


def render_grasp(path, hand: "HandModel", X_WH: np.ndarray, q: np.ndarray, obj: "GraspObject | None" = None,
                 X_WO: np.ndarray | None = None, obstacles: Sequence["Obstacle"] = (),
                 support: "Obstacle | float | None" = None, title: str | None = None, views: int = 2, *,
                 width: int = 640, height: int = 480) -> Path:
    """Write a PNG of a grasp (the scene of :func:`grasp_meshes`) to ``path``: ``views`` = 1
    (a three-quarter view) or 2 (that and a side view, side by side: the image is ``views *
    width`` wide), framed on the hand and the object; ``title`` is stamped at the top left.
    Returns the path."""
    if views not in (1, 2):
        raise ConfigError(f"render views must be 1 or 2, not {views!r}")
    width, height = _check_size(width, height)
    items, n_focus = _grasp_scene(hand, X_WH, q, obj, X_WO, obstacles, support)
    focus = np.vstack([it.vertices for it in items[:n_focus]])
    panels = []
    for direction, up in _grasp_views(np.asarray(X_WH, dtype=np.float64))[:views]:
        camera = frame_camera(focus, direction, up=up, aspect=width / height)
        panels.append(render_image(items, width=width, height=height, camera=camera, see_through=n_focus))
    if len(panels) == 2:
        seam = np.full((height, 2, 3), 200, dtype=np.uint8)
        image = np.hstack([panels[0][:, :-1], seam, panels[1][:, 1:]])
    else:
        image = panels[0]
    if title:
        stamp_text(image, title)
    return write_png(path, image)
