"""Convex decomposition of object meshes with CoACD, and a disk cache of the result.

The physics engines collide convex pieces, not arbitrary meshes, so every
:class:`~gkb.objects.GraspObject` carries a list of convex pieces in its object frame.
:func:`decompose` makes them with CoACD (approximate convex decomposition by collision-aware
concavity and tree search) and keeps the result on disk, one ``.npz`` file per mesh and
settings, so a mesh is decomposed once per machine.

What was measured on this project's 2-core machine (see ``benchmarks/README.md``):

* pybullet_data's ``objects/mug.obj`` is not closed: it has two open 12-edge boundary loops
  where the handle meets the body. CoACD's default ``preprocess_mode='auto'`` then remeshes
  it (manifold preprocessing) into about 99,000 triangles and takes about 47 s.
* :func:`repair_mesh` closes such loops with triangle fans from each loop's centroid; the
  closed mesh is manifold, so CoACD can run with ``preprocess_mode='off'`` and the fast
  :class:`CoacdParams` below: the mug takes about 2 s, in about 29 pieces with under 10 %
  excess volume, and the cup's cavity and the handle's hole stay empty.
* CoACD's documentation warns that ``preprocess_mode='off'`` may crash on non-manifold
  input, so :func:`decompose` checks :func:`is_manifold` after repair and falls back to
  ``preprocess_mode='on'`` (at ``preprocess_resolution``, 30 by default) when an edge is
  still shared by more than two faces (pybullet_data's ``objects/mug_col.obj``, for one).
  pybullet_data's duck needs no such fallback: its obj splits vertices along texture seams
  (332 open edges), and merging coincident vertices closes it into a manifold.
* ``max_convex_hull=8``, ``threshold=0.2`` and CoACD's own ``decimate`` were tried and
  rejected: they fill the mug's cavity or the handle's hole, or drop volume.

gkb ships the pieces of its own meshes (the novel objects of ``conf/novel/paper.yaml``) in
``assets/coacd/`` (:func:`shipped_cache_dir`): files named and written exactly like the user
cache's, read after a miss there and before running CoACD, never written at run time.

CoACD is imported only inside the functions that run it, so the rest of gkb imports without
it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import logging
import math
import os
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from gkb.errors import DecompositionError, MeshError
from gkb.fileio import atomic_write

__all__ = [
    "CoacdParams",
    "cache_key",
    "coacd_version",
    "coverage",
    "decompose",
    "default_cache_dir",
    "inside_pieces",
    "is_convex",
    "is_manifold",
    "needs_coacd",
    "repair_mesh",
    "shipped_cache_dir",
    "simplify_hull",
    "fewer_vertices",
    "surface_error",
    "winding_number",
]

log = logging.getLogger(__name__)

#: Relative tolerance on ``hull volume - mesh volume`` under which a mesh counts as convex.
#: A convex solid written with rounded coordinates is not exactly convex: V-HACD's hulls in
#: pybullet_data's teddy (six significant digits) are up to 2e-6 short of their hulls. At
#: 1e-4 the hull departs from such a mesh by microns on a hand-sized object.
CONVEX_RTOL = 1e-4

#: Version of the cache file layout; part of every cache key.
_CACHE_FORMAT = 1


@dataclass(frozen=True)
class CoacdParams:
    """Settings passed to ``coacd.run_coacd``.

    The defaults are the fast settings measured on this project's machine for hand-sized
    objects (the mug in about 2 s instead of about 47 s with CoACD's defaults), not CoACD's
    own defaults (``threshold=0.05, preprocess_mode='auto', preprocess_resolution=50,
    mcts_nodes=20, mcts_iterations=150, mcts_max_depth=3``).

    Attributes:
        threshold: concavity threshold in CoACD's normalised units (fraction of the
            mesh's bounding box diagonal); lower means more, tighter pieces. 0.2 fills cavities.
        mcts_iterations, mcts_max_depth, mcts_nodes: Monte-Carlo tree search budget for
            each cut.
        preprocess_mode: ``'off'``, ``'on'`` or ``'auto'``. ``'off'`` needs a manifold
            mesh; :func:`decompose` switches to ``'on'`` by itself when the repaired mesh
            is not manifold.
        preprocess_resolution: voxel resolution of the manifold preprocessing when it runs.
        max_convex_hull: upper bound on the number of pieces, -1 for none (8 drops detail).
        resolution: sampling resolution of the concavity metric.
        seed: random seed, for repeatable pieces.
        pca: align the mesh with its principal axes before cutting.
        merge: merge pieces afterwards while the concavity stays under ``threshold``.
        decimate: CoACD's own simplification of each piece to ``max_ch_vertex`` vertices
            (off: it was seen to drop volume; use :func:`simplify_hull` instead).
        max_ch_vertex: vertex limit of a piece when ``decimate`` is on.
        extrude, extrude_margin: extrude neighbouring pieces along their shared faces.
        apx_mode: ``'ch'`` (convex hulls) or ``'box'`` (boxes).
        real_metric: use the real (unnormalised) concavity metric.
    """

    threshold: float = 0.05
    mcts_iterations: int = 30
    mcts_max_depth: int = 2
    mcts_nodes: int = 10
    preprocess_mode: str = "off"
    preprocess_resolution: int = 30
    max_convex_hull: int = -1
    resolution: int = 2000
    seed: int = 0
    pca: bool = False
    merge: bool = True
    decimate: bool = False
    max_ch_vertex: int = 256
    extrude: bool = False
    extrude_margin: float = 0.01
    apx_mode: str = "ch"
    real_metric: bool = False

    def __post_init__(self) -> None:
        if self.preprocess_mode not in ("off", "on", "auto"):
            raise DecompositionError(
                f"CoACD preprocess_mode must be 'off', 'on' or 'auto', not {self.preprocess_mode!r}"
            )
        if self.apx_mode not in ("ch", "box"):
            raise DecompositionError(f"CoACD apx_mode must be 'ch' or 'box', not {self.apx_mode!r}")
        if not (np.isfinite(self.threshold) and 0.0 < self.threshold <= 1.0):
            raise DecompositionError(f"CoACD threshold must be in (0, 1], not {self.threshold!r}")

    def as_dict(self) -> dict:
        """The settings as a plain dict (the keyword arguments of ``coacd.run_coacd``)."""
        return dataclasses.asdict(self)


# ----------------------------------------------------------------------------------------
# Mesh checks and repair


def _edge_face_counts(mesh: trimesh.Trimesh) -> np.ndarray:
    """How many faces share each distinct (undirected) edge of ``mesh``."""
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=np.int64)
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return counts


def is_manifold(mesh: trimesh.Trimesh) -> bool:
    """True when every edge of ``mesh`` is shared by exactly two faces.

    Such a mesh is closed (no boundary edge) and has no edge with more than two faces
    around it. CoACD's ``preprocess_mode='off'`` needs it.
    """
    counts = _edge_face_counts(mesh)
    return bool(len(counts) > 0 and np.all(counts == 2))


def is_convex(mesh: trimesh.Trimesh, rtol: float = CONVEX_RTOL) -> bool:
    """True when ``mesh`` is closed and its volume equals its convex hull's within ``rtol``."""
    if len(mesh.faces) < 4 or not mesh.is_watertight:
        return False
    try:
        hull_volume = float(mesh.convex_hull.volume)
    except Exception:  # qhull fails on flat or degenerate input
        return False
    volume = abs(float(mesh.volume))
    return hull_volume > 0.0 and abs(hull_volume - volume) <= rtol * hull_volume


def box_pose(piece: trimesh.Trimesh, rtol: float = 1e-6) -> tuple[np.ndarray, np.ndarray] | None:
    """(pose X_OB, full extents) when a convex piece is a box, else None.

    A box is 8 vertices whose hull fills its oriented bounding box to ``rtol``. Backends use
    it to give such a piece the engine's box primitive: the same solid, and cheaper and
    steadier contacts than a general convex mesh. The pose is right-handed.
    """
    v = np.asarray(piece.vertices, dtype=np.float64)
    if len(v) != 8 or not np.all(np.isfinite(v)):
        return None
    try:
        obb = piece.bounding_box_oriented
        T = np.array(obb.primitive.transform, dtype=np.float64)
        ext = np.array(obb.primitive.extents, dtype=np.float64)
        volume = abs(float(piece.volume))
    except Exception:  # flat or degenerate input
        return None
    full = float(np.prod(ext))
    if not full > 0.0 or abs(volume - full) > rtol * full:
        return None
    if np.linalg.det(T[:3, :3]) < 0:
        T[:3, 2] = -T[:3, 2]
    return T, ext


def cylinder_pose(piece: trimesh.Trimesh, max_deviation: float = 0.005,
                  rtol: float = 1e-6) -> tuple[np.ndarray, float, float] | None:
    """(pose X_OC with z along the axis, radius, length) when a convex piece is a cylinder,
    else None.

    A cylinder here is a right prism over a regular polygon whose sides depart from the
    circle of the same area by at most ``max_deviation`` of its radius (at 0.5 %: 26 sides
    or more). The radius returned is that circle's, so the engine's cylinder has the
    piece's volume, and its surface stays within the deviation of the piece's.
    """
    v = np.asarray(piece.vertices, dtype=np.float64)
    n = len(v) // 2
    if len(v) % 2 or n < 8 or not np.all(np.isfinite(v)):
        return None
    scale = float(np.ptp(v, axis=0).max())
    if not scale > 0.0:
        return None
    centre = v.mean(axis=0)
    if np.ptp(np.linalg.norm(v - centre, axis=1)) > 1e3 * rtol * scale:
        return None  # a prism's corners are all as far from its centre
    try:
        normals = np.asarray(piece.face_normals, dtype=np.float64)
        normals = normals[np.argsort(-np.asarray(piece.area_faces, dtype=np.float64))]  # the caps' widest first
    except Exception:  # flat or degenerate input
        return None
    seen: list[np.ndarray] = []
    for axis in normals:
        if any(abs(float(axis @ s)) > 1.0 - 1e-6 for s in seen):
            continue
        seen.append(axis)
        top = (v - centre) @ axis > 0.0
        if int(top.sum()) != n:
            continue
        # the axis through both caps' planes (a face's own normal is off by the rounding of
        # its corners, much off on a sliver of a fine polygon's triangulation)
        caps = np.vstack([v[top] - v[top].mean(axis=0), v[~top] - v[~top].mean(axis=0)])
        axis = np.linalg.svd(caps, full_matrices=False)[2][-1]
        h = (v - centre) @ axis
        if h[top].mean() < 0.0:
            axis, h = -axis, -h
        if np.ptp(h[top]) > rtol * scale or np.ptp(h[~top]) > rtol * scale:
            continue
        length = float(h[top].mean() - h[~top].mean())
        radial = (v - centre) - np.outer(h, axis)
        r = np.linalg.norm(radial, axis=1)
        R = float(r.mean())
        if not (length > 0.0 and R > 0.0) or np.ptp(r) > rtol * scale:
            continue
        # a regular polygon: the angles of each cap's corners are evenly spaced
        e1 = radial[int(np.argmax(r))] / r.max()
        e2 = np.cross(axis, e1)
        ang = [np.sort(np.arctan2(radial[m] @ e2, radial[m] @ e1) % (2 * np.pi)) for m in (top, ~top)]
        if any(np.ptp(np.diff(np.r_[a, a[0] + 2 * np.pi])) > 1e3 * rtol for a in ang):
            continue
        # a right prism: every corner of one cap over a corner of the other
        gap = np.linalg.norm(radial[top][:, None, :] - radial[~top][None, :, :], axis=2).min(axis=1)
        if gap.max() > 1e3 * rtol * R:
            continue
        radius = R * math.sqrt(n * math.sin(2 * math.pi / n) / (2 * math.pi))  # the circle of the same area
        if max(R - radius, radius - R * math.cos(math.pi / n)) > max_deviation * radius:
            return None
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = e1, e2, axis
        T[:3, 3] = centre + axis * 0.5 * (h[top].mean() + h[~top].mean())
        return T, radius, length
    return None


def _boundary_loops(mesh: trimesh.Trimesh) -> list[list[tuple[int, int]]]:
    """The open boundary of ``mesh`` as loops of directed edges ``(a, b)``.

    Each edge is directed as it appears in its single face, so a loop runs the way the
    faces beside it wind.
    """
    counts = _edge_face_counts(mesh)
    if len(counts) == 0 or np.all(counts != 1):
        return []
    sorted_edges = mesh.edges_sorted
    unique, inverse = np.unique(sorted_edges, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    _, counts = np.unique(inverse, return_counts=True)
    boundary = counts[inverse] == 1
    directed = mesh.edges[boundary]

    outgoing: dict[int, list[int]] = defaultdict(list)
    for a, b in directed:
        outgoing[int(a)].append(int(b))

    loops: list[list[tuple[int, int]]] = []
    for start in list(outgoing):
        while outgoing.get(start):
            loop: list[tuple[int, int]] = []
            a = start
            while outgoing.get(a):
                b = outgoing[a].pop()
                loop.append((a, b))
                a = b
                if a == start:
                    break
            if loop and loop[-1][1] == loop[0][0] and len(loop) >= 3:
                loops.append(loop)
    return loops


def repair_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A cleaned, closed copy of ``mesh``; ``mesh`` itself is left as it is.

    Steps: drop visuals (texture seams split vertices), merge coincident vertices, drop
    degenerate and duplicate faces and unreferenced vertices, make the winding consistent,
    cap each open boundary loop with a triangle fan from the loop's centroid (wound to match
    the faces beside it), then make the winding consistent again and turn closed parts with
    negative volume inside out, so the normals point outwards.

    A mesh whose holes are simple loops (pybullet_data's mug) comes out watertight; edges
    shared by more than two faces are left as they are (check :func:`is_manifold`).
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    out = trimesh.Trimesh(vertices=vertices.copy(), faces=faces.copy(), process=False)
    if len(out.faces) == 0:
        return out
    out.merge_vertices()
    out.update_faces(out.nondegenerate_faces())
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    _fix_winding(out)  # boundary loops are traced along the faces' winding

    loops = _boundary_loops(out)
    if loops:
        new_vertices = [out.vertices]
        new_faces = [out.faces]
        next_index = len(out.vertices)
        for loop in loops:
            ring = [a for a, _ in loop]
            centre = out.vertices[ring].mean(axis=0)
            new_vertices.append(centre[None, :])
            # the face beside edge (a, b) contains a -> b, so the cap contains b -> a
            new_faces.append(np.array([[b, a, next_index] for a, b in loop], dtype=np.int64))
            next_index += 1
        log.debug("capped %d open boundary loop(s) of sizes %s", len(loops), [len(l) for l in loops])
        out = trimesh.Trimesh(
            vertices=np.vstack(new_vertices), faces=np.vstack(new_faces), process=False
        )
        out.update_faces(out.nondegenerate_faces())
    _fix_winding(out)
    return out


def _fix_winding(mesh: trimesh.Trimesh) -> None:
    """Make each connected part's faces wind consistently, and outwards when it is closed.

    Walks the face adjacency breadth first (scipy's csgraph; trimesh's own
    ``fix_normals`` needs networkx) and flips a face whose shared edge runs the same way as
    in the face it was reached from. A closed part with negative volume is then turned
    inside out.
    """
    from scipy.sparse import coo_matrix  # noqa: PLC0415
    from scipy.sparse.csgraph import breadth_first_order, connected_components  # noqa: PLC0415

    faces = np.asarray(mesh.faces, dtype=np.int64).copy()
    n = len(faces)
    adjacency = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    if n == 0:
        return
    edges = np.asarray(mesh.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)

    def runs_forward(face_ids: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        f = faces[face_ids]
        nxt = np.roll(f, -1, axis=1)
        return np.any((f == u[:, None]) & (nxt == v[:, None]), axis=1)

    # adjacent faces agree when their shared edge runs opposite ways in them
    disagree = runs_forward(adjacency[:, 0], edges[:, 0], edges[:, 1]) == runs_forward(
        adjacency[:, 1], edges[:, 0], edges[:, 1]
    )
    rows = np.concatenate([adjacency[:, 0], adjacency[:, 1]])
    cols = np.concatenate([adjacency[:, 1], adjacency[:, 0]])
    data = np.concatenate([disagree, disagree]).astype(np.int8) + 1  # 1 agree, 2 disagree
    graph = coo_matrix((data, (rows, cols)), shape=(n, n)).tocsr()
    parity = dict(zip(zip(rows.tolist(), cols.tolist()), (data == 2).tolist()))

    n_parts, labels = connected_components(graph, directed=False)
    flip = np.zeros(n, dtype=bool)
    for part in range(n_parts):
        start = int(np.flatnonzero(labels == part)[0])
        order, pred = breadth_first_order(graph, start, directed=False, return_predecessors=True)
        for f in order[1:]:
            p = int(pred[f])
            flip[f] = flip[p] ^ parity[(p, int(f))]
    faces[flip] = faces[flip][:, ::-1]

    # turn closed parts with negative volume inside out
    tri = np.asarray(mesh.vertices, dtype=np.float64)[faces]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    for part in range(n_parts):
        members = labels == part
        if signed[members].sum() < 0.0:
            faces[members] = faces[members][:, ::-1]
    mesh.faces = faces


# ----------------------------------------------------------------------------------------
# Cache


def coacd_version() -> str:
    """The installed CoACD's version string, or ``'none'`` when it is not installed."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("coacd")
    except PackageNotFoundError:
        pass
    try:
        import coacd  # noqa: PLC0415

        return str(getattr(coacd, "__version__", "unknown"))
    except ImportError:
        return "none"


def default_cache_dir() -> Path:
    """``$GKB_CACHE_DIR`` when set, else ``~/.cache/gkb/coacd``."""
    env = os.environ.get("GKB_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "gkb" / "coacd"


def shipped_cache_dir() -> Path:
    """gkb's read-only cache of the pieces of the meshes it ships: ``assets/coacd``.

    Its files are written by ``python -m gkb.novelset --decompositions`` with
    :func:`decompose` itself, so they are named by :func:`cache_key` and have the user
    cache's format. The key includes CoACD's version (and the mesh exactly as trimesh
    loaded it): with another CoACD or trimesh a shipped file simply misses, and the pieces
    are computed and written to the user cache as for any other mesh.
    """
    from gkb.resources import assets_dir  # noqa: PLC0415

    return assets_dir() / "coacd"


def cache_key(mesh: trimesh.Trimesh, params: CoacdParams = CoacdParams()) -> str:
    """The sha256 hex digest naming the cache file of ``mesh`` decomposed with ``params``.

    It hashes the raw input mesh exactly as given (vertices as little-endian float64 bytes,
    then faces as little-endian int64 bytes: no merging, no reordering), the settings as
    sorted JSON, CoACD's version and the cache layout version. A rotated, moved or rescaled
    mesh therefore gets a different key (unlike trimesh's rotation-invariant identifier).
    """
    vertices = np.ascontiguousarray(mesh.vertices, dtype="<f8")
    faces = np.ascontiguousarray(mesh.faces, dtype="<i8")
    h = hashlib.sha256()
    h.update(b"gkb-coacd-cache-v%d\0" % _CACHE_FORMAT)
    h.update(np.asarray(vertices.shape, dtype="<i8").tobytes())
    h.update(vertices.tobytes())
    h.update(np.asarray(faces.shape, dtype="<i8").tobytes())
    h.update(faces.tobytes())
    h.update(json.dumps(params.as_dict(), sort_keys=True).encode())
    h.update(b"\0coacd=" + coacd_version().encode())
    return h.hexdigest()


def _cache_path(cache_dir: Path, key: str) -> Path:
    return cache_dir / f"{key}.npz"


def _save_pieces(path: Path, key: str, pieces: list[trimesh.Trimesh]) -> None:
    """Write ``pieces`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    vertex_counts = np.array([len(p.vertices) for p in pieces], dtype=np.int64)
    face_counts = np.array([len(p.faces) for p in pieces], dtype=np.int64)
    vertices = (
        np.vstack([p.vertices for p in pieces]).astype("<f8")
        if pieces
        else np.zeros((0, 3), "<f8")
    )
    faces = (
        np.vstack([p.faces for p in pieces]).astype("<i8") if pieces else np.zeros((0, 3), "<i8")
    )
    with atomic_write(path, "wb") as f:
        np.savez(
            f,
            key=np.array(key),
            vertices=vertices,
            faces=faces,
            vertex_counts=vertex_counts,
            face_counts=face_counts,
        )


def _load_pieces(path: Path, key: str) -> list[trimesh.Trimesh]:
    """Read pieces written by :func:`_save_pieces`; raises ``ValueError`` on anything odd."""
    with np.load(path, allow_pickle=False) as data:
        if str(data["key"]) != key:
            raise ValueError("key mismatch")
        vertices = np.asarray(data["vertices"], dtype=np.float64)
        faces = np.asarray(data["faces"], dtype=np.int64)
        vertex_counts = np.asarray(data["vertex_counts"], dtype=np.int64)
        face_counts = np.asarray(data["face_counts"], dtype=np.int64)
    if (
        vertices.ndim != 2
        or vertices.shape[1] != 3
        or faces.ndim != 2
        or faces.shape[1] != 3
        or len(vertex_counts) != len(face_counts)
        or len(vertex_counts) == 0
        or vertex_counts.sum() != len(vertices)
        or face_counts.sum() != len(faces)
        or np.any(vertex_counts < 4)
        or np.any(face_counts < 4)
        or not np.all(np.isfinite(vertices))
    ):
        raise ValueError("inconsistent arrays")
    pieces = []
    v0 = f0 = 0
    for nv, nf in zip(vertex_counts, face_counts):
        v = vertices[v0 : v0 + nv]
        f = faces[f0 : f0 + nf]
        if f.min() < 0 or f.max() >= nv:
            raise ValueError("face index out of range")
        pieces.append(trimesh.Trimesh(vertices=v, faces=f, process=False))
        v0 += nv
        f0 += nf
    return pieces


# ----------------------------------------------------------------------------------------
# Decomposition


def _mesh_label(mesh: trimesh.Trimesh, name: str | None) -> str:
    if name:
        return name
    meta = getattr(mesh, "metadata", None) or {}
    for k in ("file_name", "name"):
        if meta.get(k):
            return str(meta[k])
    return f"mesh with {len(mesh.vertices)} vertices and {len(mesh.faces)} faces"


#: A convex piece CoACD returns with more vertices than this is cut down to this many
#: (:func:`fewer_vertices`). CoACD's manifold preprocessing of an open, smooth surface can
#: return the whole remeshed surface as one "convex" piece of 12,000 vertices and more, which
#: costs every engine and every geometric test dearly; CoACD's own pieces have up to ~1,000.
MAX_PIECE_VERTICES = 2048


def fewer_vertices(piece: trimesh.Trimesh, max_vertices: int) -> trimesh.Trimesh:
    """The hull of at most ``max_vertices`` of a convex piece's vertices: its farthest vertex
    (support point) along each of ``max_vertices`` directions spread evenly over the sphere
    (a Fibonacci lattice). Fast (one matrix product) where :func:`simplify_hull` is exact
    about what it keeps but slow on thousands of vertices; the result lies inside the piece.
    The piece itself when it has no more vertices than that."""
    V = np.asarray(piece.vertices, dtype=np.float64)
    if len(V) <= max_vertices:
        return piece
    k = np.arange(max_vertices) + 0.5
    z = 1.0 - 2.0 * k / max_vertices
    phi = np.pi * (1.0 + 5.0 ** 0.5) * k
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    keep = np.unique(np.argmax((V - V.mean(axis=0)) @ dirs.T, axis=0))
    try:
        hull = trimesh.convex.convex_hull(V[keep])
    except Exception:  # too few distinct support points for a solid: keep the piece
        return piece
    return hull if hull.volume > 0.0 else piece


def _run_coacd(mesh: trimesh.Trimesh, params: CoacdParams, label: str) -> list[trimesh.Trimesh]:
    """Call CoACD on a repaired mesh and return its pieces as convex trimesh meshes."""
    try:
        import coacd  # noqa: PLC0415
    except ImportError as exc:
        raise DecompositionError(
            f"cannot decompose {label}: CoACD is not installed (pip install coacd)"
        ) from exc
    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")

    kwargs = params.as_dict()
    if kwargs["preprocess_mode"] == "off" and not is_manifold(mesh):
        log.info(
            "%s is not manifold after repair: CoACD runs with preprocess_mode='on' "
            "(resolution %d)",
            label,
            params.preprocess_resolution,
        )
        kwargs["preprocess_mode"] = "on"
    signature = inspect.signature(coacd.run_coacd).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.values())
    defaults = CoacdParams().as_dict()
    for k in list(kwargs):
        if not takes_any and k not in signature:
            if kwargs[k] != defaults[k]:
                log.warning("this CoACD does not accept %s=%r: ignored", k, kwargs[k])
            del kwargs[k]

    from gkb import coacd_worker  # noqa: PLC0415

    t0 = time.perf_counter()
    try:  # in a child process under a memory cap and a time limit (gkb.coacd_worker)
        parts = coacd_worker.run(mesh.vertices, mesh.faces, kwargs, label)
    except DecompositionError as exc:
        if kwargs["preprocess_mode"] != "off" or isinstance(exc, coacd_worker.CoacdTimeout):
            raise
        # a closed but self-intersecting mesh (overlapping hulls, say) can send CoACD's cutting
        # astray; its manifold preprocessing rebuilds the surface first
        log.warning("CoACD failed on %s as it is: trying again with preprocess_mode='on' (resolution %d)",
                    label, params.preprocess_resolution)
        kwargs["preprocess_mode"] = "on"
        parts = coacd_worker.run(mesh.vertices, mesh.faces, kwargs, label)
    log.debug("CoACD: %s in %.2f s, %d pieces", label, time.perf_counter() - t0, len(parts))

    pieces = []
    for vs, fs in parts:
        vs = np.asarray(vs, dtype=np.float64)
        if len(vs) < 4 or not np.all(np.isfinite(vs)):
            continue
        try:
            hull = trimesh.convex.convex_hull(vs)
        except Exception:  # a flat sliver: qhull cannot make a solid of it
            continue
        if hull.volume > 0.0:
            if len(hull.vertices) > MAX_PIECE_VERTICES:
                n = len(hull.vertices)
                hull = fewer_vertices(hull, MAX_PIECE_VERTICES)
                log.info("%s: a convex piece of %d vertices cut down to %d", label, n, len(hull.vertices))
            pieces.append(hull)
    if not pieces:
        raise DecompositionError(f"CoACD returned no convex piece for {label}")
    return pieces


def _cached(path: Path, key: str, label: str, what: str) -> list[trimesh.Trimesh] | None:
    """The pieces in a cache file, or None when there is none or it cannot be read (a
    corrupt, truncated or foreign file is logged and recomputed)."""
    if not path.exists():
        return None
    try:
        pieces = _load_pieces(path, key)
    except Exception as exc:
        log.warning("ignoring unreadable %s %s (%s): recomputing", what, path, exc)
        return None
    log.debug("%s for %s: %s", what, label, path)
    return pieces


#: A mesh of at most this many closed convex parts is its own decomposition (see _convex_parts).
MAX_PARTS = 64


def _convex_parts(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The parts of a mesh made of 2 to :data:`MAX_PARTS` separate closed surfaces that are
    each convex, else [].

    Such a mesh (primitives concatenated, an assembly of convex parts, a collision mesh
    decomposed already) is its own convex decomposition, exact: CoACD is not needed, and its
    cutting can run astray on it for minutes, because the parts overlap and the whole
    intersects itself."""
    try:
        if not 2 <= mesh.body_count <= MAX_PARTS:
            return []
        parts = mesh.split(only_watertight=False)
    except Exception:  # a split needs the face graph; a degenerate mesh has none worth using
        return []
    if not 2 <= len(parts) <= MAX_PARTS or not all(is_convex(p) for p in parts):
        return []
    return [p.convex_hull for p in parts]


def needs_coacd(mesh: trimesh.Trimesh) -> bool:
    """Whether :func:`decompose` runs CoACD on ``mesh`` (and caches its pieces): not for a
    convex mesh, nor for one of separate closed convex parts."""
    return not _convex_parts(mesh) and not is_convex(repair_mesh(mesh))


def decompose(
    mesh: trimesh.Trimesh,
    params: CoacdParams = CoacdParams(),
    cache_dir: str | os.PathLike | None = None,
    *,
    use_cache: bool = True,
    use_shipped: bool = True,
    name: str | None = None,
) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh``, in ``mesh``'s frame, made by CoACD and cached on disk.

    The pieces are looked up in the user cache (``cache_dir``), then in gkb's shipped cache
    (:func:`shipped_cache_dir`: pieces of the meshes gkb ships, made with the CoACD
    version in their key; another CoACD version misses there), and only then computed and
    written to the user cache.

    Args:
        mesh: the object's mesh (metres, object frame); not modified.
        params: CoACD settings; they are part of the cache key.
        cache_dir: folder of the cache; ``None`` means :func:`default_cache_dir`.
        use_cache: ``False`` neither reads nor writes any cache (the shipped one included).
        use_shipped: ``False`` skips the shipped cache (to remake its files).
        name: how error messages name the mesh (default: its file name when trimesh
            recorded one).

    Returns:
        Convex, closed ``trimesh.Trimesh`` pieces. A mesh already convex (its volume within
        1e-4 relative of its hull's, :data:`CONVEX_RTOL`) gives ``[its convex hull]`` without running CoACD (and
        without writing the cache); so does each part of a mesh of closed convex parts.

    Raises:
        MeshError: the mesh has no faces or non-finite vertices.
        DecompositionError: CoACD is missing, failed, or returned nothing.

    A cache file that cannot be read is logged as a warning, recomputed and rewritten (a
    shipped one is not rewritten: the result goes to the user cache).
    The open boundary loops of the mesh are capped first (:func:`repair_mesh`); a mesh that
    is still not manifold is decomposed with ``preprocess_mode='on'``. A mesh made of
    separate closed convex parts is its own decomposition: those parts, without CoACD (and
    without writing the cache).
    """
    label = _mesh_label(mesh, name)
    if len(mesh.faces) == 0:
        raise MeshError(f"cannot decompose {label}: it has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"cannot decompose {label}: it has non-finite vertices")

    parts = _convex_parts(mesh)  # before any cache: such a mesh is its own decomposition, always
    if parts:
        return parts
    key = cache_key(mesh, params)
    path = None
    if use_cache:
        path = _cache_path(Path(cache_dir) if cache_dir is not None else default_cache_dir(), key)
        pieces = _cached(path, key, label, "CoACD cache file")
        if pieces is not None:
            return pieces
        shipped = _cache_path(shipped_cache_dir(), key) if use_shipped else None
        if shipped is not None and shipped != path:
            pieces = _cached(shipped, key, label, "shipped CoACD file")
            if pieces is not None:
                return pieces

    repaired = repair_mesh(mesh)
    if is_convex(repaired):
        return [repaired.convex_hull]

    log.info("decomposing %s into convex pieces with CoACD (once: they are cached%s)", label,
             f" in {path.parent}" if path is not None else "")
    pieces = _run_coacd(repaired, params, label)
    if path is not None:
        try:
            _save_pieces(path, key, pieces)
        except OSError as exc:
            log.warning("cannot write CoACD cache file %s: %s", path, exc)
    return pieces


# ----------------------------------------------------------------------------------------
# Checking a decomposition


def winding_number(mesh: trimesh.Trimesh, points, chunk: int = 2048) -> np.ndarray:
    """Generalised winding number of ``mesh`` at each of ``points`` (about 1 inside, 0 out).

    Sum of the signed solid angles of the triangles over 4 pi (Jacobson et al. 2013). It
    needs no spatial index (trimesh's ``contains`` needs rtree) and degrades gracefully on
    meshes with small holes. Cost: points x faces; fine for a few thousand faces.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    out = np.empty(len(pts))
    for start in range(0, len(pts), chunk):
        p = pts[start : start + chunk]
        a = tri[None, :, 0, :] - p[:, None, :]
        b = tri[None, :, 1, :] - p[:, None, :]
        c = tri[None, :, 2, :] - p[:, None, :]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ijk,ijk->ij", a, b) * lc
            + np.einsum("ijk,ijk->ij", b, c) * la
            + np.einsum("ijk,ijk->ij", c, a) * lb
        )
        out[start : start + chunk] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return out


def inside_pieces(pieces: list[trimesh.Trimesh], points, tol: float = 0.0) -> np.ndarray:
    """Whether each of ``points`` lies in at least one convex piece (``tol`` metres of slack)."""
    from scipy.spatial import ConvexHull  # noqa: PLC0415

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.zeros(len(pts), dtype=bool)
    for piece in pieces:
        eq = ConvexHull(np.asarray(piece.vertices, dtype=np.float64)).equations
        inside |= np.all(pts @ eq[:, :3].T + eq[:, 3] <= tol, axis=1)
    return inside


def coverage(
    mesh: trimesh.Trimesh, pieces: list[trimesh.Trimesh], samples: int = 20000, seed: int = 0
) -> dict[str, float]:
    """Monte-Carlo comparison of convex ``pieces`` with the solid of ``mesh`` (repaired).

    Returns a dict of fractions of the mesh's volume:

    * ``excess``: sum of the pieces' volumes over the mesh's volume, minus 1 (counts the
      pieces' overlaps; exact, no sampling);
    * ``missed``: mesh volume no piece covers;
    * ``spill``: volume of the pieces' union outside the mesh (a filled cavity shows here).
    """
    solid = repair_mesh(mesh)
    volume = abs(float(solid.volume))
    rng = np.random.default_rng(seed)
    lo = np.minimum(solid.bounds[0], np.min([p.bounds[0] for p in pieces], axis=0))
    hi = np.maximum(solid.bounds[1], np.max([p.bounds[1] for p in pieces], axis=0))
    pts = rng.uniform(lo, hi, size=(samples, 3))
    box = float(np.prod(hi - lo))
    in_mesh = np.abs(winding_number(solid, pts)) > 0.5
    in_pieces = inside_pieces(pieces, pts)
    return {
        "excess": sum(float(p.volume) for p in pieces) / volume - 1.0,
        "missed": box * np.count_nonzero(in_mesh & ~in_pieces) / samples / volume,
        "spill": box * np.count_nonzero(~in_mesh & in_pieces) / samples / volume,
    }


# ----------------------------------------------------------------------------------------
# Simplification of convex pieces


def _initial_simplex(points: np.ndarray) -> list[int]:
    """Indices of four points spanning a tetrahedron of large volume (quickhull's start)."""
    i0 = int(np.argmin(points[:, 0]))
    d = np.linalg.norm(points - points[i0], axis=1)
    i1 = int(np.argmax(d))
    line = points[i1] - points[i0]
    line /= np.linalg.norm(line)
    rel = points - points[i0]
    off_line = rel - np.outer(rel @ line, line)
    i2 = int(np.argmax(np.linalg.norm(off_line, axis=1)))
    normal = np.cross(line, points[i2] - points[i0])
    normal /= np.linalg.norm(normal)
    i3 = int(np.argmax(np.abs(rel @ normal)))
    return [i0, i1, i2, i3]


def simplify_hull(piece: trimesh.Trimesh, max_vertices: int = 16) -> trimesh.Trimesh:
    """A convex hull of at most ``max_vertices`` of ``piece``'s hull vertices.

    Some engines (DART) want convex pieces with few vertices. The simplification is a
    greedy farthest-point selection, like a quickhull stopped early: start from a large
    tetrahedron of hull vertices, then repeatedly add the hull vertex farthest outside the
    current hull's face planes, until ``max_vertices`` are chosen. The result lies inside
    ``piece`` (it is the hull of a subset of its vertices), so it never makes a piece
    collide where the object is not; it loses volume instead.

    Measured with ``max_vertices=16`` on the pieces :func:`decompose` makes of pybullet_data
    meshes (``benchmarks/README.md``), as volume kept and largest surface error (distance
    from a piece's vertex to its simplified hull, :func:`surface_error`):

    * mug (12 cm, 29 pieces of up to 59 vertices): 97.6 % kept, at most 1.4 mm;
    * duck (8 cm, 11 smooth pieces of up to 503 vertices): 77.4 % kept, at most 5.3 mm;
    * random_urdfs 000, 010, 022 (9-15 cm; their own convex parts): 80-98 % kept, at most 0.6-4.9 mm;
    * a 64-sided cylinder keeps 91 %, a sphere (642 vertices) 67 %.

    Smooth, round pieces lose most; use a larger ``max_vertices`` where the engine allows.
    Picking, at each step, the candidate that adds most volume instead of the farthest one
    was tried: at most 1 % more volume kept, for 2-3 times the time.

    Raises:
        MeshError: ``max_vertices < 4`` or the piece is flat.
    """
    if max_vertices < 4:
        raise MeshError(f"simplify_hull needs max_vertices >= 4, not {max_vertices}")
    try:
        hull = piece.convex_hull
    except Exception as exc:
        raise MeshError(f"cannot simplify a flat or empty convex piece: {exc}") from exc
    points = np.asarray(hull.vertices, dtype=np.float64)
    if len(points) <= max_vertices:
        return hull
    from scipy.spatial import ConvexHull  # noqa: PLC0415

    scale = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    chosen = _initial_simplex(points)
    if len(set(chosen)) < 4:
        raise MeshError("cannot simplify a flat convex piece")
    while len(chosen) < max_vertices:
        current = ConvexHull(points[chosen])
        # signed distance of every point to every face plane; > 0 is outside
        dist = points @ current.equations[:, :3].T + current.equations[:, 3]
        outside = dist.max(axis=1)
        outside[chosen] = -np.inf
        best = int(np.argmax(outside))
        if outside[best] <= 1e-12 * scale:
            break
        chosen.append(best)
    return trimesh.convex.convex_hull(points[chosen])


def surface_error(piece: trimesh.Trimesh, simplified: trimesh.Trimesh) -> float:
    """Largest distance (metres) from a vertex of ``piece``'s hull to ``simplified``'s surface.

    For a ``simplified`` hull inside ``piece`` (what :func:`simplify_hull` returns) this is
    the Hausdorff distance between the two solids: the distance to a convex set is convex,
    so its largest value over ``piece`` is at one of ``piece``'s vertices.
    """
    points = np.asarray(piece.convex_hull.vertices, dtype=np.float64)
    triangles = np.asarray(simplified.triangles, dtype=np.float64)
    best = np.full(len(points), np.inf)
    for start in range(0, len(points), 256):
        p = points[start : start + 256]
        P = np.repeat(p, len(triangles), axis=0)
        T = np.tile(triangles, (len(p), 1, 1))
        d = np.linalg.norm(trimesh.triangles.closest_point(T, P) - P, axis=1)
        best[start : start + 256] = d.reshape(len(p), len(triangles)).min(axis=1)
    return float(best.max()) if len(best) else 0.0
