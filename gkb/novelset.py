"""The paper's novel test objects as procedural meshes, and the generator of their files.

Curtis and Xiao test their knowledge base on novel objects (Fig. 4: flask, hammer,
icosahedron, mug, phone, wine glass) and on two scenes with an obstacle (Fig. 5: the phone
beside a cube; Fig. 6: the mug beside a cube). The paper shows them but gives no dimensions;
the builders here make plausible real-world objects at the Barrett hand's scale (its
largest graspable box is 94 x 94 x 125 mm): each one's two smaller bounding box sides are
at most 85 mm, so the open hand can close around it. ``conf/novel/paper.yaml`` lists them
with their weights, materials and the obstacle scenes.

Every builder takes its dimensions as keyword arguments in metres and returns a watertight
``trimesh.Trimesh`` in metres, in an object frame O with z up and the object resting on
z = 0 (its lowest point at z = 0). Revolved objects (flask, mug, wine glass) have their axis
along z through the origin; the others are centred in x and y.

The meshes are generated, not drawn: ``python -m gkb.novelset`` writes them as
``assets/objects/novel/<name>.obj`` (the bytes depend only on the builders, so re-running
writes identical files), ``--check`` exits 1 when a checked-in file differs from the
builders, and ``--decompositions`` writes their CoACD pieces to ``assets/coacd/`` (see
:func:`write_decompositions`).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from gkb.fileio import sync_text

__all__ = [
    "NOVEL_OBJECTS",
    "flask",
    "hammer",
    "hammer_mass_properties",
    "icosahedron",
    "main",
    "mug",
    "novel_conf",
    "novel_conf_path",
    "obj_text",
    "phone",
    "wine_glass",
    "write_decompositions",
]

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------
# Helpers


def _arc(centre, radius: float, start: float, stop: float, n: int) -> np.ndarray:
    """``n + 1`` points of a circular arc, angles in radians."""
    a = np.linspace(start, stop, n + 1)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def _fillet(before, corner, after, radius: float, n: int) -> np.ndarray:
    """The ``n + 1`` points of the arc of ``radius`` that rounds a polyline's ``corner``."""
    p = np.asarray(corner, dtype=np.float64)
    u1 = np.asarray(before, dtype=np.float64) - p
    u2 = np.asarray(after, dtype=np.float64) - p
    u1, u2 = u1 / np.linalg.norm(u1), u2 / np.linalg.norm(u2)
    half = 0.5 * math.acos(float(np.clip(u1 @ u2, -1.0, 1.0)))
    t = radius / math.tan(half)
    bisector = (u1 + u2) / np.linalg.norm(u1 + u2)
    centre = p + bisector * radius / math.sin(half)
    a1 = math.atan2(*(p + u1 * t - centre)[::-1])
    a2 = math.atan2(*(p + u2 * t - centre)[::-1])
    if a2 - a1 > math.pi:
        a2 -= 2.0 * math.pi
    elif a1 - a2 > math.pi:
        a2 += 2.0 * math.pi
    return _arc(centre, radius, a1, a2, n)


def _profile(points, radii=None, n: int = 4) -> np.ndarray:
    """An (r, z) polyline with its corners ``i`` rounded to ``radii[i]`` (0: left sharp).

    Repeated points (where two roundings meet) are dropped; radii within 1e-12 of the axis
    are set to exactly 0, so the revolved surface closes there.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    radii = np.zeros(len(points)) if radii is None else np.asarray(radii, dtype=np.float64)
    out = [points[:1]]
    for i in range(1, len(points) - 1):
        if radii[i] > 0.0:
            out.append(_fillet(points[i - 1], points[i], points[i + 1], radii[i], n))
        else:
            out.append(points[i : i + 1])
    out.append(points[-1:])
    pts = np.vstack(out)
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9
    pts = pts[keep]
    pts[np.abs(pts[:, 0]) < 1e-12, 0] = 0.0
    return pts


def _finish(mesh: trimesh.Trimesh, name: str, *, centre_xy: bool) -> trimesh.Trimesh:
    """Check that ``mesh`` is a closed, outward-wound solid; rest it on z = 0.

    ``centre_xy`` moves its axis-aligned box's centre to x = y = 0 (for revolved objects the
    axis is already there).

    Raises:
        ValueError: the construction did not close the mesh (a bug in a builder).
    """
    mesh = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=True)
    if not (mesh.is_watertight and mesh.is_winding_consistent):
        raise ValueError(f"novel object '{name}': the mesh is not closed")
    if mesh.volume < 0.0:
        mesh.invert()
    lo, hi = mesh.bounds
    shift = np.array([0.0, 0.0, -lo[2]])
    if centre_xy:
        shift[:2] = -(lo[:2] + hi[:2]) / 2.0
    mesh.apply_translation(shift)
    mesh.metadata["name"] = name
    return mesh


def _revolve(profile: np.ndarray, sections: int, name: str) -> trimesh.Trimesh:
    """A closed solid of revolution about z of a profile that starts and ends on the axis."""
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0:
        raise ValueError(f"novel object '{name}': the profile must start and end on the axis")
    return _finish(trimesh.creation.revolve(profile, sections=int(sections)), name, centre_xy=False)


def _prism(polygon: np.ndarray, triangles: np.ndarray, height: float, name: str) -> trimesh.Trimesh:
    """A counter-clockwise polygon (triangulated by ``triangles``) extruded along +z."""
    mesh = trimesh.creation.extrude_triangulation(np.asarray(polygon, float), np.asarray(triangles), float(height))
    return _finish(mesh, name, centre_xy=True)


def _check_positive(name: str, **values: float) -> None:
    for key, v in values.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
            raise ValueError(f"novel object '{name}': {key} must be a number > 0 m, not {v!r}")


# ----------------------------------------------------------------------------------------
# The objects


def flask(
    *,
    base_diameter: float = 0.080,
    height: float = 0.130,
    neck_diameter: float = 0.030,
    neck_length: float = 0.030,
    lip_diameter: float = 0.034,
    lip_height: float = 0.005,
    sections: int = 48,
) -> trimesh.Trimesh:
    """An Erlenmeyer flask (250 ml): a cone on a flat base, a round shoulder, a neck and a lip.

    A closed solid of revolution: the mouth is capped (a stopper). Default: 80 mm across
    the base (a rounded edge, 6 mm of straight side), 130 mm tall, a 30 mm neck 30 mm long
    (above an 8 mm round shoulder) under a 34 mm lip 5 mm tall; 281 cm^3. Bounding box
    130 x 80 x 80 mm.
    """
    _check_positive("flask", base_diameter=base_diameter, height=height, neck_diameter=neck_diameter,
                    neck_length=neck_length, lip_diameter=lip_diameter, lip_height=lip_height)
    R, rn, rl, H = base_diameter / 2.0, neck_diameter / 2.0, lip_diameter / 2.0, height
    if not (rn < rl < R and neck_length + lip_height < H):
        raise ValueError("novel object 'flask': inconsistent dimensions")
    z_lip = H - lip_height
    profile = _profile(
        [[0.0, 0.0], [R, 0.0], [R, 0.006], [rn, z_lip - neck_length], [rn, z_lip], [rl, z_lip], [rl, H], [0.0, H]],
        [0.0, 0.003, 0.010, 0.008, 0.0, 0.001, 0.001, 0.0],
        n=6,
    )
    return _revolve(profile, sections, "flask")


def hammer(
    *,
    length: float = 0.260,
    head_length: float = 0.080,
    head_width: float = 0.020,
    handle_width: float = 0.024,
    thickness: float = 0.022,
) -> trimesh.Trimesh:
    """A small hammer lying flat: a T-shaped prism, the handle along y, the head across it.

    One closed solid (the T outline extruded ``thickness`` along z), so it needs no boolean
    union of boxes. Default: 260 mm long overall, an 80 x 20 mm head across the +y end, a
    24 mm wide handle, all 22 mm thick. Bounding box 260 x 80 x 22 mm. The head is steel and
    the handle wood: :func:`hammer_mass_properties` gives the weight and centre of mass.
    """
    _check_positive("hammer", length=length, head_length=head_length, head_width=head_width,
                    handle_width=handle_width, thickness=thickness)
    if handle_width >= head_length or head_width >= length:
        raise ValueError("novel object 'hammer': the head must be longer than the handle is wide")
    L, a, b, w = length / 2.0, head_length / 2.0, head_width, handle_width / 2.0
    y = L - b  # where the head begins
    polygon = [[-w, -L], [w, -L], [w, y], [a, y], [a, L], [-a, L], [-a, y], [-w, y]]
    triangles = [[0, 1, 2], [0, 2, 7],  # handle
                 [5, 6, 7], [5, 7, 2], [5, 2, 3], [5, 3, 4]]  # head, fanned from a corner
    return _prism(np.array(polygon), np.array(triangles), thickness, "hammer")


def hammer_mass_properties(
    *,
    head_density: float = 7850.0,
    handle_density: float = 700.0,
    length: float = 0.260,
    head_length: float = 0.080,
    head_width: float = 0.020,
    handle_width: float = 0.024,
    thickness: float = 0.022,
) -> tuple[float, np.ndarray]:
    """``(weight kg, com in O)`` of :func:`hammer` with a steel head and a wooden handle.

    The densities default to gkb's metal (steel) and wood (:mod:`gkb.materials`). With the
    default dimensions: a 276 g head and an 89 g handle, 365 g, the centre of mass 88 mm
    from the middle towards the head.
    """
    head = head_length * head_width * thickness * head_density
    handle = handle_width * (length - head_width) * thickness * handle_density
    y_head = length / 2.0 - head_width / 2.0
    y_handle = -length / 2.0 + (length - head_width) / 2.0
    com = np.array([0.0, (head * y_head + handle * y_handle) / (head + handle), thickness / 2.0])
    return float(head + handle), com


def icosahedron(*, edge: float = 0.0315) -> trimesh.Trimesh:
    """A regular icosahedron resting on a face, ``edge`` long (default 31.5 mm).

    Default: 51 mm across opposite edges (2 in, the paper's Table V type 5), 60 mm across
    opposite vertices, 48 mm across opposite faces; 68 cm^3. gkb's bounding box (trimesh
    fits it to a face) is 59 x 51 x 48 mm, not the 51 mm cube through the edges.
    """
    _check_positive("icosahedron", edge=edge)
    mesh = trimesh.creation.icosahedron()  # circumradius 1
    mesh.apply_scale(edge / float(np.linalg.norm(mesh.vertices[mesh.edges[0, 0]] - mesh.vertices[mesh.edges[0, 1]])))
    normal = mesh.face_normals[0]
    mesh.apply_transform(trimesh.geometry.align_vectors(normal, [0.0, 0.0, -1.0]))
    return _finish(mesh, "icosahedron", centre_xy=True)


def phone(
    *, length: float = 0.146, width: float = 0.071, thickness: float = 0.008, corner_radius: float = 0.009,
    corner_segments: int = 8,
) -> trimesh.Trimesh:
    """A phone: a slab with rounded corners, lying flat, its length along x.

    Default: 146 x 71 x 8 mm (a 5.7 in phone), 9 mm corner radius.
    """
    _check_positive("phone", length=length, width=width, thickness=thickness, corner_radius=corner_radius)
    if 2.0 * corner_radius >= min(length, width):
        raise ValueError("novel object 'phone': the corner radius must be under half the width")
    cx, cy = length / 2.0 - corner_radius, width / 2.0 - corner_radius
    outline = []
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        a = _arc((sx * cx, sy * cy), corner_radius, k * np.pi / 2, (k + 1) * np.pi / 2, int(corner_segments))
        outline.append(a)
    polygon = np.vstack(outline)
    n = len(polygon)
    triangles = np.array([[0, i, i + 1] for i in range(1, n - 1)])  # a convex outline: a fan
    return _prism(polygon, triangles, thickness, "phone")


def wine_glass(
    *,
    height: float = 0.130,
    bowl_diameter: float = 0.076,
    rim_diameter: float = 0.068,
    bowl_height: float = 0.080,
    wall: float = 0.002,
    cavity_depth: float = 0.070,
    stem_diameter: float = 0.008,
    foot_diameter: float = 0.070,
    foot_thickness: float = 0.0025,
    hollow: bool = False,
    sections: int = 48,
) -> trimesh.Trimesh:
    """A wine glass: a foot, a stem and a tulip bowl, solid or hollow.

    The bowl's outside is a half ellipse below its widest point (5 mm under the bowl's
    middle) and a straight taper to the rim above it. By default the bowl is closed at the
    rim (a solid of revolution, like a glass filled to the brim); with ``hollow`` it is open,
    its inside ``wall`` inside the outside at the sides and ``cavity_depth`` deep, over a
    solid bottom. Default: 130 mm tall, the bowl 76 mm across at its widest and 80 mm tall,
    a 68 mm rim, an 8 mm stem and a 70 mm foot 2.5 mm thick at its edge; 2 mm walls and a
    cavity 70 mm deep when hollow. Bounding box 130 x 76 x 76 mm.

    The hollow glass's CoACD pieces were seen to put thin lids across part of the rim
    (CoACD merges thin arcs of the rim into pieces spanning the mouth), so the shipped
    novel object is the solid one, with the hollow glass's centre of mass.
    """
    _check_positive("wine_glass", height=height, bowl_diameter=bowl_diameter, rim_diameter=rim_diameter,
                    bowl_height=bowl_height, wall=wall, cavity_depth=cavity_depth,
                    stem_diameter=stem_diameter, foot_diameter=foot_diameter, foot_thickness=foot_thickness)
    R, Rr, rs, Rf, H = bowl_diameter / 2.0, rim_diameter / 2.0, stem_diameter / 2.0, foot_diameter / 2.0, height
    z_wide = H - bowl_height / 2.0 - 0.005  # the widest point: the ellipses' centre
    b_out = z_wide - (H - bowl_height)  # the outside ellipse's half height
    b_in = z_wide - (H - cavity_depth)
    z_root = foot_thickness + 0.006  # where the foot's sloping top meets the stem
    if not (0.0 < b_in < b_out and rs < Rr - wall and Rr < R and 2.0 * wall < Rr and z_root < H - bowl_height):
        raise ValueError("novel object 'wine_glass': inconsistent dimensions")

    def half_ellipse(a: float, b: float, r_from: float, n: int) -> np.ndarray:
        t = np.linspace(math.asin(min(r_from / a, 1.0)), np.pi / 2, n + 1)
        return np.column_stack([a * np.sin(t), z_wide - b * np.cos(t)])

    outside = half_ellipse(R, b_out, rs, 16)
    top = [[Rr, H], [Rr - wall, H]] if hollow else [[Rr, H], [0.0, H]]
    inside = half_ellipse(R - wall, b_in, 0.0, 16)[::-1] if hollow else np.zeros((0, 2))
    points = np.vstack([[[0.0, 0.0], [Rf, 0.0], [Rf, foot_thickness], [rs, z_root]], outside, top, inside])
    radii = np.zeros(len(points))
    radii[1:4] = [0.001, 0.001, 0.004]  # the foot's edge and the stem's root
    k = 4 + len(outside)
    radii[k : k + (2 if hollow else 1)] = wall / 2.0  # a round rim
    return _revolve(_profile(points, radii), sections, "wine_glass")


def mug(
    *,
    diameter: float = 0.080,
    height: float = 0.082,
    wall: float = 0.004,
    bottom: float = 0.006,
    handle_top: float = 0.066,
    handle_bottom: float = 0.022,
    handle_offset: float = 0.008,
    handle_thickness: float = 0.010,
    handle_cells: int = 3,
    sections: int = 96,
) -> trimesh.Trimesh:
    """A mug: a cup with 4 mm walls and a real cavity open at the top, and a C-shaped handle.

    The cup is a solid of revolution about z (a rounded foot edge and rim); the handle
    (on +x) is a tube swept along two short horizontal stubs and a half circle, its ends
    stitched into openings of the cup's outer wall, so the whole is one closed surface.
    The handle's cross-section is ``2 * handle_cells`` angular cells of the cup wide
    (16 mm by default) and ``handle_thickness`` thick, with rounded corners away from the
    wall. Default: 80 mm across, 82 mm tall, the handle's centre line at 22 and 66 mm
    above the base, its outside 75 mm from the cup's axis: 115 x 80 x 82 mm overall.
    Unlike pybullet_data's mug it is closed (no open loops) and has a thick base.
    """
    _check_positive("mug", diameter=diameter, height=height, wall=wall, bottom=bottom, handle_top=handle_top,
                    handle_bottom=handle_bottom, handle_offset=handle_offset, handle_thickness=handle_thickness)
    R = diameter / 2.0
    Ri = R - wall
    t2 = handle_thickness / 2.0
    if not (bottom + t2 < handle_bottom < handle_top - handle_thickness and handle_top + t2 < height - wall):
        raise ValueError("novel object 'mug': the handle must fit on the cup's outer wall")
    nz = 4  # rows of cells across the handle's thickness
    rows_bottom = handle_bottom + np.linspace(-t2, t2, nz + 1)
    rows_top = handle_top + np.linspace(-t2, t2, nz + 1)
    wall_z = np.concatenate([rows_bottom, [(handle_bottom + handle_top) / 2.0], rows_top])
    points = np.vstack([[[0.0, 0.0], [R, 0.0]], np.column_stack([np.full(len(wall_z), R), wall_z]),
                        [[R, height], [Ri, height], [Ri, bottom], [0.0, bottom]]])
    radii = np.zeros(len(points))
    radii[1] = 0.0015  # the foot's edge
    radii[-4:-2] = wall / 2.0  # a round rim
    radii[-2] = 0.003  # the cavity's bottom edge
    profile = _profile(points, radii, n=4)
    per = len(profile)
    body = trimesh.creation.revolve(profile, sections=int(sections), process=False)
    vertices = np.asarray(body.vertices, dtype=np.float64)
    faces = np.asarray(body.faces, dtype=np.int64)

    def row_index(z: float) -> int:
        (i,) = np.flatnonzero((profile[:, 0] == R) & (np.abs(profile[:, 1] - z) < 1e-12))
        return int(i)

    m = int(handle_cells)
    S = int(sections)

    def vid(s: int, i: int) -> int:
        return (s % S) * per + i

    # drop the outer wall's faces where the handle meets it
    s_of = (np.arange(len(vertices)) // per)
    s_of = np.where(s_of > S // 2, s_of - S, s_of)
    i_of = np.arange(len(vertices)) % per
    keep = np.ones(len(faces), dtype=bool)
    loops = []
    for rows in (rows_top, rows_bottom):
        ia, ib = row_index(rows[0]), row_index(rows[-1])
        inside = (np.abs(s_of) <= m) & (i_of >= ia) & (i_of <= ib)
        keep &= ~np.all(inside[faces], axis=1)
        # the opening's boundary: (cell column s, row offset k) around the rectangle
        loop = [(s, 0) for s in range(-m, m + 1)] + [(m, k) for k in range(1, nz + 1)]
        loop += [(s, nz) for s in range(m - 1, -m - 1, -1)] + [(-m, k) for k in range(nz - 1, 0, -1)]
        loops.append((ia, loop))
    faces = faces[keep]

    # the handle's cross-section in its own (u, v) coordinates: u along y, v across the path
    (ia_top, loop), (ia_bottom, _) = loops
    theta = 2.0 * np.pi / S
    u = np.array([R * math.sin(s * theta) for s, _ in loop])
    v = np.array([rows_top[k] - handle_top for _, k in loop])
    half_u = R * math.sin(m * theta)
    # rounded corners: the rectangle's points pushed onto a superellipse of exponent 4
    ang = np.arctan2(v / t2, u / half_u)
    c, s_ = np.cos(ang), np.sin(ang)
    norm = (np.abs(c) ** 4 + np.abs(s_) ** 4) ** 0.25
    u_round, v_round = half_u * c / norm, t2 * s_ / norm

    rho = (handle_top - handle_bottom) / 2.0
    z_mid = (handle_top + handle_bottom) / 2.0
    xc = R + handle_offset
    new_vertices = []
    rings = [[vid(s, ia_top + k) for s, k in loop]]  # the top opening, on the wall

    def add_ring(points: np.ndarray) -> None:
        start = len(vertices) + sum(len(p) for p in new_vertices)
        new_vertices.append(points)
        rings.append(list(range(start, start + len(points))))

    def ring(P, V, round_: bool) -> np.ndarray:
        uu, vv = (u_round, v_round) if round_ else (u, v)
        return np.column_stack([P[0] + vv * V[0], uu, P[2] + vv * V[2]])

    stub = [0.0015, handle_offset / 2.0]
    for k, d in enumerate(stub):
        add_ring(ring((R + d, 0.0, handle_top), (0.0, 0.0, 1.0), round_=k > 0))
    for phi in np.linspace(0.0, np.pi, 17):
        V = (math.sin(phi), 0.0, math.cos(phi))
        add_ring(ring((xc + rho * V[0], 0.0, z_mid + rho * V[2]), V, round_=True))
    for k, d in enumerate(stub[::-1]):
        add_ring(ring((R + d, 0.0, handle_bottom), (0.0, 0.0, -1.0), round_=k == 0))
    # the bottom opening: at the end of the sweep v points down, so row k meets row nz - k
    rings.append([vid(s, ia_bottom + nz - k) for s, k in loop])

    tube = []
    n = len(loop)
    for a, b in zip(rings[:-1], rings[1:]):
        for j in range(n):
            j1 = (j + 1) % n
            tube.append([a[j], a[j1], b[j1]])
            tube.append([a[j], b[j1], b[j]])
    tube = np.array(tube, dtype=np.int64)
    all_vertices = np.vstack([vertices, *new_vertices])
    mesh = trimesh.Trimesh(vertices=all_vertices, faces=np.vstack([faces, tube]), process=True)
    if not mesh.is_winding_consistent:
        mesh = trimesh.Trimesh(vertices=all_vertices, faces=np.vstack([faces, tube[:, ::-1]]), process=True)
    return _finish(mesh, "mug", centre_xy=False)


#: The novel objects of the paper's Fig. 4 by name: ``NOVEL_OBJECTS['mug']()``.
NOVEL_OBJECTS: dict[str, Callable[..., trimesh.Trimesh]] = {
    "flask": flask,
    "hammer": hammer,
    "icosahedron": icosahedron,
    "mug": mug,
    "phone": phone,
    "wine_glass": wine_glass,
}


# ----------------------------------------------------------------------------------------
# Files


def _number(x: float) -> str:
    """``x`` to 9 decimals (a nanometre), trailing zeros trimmed, never ``-0``."""
    text = np.format_float_positional(round(float(x), 9) + 0.0, precision=9, unique=False, trim="-")
    return "0" if text in ("0", "-0") else text


def obj_text(mesh: trimesh.Trimesh, name: str) -> str:
    """The mesh as Wavefront OBJ text: vertices to the nanometre, 1-based faces, no normals.

    The text depends only on the vertices and faces, so the same mesh always gives the same
    bytes (unlike an exporter that writes its version or the date).
    """
    lines = [f"# {name}: generated by gkb.novelset; do not edit (python -m gkb.novelset)"]
    lines += ["v " + " ".join(_number(x) for x in v) for v in np.asarray(mesh.vertices, dtype=np.float64)]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in np.asarray(mesh.faces, dtype=np.int64)]
    return "\n".join(lines) + "\n"


def _objects_dir() -> Path:
    from gkb.resources import assets_dir  # noqa: PLC0415

    return assets_dir() / "objects" / "novel"


def novel_conf_path() -> Path:
    """``conf/novel/paper.yaml``: the novel objects' entries and the obstacle scenes."""
    from gkb.resources import conf_dir  # noqa: PLC0415

    return conf_dir() / "novel" / "paper.yaml"


def novel_conf() -> dict:
    """The content of :func:`novel_conf_path` as plain Python (``objects``, ``support``, ``scenes``)."""
    import yaml  # noqa: PLC0415

    return yaml.safe_load(novel_conf_path().read_text(encoding="utf-8"))


def write_decompositions(out: Path | None = None, *, check: bool = False) -> list[str]:
    """Write the shipped CoACD pieces of every novel object of ``conf/novel/paper.yaml``.

    Each object is built by :func:`gkb.catalog.build_object` from its conf entry exactly as
    a run builds it (the checked-in ``.obj`` read and scaled by :func:`gkb.objects.load_mesh`)
    and decomposed by :func:`gkb.decompose.decompose` with its default settings into ``out``
    (default: :func:`gkb.decompose.shipped_cache_dir`), so the files have the names and
    format of the user cache. Convex objects (phone, icosahedron), and objects of separate convex
    parts, need no file. Files of
    ``out`` no object needs any more are removed.

    With ``check`` nothing is written: the names of the missing or stale files are returned.
    """
    from gkb.catalog import build_object, spec_from_mapping  # noqa: PLC0415
    from gkb.decompose import CoacdParams, cache_key, decompose, needs_coacd, shipped_cache_dir  # noqa: PLC0415
    from gkb.hands import get_hand  # noqa: PLC0415

    out = Path(out) if out is not None else shipped_cache_dir()
    hand = get_hand("barrett")
    wanted = {}
    for entry in novel_conf()["objects"]:
        # as the main job builds it: a mesh implies shape mesh, relative paths from the conf's folder
        obj = build_object(spec_from_mapping(entry, base_dir=novel_conf_path().parent), hand, decompose=False)
        if not needs_coacd(obj.mesh):  # convex, or of convex parts: no file
            continue
        wanted[f"{cache_key(obj.mesh, CoacdParams())}.npz"] = obj
    problems = [name for name in wanted if not (out / name).is_file()]
    problems += [p.name for p in sorted(out.glob("*.npz")) if p.name not in wanted]
    if check:
        return problems
    out.mkdir(parents=True, exist_ok=True)
    for p in sorted(out.glob("*.npz")):
        if p.name not in wanted:
            p.unlink()
    for name, obj in wanted.items():
        if (out / name).is_file():
            continue
        log.info("decomposing %s into %s", obj.name, out / name)
        decompose(obj.mesh, cache_dir=out, use_shipped=False, name=obj.name)
    return problems


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Write the meshes of the paper's novel objects (assets/objects/novel).")
    parser.add_argument("--out", type=Path, default=None, help="the directory of the .obj files")
    parser.add_argument("--check", action="store_true", help="exit 1 if the files on disk differ; write nothing")
    parser.add_argument("--decompositions", action="store_true",
                        help="also write (with --check: check) the shipped CoACD pieces in assets/coacd")
    args = parser.parse_args(argv)
    out = args.out if args.out is not None else _objects_dir()
    stale = []
    for name, build in NOVEL_OBJECTS.items():
        text = obj_text(build(), name)
        path = out / f"{name}.obj"
        if sync_text(path, text, check=args.check):
            stale.append(str(path))
    if args.decompositions:
        if args.check:
            stale += write_decompositions(check=True)
        else:
            logging.basicConfig(level=logging.INFO, format="%(message)s")
            write_decompositions()
    if stale:
        sys.stderr.write("out of date (run python -m gkb.novelset [--decompositions]): " + ", ".join(stale) + "\n")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
