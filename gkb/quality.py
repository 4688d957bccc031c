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
Epsilon is found without building the hull, by an expanding polytope (EPA-style) search
over the ``m = n * edges`` wrenches (a frictionless contact contributes one):

1. A 6-simplex of wrenches is chosen greedily (first the wrench farthest from their mean,
   then each time the one farthest from the affine hull of those chosen).  If none is
   full-dimensional (thinner than 1e-10 times the largest wrench norm), ``K`` is flat and
   the grasp is not force closure.  The simplex's centroid ``c0`` lies inside every later
   polytope and orients all facets.
2. Repeatedly take the facet of the current polytope ``P`` (a subset of ``K``) with the
   smallest offset ``b`` from the origin (outward unit normal ``a``, plane ``a.x = b``) and
   the wrench ``w`` farthest along ``a``.  If ``a.w - b`` exceeds the tolerance, ``w`` is
   added: the facets it sees are removed and every horizon ridge (a ridge of exactly one
   removed facet) is joined to ``w``.  Otherwise the facet is a facet of ``K``.  If its
   offset is positive, the origin is inside ``P`` and that offset is epsilon: no facet of
   ``K`` is nearer than the nearest of ``P``, and this one is a facet of ``K``.  If it is not
   positive, its plane bounds a wrench-free half-space that holds the origin: no force
   closure.

Step 2 needs no separate search for a simplex of wrenches that contains the origin:
while the origin is outside ``P``, the chosen facet (most negative offset) is one it lies
beyond, and the same step grows ``P`` toward the origin until ``P`` holds it or a facet of
``K`` separates it from ``K``.  ``force_closure`` stops as soon as every facet of ``P`` has
a positive offset.

Each step costs ``O(m)`` for the farthest wrench, ``O(f)`` for the visibility test over
the ``f`` live facets, ``O(r log r)`` to match the ``r = 6 * seen`` ridges, and one 6x6
solve per new facet (a solve of ``(W_facet - c0) x = 1`` in numpy, a Gram-Schmidt on the
facet's edges with numba).  The number of steps is the number of hull vertices the search
needs: a few tens for 4 to 30 contacts, the most when every normal passes through the
centre, as on a sphere, whose wrench spaces are round.  The tolerance is 1e-12 times the
largest wrench norm, so the result is within that of the exact epsilon; against Qhull it
agrees to about 1e-13 relative (the worst seen on random grasps: 3e-13).  The final value
is recomputed from all the wrenches on the facet found (six well-spread ones, plane by
SVD), so it does not depend on which six of them the search stopped on.  A numerical
inconsistency (a degenerate new facet, a ridge of three removed facets, too many steps)
or more than 6208 wrenches make the call fall back to the full hull
(``scipy.spatial.ConvexHull``).  Results are deterministic.

Numba
-----
When numba is installed the search runs compiled: a whole call is about 3 to 4 times
faster than with numpy for 4 to 30 contacts (the search alone 4 to 8 times; see
``benchmarks/README.md``).  Without numba, or with the environment variable
``GKB_QUALITY_NUMBA=0``, it runs in numpy.  Compilation happens at the first call in a
process, not at import: about 4 s of one core the first time (longer on a busy machine),
after which ``cache=True`` keeps the machine code in ``__pycache__`` beside this file (or,
when that is not writable, in numba's user cache directory, or ``NUMBA_CACHE_DIR``) and
later processes load it in about 0.3 to 0.5 s; where no cache directory is writable it
compiles in every process.  Both paths make the same choices in the same order (first
smallest offset, first farthest wrench, facets kept in creation order, new facets in
ascending ridge order) with the same tolerances and share the final step, so they return
the same value.  Only the last bits of intermediate planes differ, which can change the
choice between exactly tied facets (a symmetric grasp with several nearest facets), and
then the two results may differ in the last bit.
"""

from __future__ import annotations

import functools
import math
import numbers
import os
import warnings

import numpy as np

__all__ = ["contact_wrenches", "ferrari_canny", "force_closure", "gws_volume", "wrench_space_gap"]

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
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers: {exc}") from None
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite (got NaN or inf)")
    return arr


def _scalar(value, name: str) -> float | None:
    """A finite real scalar as float, None when value is not a scalar."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite (got NaN or inf)")
    return value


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
    if (lengths < 1e-12).any():
        raise ValueError("normals must be non-zero vectors")
    N = N / lengths[:, None]
    m = _scalar(mu, "mu")
    if m is not None:
        if m < 0:
            raise ValueError("mu must be >= 0")
        MU = np.full(n, m)
    else:
        MU = _array(mu, "mu")
        if MU.shape != (n,) and MU.ndim != 0:
            raise ValueError(f"mu must be a scalar or have shape {(n,)}, got {MU.shape}")
        if (MU < 0).any():
            raise ValueError("mu must be >= 0")
        MU = np.broadcast_to(MU, (n,))
    C = _array(center, "center")
    if C.shape != (3,):
        raise ValueError(f"center must have shape (3,), got {C.shape}")
    R = _scalar(max_radius, "max_radius")
    if R is None:
        R = _array(max_radius, "max_radius")
        R = float(R) if R.ndim == 0 else None
    if R is None or not R > 0:
        raise ValueError(f"max_radius must be a positive scalar, got {max_radius!r}")
    if isinstance(edges, bool) or not isinstance(edges, numbers.Integral) or edges < 3:
        raise ValueError(f"edges must be an integer >= 3, got {edges!r}")
    return P, N, MU, C, R, int(edges)


def _cross(u, v):
    """Row-wise cross products of (..., 3) arrays (cheaper than np.cross for small inputs)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[..., 0] = u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1]
    out[..., 1] = u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2]
    out[..., 2] = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    return out


@functools.lru_cache(maxsize=16)
def _cone_angles(E: int):
    theta = 2.0 * np.pi * np.arange(E) / E
    cos, sin = np.cos(theta), np.sin(theta)
    cos[np.abs(cos) < 1e-15] = 0.0  # exact zeros at quarter turns keep symmetric grasps exact
    sin[np.abs(sin) < 1e-15] = 0.0
    cos.flags.writeable = sin.flags.writeable = False
    return cos, sin


def _wrenches(P, N, MU, C, R, E) -> np.ndarray:
    n = len(P)
    if n == 0:
        return np.zeros((0, _DIM))
    lever = P - C
    tang = lever - np.einsum("ij,ij->i", lever, N)[:, None] * N
    tlen = np.sqrt(np.einsum("ij,ij->i", tang, tang))
    short = ~(tlen > _AXIS_TOL * R)
    if short.any():  # lever arm along the normal: take the world axis least aligned with n
        rows = np.flatnonzero(short)
        axis = np.argmin(np.abs(N[rows]), axis=1)
        tang[rows] = np.eye(3)[axis] - N[rows, axis][:, None] * N[rows]
        tlen[rows] = np.sqrt(np.einsum("ij,ij->i", tang[rows], tang[rows]))
    # basis (n, 3, 3): normal, t1, t2; the wrench of a force is linear in it
    basis = np.empty((n, 3, 3))
    basis[:, 0] = N
    basis[:, 1] = tang / tlen[:, None]
    basis[:, 2] = _cross(N, basis[:, 1])
    wb = np.empty((n, 3, _DIM))
    wb[:, :, :3] = basis
    cos, sin = _cone_angles(E)
    coef = np.empty((n, E, 3))
    coef[:, :, 0] = 1.0
    coef[:, :, 1] = MU[:, None] * cos
    coef[:, :, 2] = MU[:, None] * sin
    with np.errstate(over="ignore", invalid="ignore"):  # reported just below
        wb[:, :, 3:] = _cross(lever[:, None, :], basis) / R
        W = (coef @ wb).reshape(n * E, _DIM)
    if not np.isfinite(W).all():
        raise ValueError("points, center, mu or max_radius are too large: the wrenches overflow")
    return W


def contact_wrenches(points, normals, mu, center, max_radius, edges=8) -> np.ndarray:
    """Wrenches of the friction-cone edges of every contact, shape ``(n * edges, 6)``.

    Row ``i * edges + k`` is ``(f, (p_i - center) x f / max_radius)`` for the cone edge
    ``f = n_i + mu_i (cos t_k t1_i + sin t_k t2_i)``, ``t_k = 2 pi k / edges`` (see the module
    docstring for the tangents).  Raises ValueError on bad shapes or non-finite input.
    """
    return _wrenches(*_inputs(points, normals, mu, center, max_radius, edges))


# ----------------------------------------------------------------------------- geometry
#
# Both search paths (numpy below, numba further down) store a facet as its sorted vertex
# indices F, its outward unit normal A and its offset B from the origin (the signed
# distance of the origin inside it); a removed facet has B = inf until the arrays are
# compacted.  Planes are computed in coordinates centred on c0, the initial simplex's
# centroid, where the plane of a facet lies at a distance d > 0 and B = d + A.c0.


def _greedy_simplex(X: np.ndarray, k: int, flat: float):
    """k affinely independent rows of X chosen greedily (each the farthest from the affine
    hull of those before, the first the farthest from the mean), or None when X is flat."""
    D = X - X.mean(axis=0)
    chosen = [int(np.argmax(np.einsum("ij,ij->i", D, D)))]
    D = X - X[chosen[0]]
    for _ in range(k - 1):
        d2 = np.einsum("ij,ij->i", D, D)
        j = int(np.argmax(d2))
        if not d2[j] > flat * flat:
            return None
        q = D[j] / np.sqrt(d2[j])
        D = D - np.outer(D @ q, q)
        chosen.append(j)
    return np.array(chosen, dtype=np.int64)


def _planes(Wc: np.ndarray, facets: np.ndarray):
    """Outward unit normals (h, 6) and distances from c0 (h,) of facets (h, 6).

    Solves ``Wc[facet] x = 1`` (rows centred on c0): ``a = x / |x|`` and the plane lies
    ``1 / |x|`` beyond c0.  Raises ``np.linalg.LinAlgError`` for an exactly degenerate facet.
    """
    x = np.linalg.solve(Wc[facets], np.ones(facets.shape + (1,)))[..., 0]
    norm = np.sqrt(np.einsum("ij,ij->i", x, x))
    return x / norm[:, None], 1.0 / norm


_DROP = np.array([[j for j in range(_DIM) if j != i] for i in range(_DIM)], dtype=np.int64)
_DROP7 = np.array([[j for j in range(_DIM + 1) if j != i] for i in range(_DIM + 1)], dtype=np.int64)


def _expand_numpy(W, tol, flat, closure_only):
    """The expanding-polytope search in numpy: (status, final facet's vertex indices)."""
    m = len(W)
    simplex = _greedy_simplex(W, _DIM + 1, flat)
    if simplex is None:
        return _NOT_FC, None
    c0 = W[simplex].mean(axis=0)
    Wc = W - c0
    facets = np.sort(simplex)[_DROP7]
    try:
        a, d = _planes(Wc, facets)
    except np.linalg.LinAlgError:
        return _FAIL, None
    min_dist = 0.5 * d.min()  # every facet of a polytope holding the simplex is farther
    cap = 1024
    F = np.empty((cap, _DIM), dtype=np.int64)
    A = np.empty((cap, _DIM))
    B = np.full(cap, np.inf)
    nf = live = _DIM + 1
    F[:nf], A[:nf], B[:nf] = facets, a, d + a @ c0
    powers = m ** np.arange(_DIM - 1, dtype=np.int64)
    for _ in range(2 * m + 10):
        i = int(np.argmin(B[:nf]))
        if closure_only and B[i] > tol:
            return _FC, None
        s = W @ A[i]
        j = int(np.argmax(s))
        if not s[j] - B[i] > tol:
            return (_DONE if B[i] > tol else _NOT_FC), F[i].copy()
        vis = A[:nf] @ W[j] - B[:nf] > tol  # dead facets have B = inf
        vis[i] = True  # seen by construction, whatever the rounding of the second product
        ridges = F[:nf][vis][:, _DROP].reshape(-1, _DIM - 1)
        keys = ridges @ powers
        order = np.argsort(keys, kind="stable")
        ks = keys[order]
        differ = np.empty(len(ks) + 1, dtype=bool)
        differ[0] = differ[-1] = True
        np.not_equal(ks[1:], ks[:-1], out=differ[1:-1])
        if len(ks) > 2 and (ks[2:] == ks[:-2]).any():  # a ridge of three seen facets
            return _FAIL, None
        once = order[differ[:-1] & differ[1:]]
        h = len(once)
        new = np.empty((h, _DIM), dtype=np.int64)
        new[:, :-1] = ridges[once]
        new[:, -1] = j
        new.sort(axis=1)
        try:
            a, d = _planes(Wc, new)
        except np.linalg.LinAlgError:  # j lies on a horizon ridge's flat
            return _FAIL, None
        if h and not d.min() > min_dist:  # no ridge seen once: no new facet (as the loops)
            return _FAIL, None
        B[:nf][vis] = np.inf
        if nf + h > cap:
            while nf + h > cap:
                cap *= 2
            grow = cap - len(F)
            F = np.concatenate([F, np.empty((grow, _DIM), dtype=np.int64)])
            A = np.concatenate([A, np.empty((grow, _DIM))])
            B = np.concatenate([B, np.full(grow, np.inf)])
        F[nf : nf + h], A[nf : nf + h], B[nf : nf + h] = new, a, d + a @ c0
        nf += h
        live += h - len(ridges) // _DIM
        if nf > 2 * live + 64:  # mostly dead: compact, keeping the creation order
            keep = np.flatnonzero(B[:nf] < np.inf)
            F[: len(keep)], A[: len(keep)], B[: len(keep)] = F[keep], A[keep], B[keep]
            B[len(keep) : nf] = np.inf
            nf = len(keep)
    return _FAIL, None


def _facet_offset(W, facet, tol, flat) -> float:
    """Offset of the hull facet found by either path, computed the same way for both.

    The wrenches within ``tol`` of the facet's plane are gathered (a facet of the hull may
    hold more than six), six well-spread ones are picked from them and the plane through
    those is fitted by an SVD; only the set of wrenches on the facet matters, not which
    six vertices the search stopped on.
    """
    center = W.mean(axis=0)  # interior: orients the plane

    def plane(idx):
        X = W[np.sort(idx)]
        a = np.linalg.svd(X[1:] - X[0])[2][-1]
        if a @ (center - X[0]) > 0:
            a = -a
        return a, float(np.mean(X @ a))

    a, b = plane(facet)
    on = np.flatnonzero(W @ a >= b - tol)
    if len(on) > _DIM:
        pick = _greedy_simplex(W[on], _DIM, flat)
        if pick is not None:
            a, b = plane(on[pick])
    return b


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
# The same search written as loops for numba: the same greedy simplex, the same choices in
# the same order (first smallest offset, first farthest wrench, facets kept in creation
# order, new facets in ascending ridge-key order), the same compaction and checks.  Planes
# come from a Gram-Schmidt on the facet's edges instead of a solve, so intermediate values
# may differ from the numpy path in the last bits; the final value is computed from the
# facet by the shared ``_facet_offset``.


def _plane_loops(Wc, facet, a_out, Q, scale):
    """Plane of one facet (rows of Wc centred on c0): writes a_out, returns its distance
    from c0, or -1.0 when the facet is (nearly) degenerate.  Q (5, 6) is scratch."""
    f0 = facet[0]
    for k in range(_DIM - 1):
        fk = facet[k + 1]
        for c in range(_DIM):
            Q[k, c] = Wc[fk, c] - Wc[f0, c]
        for g in range(k):
            t = 0.0
            for c in range(_DIM):
                t += Q[k, c] * Q[g, c]
            for c in range(_DIM):
                Q[k, c] -= t * Q[g, c]
        t = 0.0
        for c in range(_DIM):
            t += Q[k, c] * Q[k, c]
        if not t > (_FLAT * scale) ** 2:
            return -1.0
        t = 1.0 / np.sqrt(t)
        for c in range(_DIM):
            Q[k, c] *= t
    for c in range(_DIM):
        a_out[c] = Wc[f0, c]
    for g in range(_DIM - 1):
        t = 0.0
        for c in range(_DIM):
            t += a_out[c] * Q[g, c]
        for c in range(_DIM):
            a_out[c] -= t * Q[g, c]
    t = 0.0
    for c in range(_DIM):
        t += a_out[c] * a_out[c]
    dist = np.sqrt(t)
    if not dist > 0.0:
        return -1.0
    for c in range(_DIM):
        a_out[c] /= dist
    return dist


def _argsort_loops(keys, n, order, tmp):
    """Stable ascending order of keys[:n] into order[:n] (bottom-up merge sort; tmp scratch).

    Hand-written: numba's np.argsort and np.sort take seconds to compile."""
    for t in range(n):
        order[t] = t
    width = 1
    while width < n:
        lo = 0
        while lo < n:
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            a, b, t = lo, mid, lo
            while a < mid and b < hi:
                if keys[order[b]] < keys[order[a]]:
                    tmp[t] = order[b]
                    b += 1
                else:
                    tmp[t] = order[a]
                    a += 1
                t += 1
            while a < mid:
                tmp[t] = order[a]
                a += 1
                t += 1
            while b < hi:
                tmp[t] = order[b]
                b += 1
                t += 1
            lo = hi
        for t in range(n):
            order[t] = tmp[t]
        width *= 2


def _fill(arr, value):
    for t in range(arr.shape[0]):
        arr[t] = value


def _greedy_simplex_loops(W, flat):
    m = W.shape[0]
    chosen = np.empty(_DIM + 1, dtype=np.int64)
    mean = np.zeros(_DIM)
    for p in range(m):
        for c in range(_DIM):
            mean[c] += W[p, c]
    for c in range(_DIM):
        mean[c] /= m
    best = -1.0
    for p in range(m):
        t = 0.0
        for c in range(_DIM):
            t += (W[p, c] - mean[c]) * (W[p, c] - mean[c])
        if t > best:
            best = t
            chosen[0] = p
    D = np.empty((m, _DIM))
    for p in range(m):
        for c in range(_DIM):
            D[p, c] = W[p, c] - W[chosen[0], c]
    q = np.empty(_DIM)
    for k in range(1, _DIM + 1):
        best = -1.0
        j = 0
        for p in range(m):
            t = 0.0
            for c in range(_DIM):
                t += D[p, c] * D[p, c]
            if t > best:
                best = t
                j = p
        if not best > flat * flat:
            chosen[0] = -1
            return chosen
        t = np.sqrt(best)
        for c in range(_DIM):
            q[c] = D[j, c] / t
        for p in range(m):
            t = 0.0
            for c in range(_DIM):
                t += D[p, c] * q[c]
            for c in range(_DIM):
                D[p, c] -= t * q[c]
        chosen[k] = j
    return chosen


def _expand_loops(W, tol, flat, scale, closure_only):
    m = W.shape[0]
    none = np.empty(_DIM, dtype=np.int64)  # the returned facet, -1 when there is none
    _fill(none, -1)
    simplex = _greedy_simplex_loops(W, flat)
    if simplex[0] < 0:
        return _NOT_FC, none
    c0 = np.zeros(_DIM)
    for v in simplex:
        for c in range(_DIM):
            c0[c] += W[v, c]
    for c in range(_DIM):
        c0[c] /= _DIM + 1
    Wc = np.empty((m, _DIM))
    for p in range(m):
        for c in range(_DIM):
            Wc[p, c] = W[p, c] - c0[c]
    Q = np.empty((_DIM - 1, _DIM))
    cap = 1024
    F = np.empty((cap, _DIM), dtype=np.int64)
    A = np.empty((cap, _DIM))
    B = np.empty(cap)
    _fill(B, np.inf)
    simp = simplex  # sorted in place (insertion sort)
    for t in range(1, _DIM + 1):
        v = simp[t]
        u = t
        while u > 0 and simp[u - 1] > v:
            simp[u] = simp[u - 1]
            u -= 1
        simp[u] = v
    min_dist = np.inf
    for i in range(_DIM + 1):
        g = 0
        for k in range(_DIM + 1):
            if k != i:
                F[i, g] = simp[k]
                g += 1
        d = _plane_loops(Wc, F[i], A[i], Q, scale)
        if d < 0.0:
            return _FAIL, none
        t = d
        for c in range(_DIM):
            t += A[i, c] * c0[c]
        B[i] = t
        min_dist = min(min_dist, d)
    min_dist *= 0.5
    nf = live = _DIM + 1
    powers = np.empty(_DIM - 1, dtype=np.int64)
    powers[0] = 1
    for k in range(1, _DIM - 1):
        powers[k] = powers[k - 1] * m
    vis = np.empty(cap, dtype=np.int64)
    keys = np.empty(64 * _DIM, dtype=np.int64)
    ridges = np.empty((64 * _DIM, _DIM - 1), dtype=np.int64)
    order = np.empty(64 * _DIM, dtype=np.int64)
    tmp = np.empty(64 * _DIM, dtype=np.int64)
    once = np.empty(64 * _DIM, dtype=np.bool_)
    for _ in range(2 * m + 10):
        i = 0
        for f in range(1, nf):
            if B[f] < B[i]:
                i = f
        if closure_only and B[i] > tol:
            return _FC, none
        j = 0
        sj = -np.inf
        for p in range(m):
            t = 0.0
            for c in range(_DIM):
                t += W[p, c] * A[i, c]
            if t > sj:
                sj = t
                j = p
        if not sj - B[i] > tol:
            for c in range(_DIM):
                none[c] = F[i, c]
            return (_DONE if B[i] > tol else _NOT_FC), none
        if vis.shape[0] < nf:
            vis = np.empty(cap, dtype=np.int64)
        nv = 0
        for f in range(nf):
            if B[f] == np.inf:  # dead
                continue
            t = 0.0
            for c in range(_DIM):
                t += A[f, c] * W[j, c]
            if f == i or t - B[f] > tol:
                vis[nv] = f
                nv += 1
        nr = nv * _DIM
        if keys.shape[0] < nr:
            size = 2 * nr
            keys = np.empty(size, dtype=np.int64)
            ridges = np.empty((size, _DIM - 1), dtype=np.int64)
            order = np.empty(size, dtype=np.int64)
            tmp = np.empty(size, dtype=np.int64)
            once = np.empty(size, dtype=np.bool_)
        r = 0
        for t in range(nv):
            f = vis[t]
            for d in range(_DIM):
                g = 0
                key = 0
                for k in range(_DIM):
                    if k != d:
                        ridges[r, g] = F[f, k]
                        key += F[f, k] * powers[g]
                        g += 1
                keys[r] = key
                r += 1
        _argsort_loops(keys, nr, order, tmp)
        h = 0
        for t in range(nr):
            key = keys[order[t]]
            if t > 1 and key == keys[order[t - 2]]:  # a ridge of three seen facets
                return _FAIL, none
            once[t] = not ((t > 0 and key == keys[order[t - 1]]) or
                           (t < nr - 1 and key == keys[order[t + 1]]))
            if once[t]:
                h += 1
        if nf + h > cap:
            while nf + h > cap:
                cap *= 2
            F2 = np.empty((cap, _DIM), dtype=np.int64)
            A2 = np.empty((cap, _DIM))
            B2 = np.empty(cap)
            _fill(B2, np.inf)
            for f in range(nf):
                for c in range(_DIM):
                    F2[f, c] = F[f, c]
                    A2[f, c] = A[f, c]
                B2[f] = B[f]
            F, A, B = F2, A2, B2
        g = nf
        for t in range(nr):
            if not once[t]:
                continue
            row = ridges[order[t]]
            c = 0
            placed = False
            for k in range(_DIM - 1):  # insert j into the sorted ridge
                if not placed and j < row[k]:
                    F[g, c] = j
                    c += 1
                    placed = True
                F[g, c] = row[k]
                c += 1
            if not placed:
                F[g, c] = j
            d = _plane_loops(Wc, F[g], A[g], Q, scale)
            if not d > min_dist:
                return _FAIL, none
            tt = d
            for k in range(_DIM):
                tt += A[g, k] * c0[k]
            B[g] = tt
            g += 1
        for t in range(nv):
            B[vis[t]] = np.inf
        nf += h
        live += h - nv
        if nf > 2 * live + 64:  # mostly dead: compact, keeping the creation order
            g = 0
            for f in range(nf):
                if B[f] < np.inf:
                    if g != f:
                        for c in range(_DIM):
                            F[g, c] = F[f, c]
                            A[g, c] = A[f, c]
                        B[g] = B[f]
                    g += 1
            for f in range(g, nf):
                B[f] = np.inf
            nf = g
    return _FAIL, none


_ACCEL = {"tried": False, "expand": None}


def _numba_expand():
    """The numba-compiled search, compiled (or loaded from the cache) at the first call; None
    when numba is absent, disabled by GKB_QUALITY_NUMBA=0 or fails to compile."""
    if not _ACCEL["tried"]:
        _ACCEL["tried"] = True
        if os.environ.get("GKB_QUALITY_NUMBA", "1") == "0":
            return None
        try:
            import numba
            from numba.extending import register_jitable
        except ImportError:
            return None
        try:
            for helper in (_plane_loops, _argsort_loops, _fill, _greedy_simplex_loops):
                register_jitable(helper)  # callable from the compiled search
            try:  # numba caches beside this file, else in its user cache directory
                kernel = numba.njit(cache=True, nogil=True)(_expand_loops)
            except RuntimeError:  # no writable cache directory: compile in every process
                kernel = numba.njit(nogil=True)(_expand_loops)
            probe = np.vstack([np.eye(_DIM), -np.ones((1, _DIM))])  # a simplex around 0
            kernel(probe, 1e-12, 1e-10, 1.0, False)  # compile now, inside the try
            from gkb.errors import SIGINT_SEEN

            if SIGINT_SEEN[0]:  # Ctrl-C in the compile that llvmlite's callbacks swallowed: raise it here
                _ACCEL["tried"] = False
                raise KeyboardInterrupt
        except Exception as exc:  # a numba that cannot compile this: stay with numpy
            from gkb.errors import is_interrupt

            if is_interrupt(exc):  # Ctrl-C during the compile: not numba's failure
                _ACCEL["tried"] = False
                raise KeyboardInterrupt from exc
            warnings.warn(f"gkb.quality: numba search unavailable ({exc!r}); using numpy",
                          RuntimeWarning, stacklevel=3)
            return None
        _ACCEL["expand"] = kernel
    return _ACCEL["expand"]


# ----------------------------------------------------------------------------- metrics


def _epsilon(W, closure_only=False):
    """(epsilon, force closure) of the wrench set W (m, 6); epsilon is NaN when
    ``closure_only`` stopped the search early on force closure."""
    m = len(W)
    if m < _DIM + 1:
        return 0.0, False
    scale = float(np.sqrt(np.einsum("ij,ij->i", W, W).max()))
    tol, flat = _TOL * scale, _FLAT * scale
    status, facet = _FAIL, None
    if m <= _MAX_KEYED:
        kernel = _numba_expand()
        if kernel is not None:
            status, facet = kernel(np.ascontiguousarray(W), tol, flat, scale, closure_only)
        else:
            status, facet = _expand_numpy(W, tol, flat, closure_only)
    if status == _FC:
        return float("nan"), True
    if status == _NOT_FC:
        return 0.0, False
    if status == _DONE:
        eps = _facet_offset(W, facet, tol, flat)
        return (eps, True) if eps > tol else (0.0, False)
    eps = _hull_epsilon(W, tol)
    return eps, eps > 0.0


def _grasp_wrenches(points, normals, mu, center, max_radius, edges) -> np.ndarray:
    """Validated contact wrenches, with the copies of frictionless contacts' edges dropped."""
    P, N, MU, C, R, E = _inputs(points, normals, mu, center, max_radius, edges)
    W = _wrenches(P, N, MU, C, R, E)
    frictionless = MU == 0.0
    if frictionless.any():  # all edges of a frictionless contact are the normal
        keep = np.ones((len(P), E), dtype=bool)
        keep[frictionless, 1:] = False
        W = W[keep.ravel()]
    return W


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
    return _epsilon(_grasp_wrenches(points, normals, mu, center, max_radius, edges))[0]


def force_closure(points, normals, mu, center, max_radius, edges=8) -> bool:
    """Whether the origin lies strictly inside the L1 grasp wrench space (epsilon > 0).

    Same arguments as ``ferrari_canny``; stops as soon as the answer is known.
    """
    W = _grasp_wrenches(points, normals, mu, center, max_radius, edges)
    return bool(_epsilon(W, closure_only=True)[1])


def gws_volume(points, normals, mu, center, max_radius, edges=8) -> float:
    """6-D volume of the L1 grasp wrench space (Qhull), 0.0 when it is flat or empty.

    Same arguments as ``ferrari_canny``.
    """
    from scipy.spatial import ConvexHull, QhullError

    W = _grasp_wrenches(points, normals, mu, center, max_radius, edges)
    if len(W) < _DIM + 1:
        return 0.0
    try:
        return float(ConvexHull(W).volume)
    except (QhullError, ValueError):
        return 0.0


def wrench_space_gap(points, normals, mu, center, max_radius, edges=8) -> float:
    """How far the origin lies outside the L1 grasp wrench space: 0.0 for a force-closure
    grasp (or one whose hull touches the origin), else the distance from the origin to the
    nearest point of the hull (in the units of ``contact_wrenches``; ``inf`` without contacts).

    Where epsilon is 0 it says how far a grasp is from force closure, so a local search
    has a slope to climb. The nearest point of the hull ``W' l`` (``l >= 0``, ``sum l = 1``)
    is found by non-negative least squares with the sum held by a heavy row. Same arguments
    as ``ferrari_canny``.
    """
    from scipy.optimize import nnls

    if len(np.asarray(points).reshape(-1, 3)) == 0:
        return math.inf
    W = _grasp_wrenches(points, normals, mu, center, max_radius, edges)
    if len(W) == 0:
        return math.inf
    heavy = 1e3 * max(1.0, float(np.abs(W).max()))
    A = np.vstack([W.T, np.full((1, len(W)), heavy)])
    b = np.zeros(_DIM + 1)
    b[-1] = heavy
    lam, _ = nnls(A, b, maxiter=50 * len(W))
    return float(np.linalg.norm(W.T @ lam))


def warm_up() -> None:
    """Run one epsilon computation so the compiled search is loaded (or compiled) now, not
    inside the first timed grasp."""
    p = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    ferrari_canny(p, -p, 0.5, np.zeros(3), 1.0)
