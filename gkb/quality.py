"""Grasp quality: the Ferrari-Canny L1 epsilon and the grasp wrench space volume.

The metric
----------
Each contact ``i`` at point ``p_i`` pushes along the unit normal ``n_i`` (pointing INTO the
object) with friction coefficient ``mu_i``.  Its Coulomb friction cone is approximated by
``edges`` forces of unit normal component

    f_ik = n_i + mu_i (cos t_k t1_i + sin t_k t2_i),    t_k = 2 pi k / edges,

and each force gives the 6-D wrench ``w_ik = (f_ik, (p_i - center) x f_ik / max_radius)``.
Dividing the torque by ``max_radius`` (the largest distance from the centre of mass to the
surface) makes torques commensurate with forces and the metric independent of the object's
size.  The L1 grasp wrench space (GWS) is the convex hull ``K`` of all contact wrenches; it is
the set of wrenches the grasp can resist when the sum of the normal contact forces is at most
one.  As in GraspIt!:

* the grasp is force closure when the origin lies strictly inside ``K``;
* epsilon (``ferrari_canny``) is the radius of the largest ball about the origin inside
  ``K``: the smallest distance from the origin to a facet of ``K``; it is 0.0 for a grasp
  that is not force closure (no contacts, one contact, two contacts, all contacts on one
  face, a flat hull, the origin on the boundary, ...);
* the GWS volume (``gws_volume``) is the 6-D volume of ``K`` (0.0 when ``K`` is flat).

Conventions
-----------
Points, normals and the centre are in one frame (usually the object's).  Normals are
normalised here.  The tangent ``t1_i`` is the direction of the component of the lever arm
``p_i - center`` orthogonal to ``n_i``, so the polyhedral cone, and with it every result,
is invariant under a rigid motion of points, normals and centre together, and under a
common scaling of points, centre and ``max_radius``.  Where the lever arm is (within
1e-6 ``max_radius``) along the normal, ``t1_i`` is taken from the world axis least aligned
with ``n_i``.  ``t2_i = n_i x t1_i``.

The method
----------
Epsilon is computed without building the hull, by an expanding polytope (EPA-style):

1. A 6-simplex of wrenches is chosen greedily (each vertex the wrench farthest from the
   affine hull of those before); if none is full-dimensional, ``K`` is flat and the grasp
   is not force closure.  Its centroid ``c0`` is interior to every later polytope and
   orients all facets.
2. Repeatedly take the facet of the current polytope ``P`` (a subset of ``K``) with the
   smallest signed offset ``b`` (outward unit normal ``a``, plane ``a.x = b``) and the wrench
   ``w`` farthest along ``a``.  If ``a.w - b`` exceeds the tolerance, ``w`` is added: the
   facets it sees are removed and each horizon ridge (a ridge of exactly one seen facet) is
   joined to ``w``.  Otherwise the facet is a facet of ``K``; if its offset is positive, it
   is the one nearest the origin and ``b`` is epsilon (every facet of ``P`` is at least as
   close as the nearest of ``K``, and this one is a facet of ``K``); if it is not positive,
   that facet's plane bounds a wrench-free half-space containing the origin: no force
   closure.  While the origin lies outside ``P`` the same step grows ``P`` toward it, so no
   separate containment search is needed.

Each step costs ``O(m)`` for the support search over the ``m = n * edges`` wrenches plus
``O(f)`` for the visibility test over the ``f`` facets built so far; the number of steps is
at most the number of hull vertices used, in practice a few tens.  Offsets and normals come
from one 6x6 solve per new facet, ``(P_facet - c0) x = 1``, which is well conditioned
because ``c0`` is deep inside.  The tolerance is ``1e-12`` times the largest wrench norm;
the result agrees with a full Qhull computation to about ``1e-13`` relative.  Any
numerical inconsistency (a degenerate new facet, a non-manifold horizon, too many steps)
makes the call fall back to the full hull by ``scipy.spatial.ConvexHull``; so do more than
6000 wrenches.  Results are deterministic.

Numba, when installed, compiles the same expansion (``cache=True``; the cache goes to
``NUMBA_CACHE_DIR`` or, when the package directory is not writable, to a ``gkb`` folder in
the user cache directory).  The first call in a fresh environment compiles it, which takes
a few seconds (later processes load the cache in well under a second); every call after
that is about ten times faster than the numpy path.  The two paths take the same steps
and finish on the same facet, whose plane is computed by one shared routine, so they
return the same value.  ``GKB_QUALITY_NUMBA=0`` disables numba.
"""

from __future__ import annotations

import numbers
import os

import numpy as np

__all__ = ["contact_wrenches", "ferrari_canny", "force_closure", "gws_volume"]

_DIM = 6
# relative tolerances (times the largest wrench norm)
_TOL = 1e-12  # a wrench farther than this beyond a facet is added
_FLAT = 1e-10  # a simplex thinner than this is flat
_AXIS_TOL = 1e-6  # lever arm tangential part (times max_radius) below which t1 uses an axis
_MAX_KEYED = 6208  # 6208**5 < 2**63: ridges are keyed as one int64 up to this many wrenches

# status codes of the expansion
_NOT_FC = 0  # origin outside or on the boundary of K
_DONE = 1  # converged: nearest facet found
_FC = 2  # origin strictly inside P (force closure established early)
_FAIL = -1  # numerical trouble: use the full hull


# ----------------------------------------------------------------------------- inputs


def _array(value, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers: {exc}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got NaN or inf)")
    return arr


def _inputs(points, normals, mu, center, max_radius, edges):
    """Validate and convert the common arguments; returns (P, N, MU, C, R, E)."""
    P = _array(points, "points")
    if P.size == 0:
        P = P.reshape(0, 3)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {P.shape}")
    n = len(P)
    N = _array(normals, "normals")
    if N.size == 0:
        N = N.reshape(0, 3)
    if N.shape != (n, 3):
        raise ValueError(f"normals must have shape {(n, 3)} like points, got {N.shape}")
    lengths = np.sqrt(np.einsum("ij,ij->i", N, N))
    if np.any(lengths < 1e-12):
        raise ValueError("normals must be non-zero vectors")
    N = N / lengths[:, None]
    MU = _array(mu, "mu")
    if MU.ndim == 0:
        MU = np.full(n, float(MU))
    elif MU.shape != (n,):
        raise ValueError(f"mu must be a scalar or have shape {(n,)}, got {MU.shape}")
    if np.any(MU < 0):
        raise ValueError("mu must be >= 0")
    C = _array(center, "center")
    if C.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {C.shape}")
    R = _array(max_radius, "max_radius")
    if R.ndim != 0 or not R > 0:
        raise ValueError(f"max_radius must be a positive scalar, got {max_radius!r}")
    if isinstance(edges, bool) or not isinstance(edges, numbers.Integral) or edges < 3:
        raise ValueError(f"edges must be an integer >= 3, got {edges!r}")
    return P, N, MU, C, float(R), int(edges)


def _wrenches(P, N, MU, C, R, E) -> np.ndarray:
    n = len(P)
    if n == 0:
        return np.zeros((0, _DIM))
    lever = P - C
    tang = lever - np.einsum("ij,ij->i", lever, N)[:, None] * N
    tlen = np.sqrt(np.einsum("ij,ij->i", tang, tang))
    axis = np.argmin(np.abs(N), axis=1)
    fallback = np.eye(3)[axis] - N[np.arange(n), axis][:, None] * N
    fallback /= np.sqrt(np.einsum("ij,ij->i", fallback, fallback))[:, None]
    use_lever = tlen > _AXIS_TOL * R
    t1 = np.where(use_lever[:, None], tang / np.where(use_lever, tlen, 1.0)[:, None], fallback)
    t2 = np.cross(N, t1)
    theta = 2.0 * np.pi * np.arange(E) / E
    cos, sin = np.cos(theta), np.sin(theta)
    forces = N[:, None, :] + MU[:, None, None] * (
        cos[None, :, None] * t1[:, None, :] + sin[None, :, None] * t2[:, None, :]
    )
    torques = np.cross(lever[:, None, :], forces) / R
    return np.ascontiguousarray(np.concatenate([forces, torques], axis=2).reshape(n * E, _DIM))


def contact_wrenches(points, normals, mu, center, max_radius, edges=8) -> np.ndarray:
    """Wrenches of the friction-cone edges of every contact, shape ``(n * edges, 6)``.

    Row ``i * edges + k`` is ``(f, (p_i - center) x f / max_radius)`` for the cone edge
    ``f = n_i + mu_i (cos t_k t1_i + sin t_k t2_i)``, ``t_k = 2 pi k / edges`` (see the module
    docstring for the tangents).  Raises ValueError on bad shapes or non-finite input.
    """
    return _wrenches(*_inputs(points, normals, mu, center, max_radius, edges))


# ----------------------------------------------------------------------------- geometry


def _initial_simplex(W: np.ndarray, flat: float):
    """Greedy 6-simplex: indices (7,) or None when the wrenches span less than 6 dimensions."""
    if len(W) < _DIM + 1:
        return None
    D = W - W.mean(axis=0)
    first = int(np.argmax(np.einsum("ij,ij->i", D, D)))
    chosen = [first]
    D = W - W[first]
    for _ in range(_DIM):
        d2 = np.einsum("ij,ij->i", D, D)
        j = int(np.argmax(d2))
        if not d2[j] > flat * flat:
            return None
        q = D[j] / np.sqrt(d2[j])
        D = D - np.outer(D @ q, q)
        chosen.append(j)
    return np.array(chosen, dtype=np.int64)


def _planes(W: np.ndarray, facets: np.ndarray, c0: np.ndarray):
    """Outward unit normals (h,6), offsets (h,) and distances from c0 (h,) of facets (h,6).

    Solves ``(W[facet] - c0) x = 1``: then ``a = x / |x|`` and the plane lies ``1 / |x|``
    beyond ``c0``.  Raises ``np.linalg.LinAlgError`` for an exactly degenerate facet.
    """
    M = W[facets] - c0
    x = np.linalg.solve(M, np.ones(facets.shape + (1,)))[..., 0]
    norm = np.sqrt(np.einsum("ij,ij->i", x, x))
    a = x / norm[:, None]
    dist = 1.0 / norm
    return a, a @ c0 + dist, dist


def _final_offset(W, facet, c0) -> float:
    """Offset of one facet's plane (the shared last step of both expansion paths)."""
    a, b, _ = _planes(W, np.sort(facet)[None, :], c0)
    return float(b[0])


_DROP = np.array([[j for j in range(_DIM) if j != i] for i in range(_DIM)], dtype=np.int64)
_DROP7 = np.array([[j for j in range(_DIM + 1) if j != i] for i in range(_DIM + 1)], dtype=np.int64)


def _expand_numpy(W, simplex, tol, closure_only):
    """The expanding-polytope search in numpy: (status, facet vertex indices or None)."""
    m = len(W)
    c0 = W[simplex].mean(axis=0)
    facets = np.sort(simplex)[_DROP7]
    try:
        a, b, dist = _planes(W, facets, c0)
    except np.linalg.LinAlgError:
        return _FAIL, None
    min_dist = 0.5 * dist.min()  # every facet of a polytope containing the simplex is farther
    cap = 256
    F = np.empty((cap, _DIM), dtype=np.int64)
    A = np.empty((cap, _DIM))
    B = np.full(cap, np.inf)
    nf = 7
    F[:nf], A[:nf], B[:nf] = facets, a, b
    powers = m ** np.arange(_DIM - 1, dtype=np.int64)
    for _ in range(2 * m + 10):
        i = int(np.argmin(B[:nf]))
        bi = B[i]
        if closure_only and bi > tol:
            return _FC, None
        s = W @ A[i]
        j = int(np.argmax(s))
        if not s[j] - bi > tol:
            return (_DONE if bi > tol else _NOT_FC), F[i].copy()
        vis = A[:nf] @ W[j] - B[:nf] > tol
        V = F[:nf][vis]
        if np.any(V == j):
            return _FAIL, None
        ridges = V[:, _DROP].reshape(-1, _DIM - 1)
        keys = ridges @ powers
        order = np.argsort(keys, kind="stable")
        ks = keys[order]
        differ = np.empty(len(ks) + 1, dtype=bool)
        differ[0] = differ[-1] = True
        np.not_equal(ks[1:], ks[:-1], out=differ[1:-1])
        once = differ[:-1] & differ[1:]
        if len(ks) >= 3 and np.any(ks[2:] == ks[:-2]):  # a ridge of three seen facets
            return _FAIL, None
        new = np.empty((int(once.sum()), _DIM), dtype=np.int64)
        new[:, :-1] = ridges[order[once]]
        new[:, -1] = j
        new.sort(axis=1)
        try:
            a, b, dist = _planes(W, new, c0)
        except np.linalg.LinAlgError:
            return _FAIL, None
        if not dist.min() > min_dist:
            return _FAIL, None
        B[:nf][vis] = np.inf
        h = len(new)
        if nf + h > cap:
            while nf + h > cap:
                cap *= 2
            F = np.concatenate([F, np.empty((cap - len(F), _DIM), dtype=np.int64)])
            A = np.concatenate([A, np.empty((cap - len(A), _DIM))])
            B = np.concatenate([B, np.full(cap - len(B), np.inf)])
        F[nf : nf + h], A[nf : nf + h], B[nf : nf + h] = new, a, b
        nf += h
    return _FAIL, None


def _hull_epsilon(W, tol) -> float:
    """Epsilon from the full hull (scipy / Qhull); the fallback and the reference."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(W)
    except (QhullError, ValueError):
        return 0.0
    eps = float(np.min(-hull.equations[:, -1]))
    return eps if eps > tol else 0.0


# ----------------------------------------------------------------------------- numba
#
# The same expansion, written as loops for numba.  Every choice is made in the same order
# as in ``_expand_numpy``: first minimum offset, first farthest wrench, facets stored in
# creation order, new facets in ascending ridge-key order, the same failure checks.


def _plane_loops(W, facet, c0, a_out, M, r, x):
    """Plane of one facet by Gaussian elimination; writes a_out, returns (offset, dist).

    M (6, 6), r (6,) and x (6,) are scratch arrays.
    """
    for row in range(_DIM):
        r[row] = 1.0
        for col in range(_DIM):
            M[row, col] = W[facet[row], col] - c0[col]
    for k in range(_DIM):
        p = k
        best = abs(M[k, k])
        for row in range(k + 1, _DIM):
            v = abs(M[row, k])
            if v > best:
                best = v
                p = row
        if best == 0.0:
            return 0.0, -1.0
        if p != k:
            for col in range(_DIM):
                t = M[k, col]
                M[k, col] = M[p, col]
                M[p, col] = t
            t = r[k]
            r[k] = r[p]
            r[p] = t
        for row in range(k + 1, _DIM):
            f = M[row, k] / M[k, k]
            for col in range(k + 1, _DIM):
                M[row, col] -= f * M[k, col]
            r[row] -= f * r[k]
    for k in range(_DIM - 1, -1, -1):
        s = r[k]
        for col in range(k + 1, _DIM):
            s -= M[k, col] * x[col]
        x[k] = s / M[k, k]
    norm = 0.0
    for k in range(_DIM):
        norm += x[k] * x[k]
    norm = np.sqrt(norm)
    off = 0.0
    for k in range(_DIM):
        a_out[k] = x[k] / norm
        off += a_out[k] * c0[k]
    dist = 1.0 / norm
    return off + dist, dist


def _expand_loops(W, simplex, tol, closure_only):
    m = W.shape[0]
    fail = np.full(_DIM, -1, dtype=np.int64)
    c0 = np.zeros(_DIM)
    for v in simplex:
        for k in range(_DIM):
            c0[k] += W[v, k]
    for k in range(_DIM):
        c0[k] /= _DIM + 1
    cap = 256
    F = np.empty((cap, _DIM), dtype=np.int64)
    A = np.empty((cap, _DIM))
    B = np.full(cap, np.inf)
    simp = np.sort(simplex)
    scratch_M = np.empty((_DIM, _DIM))
    scratch_r = np.empty(_DIM)
    scratch_x = np.empty(_DIM)
    min_dist = np.inf
    for i in range(_DIM + 1):
        c = 0
        for k in range(_DIM + 1):
            if k != i:
                F[i, c] = simp[k]
                c += 1
        b, dist = _plane_loops(W, F[i], c0, A[i], scratch_M, scratch_r, scratch_x)
        if dist < 0.0:
            return _FAIL, fail
        B[i] = b
        min_dist = min(min_dist, dist)
    min_dist *= 0.5
    nf = _DIM + 1
    powers = np.empty(_DIM - 1, dtype=np.int64)
    powers[0] = 1
    for k in range(1, _DIM - 1):
        powers[k] = powers[k - 1] * m
    w = np.empty(_DIM)
    vis = np.empty(cap, dtype=np.int64)
    for _ in range(2 * m + 10):
        i = 0
        bi = B[0]
        for k in range(1, nf):
            if B[k] < bi:
                bi = B[k]
                i = k
        if closure_only and bi > tol:
            return _FC, fail
        j = 0
        sj = -np.inf
        for p in range(m):
            s = 0.0
            for k in range(_DIM):
                s += W[p, k] * A[i, k]
            if s > sj:
                sj = s
                j = p
        if not sj - bi > tol:
            return (_DONE if bi > tol else _NOT_FC), F[i].copy()
        for k in range(_DIM):
            w[k] = W[j, k]
        if vis.shape[0] < nf:
            vis = np.empty(cap, dtype=np.int64)
        nv = 0
        for f in range(nf):
            if B[f] == np.inf:
                continue
            s = 0.0
            for k in range(_DIM):
                s += A[f, k] * w[k]
            if s - B[f] > tol:
                vis[nv] = f
                nv += 1
        ridges = np.empty((nv * _DIM, _DIM - 1), dtype=np.int64)
        keys = np.empty(nv * _DIM, dtype=np.int64)
        r = 0
        for t in range(nv):
            f = vis[t]
            for d in range(_DIM):
                if F[f, d] == j:
                    return _FAIL, fail
            for d in range(_DIM):
                c = 0
                key = 0
                for k in range(_DIM):
                    if k != d:
                        ridges[r, c] = F[f, k]
                        key += F[f, k] * powers[c]
                        c += 1
                keys[r] = key
                r += 1
        order = np.argsort(keys, kind="mergesort")
        nr = nv * _DIM
        once = np.empty(nr, dtype=np.bool_)
        h = 0
        for t in range(nr):
            same_prev = t > 0 and keys[order[t]] == keys[order[t - 1]]
            same_next = t < nr - 1 and keys[order[t]] == keys[order[t + 1]]
            if t > 1 and keys[order[t]] == keys[order[t - 2]]:
                return _FAIL, fail
            once[t] = not (same_prev or same_next)
            if once[t]:
                h += 1
        if nf + h > cap:
            while nf + h > cap:
                cap *= 2
            F2 = np.empty((cap, _DIM), dtype=np.int64)
            A2 = np.empty((cap, _DIM))
            B2 = np.full(cap, np.inf)
            F2[:nf] = F[:nf]
            A2[:nf] = A[:nf]
            B2[:nf] = B[:nf]
            F, A, B = F2, A2, B2
        g = nf
        for t in range(nr):
            if not once[t]:
                continue
            row = ridges[order[t]]
            # insert j into the sorted ridge
            c = 0
            placed = False
            for k in range(_DIM - 1):
                if not placed and j < row[k]:
                    F[g, c] = j
                    c += 1
                    placed = True
                F[g, c] = row[k]
                c += 1
            if not placed:
                F[g, c] = j
            b, dist = _plane_loops(W, F[g], c0, A[g], scratch_M, scratch_r, scratch_x)
            if not dist > min_dist:
                return _FAIL, fail
            B[g] = b
            g += 1
        for t in range(nv):
            B[vis[t]] = np.inf
        nf += h
    return _FAIL, fail


_ACCEL = {"tried": False, "expand": None}


def _numba_expand():
    """The numba-compiled expansion, or None (numba absent or disabled by GKB_QUALITY_NUMBA=0)."""
    if not _ACCEL["tried"]:
        _ACCEL["tried"] = True
        if os.environ.get("GKB_QUALITY_NUMBA", "1") != "0":
            try:
                import numba
            except ImportError:
                numba = None
            if numba is not None:
                from numba.extending import register_jitable

                register_jitable(_plane_loops)  # callable from the compiled expansion
                try:  # numba caches beside this file, else in the user cache directory
                    _ACCEL["expand"] = numba.njit(cache=True, nogil=True)(_expand_loops)
                except RuntimeError:  # no writable cache directory: compile in every process
                    _ACCEL["expand"] = numba.njit(nogil=True)(_expand_loops)
    return _ACCEL["expand"]


# ----------------------------------------------------------------------------- metrics


def _epsilon(W, closure_only=False):
    """(epsilon, force closure) of the wrench set W (m, 6)."""
    m = len(W)
    if m < _DIM + 1:
        return 0.0, False
    scale = float(np.sqrt(np.einsum("ij,ij->i", W, W).max()))
    tol = _TOL * scale
    simplex = _initial_simplex(W, _FLAT * scale)
    if simplex is None:
        return 0.0, False
    if m <= _MAX_KEYED:
        expand = _numba_expand() or _expand_numpy
        status, facet = expand(W, simplex, tol, closure_only)
    else:
        status, facet = _FAIL, None
    if status == _FC:
        return float("nan"), True
    if status == _NOT_FC:
        return 0.0, False
    if status == _DONE:
        eps = _final_offset(W, facet, W[simplex].mean(axis=0))
        return (eps, True) if eps > tol else (0.0, False)
    eps = _hull_epsilon(W, tol)
    return eps, eps > 0.0


def ferrari_canny(points, normals, mu, center, max_radius, edges=8) -> float:
    """Ferrari-Canny L1 grasp quality (epsilon) as GraspIt! defines it.

    The distance from the origin to the nearest facet of the convex hull of the contact
    wrenches (``contact_wrenches``), or 0.0 when the origin is not strictly inside it (the
    grasp is not force closure).  ``points`` (n, 3) contact points; ``normals`` (n, 3)
    normals pointing into the object; ``mu`` scalar or (n,) friction coefficients;
    ``center`` (3,) the centre of mass; ``max_radius`` the largest distance from it to the
    surface.  Never raises for a valid grasp, however degenerate; raises ValueError on bad
    shapes or non-finite input.
    """
    W = contact_wrenches(points, normals, mu, center, max_radius, edges)
    return _epsilon(W)[0]


def force_closure(points, normals, mu, center, max_radius, edges=8) -> bool:
    """Whether the origin lies strictly inside the L1 grasp wrench space (epsilon > 0).

    Same arguments as ``ferrari_canny``; stops as soon as the answer is known.
    """
    W = contact_wrenches(points, normals, mu, center, max_radius, edges)
    return bool(_epsilon(W, closure_only=True)[1])


def gws_volume(points, normals, mu, center, max_radius, edges=8) -> float:
    """6-D volume of the L1 grasp wrench space (Qhull), 0.0 when it is flat or empty.

    Same arguments as ``ferrari_canny``.
    """
    from scipy.spatial import ConvexHull, QhullError

    W = contact_wrenches(points, normals, mu, center, max_radius, edges)
    if len(W) < _DIM + 1:
        return 0.0
    try:
        return float(ConvexHull(W).volume)
    except (QhullError, ValueError):
        return 0.0
