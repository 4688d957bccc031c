"""Objects to grasp: rough shape, size, weight, material, mesh and convex pieces.

gkb describes an object the way Curtis and Xiao's grasping knowledge base does: by a rough
shape (its oriented bounding box), a size in [0, 1] (the box's volume over the largest box
the hand can enclose), a weight and a material; and, for the physics engines, by its mesh
and its convex pieces.

Frames: the object frame O is the frame the mesh's vertices are given in (metres). The
bounding box frame B sits at the box's centre with its x, y, z axes along the box's length,
width and height (length >= width >= height), right-handed; ``OBB.X_OB`` is B's pose in O.
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from gkb.errors import ConfigError, MeshError
from gkb.materials import Material, get_material

__all__ = [
    "MAX_LENGTH",
    "MIN_THICKNESS",
    "OBB",
    "SHAPES",
    "GraspObject",
    "box_mesh",
    "compute_obb",
    "cylinder_mesh",
    "load_mesh",
    "make_object",
    "mug_mesh",
    "mug_mesh_path",
    "size_of",
    "validate_mesh",
]

log = logging.getLogger(__name__)

#: A mesh whose bounding box is thinner than this (metres) is flat: it has no volume to grasp.
MIN_THICKNESS = 1e-4
#: kg/m^3: osmium, the densest element, is 22,590; an object denser than this is a unit mistake
MAX_DENSITY = 23000.0

#: A mesh longer than this (metres) is taken to be in another unit (millimetres, centimetres).
MAX_LENGTH = 2.0


# ----------------------------------------------------------------------------------------
# Oriented bounding box


@dataclass(frozen=True)
class OBB:
    """An oriented bounding box: the object's rough shape.

    Attributes:
        X_OB: 4x4 pose of the box frame B in the object frame O. B's origin is the box's
            centre; its x, y, z axes are the box's length, width and height axes (a proper
            rotation, det +1).
        extents: full side lengths (metres) along B's x, y, z: length >= width >= height.
    """

    X_OB: np.ndarray
    extents: np.ndarray

    def __post_init__(self) -> None:
        X = np.array(self.X_OB, dtype=np.float64)
        e = np.array(self.extents, dtype=np.float64).reshape(3)
        X.setflags(write=False)
        e.setflags(write=False)
        object.__setattr__(self, "X_OB", X)
        object.__setattr__(self, "extents", e)

    @property
    def volume(self) -> float:
        """The box's volume, m^3."""
        return float(np.prod(self.extents))

    @property
    def center(self) -> np.ndarray:
        """The box's centre in O."""
        return self.X_OB[:3, 3].copy()

    @property
    def axes(self) -> np.ndarray:
        """3x3 rotation whose columns are the length, width and height axes in O."""
        return self.X_OB[:3, :3].copy()

    def contains(self, point_O, tol: float = 1e-9) -> bool:
        """True when ``point_O`` (in O) lies in the box, with ``tol`` metres of slack."""
        p = np.asarray(point_O, dtype=np.float64).reshape(3)
        p_B = self.axes.T @ (p - self.center)
        return bool(np.all(np.abs(p_B) <= self.extents / 2.0 + tol))


#: a mesh of more vertices than this gets its box from :data:`_OBB_POINTS` of them (trimesh's
#: minimum box, on the convex hull, takes ~30 s on a mesh of 85,000 vertices)
_OBB_VERTEX_LIMIT = 10000
_OBB_POINTS = 2000


def compute_obb(mesh: trimesh.Trimesh) -> OBB:
    """The minimum-volume oriented bounding box of ``mesh`` (trimesh's, on its convex hull).
    A mesh of more than 10,000 vertices gets the minimum box of 2000 of them, spread over the
    mesh, grown to hold every vertex: near the minimum, in about a second instead of tens.

    The box's axes are reordered so that the extents are sorted descending (length, width,
    height), and the height axis is flipped if needed so the rotation is proper.

    Raises:
        MeshError: the mesh is flat or has too few vertices for a box with volume.
    """
    try:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        if len(v) <= _OBB_VERTEX_LIMIT:
            box = mesh.bounding_box_oriented
            T = np.asarray(box.primitive.transform, dtype=np.float64)
            ext = np.asarray(box.primitive.extents, dtype=np.float64)
        else:  # fitted to a spread subset of the vertices, then grown to hold them all
            sub = v[np.linspace(0, len(v) - 1, _OBB_POINTS).astype(int)]
            to_box, _ = trimesh.bounds.oriented_bounds(sub)
            P = trimesh.transform_points(v, to_box)
            lo, hi = P.min(axis=0), P.max(axis=0)
            centre = np.eye(4)
            centre[:3, 3] = -0.5 * (lo + hi)
            T, ext = np.linalg.inv(centre @ to_box), hi - lo
    except Exception as exc:  # qhull on flat input, or trimesh's 2-D path
        raise MeshError(f"cannot fit a bounding box to a flat or empty mesh: {exc}") from exc
    order = np.argsort(-ext, kind="stable")
    R = T[:3, :3][:, order]
    ext = ext[order]
    # re-orthonormalise (trimesh's transform is orthonormal up to rounding)
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    if np.linalg.det(R) < 0.0:
        R[:, 2] = -R[:, 2]
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = T[:3, 3]
    return OBB(X_OB=X, extents=ext)


def size_of(obb: OBB, max_volume: float) -> float:
    """The paper's size of an object: its box's volume over ``max_volume``.

    ``max_volume`` is the largest box volume the hand can enclose, supplied by the hand.
    The ratio is returned as it is: above 1 means the object is too big for the hand.

    Raises:
        ConfigError: ``max_volume`` is not a finite number > 0.
    """
    if not _positive_finite(max_volume):
        raise ConfigError(f"max_volume must be a finite number > 0 m^3, not {max_volume!r}")
    return obb.volume / float(max_volume)


# ----------------------------------------------------------------------------------------
# Loading and checking meshes


def _positive_finite(x) -> bool:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return False
    return math.isfinite(x) and x > 0.0


def _unit_hint(length: float) -> str:
    """What the unit of a mesh ``length`` units long may be, with the length each scale gives
    (a part of a few millimetres drawn in millimetres is as long as a hand-sized one in
    centimetres: the user can tell them apart, gkb cannot)."""
    mm, cm = f"{length:.3g} mm", f"{10 * length:.3g} mm"
    if length >= 20.0:
        return f"is it in millimetres? set object.scale=0.001 (it is then {mm} long; 0.01 for centimetres: {cm})"
    return f"is it in centimetres? set object.scale=0.01 (it is then {cm} long; 0.001 for millimetres: {mm})"


def _check_scale(label: str, vertices, faces, scale: float) -> None:
    """Before a mesh's numbers (``vertices`` in the file's units) are multiplied by ``scale``:
    a MeshError when the scale given is wrong (the mesh would be too long to be in metres,
    beyond floating point, or smaller than any hand can hold). Nothing at scale 1, where
    :func:`validate_mesh` says what is wrong with the mesh itself."""
    used = np.unique(np.asarray(faces))
    if not len(used):  # no face (a primitive too small for trimesh keeps none): validate_mesh says so
        return
    with np.errstate(over="ignore", invalid="ignore"):  # trimesh warns on numbers this large
        length = float(np.ptp(np.asarray(vertices)[used], axis=0).max() * scale)
    if scale != 1.0 or not math.isfinite(length):
        _check_size(label, length, scale)


def _check_size(label: str, length: float, scale: float = 1.0) -> None:
    """A MeshError when a mesh ``length`` m long (at ``scale``) is in another unit or at a
    wrong scale: too long (or beyond floating point) or smaller than any hand can hold."""
    shown = f"{length:.0f}" if 100 <= length < 1e6 else f"{length:.3g}"
    at = f"at object.scale={scale:g}: is the scale right? (at object.scale=1 it is {length / scale:.3g} m long)"
    if not math.isfinite(length):
        raise MeshError(f"mesh '{label}' is too large to compute with {at}")
    if length > MAX_LENGTH:
        raise MeshError(f"mesh '{label}' is {shown} m long " + at if scale != 1.0
                        else f"mesh '{label}' is {shown} m long: {_unit_hint(length)}")
    if 0.0 < length < MIN_THICKNESS and scale != 1.0:
        raise MeshError(f"mesh '{label}' is {shown} m long, smaller than any hand can hold, {at}")


def validate_mesh(mesh: trimesh.Trimesh, label: str) -> OBB:
    """Check that ``mesh`` is a solid in metres and return its bounding box.

    ``label`` names the mesh in the messages (its file name, say).

    Raises:
        MeshError: no faces; non-finite vertices; flat (thinner than :data:`MIN_THICKNESS`)
            or of zero volume; longer than :data:`MAX_LENGTH` (another unit).
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if len(mesh.faces) == 0 or len(vertices) == 0:
        raise MeshError(f"mesh '{label}' is empty: it has no faces")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
        raise MeshError(f"mesh '{label}' has {bad} non-finite (nan or inf) vertices")
    used = vertices[np.unique(np.asarray(mesh.faces))]
    # flat check first: trimesh's bounding box of a flat mesh needs optional packages
    centred = used - used.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    spans = np.ptp(centred @ vt.T, axis=0)
    if len(used) < 4 or spans.min() < MIN_THICKNESS:
        raise MeshError(
            f"mesh '{label}' is degenerate: it is flat (thickness {spans.min():.2g} m < "
            f"{MIN_THICKNESS:g} m)"
        )
    try:
        obb = compute_obb(mesh)
    except MeshError as exc:
        raise MeshError(f"mesh '{label}' is degenerate: {exc}") from None
    length = float(obb.extents[0])
    if length > MAX_LENGTH:
        shown = f"{length:.0f}" if length >= 100 else f"{length:.3g}"
        raise MeshError(f"mesh '{label}' is {shown} m long: {_unit_hint(length)}")
    if obb.extents[2] < MIN_THICKNESS:
        raise MeshError(
            f"mesh '{label}' is degenerate: it is flat (thickness {obb.extents[2]:.2g} m < "
            f"{MIN_THICKNESS:g} m)"
        )
    with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by a zero volume
        # a closed mesh with some faces wound the other way (common in STL exports) has a
        # volume of its flipped faces cancelling the others: measure it wound consistently
        solid = mesh if mesh.is_winding_consistent else _repaired(mesh)
        volume = abs(float(solid.volume))
    if volume <= 1e-6 * obb.volume:
        raise MeshError(f"mesh '{label}' is degenerate: its volume is zero")
    return obb


def _sniff_format(head: bytes, size: int) -> str | None:
    """The mesh format the first bytes of a file of ``size`` bytes look like, or None."""
    if head[:4] == b"glTF":
        return "glb"
    if len(head) >= 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return "stl"  # binary STL: an 80-byte header, a triangle count, 50 bytes a triangle
    text = head.lstrip()
    if text[:4] == b"ply\n" or text[:5] == b"ply\r\n":
        return "ply"
    if text[:3] == b"OFF":
        return "off"
    if text[:5].lower() == b"solid" and b"facet" in head:
        return "stl"
    if b"<COLLADA" in head:
        return "dae"
    if text[:1] == b"{" and b'"asset"' in head:
        return "gltf"
    if re.search(rb"(?m)^\s*v\s+[-+.\d]", head) and b"\0" not in head:
        return "obj"
    return None


def _format_hint(p: Path, suffix: str) -> str:
    """': its contents look like a .X file' when they look like another format than ``suffix``."""
    try:
        with open(p, "rb") as f:
            head = f.read(4096)
        size = p.stat().st_size
    except OSError:
        return ""
    found = _sniff_format(head, size)
    if found is None or found == suffix or {found, suffix} <= {"glb", "gltf"}:
        return ""
    return f" (its contents look like a .{found} file: is its extension wrong?)"


def _is_decoding_error(exc: BaseException) -> bool:
    """Whether ``exc`` (or what it was raised from) is trimesh failing to decode text: a
    UnicodeDecodeError, or its fallback's missing character-set detector."""
    seen = 0
    while exc is not None and seen < 8:
        if isinstance(exc, UnicodeDecodeError) or (
                isinstance(exc, ImportError) and "charset" in str(getattr(exc, "name", "") or exc)):
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


def _as_text(p: Path, exc: BaseException) -> str | None:
    """The text of ``p`` in Latin-1 when trimesh failed to decode it and it is text (no NUL
    byte) that is not UTF-8, else None."""
    if not _is_decoding_error(exc):
        return None
    try:
        data = p.read_bytes()
    except OSError:
        return None
    if b"\0" in data:
        return None  # binary data: not a text file in some encoding
    try:
        data.decode("utf-8")
        return None
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _wind_consistently(mesh: trimesh.Trimesh) -> None:
    """Turn the faces of ``mesh`` wound against their neighbours (in place), when some are.

    A closed mesh with some faces flipped (common in STL exports) would otherwise have the
    wrong volume, centroid and inertia: the flipped faces count negative."""
    if len(mesh.faces) == 0 or mesh.is_winding_consistent:
        return
    from gkb.decompose import _fix_winding  # noqa: PLC0415  (no CoACD needed)

    _fix_winding(mesh)


def _scene_to_mesh(scene: trimesh.Scene) -> trimesh.Trimesh:
    """Concatenate a scene's triangle meshes, placed by the scene graph, without visuals.

    Visuals are dropped on purpose: copying textured geometry needs Pillow, and neither the
    planner nor the engines use them.
    """
    vertices, faces = [], []
    offset = 0
    for node in scene.graph.nodes_geometry:
        T, geometry_name = scene.graph[node]
        geometry = scene.geometry.get(geometry_name)
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        v = np.asarray(geometry.vertices, dtype=np.float64)
        if T is not None and not np.allclose(T, np.eye(4)):
            v = trimesh.transform_points(v, T)
        vertices.append(v)
        faces.append(np.asarray(geometry.faces, dtype=np.int64) + offset)
        offset += len(v)
    if not vertices:
        return trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), int), process=False)
    return trimesh.Trimesh(vertices=np.vstack(vertices), faces=np.vstack(faces), process=False)


def load_mesh(path: str | os.PathLike, *, scale: float = 1.0) -> trimesh.Trimesh:
    """Read a mesh file into one triangle mesh in metres (vertices times ``scale``).

    Any format this trimesh reads works (obj, stl, ply, off, glb/gltf; dae when pycollada
    is installed). A file with several meshes (a scene) is concatenated, each placed by the
    scene graph. Coincident vertices are merged (texture seams split them in obj files).

    Raises:
        MeshError: one line naming the file and the problem: ``scale`` not finite and > 0;
            missing file; format not readable here; unparseable; and every problem of
            :func:`validate_mesh` (empty, non-finite, flat or zero volume, not in metres).
    """
    p = Path(path)
    label = p.name
    if not _positive_finite(scale):
        raise MeshError(f"mesh '{label}': scale must be a finite number > 0, not {scale!r}")
    if p.is_dir():  # named by the full path looked at, whatever the working directory
        raise MeshError(f"mesh file '{p.absolute()}' is a directory, not a mesh file")
    if not p.is_file():
        raise MeshError(f"mesh file '{p.absolute()}' does not exist")
    suffix = p.suffix.lower().lstrip(".")
    formats = trimesh.available_formats()
    if suffix not in formats:
        readable = ", ".join(sorted(f for f in formats if f in {"obj", "stl", "ply", "off", "glb", "gltf", "dae"}))
        extra = " (install pycollada for dae)" if suffix == "dae" else ""
        if not suffix:
            raise MeshError(f"mesh '{label}' cannot be read: its name has no extension to tell its format "
                            f"(trimesh here reads {readable}){_format_hint(p, suffix)}")
        raise MeshError(
            f"mesh '{label}' cannot be read: trimesh here reads {readable}, not '.{suffix}'{extra}"
        )
    try:
        # process=False: trimesh would silently drop non-finite vertices
        try:
            scene = trimesh.load_scene(str(p), file_type=suffix, process=False)
        except Exception as exc:
            text = _as_text(p, exc)
            if text is None:
                raise
            # a text mesh in another encoding than UTF-8 (Latin-1 comments, say)
            scene = trimesh.load_scene(io.BytesIO(text.encode("utf-8")), file_type=suffix, process=False,
                                       resolver=trimesh.resolvers.FilePathResolver(str(p)))
        raw = _scene_to_mesh(scene)
    except Exception as exc:  # trimesh raises many kinds on bad input
        if _is_decoding_error(exc):
            detail = "it holds binary data, not the text of a ." + suffix + " file"
        else:
            text = str(exc).strip().splitlines()
            detail = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
        raise MeshError(f"mesh '{label}' cannot be read as .{suffix}: {detail}{_format_hint(p, suffix)}") from None
    if len(raw.faces) == 0:
        if p.stat().st_size > 0:  # a file with bytes in it that gave no triangle
            raise MeshError(f"mesh '{label}' has no faces: it is not a .{suffix} mesh, or one without triangles"
                            f"{_format_hint(p, suffix)}")
        raise MeshError(f"mesh '{label}' is empty: it has no faces")
    vertices = np.asarray(raw.vertices, dtype=np.float64)
    if not np.all(np.isfinite(vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(vertices), axis=1)))
        raise MeshError(f"mesh '{label}' has {bad} non-finite (nan or inf) vertices")
    _check_scale(label, vertices, raw.faces, float(scale))  # a wrong scale before a flat or long mesh
    mesh = trimesh.Trimesh(vertices=vertices * float(scale), faces=raw.faces, process=True)
    _wind_consistently(mesh)
    mesh.metadata["file_name"] = label
    mesh.metadata["file_path"] = str(p.resolve())
    mesh.metadata["scale"] = float(scale)  # what the file's numbers were multiplied by
    validate_mesh(mesh, label)
    return mesh


# ----------------------------------------------------------------------------------------
# Objects


@dataclass
class GraspObject:
    """An object to grasp, in its object frame O (metres, kilograms).

    Attributes:
        name: how logs and results name the object.
        mesh: triangle mesh in O.
        weight: kg.
        material: its :class:`~gkb.materials.Material` (friction against the finger pads).
        com: (3,) centre of mass in O; need not be the volume centroid.
        obb: minimum-volume oriented bounding box (the rough shape).
        size: ``obb.volume`` over the hand's largest enclosable box volume.
        max_radius: largest distance from ``com`` to a mesh vertex (the quality metric's
            torque scale).
        pieces: convex pieces in O for the physics engines; empty until decomposed
            (:func:`gkb.decompose.decompose`).
        source: the mesh file's path, or None for a mesh made in memory.
    """

    name: str
    mesh: trimesh.Trimesh
    weight: float
    material: Material
    com: np.ndarray
    obb: OBB
    size: float
    max_radius: float
    pieces: list = field(default_factory=list)
    source: str | None = None

    @property
    def friction(self) -> float:
        """Coulomb friction coefficient of the material against the finger pads."""
        return self.material.friction


def _repaired(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    from gkb.decompose import repair_mesh  # noqa: PLC0415  (no CoACD needed)

    return repair_mesh(mesh)


def _solid_for_mass(mesh: trimesh.Trimesh) -> trimesh.Trimesh | None:
    """``mesh`` if watertight and consistently wound, else its repaired copy (winding made
    consistent, holes capped) if that is, else None. A closed mesh with faces wound the
    wrong way has a wrong volume and centroid: its flipped faces count negative."""
    if mesh.is_watertight and mesh.is_winding_consistent:
        return mesh
    repaired = _repaired(mesh)
    return repaired if repaired.is_watertight and repaired.is_winding_consistent else None


def make_object(
    mesh_or_path: trimesh.Trimesh | str | os.PathLike,
    *,
    name: str | None = None,
    weight: float | None = None,
    material: str | Material = "plastic",
    com=None,
    scale: float = 1.0,
    max_volume: float,
) -> GraspObject:
    """Build a :class:`GraspObject` from a mesh or a mesh file.

    Args:
        mesh_or_path: a ``trimesh.Trimesh`` (copied without its visuals, then scaled) or a
            file for :func:`load_mesh`.
        name: default: the file's stem, else ``'object'``.
        weight: kg; default: the material's density times the mesh's volume. The volume is
            the mesh's when it is watertight, or its repaired copy's when capping its open
            boundary loops closes it (:func:`gkb.decompose.repair_mesh`), else the box's.
        material: a name of :data:`gkb.materials.MATERIALS` or a ``Material``.
        com: centre of mass in O; default: the volume centroid of the (repaired) watertight
            mesh, else the box's centre. It must lie in the bounding box.
        scale: multiplies the vertices (0.001 for a mesh in millimetres).
        max_volume: the largest box volume the hand can enclose (m^3), for the size.

    Raises:
        MeshError: the mesh is bad (see :func:`load_mesh`).
        MaterialError: unknown material.
        ConfigError: weight, com or max_volume invalid.
    """
    mat = get_material(material)
    if not _positive_finite(max_volume):
        raise ConfigError(f"max_volume must be a finite number > 0 m^3, not {max_volume!r}")
    if isinstance(mesh_or_path, trimesh.Trimesh):
        label = name or str(mesh_or_path.metadata.get("file_name") or "object")
        if not _positive_finite(scale):
            raise MeshError(f"mesh '{label}': scale must be a finite number > 0, not {scale!r}")
        # a copy without visuals (copying textures needs Pillow; nothing here uses them)
        mesh = trimesh.Trimesh(
            vertices=np.array(mesh_or_path.vertices, dtype=np.float64),
            faces=np.array(mesh_or_path.faces, dtype=np.int64),
            process=False,
            metadata=dict(mesh_or_path.metadata),
        )
        _check_scale(label, mesh.vertices, mesh.faces, float(scale))
        if float(scale) != 1.0:
            mesh.apply_scale(float(scale))
            mesh.metadata["scale"] = float(mesh.metadata.get("scale", 1.0)) * float(scale)
        _wind_consistently(mesh)
        if name is None and mesh.metadata.get("file_name"):
            name = Path(str(mesh.metadata["file_name"])).stem
        source = mesh.metadata.get("file_path")
        obb = validate_mesh(mesh, label)
    else:
        mesh = load_mesh(mesh_or_path, scale=scale)
        source = str(mesh_or_path)
        if name is None:
            name = Path(mesh_or_path).stem
        obb = compute_obb(mesh)
    name = name or "object"

    solid = None
    if weight is None or com is None:
        solid = _solid_for_mass(mesh)
        if solid is None and weight is not None:
            log.info("object '%s': mesh is not watertight: centre of mass taken from its bounding box", name)

    if weight is None:
        volume = abs(float(solid.volume)) if solid is not None else obb.volume
        weight = mat.density * volume
        # a weight from the density is a solid's: say so where the mesh does not enclose one
        if solid is None:
            log.warning("object '%s': its mesh is not watertight: its weight, %.3g kg, is its bounding box's "
                        "full of %s; set object.weight", name, weight, mat.name)
        elif not mesh.is_watertight:
            log.warning("object '%s': its mesh is open (holes capped): its weight, %.3g kg, is the closed solid's "
                        "of %s; set object.weight for a hollow or thin-walled object", name, weight, mat.name)
    elif isinstance(weight, bool) or not _positive_finite(weight):
        raise ConfigError(f"object '{name}': weight must be a finite number > 0 kg, not {weight!r}")
    weight = float(weight)
    if weight > MAX_DENSITY * obb.volume:  # heavier than its whole bounding box of the densest solid
        e = 1e3 * np.asarray(obb.extents)
        raise ConfigError(
            f"object '{name}': {weight:g} kg in a {e[0]:.0f} x {e[1]:.0f} x {e[2]:.0f} mm box would be "
            f"{weight / obb.volume:.3g} kg/m^3, denser than any solid (osmium: 22,590 kg/m^3): a weight in "
            "grams? (weights are in kg)")

    if com is None:
        com = np.asarray(solid.center_mass, dtype=np.float64) if solid is not None else obb.center
        if not obb.contains(com, tol=1e-6):  # a centroid always lies in the hull; rounding aside
            com = obb.center
    else:
        try:
            com = np.asarray(com, dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise ConfigError(f"object '{name}': com must be 3 numbers (metres), not {com!r}") from None
        if not np.all(np.isfinite(com)):
            raise ConfigError(f"object '{name}': com must be finite, not {com.tolist()}")
        if not obb.contains(com, tol=1e-9):
            raise ConfigError(
                f"object '{name}': com {com.tolist()} lies outside the object's bounding box"
            )

    max_radius = float(np.linalg.norm(np.asarray(mesh.vertices) - com, axis=1).max())
    return GraspObject(
        name=name,
        mesh=mesh,
        weight=weight,
        material=mat,
        com=com,
        obb=obb,
        size=size_of(obb, max_volume),
        max_radius=max_radius,
        pieces=[],
        source=source,
    )


# ----------------------------------------------------------------------------------------
# Primitive shapes


def _check_lengths(what: str, values) -> None:
    for v in values:
        if not _positive_finite(v):
            raise ConfigError(f"{what} must be finite numbers > 0 m, not {list(values)!r}")


def box_mesh(extents) -> trimesh.Trimesh:
    """A box with full side lengths ``extents`` (metres) along x, y, z, centred at the origin."""
    try:
        e = [float(x) for x in np.asarray(extents, dtype=np.float64).reshape(3)]
    except (TypeError, ValueError):
        given = ", ".join(str(x) for x in extents) if isinstance(extents, (list, tuple)) else str(extents)
        raise ConfigError(f"box extents must be 3 lengths in m (x, y, z), got [{given}]") from None
    _check_lengths("box extents", e)
    return trimesh.creation.box(extents=e)


def cylinder_mesh(radius: float, height: float, sections: int = 32) -> trimesh.Trimesh:
    """A cylinder along z (metres), centred at the origin, with ``sections`` sides."""
    _check_lengths("cylinder radius and height", [radius, height])
    if int(sections) < 3:
        raise ConfigError(f"cylinder sections must be >= 3, not {sections!r}")
    return trimesh.creation.cylinder(radius=float(radius), height=float(height), sections=int(sections))


def mug_mesh_path() -> str:
    """Path of pybullet_data's ``objects/mug.obj`` (a mug about 12 cm long, in metres).

    Raises:
        MeshError: pybullet (which ships pybullet_data) is not installed.
    """
    try:
        import pybullet_data  # noqa: PLC0415
    except ImportError:
        raise MeshError("mesh 'mug.obj' needs pybullet_data: pip install pybullet") from None
    return os.path.join(pybullet_data.getDataPath(), "objects", "mug.obj")


def mug_mesh() -> trimesh.Trimesh:
    """pybullet_data's mug, loaded with :func:`load_mesh` (open at the handle: see decompose)."""
    return load_mesh(mug_mesh_path())


#: Shape builders by name: ``SHAPES['box']((0.1, 0.06, 0.04))``, ``SHAPES['mug']()``.
SHAPES: dict[str, Callable[..., trimesh.Trimesh]] = {
    "box": box_mesh,
    "cylinder": cylinder_mesh,
    "mug": mug_mesh,
}
