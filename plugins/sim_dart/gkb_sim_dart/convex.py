"""Signed distances between the hand's link boxes and convex polytopes, compiled with numba.

The kinematic close asks, every iteration, for the signed distance from each moving link to
the object (and the obstacles). dartpy 6.20 reaches FCL's distance only within one
collision group, clamps it at zero in penetration (no signed distance), and measures a box
against a convex piece as a box against a triangle mesh (13-23 us a pair through Python);
this module answers the same question exactly for convex geometry in about a microsecond a
pair:

* separation: GJK on the box and the piece's vertices (Ericson's closest-point-on-simplex
  subalgorithm); for polytopes it ends on the exact closest features, so the closest points
  and their direction are exact to rounding even 10 um apart;
* penetration (GJK finds the origin inside the Minkowski difference, or the pair closer
  than 1 nm): the separating-axis test over the box's face normals, the piece's face
  normals and every box-edge x piece-edge cross product, which is the exact penetration
  depth of two convex polytopes (the minimum translation to separate them) and its axis;
* culling: each piece's bounding sphere against the box bounds the distance from below;
  pieces are measured in the order of that bound until it exceeds the best distance found.

Polytopes are "targets" packed in flat arrays (vertices, face normals and edge directions of
target ``i`` between offsets ``o[i]`` and ``o[i + 1]``), in the world frame. Boxes are given by
their world pose ``(K, 4, 4)`` and half extents ``(K, 3)``.
"""

from __future__ import annotations

import numpy as np

try:  # numba is what makes this fast; without it the same code runs (slowly) in Python
    import numba

    def _jit(fn):
        try:
            return numba.njit(cache=True, nogil=True)(fn)
        except RuntimeError:  # no writable cache directory
            return numba.njit(nogil=True)(fn)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def _jit(fn):
        return fn


_TOUCH = 1e-9  # closer than this (m) is measured by the separating-axis test
_GJK_TOL = 1e-11  # m: GJK stops when its upper and lower bounds are this close
_GJK_ITERS = 64


@_jit
def _box_support(c, R, h, dx, dy, dz):
    """The corner of the box (centre c, axes R's columns, half extents h) farthest along d."""
    px, py, pz = c[0], c[1], c[2]
    for i in range(3):
        s = R[0, i] * dx + R[1, i] * dy + R[2, i] * dz
        f = h[i] if s >= 0.0 else -h[i]
        px += f * R[0, i]
        py += f * R[1, i]
        pz += f * R[2, i]
    return px, py, pz


@_jit
def _poly_support(V, lo, hi, dx, dy, dz):
    best = -1e300
    k = lo
    for j in range(lo, hi):
        s = V[j, 0] * dx + V[j, 1] * dy + V[j, 2] * dz
        if s > best:
            best = s
            k = j
    return k


@_jit
def _closest_segment(W, i, j):
    """Closest point of segment W[i]W[j] to the origin: (count, a, b, la, lb)."""
    abx, aby, abz = W[j, 0] - W[i, 0], W[j, 1] - W[i, 1], W[j, 2] - W[i, 2]
    den = abx * abx + aby * aby + abz * abz
    if den <= 0.0:
        return 1, i, j, 1.0, 0.0
    t = -(W[i, 0] * abx + W[i, 1] * aby + W[i, 2] * abz) / den
    if t <= 0.0:
        return 1, i, j, 1.0, 0.0
    if t >= 1.0:
        return 1, j, i, 1.0, 0.0
    return 2, i, j, 1.0 - t, t


@_jit
def _closest_triangle(W, ia, ib, ic, out_idx, out_lam):
    """Closest point of triangle W[ia]W[ib]W[ic] to the origin (Ericson 5.1.5).

    Writes the kept vertex indices and their weights; returns how many are kept."""
    ax, ay, az = W[ia, 0], W[ia, 1], W[ia, 2]
    bx, by, bz = W[ib, 0], W[ib, 1], W[ib, 2]
    cx, cy, cz = W[ic, 0], W[ic, 1], W[ic, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    d1 = -(abx * ax + aby * ay + abz * az)
    d2 = -(acx * ax + acy * ay + acz * az)
    if d1 <= 0.0 and d2 <= 0.0:
        out_idx[0] = ia
        out_lam[0] = 1.0
        return 1
    d3 = -(abx * bx + aby * by + abz * bz)
    d4 = -(acx * bx + acy * by + acz * bz)
    if d3 >= 0.0 and d4 <= d3:
        out_idx[0] = ib
        out_lam[0] = 1.0
        return 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        out_idx[0], out_idx[1] = ia, ib
        out_lam[0], out_lam[1] = 1.0 - v, v
        return 2
    d5 = -(abx * cx + aby * cy + abz * cz)
    d6 = -(acx * cx + acy * cy + acz * cz)
    if d6 >= 0.0 and d5 <= d6:
        out_idx[0] = ic
        out_lam[0] = 1.0
        return 1
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        out_idx[0], out_idx[1] = ia, ic
        out_lam[0], out_lam[1] = 1.0 - w, w
        return 2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out_idx[0], out_idx[1] = ib, ic
        out_lam[0], out_lam[1] = 1.0 - w, w
        return 2
    s = va + vb + vc
    if s <= 0.0:  # degenerate (collinear) triangle: the best of its edges
        best = 1e300
        n = 0
        for (p, q) in ((ia, ib), (ia, ic), (ib, ic)):
            k, i, j, li, lj = _closest_segment(W, p, q)
            x = li * W[i, 0] + (lj * W[j, 0] if k == 2 else 0.0)
            y = li * W[i, 1] + (lj * W[j, 1] if k == 2 else 0.0)
            z = li * W[i, 2] + (lj * W[j, 2] if k == 2 else 0.0)
            dd = x * x + y * y + z * z
            if dd < best:
                best = dd
                n = k
                out_idx[0], out_idx[1] = i, j
                out_lam[0], out_lam[1] = li, lj
        return n
    v = vb / s
    w = vc / s
    out_idx[0], out_idx[1], out_idx[2] = ia, ib, ic
    out_lam[0], out_lam[1], out_lam[2] = 1.0 - v - w, v, w
    return 3


@_jit
def _closest_tetra(W, out_idx, out_lam, tmp_idx, tmp_lam):
    """Closest point of the tetrahedron W[0..3] to the origin; 4 when the origin is inside."""
    faces = ((0, 1, 2, 3), (0, 2, 3, 1), (0, 3, 1, 2), (1, 3, 2, 0))
    best = 1e300
    n_best = 4
    # scale of the tetrahedron, for the degeneracy test
    ex = W[1, 0] - W[0, 0]
    ey = W[1, 1] - W[0, 1]
    ez = W[1, 2] - W[0, 2]
    L = ex * ex + ey * ey + ez * ez
    for a, b, c, d in faces:
        abx, aby, abz = W[b, 0] - W[a, 0], W[b, 1] - W[a, 1], W[b, 2] - W[a, 2]
        acx, acy, acz = W[c, 0] - W[a, 0], W[c, 1] - W[a, 1], W[c, 2] - W[a, 2]
        nx = aby * acz - abz * acy
        ny = abz * acx - abx * acz
        nz = abx * acy - aby * acx
        so = -(nx * W[a, 0] + ny * W[a, 1] + nz * W[a, 2])
        sd = nx * (W[d, 0] - W[a, 0]) + ny * (W[d, 1] - W[a, 1]) + nz * (W[d, 2] - W[a, 2])
        degenerate = abs(sd) <= 1e-12 * (L ** 1.5 + 1e-300)
        if not degenerate and so * sd >= 0.0:
            continue  # the origin is on the inner side of this face
        k = _closest_triangle(W, a, b, c, tmp_idx, tmp_lam)
        x = y = z = 0.0
        for m in range(k):
            x += tmp_lam[m] * W[tmp_idx[m], 0]
            y += tmp_lam[m] * W[tmp_idx[m], 1]
            z += tmp_lam[m] * W[tmp_idx[m], 2]
        dd = x * x + y * y + z * z
        if dd < best:
            best = dd
            n_best = k
            for m in range(k):
                out_idx[m] = tmp_idx[m]
                out_lam[m] = tmp_lam[m]
    return n_best


@_jit
def _gjk(c, R, h, V, lo, hi, pa, pb):
    """Distance from the box to the polytope V[lo:hi]; closest points into pa (box), pb.

    Returns the distance, or -1.0 when they touch or overlap (closer than _TOUCH)."""
    Wa = np.empty((4, 3))
    Wb = np.empty((4, 3))
    W = np.empty((4, 3))
    lam = np.zeros(4)
    idx = np.zeros(4, dtype=np.int64)
    tmp_idx = np.zeros(4, dtype=np.int64)
    tmp_lam = np.zeros(4)
    t_idx = np.zeros(4, dtype=np.int64)
    t_lam = np.zeros(4)
    A2 = np.empty((4, 3))
    B2 = np.empty((4, 3))
    # start from the centres
    vx, vy, vz = c[0] - V[lo, 0], c[1] - V[lo, 1], c[2] - V[lo, 2]
    n = 0
    from_simplex = False  # the first v (centre to a vertex) is not the simplex's closest point
    for _ in range(_GJK_ITERS):
        vv = vx * vx + vy * vy + vz * vz
        if vv < _TOUCH * _TOUCH:
            return -1.0
        ax, ay, az = _box_support(c, R, h, -vx, -vy, -vz)
        k = _poly_support(V, lo, hi, vx, vy, vz)
        bx, by, bz = V[k, 0], V[k, 1], V[k, 2]
        wx, wy, wz = ax - bx, ay - by, az - bz
        vw = vx * wx + vy * wy + vz * wz
        if vv - vw <= _GJK_TOL * np.sqrt(vv):
            break  # |v| - (v.w)/|v| <= tol: v is the distance to within tol
        dup = False
        for m in range(n):
            if W[m, 0] == wx and W[m, 1] == wy and W[m, 2] == wz:
                dup = True
        if dup:
            break
        Wa[n, 0], Wa[n, 1], Wa[n, 2] = ax, ay, az
        Wb[n, 0], Wb[n, 1], Wb[n, 2] = bx, by, bz
        W[n, 0], W[n, 1], W[n, 2] = wx, wy, wz
        n += 1
        if n == 1:
            kept = 1
            t_idx[0] = 0
            t_lam[0] = 1.0
        elif n == 2:
            kept, i, j, li, lj = _closest_segment(W, 0, 1)
            t_idx[0], t_idx[1] = i, j
            t_lam[0], t_lam[1] = li, lj
        elif n == 3:
            kept = _closest_triangle(W, 0, 1, 2, t_idx, t_lam)
        else:
            kept = _closest_tetra(W, t_idx, t_lam, tmp_idx, tmp_lam)
            if kept == 4:
                return -1.0  # the origin is inside: they overlap
        # compact the simplex to the kept vertices
        nx = ny = nz = 0.0
        for m in range(kept):
            idx[m] = t_idx[m]
            lam[m] = t_lam[m]
        for m in range(kept):
            for e in range(3):
                A2[m, e] = Wa[idx[m], e]
                B2[m, e] = Wb[idx[m], e]
        for m in range(kept):
            for e in range(3):
                Wa[m, e] = A2[m, e]
                Wb[m, e] = B2[m, e]
                W[m, e] = A2[m, e] - B2[m, e]
            nx += lam[m] * W[m, 0]
            ny += lam[m] * W[m, 1]
            nz += lam[m] * W[m, 2]
        n = kept
        nvv = nx * nx + ny * ny + nz * nz
        if from_simplex and nvv >= vv:  # no progress: v is as close as rounding allows
            break
        from_simplex = True
        vx, vy, vz = nx, ny, nz
    # closest points from the barycentric weights
    if n == 0:
        ax, ay, az = _box_support(c, R, h, -vx, -vy, -vz)
        k = _poly_support(V, lo, hi, vx, vy, vz)
        pa[0], pa[1], pa[2] = ax, ay, az
        pb[0], pb[1], pb[2] = V[k, 0], V[k, 1], V[k, 2]
    else:
        for e in range(3):
            sa = 0.0
            sb = 0.0
            for m in range(n):
                sa += lam[m] * Wa[m, e]
                sb += lam[m] * Wb[m, e]
            pa[e] = sa
            pb[e] = sb
    dx, dy, dz = pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]
    d = np.sqrt(dx * dx + dy * dy + dz * dz)
    if d < _TOUCH:
        return -1.0
    return d


@_jit
def _sat(c, R, h, V, lo, hi, N, nlo, nhi, E, elo, ehi, normal):
    """Penetration depth of the box into the polytope and the axis into the polytope.

    Returns the depth (>= 0 when they overlap; negative is a separating gap)."""
    best = 1e300
    naxes = 3 + (nhi - nlo) + 3 * (ehi - elo)
    for a in range(naxes):
        if a < 3:
            x, y, z = R[0, a], R[1, a], R[2, a]
        elif a < 3 + (nhi - nlo):
            j = nlo + a - 3
            x, y, z = N[j, 0], N[j, 1], N[j, 2]
        else:
            r = a - 3 - (nhi - nlo)
            i = r % 3
            j = elo + r // 3
            ux, uy, uz = R[0, i], R[1, i], R[2, i]
            x = uy * E[j, 2] - uz * E[j, 1]
            y = uz * E[j, 0] - ux * E[j, 2]
            z = ux * E[j, 1] - uy * E[j, 0]
            L = np.sqrt(x * x + y * y + z * z)
            if L < 1e-9:
                continue
            x, y, z = x / L, y / L, z / L
        cb = c[0] * x + c[1] * y + c[2] * z
        rb = 0.0
        for i in range(3):
            rb += h[i] * abs(R[0, i] * x + R[1, i] * y + R[2, i] * z)
        pmin = 1e300
        pmax = -1e300
        for j in range(lo, hi):
            s = V[j, 0] * x + V[j, 1] * y + V[j, 2] * z
            if s < pmin:
                pmin = s
            if s > pmax:
                pmax = s
        o1 = (cb + rb) - pmin  # the polytope on the +axis side
        o2 = pmax - (cb - rb)  # the polytope on the -axis side
        if o1 <= o2:
            if o1 < best:
                best = o1
                normal[0], normal[1], normal[2] = x, y, z
        else:
            if o2 < best:
                best = o2
                normal[0], normal[1], normal[2] = -x, -y, -z
        if best < 0.0:
            return best
    return best


@_jit
def _sphere_bound(c, R, h, sc, sr):
    """A lower bound on the signed distance from the box to anything inside the sphere (sc,
    sr): the centre's distance to the box less the radius; with the centre inside the box,
    minus the radius and the centre's depth (moved that far out through its nearest face, the
    sphere clears the box: no penetration is deeper)."""
    s = 0.0
    inner = 1e300
    for i in range(3):
        p = R[0, i] * (sc[0] - c[0]) + R[1, i] * (sc[1] - c[1]) + R[2, i] * (sc[2] - c[2])
        e = abs(p) - h[i]
        if e > 0.0:
            s += e * e
        elif -e < inner:
            inner = -e
    if s > 0.0:
        return np.sqrt(s) - sr
    return -inner - sr


@_jit
def _pair(c, R, h, t, V, vo, N, no, E, eo, pa, pb, normal, witness, c_out):
    """Signed distance of the box to target t; closest points (pb on the target) and the
    unit normal pointing from the box into the target. In penetration the points are
    computed only with ``witness`` (the distance needs none); ``c_out`` is scratch."""
    d = _gjk(c, R, h, V, vo[t], vo[t + 1], pa, pb)
    if d >= 0.0:
        for e in range(3):
            normal[e] = (pb[e] - pa[e]) / d
        return d
    depth = _sat(c, R, h, V, vo[t], vo[t + 1], N, no[t], no[t + 1], E, eo[t], eo[t + 1], normal)
    if depth < 0.0:  # touching within _TOUCH but separated along an axis
        depth = 0.0
    if witness:
        # where they touch, on the target: GJK's closest point once the box is moved back out
        # along the normal, just clear of the target. The box's deepest corner is no witness
        # when a face is deepest (a box face on a piece's vertex: the corner may lie beside
        # the piece altogether).
        back = depth + _TOUCH * 10.0
        for e in range(3):
            c_out[e] = c[e] - back * normal[e]
        if _gjk(c_out, R, h, V, vo[t], vo[t + 1], pa, pb) <= 0.0:
            # not clear (rounding): the box's deepest corner, moved back onto the target's surface
            ax, ay, az = _box_support(c, R, h, normal[0], normal[1], normal[2])
            pb[0], pb[1], pb[2] = ax - depth * normal[0], ay - depth * normal[1], az - depth * normal[2]
    return -depth


@_jit
def link_distances(bT, bh, bl, nl, V, vo, N, no, E, eo, sc, sr, mask, distmax):
    """Signed distance of each link (the min over its boxes) to the masked targets.

    A link farther than ``distmax`` from every target gets a lower bound >= distmax."""
    out = np.full(nl, 1e300)
    nt = sr.shape[0]
    bounds = np.empty(nt)
    order = np.empty(nt, dtype=np.int64)
    pa = np.empty(3)
    pb = np.empty(3)
    nrm = np.empty(3)
    c_out = np.empty(3)
    c = np.empty(3)
    R = np.empty((3, 3))
    for k in range(bT.shape[0]):
        for i in range(3):
            c[i] = bT[k, i, 3]
            for j in range(3):
                R[i, j] = bT[k, i, j]
        h = bh[k]
        m = 0
        for t in range(nt):
            if mask[t]:
                bounds[m] = _sphere_bound(c, R, h, sc[t], sr[t])
                order[m] = t
                m += 1
        # insertion sort by bound (a few dozen targets at most)
        for i in range(1, m):
            bv = bounds[i]
            ov = order[i]
            j = i - 1
            while j >= 0 and bounds[j] > bv:
                bounds[j + 1] = bounds[j]
                order[j + 1] = order[j]
                j -= 1
            bounds[j + 1] = bv
            order[j + 1] = ov
        best = 1e300
        for i in range(m):
            if bounds[i] >= best:
                break
            if bounds[i] >= distmax:
                if bounds[i] < best:
                    best = bounds[i]
                break
            d = _pair(c, R, h, order[i], V, vo, N, no, E, eo, pa, pb, nrm, False, c_out)
            if d < best:
                best = d
        L = bl[k]
        if best < out[L]:
            out[L] = best
    return out


@_jit
def pair_contacts(bT, bh, V, vo, N, no, E, eo, sc, sr, mask, margin):
    """Every (box, target) pair closer than ``margin``: rows of
    (box, target, distance, point on the target xyz, normal into the target xyz)."""
    nt = sr.shape[0]
    rows = np.empty((bT.shape[0] * nt, 9))
    n = 0
    pa = np.empty(3)
    pb = np.empty(3)
    nrm = np.empty(3)
    c_out = np.empty(3)
    c = np.empty(3)
    R = np.empty((3, 3))
    for k in range(bT.shape[0]):
        for i in range(3):
            c[i] = bT[k, i, 3]
            for j in range(3):
                R[i, j] = bT[k, i, j]
        h = bh[k]
        for t in range(nt):
            if not mask[t] or _sphere_bound(c, R, h, sc[t], sr[t]) >= margin:
                continue
            d = _pair(c, R, h, t, V, vo, N, no, E, eo, pa, pb, nrm, True, c_out)
            if d < margin:
                rows[n, 0] = k
                rows[n, 1] = t
                rows[n, 2] = d
                rows[n, 3], rows[n, 4], rows[n, 5] = pb[0], pb[1], pb[2]
                rows[n, 6], rows[n, 7], rows[n, 8] = nrm[0], nrm[1], nrm[2]
                n += 1
    return rows[:n]


# ----------------------------------------------------------------------------------------
# Packing convex pieces


def polytope_features(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hull vertices, unique outward face normals and unique edge directions of a convex set."""
    from scipy.spatial import ConvexHull  # noqa: PLC0415

    pts = np.asarray(vertices, dtype=np.float64)
    hull = ConvexHull(pts)
    verts = pts[hull.vertices]
    normals = hull.equations[:, :3] / np.linalg.norm(hull.equations[:, :3], axis=1, keepdims=True)
    normals = _unique_rows(normals)
    # edges of the facets: a triangle edge shared by two facets of different planes
    edges = []
    eq = hull.equations
    for f, simplex in enumerate(hull.simplices):
        for a in range(3):
            i, j = simplex[a], simplex[(a + 1) % 3]
            opposite = hull.neighbors[f][(a + 2) % 3]
            if np.dot(eq[f, :3], eq[opposite, :3]) > 1.0 - 1e-9:
                continue  # a diagonal inside one flat face
            e = pts[j] - pts[i]
            L = np.linalg.norm(e)
            if L > 0:
                edges.append(e / L)
    edges = np.array(edges, dtype=np.float64).reshape(-1, 3)
    if len(edges):
        # one direction per line: make the largest component positive
        flip = np.take_along_axis(edges, np.argmax(np.abs(edges), axis=1)[:, None], axis=1) < 0
        edges = np.where(flip, -edges, edges)
        edges = _unique_rows(edges)
    return verts, normals, edges


def _unique_rows(a: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    if len(a) == 0:
        return a
    key = np.round(a / tol).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return a[np.sort(first)]


class Targets:
    """Convex polytopes packed for the kernels, in the world frame."""

    def __init__(self) -> None:
        self.local: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per target, own frame
        self.poses: list[np.ndarray] = []
        self.kind: list[int] = []  # 0 object, 1 obstacle
        self.owner: list[int] = []  # index of the object piece or obstacle
        self._packed = None

    def add(self, vertices_local: np.ndarray, X_WT: np.ndarray, kind: int, owner: int) -> None:
        self.local.append(polytope_features(vertices_local))
        self.poses.append(np.asarray(X_WT, dtype=np.float64).copy())
        self.kind.append(kind)
        self.owner.append(owner)
        self._packed = None

    def remove_kind(self, kind: int) -> None:
        keep = [i for i, k in enumerate(self.kind) if k != kind]
        self.local = [self.local[i] for i in keep]
        self.poses = [self.poses[i] for i in keep]
        self.kind = [self.kind[i] for i in keep]
        self.owner = [self.owner[i] for i in keep]
        self._packed = None

    def set_pose(self, kind: int, X_WT: np.ndarray) -> None:
        for i, k in enumerate(self.kind):
            if k == kind:
                self.poses[i] = np.asarray(X_WT, dtype=np.float64).copy()
        self._packed = None

    def packed(self):
        """(V, vo, N, no, E, eo, centres, radii, kind) in the world frame."""
        if self._packed is None:
            Vs, Ns, Es, sc, sr = [], [], [], [], []
            for (v, n, e), X in zip(self.local, self.poses):
                R, p = X[:3, :3], X[:3, 3]
                vw = v @ R.T + p
                Vs.append(vw)
                Ns.append(n @ R.T)
                Es.append(e @ R.T)
                centre = 0.5 * (vw.min(axis=0) + vw.max(axis=0))
                sc.append(centre)
                sr.append(float(np.linalg.norm(vw - centre, axis=1).max()) + 1e-12)

            def cat(parts):
                offs = np.zeros(len(parts) + 1, dtype=np.int64)
                offs[1:] = np.cumsum([len(x) for x in parts])
                arr = np.vstack(parts) if parts else np.zeros((0, 3))
                return np.ascontiguousarray(arr, dtype=np.float64).reshape(-1, 3), offs

            V, vo = cat(Vs)
            N, no = cat(Ns)
            E, eo = cat(Es)
            self._packed = (V, vo, N, no, E, eo, np.array(sc, dtype=np.float64).reshape(-1, 3),
                            np.array(sr, dtype=np.float64), np.array(self.kind, dtype=np.int64))
        return self._packed

    def __len__(self) -> int:
        return len(self.kind)
