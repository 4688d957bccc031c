"""Clustering and condensing the good grasps of a training object (the paper's IV.B.ii).

The exhaustive grasp search finds hundreds of good grasps of a training object; the
knowledge base keeps 10-15 of them, the *pregrasp set*. The pipeline
(:func:`condense_grasps`) is the paper's:

1. describe each grasp by a feature vector (:func:`grasp_features`) whose Euclidean
   distance is the distance between grasps (:func:`grasp_distance_matrix`);
2. hard-partition the grasps with K-medoids (:func:`kmedoids`, PAM after Kaufman and
   Rousseeuw, the paper's reference [8]) for K = 2..6;
3. score each partition with the Partition Index SC and the Separation Index S
   (:func:`partition_index`, :func:`separation_index`; lower is better) and take the
   smallest K whose scores are close to the best (:func:`choose_k`);
4. from each cluster keep the M grasps with the largest mean squared difference to the
   other grasps of their cluster, the paper's "most directionally different" ones
   (:func:`condense`), with M chosen so that K*M lands in 10-15 (:func:`choose_m`).

The grasp feature vector
------------------------
Blocks, in this order (``FEATURE_BLOCKS`` names them; ``weights`` scales each block):

============ ===== =====================================================================
block        width  value, and the largest distance between two grasps in that block
============ ===== =====================================================================
approach     3     the approach direction, ``X_OH[:3, 2]`` normalised; a unit vector, each
                   component in [-1, 1]; distance <= 2 (opposite approaches)
position     3     the palm centre ``X_OH[:3, 3]`` over the object's size scale (its OBB
                   diagonal, say), so the block does not depend on the unit or the size of
                   the object; distance about <= 1-2 (grasps on opposite sides)
roll         3     the hand's x axis ``X_OH[:3, 0]``: the roll about the approach. A unit
                   vector: periodic, and for two grasps with the same approach its distance
                   is exactly the chord ``|(cos a, sin a) - (cos b, sin b)| = 2 sin(|a-b|/2)``
                   of the roll angles; distance <= 2
spread       1     the spread angle over the hand's spread range, in [0, 1]; distance <= 1
joints       nj    each (non-spread) finger joint over its joint range, in [0, 1], the
                   block divided by sqrt(nj) so its distance is the RMS of the joint
                   differences, <= 1 like the spread
============ ===== =====================================================================

Why the x axis and not a (cos, sin) pair of a roll angle: a roll angle needs a reference
direction perpendicular to every approach, and no such direction field is continuous over
all approach directions (the hairy-ball theorem), so any choice jumps somewhere. The x axis
needs no reference, and has the same distance where a roll angle is defined.

The default weights are all 1: the three orientation and position blocks then span about
[0, 2] each and the finger blocks [0, 1], so no unit (metres, radians) dominates and the
pose of the hand counts more than its finger closure, which follows from the pose.

The validity indices
--------------------
As in the Fuzzy Clustering and Data Analysis Toolbox (Balasko, Abonyi and Feil), after
Bensaid et al. and Bezdek, with the fuzzy memberships of K-medoids' hard partition (0 or 1)
and the cluster centres ``v_i`` the medoids:

- Partition Index ``SC = sum_i [ sum_{j in i} |x_j - v_i|^2 / (N_i sum_k |v_k - v_i|^2) ]``,
- Separation Index ``S = sum_i sum_{j in i} |x_j - v_i|^2 / (N min_{i != k} |v_i - v_k|^2)``.

The paper prints S's denominator as ``N_min d_min^2`` (the smallest cluster's size); the
toolbox (its ``validity.m``) and the literature divide by the number of data points N, which
makes S an average compactness over the squared smallest separation; gkb uses N, what the
toolbox the paper quotes computes (its SC paragraph is the toolbox's text). The choice
matters: with N_min, K on the paper's training set (MuJoCo, PAM) would be 4 instead of 6 for
type 2, 2 instead of 4 for type 3, 3 instead of 6 for type 4 and 3 instead of 5 for the wood
cube: N_min penalises a partition that has a small cluster. Both
indices need K >= 2 (for K = 1 they are infinite) and distinct centres.
"""

from __future__ import annotations

import math
from typing import Iterable, NamedTuple, Sequence

import numpy as np

__all__ = [
    "DEFAULT_KS",
    "DEFAULT_TARGET",
    "DEFAULT_TOL",
    "DEFAULT_WEIGHTS",
    "FEATURE_BLOCKS",
    "KChoice",
    "choose_k",
    "choose_m",
    "condense",
    "condense_grasps",
    "grasp_distance_matrix",
    "grasp_features",
    "kmedoids",
    "partition_index",
    "separation_index",
    "validity_indices",
]

#: The blocks of :func:`grasp_features`, in order.
FEATURE_BLOCKS = ("approach", "position", "roll", "spread", "joints")

#: Weight of each block in the distance (see the module docstring).
DEFAULT_WEIGHTS = {"approach": 1.0, "position": 1.0, "roll": 1.0, "spread": 1.0, "joints": 1.0}

#: The values of K the paper tests.
DEFAULT_KS = range(2, 7)

#: Two partitions whose indices are within this relative margin count as equally good.
DEFAULT_TOL = 0.1

#: The paper's size of a pregrasp set: K*M in 10..15.
DEFAULT_TARGET = (10, 15)


# ----------------------------------------------------------------------------------------
# Features and distances


def _unit_rows(v: np.ndarray, what: str) -> np.ndarray:
    n = np.linalg.norm(v, axis=1, keepdims=True)
    if np.any(~np.isfinite(n)) or np.any(n < 1e-12):
        raise ValueError(f"grasp_features: a grasp has a zero or non-finite {what} axis")
    return v / n


def grasp_features(grasps: Sequence, scale: float, *, hand=None, weights: dict | None = None) -> np.ndarray:
    """The feature vector of each grasp, one row per grasp (see the module docstring).

    Args:
        grasps: :class:`gkb.grasp.Grasp` objects of one object (poses ``X_OH`` in its frame).
        scale: the object's size scale in metres (its OBB diagonal), > 0.
        hand: the :class:`gkb.hand.HandModel` whose joint vectors the grasps hold; gives the
            spread range and the joint ranges, and which joints are the spread's (left out of
            the joints block, the spread block has them). Without it the spread and every
            joint are taken over [0, pi].
        weights: per-block weights, overriding :data:`DEFAULT_WEIGHTS`.

    Every grasp must have joints, or none: a set where none has joints has no joints block.

    Raises:
        ValueError: ``scale`` not finite and > 0; an unknown block in ``weights``; some
            grasps with joints and some without, or joint vectors of different lengths; a
            degenerate pose.
    """
    if not (isinstance(scale, (int, float, np.floating)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"grasp_features: scale must be a finite number > 0 m, not {scale!r}")
    w = dict(DEFAULT_WEIGHTS)
    for key, value in (weights or {}).items():
        if key not in w:
            raise ValueError(f"grasp_features: unknown block '{key}'; blocks: {', '.join(FEATURE_BLOCKS)}")
        w[key] = float(value)
    grasps = list(grasps)
    n = len(grasps)
    if hand is not None:
        spread_lo, spread_hi = (float(v) for v in hand.spread_limits)
        keep = [i for i, name in enumerate(hand.joint_names) if name not in hand.spread_joints]
        j_lo, j_hi = hand.lower()[keep], hand.upper()[keep]
        n_hand = hand.n_joints
    else:
        spread_lo, spread_hi = 0.0, math.pi
        keep, j_lo, j_hi, n_hand = None, None, None, None

    X = np.array([np.asarray(g.X_OH, dtype=np.float64).reshape(4, 4) for g in grasps]).reshape(n, 4, 4)
    approach = _unit_rows(X[:, :3, 2], "approach (z)") if n else np.zeros((0, 3))
    roll = _unit_rows(X[:, :3, 0], "x") if n else np.zeros((0, 3))
    position = X[:, :3, 3] / float(scale)
    spread = np.array([float(g.spread) for g in grasps], dtype=np.float64).reshape(n, 1)
    spread = (spread - spread_lo) / max(spread_hi - spread_lo, 1e-12)

    has_joints = [g.joints is not None for g in grasps]
    if any(has_joints) and not all(has_joints):
        raise ValueError("grasp_features: some grasps have joints and some do not")
    if n and all(has_joints):
        q = [np.asarray(g.joints, dtype=np.float64).reshape(-1) for g in grasps]
        if len({len(v) for v in q}) != 1:
            raise ValueError("grasp_features: the grasps' joint vectors differ in length")
        q = np.array(q)
        if keep is not None:
            if q.shape[1] != n_hand:
                raise ValueError(
                    f"grasp_features: joint vectors have {q.shape[1]} values, hand '{hand.name}' has {n_hand} joints"
                )
            q = q[:, keep]
            lo, hi = j_lo, j_hi
        else:
            lo, hi = np.zeros(q.shape[1]), np.full(q.shape[1], math.pi)
        joints = (q - lo) / np.maximum(hi - lo, 1e-12)
        if joints.shape[1]:
            joints = joints / math.sqrt(joints.shape[1])
    else:
        joints = np.zeros((n, 0))

    F = np.hstack(
        [
            w["approach"] * approach,
            w["position"] * position,
            w["roll"] * roll,
            w["spread"] * spread,
            w["joints"] * joints,
        ]
    )
    if not np.all(np.isfinite(F)):
        raise ValueError("grasp_features: a grasp has non-finite values")
    return F


def grasp_distance_matrix(features: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of ``features``: a symmetric (n, n) matrix, 0 on
    the diagonal."""
    F = np.asarray(features, dtype=np.float64)
    if F.ndim != 2:
        raise ValueError(f"grasp_distance_matrix: features must be 2-D, not of shape {F.shape}")
    sq = np.sum(F * F, axis=1)
    D2 = sq[:, None] + sq[None, :] - 2.0 * (F @ F.T)
    np.maximum(D2, 0.0, out=D2)
    D = np.sqrt(D2)
    D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D


# ----------------------------------------------------------------------------------------
# K-medoids


def _nearest_two(D: np.ndarray, medoids: np.ndarray):
    """Per point: slot of the nearest medoid, its distance, and the second-nearest distance."""
    Dm = D[:, medoids]  # (n, k)
    if Dm.shape[1] == 1:
        return np.zeros(len(D), dtype=np.intp), Dm[:, 0].copy(), np.full(len(D), np.inf)
    order = np.argsort(Dm, axis=1, kind="stable")
    rows = np.arange(len(D))
    return order[:, 0], Dm[rows, order[:, 0]], Dm[rows, order[:, 1]]


def _build(D: np.ndarray, k: int) -> np.ndarray:
    """PAM's BUILD: greedy medoids, each reducing the total distance the most."""
    first = int(np.argmin(D.sum(axis=1)))
    medoids = [first]
    d1 = D[first].copy()
    for _ in range(1, k):
        gain = np.maximum(d1[None, :] - D, 0.0).sum(axis=1)
        gain[medoids] = -1.0
        h = int(np.argmax(gain))
        medoids.append(h)
        d1 = np.minimum(d1, D[h])
    return np.array(medoids, dtype=np.intp)


def _swap(D: np.ndarray, medoids: np.ndarray, max_iter: int) -> np.ndarray:
    """PAM's SWAP: apply the best improving (medoid, non-medoid) exchange until none is left."""
    n = len(D)
    medoids = medoids.copy()
    for _ in range(max_iter):
        nearest, d1, d2 = _nearest_two(D, medoids)
        best_delta, best = -1e-12 * max(1.0, float(d1.sum())), None
        is_medoid = np.zeros(n, dtype=bool)
        is_medoid[medoids] = True
        for slot in range(len(medoids)):
            mine = nearest == slot
            # candidate h replaces medoids[slot]: rows h, columns the points j
            alt = np.where(mine[None, :], d2[None, :], d1[None, :])
            new = np.minimum(alt, D)
            delta = new.sum(axis=1) - d1.sum()
            delta[is_medoid] = np.inf
            h = int(np.argmin(delta))
            if delta[h] < best_delta:
                best_delta, best = float(delta[h]), (slot, h)
        if best is None:
            break
        medoids[best[0]] = best[1]
    return medoids


def _alternate(D: np.ndarray, medoids: np.ndarray, max_iter: int) -> np.ndarray:
    """Voronoi iteration: assign, then make each cluster's centre the member nearest its mean.

    For Euclidean distances the member nearest the mean is the one with the smallest sum of
    squared distances to the other members (``|x - m|^2 = mean_l |x - x_l|^2 - const``), so
    this needs only ``D``.
    """
    medoids = medoids.copy()
    D2 = D * D
    for _ in range(max_iter):
        labels = np.argmin(D[:, medoids], axis=1)
        labels[medoids] = np.arange(len(medoids))
        new = medoids.copy()
        for slot in range(len(medoids)):
            members = np.flatnonzero(labels == slot)
            within = D2[np.ix_(members, members)].sum(axis=1)
            new[slot] = members[int(np.argmin(within))]
        if np.array_equal(new, medoids):
            break
        medoids = new
    return medoids


def kmedoids(D: np.ndarray, k: int, seed: int = 0, *, method: str = "pam", max_iter: int = 100):
    """K-medoids on a precomputed distance matrix: ``(labels, medoid_indices, cost)``.

    ``method='pam'`` (the default) is Kaufman and Rousseeuw's PAM, BUILD then SWAP, which
    minimises the total distance of the points to their medoids; ``method='alternate'`` is the
    Voronoi iteration of the fuzzy clustering toolbox, whose centres are the members nearest
    their cluster's mean (the paper's description), started from BUILD.

    The result depends only on ``D``, ``k`` and ``seed``: the seed fixes the order in which
    equally good candidates are tried (ties only; a matrix without ties gives the same
    partition for every seed). ``k`` is capped at the number of distinct points (rows of
    ``D`` at distance 0 are one point). Medoids are returned in increasing index order and
    label ``i`` is the cluster of ``medoid_indices[i]``; ``cost`` is the total distance.

    Raises:
        ValueError: ``D`` not a square matrix of finite distances >= 0; ``k`` < 1 with points.
    """
    D = np.asarray(D, dtype=np.float64)
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise ValueError(f"kmedoids: D must be a square matrix, not of shape {D.shape}")
    if not np.all(np.isfinite(D)) or np.any(D < 0):
        raise ValueError("kmedoids: D must hold finite distances >= 0")
    if method not in ("pam", "alternate"):
        raise ValueError(f"kmedoids: method must be 'pam' or 'alternate', not {method!r}")
    n = len(D)
    if n == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), 0.0
    if int(k) < 1:
        raise ValueError(f"kmedoids: k must be >= 1, not {k!r}")
    k = min(int(k), _n_distinct(D))
    perm = np.random.default_rng(seed).permutation(n)
    Dp = D[np.ix_(perm, perm)]
    med = _build(Dp, k)
    med = _swap(Dp, med, max_iter) if method == "pam" else _alternate(Dp, med, max_iter)
    medoids = np.sort(perm[med])
    labels = np.argmin(D[:, medoids], axis=1).astype(np.intp)
    labels[medoids] = np.arange(len(medoids))
    cost = float(D[np.arange(n), medoids[labels]].sum())
    return labels, medoids, cost


def _n_distinct(D: np.ndarray) -> int:
    """The number of distinct points: rows at distance 0 from an earlier row are repeats."""
    n = len(D)
    seen = np.zeros(n, dtype=bool)
    count = 0
    for i in range(n):
        if seen[i]:
            continue
        count += 1
        seen |= D[i] <= 0.0
    return count


# ----------------------------------------------------------------------------------------
# Validity indices


def _check_partition(X, labels, centers):
    X = np.asarray(X, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    labels = np.asarray(labels, dtype=np.intp).reshape(-1)
    V = np.asarray(centers, dtype=np.float64)
    if V.ndim == 1:
        V = V[:, None]
    if len(labels) != len(X) or V.shape[1] != X.shape[1]:
        raise ValueError("validity index: X, labels and centers do not match")
    if len(labels) and (labels.min() < 0 or labels.max() >= len(V)):
        raise ValueError("validity index: a label has no centre")
    return X, labels, V


def _compactness(X, labels, V) -> np.ndarray:
    """Per cluster: the sum of squared distances of its points to its centre."""
    sq = np.sum((X - V[labels]) ** 2, axis=1)
    return np.bincount(labels, weights=sq, minlength=len(V))


def partition_index(X, labels, centers) -> float:
    """The Partition Index SC of a hard partition (lower is better; see the module docstring).

    Empty clusters are left out; ``inf`` when a centre coincides with every other (K = 1).
    """
    X, labels, V = _check_partition(X, labels, centers)
    comp = _compactness(X, labels, V)
    sizes = np.bincount(labels, minlength=len(V))
    sep = np.sum((V[:, None, :] - V[None, :, :]) ** 2, axis=(1, 2))
    total = 0.0
    for i in range(len(V)):
        if sizes[i] == 0:
            continue
        if sep[i] <= 0.0:
            return math.inf
        total += comp[i] / (sizes[i] * sep[i])
    return float(total)


def separation_index(X, labels, centers) -> float:
    """The Separation Index S of a hard partition (lower is better; see the module docstring).

    ``inf`` with fewer than two centres or two coinciding centres.
    """
    X, labels, V = _check_partition(X, labels, centers)
    if len(V) < 2 or len(X) == 0:
        return math.inf
    d2 = np.sum((V[:, None, :] - V[None, :, :]) ** 2, axis=2)
    d2[np.diag_indices(len(V))] = np.inf
    dmin2 = float(d2.min())
    if dmin2 <= 0.0:
        return math.inf
    return float(_compactness(X, labels, V).sum() / (len(X) * dmin2))


def validity_indices(X, labels, centers) -> tuple[float, float]:
    """``(SC, S)`` of a hard partition."""
    return partition_index(X, labels, centers), separation_index(X, labels, centers)


# ----------------------------------------------------------------------------------------
# Choosing K


class KChoice(NamedTuple):
    """What :func:`choose_k` chose: K, the partition, and the scores of every K tried.

    ``table`` rows are dicts ``{k, sc, s, cost, score}``; ``score`` is the larger of SC and S
    each over its best value (1.0: best on both indices).
    """

    k: int
    labels: np.ndarray
    medoids: np.ndarray
    table: list


def _ratio(value: float, best: float) -> float:
    if value == best:
        return 1.0
    if best <= 0.0 or not math.isfinite(value):
        return math.inf
    return value / best


def choose_k(
    features: np.ndarray,
    ks: Iterable[int] = DEFAULT_KS,
    tol: float = DEFAULT_TOL,
    seed: int = 0,
    *,
    method: str = "pam",
    D: np.ndarray | None = None,
) -> KChoice:
    """Cluster ``features`` for each K in ``ks`` and choose K by the SC and S indices.

    The rule: each K's *score* is ``max(SC_K / min SC, S_K / min S)``, how far it is from the
    best value of the worse of its two indices (1.0 when a K is best on both). gkb chooses the
    smallest K whose score is within ``1 + tol`` of the best score. When one K is best on
    both indices this is the paper's rule, "when the results ... are close, choose the
    smaller K", with close meaning within ``tol`` relative on both indices; when the indices
    disagree it takes the best compromise, again preferring the smaller K.

    Few grasps: each K is capped at the number of distinct grasps; with fewer than two
    distinct grasps there is one cluster (K = 1, no scores).

    Args:
        features: (n, d) rows of :func:`grasp_features`.
        ks: the values of K to try (the paper's 2..6).
        tol: relative margin within which two partitions are equally good, >= 0.
        seed: K-medoids' seed.
        method: K-medoids' method (:func:`kmedoids`).
        D: the distance matrix of ``features`` if already computed.
    """
    F = np.asarray(features, dtype=np.float64)
    if F.ndim != 2:
        raise ValueError(f"choose_k: features must be 2-D, not of shape {F.shape}")
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"choose_k: tol must be a finite number >= 0, not {tol!r}")
    n = len(F)
    D = grasp_distance_matrix(F) if D is None else np.asarray(D, dtype=np.float64)
    n_distinct = _n_distinct(D) if n else 0
    if n_distinct < 2:
        labels = np.zeros(n, dtype=np.intp)
        medoids = np.zeros(1 if n else 0, dtype=np.intp)
        cost = float(D[0].sum()) if n else 0.0
        return KChoice(1 if n else 0, labels, medoids, [{"k": 1 if n else 0, "sc": None, "s": None, "cost": cost, "score": None}])
    tried = sorted({min(int(k), n_distinct) for k in ks if int(k) >= 2})
    if not tried:
        raise ValueError(f"choose_k: no K >= 2 in {list(ks)!r}")
    results = []
    for k in tried:
        labels, medoids, cost = kmedoids(D, k, seed, method=method)
        sc, s = validity_indices(F, labels, F[medoids])
        results.append((k, labels, medoids, cost, sc, s))
    sc_best = min(r[4] for r in results)
    s_best = min(r[5] for r in results)
    scores = [max(_ratio(r[4], sc_best), _ratio(r[5], s_best)) for r in results]
    best = min(scores)
    chosen = next(i for i, sc in enumerate(scores) if sc <= best * (1.0 + tol) or sc == best)
    table = [
        {"k": r[0], "sc": r[4], "s": r[5], "cost": r[3], "score": scores[i]} for i, r in enumerate(results)
    ]
    k, labels, medoids = results[chosen][:3]
    return KChoice(k, labels, medoids, table)


# ----------------------------------------------------------------------------------------
# Condensing


def choose_m(k: int, target: tuple[int, int] = DEFAULT_TARGET, sizes: Sequence[int] | None = None) -> int:
    """M, the grasps kept per cluster, so that the pregrasp set has ``target`` grasps.

    A cluster of N_i grasps gives ``min(M, N_i)``; with the cluster ``sizes`` unknown every
    cluster is taken to be large. M is the smallest value whose total reaches ``target[0]``;
    if that total overshoots ``target[1]``, the total closer to the range is taken, M - 1
    or M (the larger on a tie: too many grasps is better than too few). When all grasps
    together are fewer than ``target[0]``, M takes every grasp of the largest cluster.
    """
    lo, hi = int(target[0]), int(target[1])
    if not (1 <= lo <= hi):
        raise ValueError(f"choose_m: target must be (lo, hi) with 1 <= lo <= hi, not {target!r}")
    k = int(k)
    if k < 1:
        return 0
    sizes = [math.inf] * k if sizes is None else [int(s) for s in sizes]
    if len(sizes) != k:
        raise ValueError(f"choose_m: {len(sizes)} cluster sizes for k = {k}")
    largest = max(sizes)

    def total(m: int) -> float:
        return sum(min(m, s) for s in sizes)

    m = 1
    while total(m) < lo:
        if m >= largest:
            return int(largest)
        m += 1
    if total(m) <= hi or m == 1:
        return m
    under, over = lo - total(m - 1), total(m) - hi
    return m - 1 if under < over else m


def condense(features: np.ndarray, labels: np.ndarray, m: int) -> np.ndarray:
    """The indices of the pregrasp set: the ``m`` most different grasps of each cluster.

    A grasp's difference is its mean squared error to the other grasps of its cluster, the
    mean over them of the mean squared difference of the feature vectors. Per cluster (in
    label order) the ``m`` largest are kept, largest first (ties: lower index first); a
    cluster of at most ``m`` grasps is kept whole.
    """
    F = np.asarray(features, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.intp).reshape(-1)
    if len(labels) != len(F):
        raise ValueError(f"condense: {len(labels)} labels for {len(F)} grasps")
    m = int(m)
    out: list[int] = []
    if m <= 0 or len(F) == 0:
        return np.zeros(0, dtype=np.intp)
    d = max(F.shape[1], 1)
    for c in np.unique(labels):
        members = np.flatnonzero(labels == c)
        if len(members) <= 1:
            out.extend(members.tolist())
            continue
        G = F[members]
        sq = np.sum(G * G, axis=1)
        D2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * (G @ G.T), 0.0)
        mse = D2.sum(axis=1) / ((len(members) - 1) * d)
        order = np.lexsort((members, -mse))  # largest mse first, then lower index
        out.extend(members[order[:m]].tolist())
    return np.array(out, dtype=np.intp)


def _object_scale(obj_or_scale) -> float:
    obb = getattr(obj_or_scale, "obb", None)
    if obb is not None:
        return float(np.linalg.norm(obb.extents))
    return float(obj_or_scale)


def condense_grasps(
    grasps: Sequence,
    scale,
    *,
    hand=None,
    ks: Iterable[int] = DEFAULT_KS,
    tol: float = DEFAULT_TOL,
    target: tuple[int, int] = DEFAULT_TARGET,
    seed: int = 0,
    method: str = "pam",
    weights: dict | None = None,
):
    """The whole condensing pipeline: ``(indices, report)``.

    ``indices`` index ``grasps``: the pregrasp set, cluster by cluster (see :func:`condense`).
    ``scale`` is the object's size scale in metres, or a :class:`gkb.objects.GraspObject`
    (its OBB diagonal is taken). ``report`` is JSON-safe: ``n_grasps``, ``k``, ``m``,
    ``table`` (K, SC, S, cost and score of every K tried), ``labels``, ``medoids``,
    ``cluster_sizes``, ``indices``, ``per_cluster`` (indices kept from each cluster),
    ``scale``, ``weights``, ``tol``, ``target``, ``seed`` and ``method``.
    """
    grasps = list(grasps)
    s = _object_scale(scale)
    F = grasp_features(grasps, s, hand=hand, weights=weights)
    choice = choose_k(F, ks, tol, seed, method=method)
    sizes = np.bincount(choice.labels, minlength=len(choice.medoids)).tolist() if len(grasps) else []
    m = choose_m(choice.k, target, sizes) if len(grasps) else 0
    indices = condense(F, choice.labels, m)
    w = dict(DEFAULT_WEIGHTS)
    w.update({k: float(v) for k, v in (weights or {}).items()})
    report = {
        "n_grasps": len(grasps),
        "k": int(choice.k),
        "m": int(m),
        "table": [
            {key: (None if v is None else (float(v) if key != "k" else int(v))) for key, v in row.items()}
            for row in choice.table
        ],
        "labels": [int(v) for v in choice.labels],
        "medoids": [int(v) for v in choice.medoids],
        "cluster_sizes": [int(v) for v in sizes],
        "indices": [int(v) for v in indices],
        "per_cluster": [[int(i) for i in indices if choice.labels[i] == c] for c in range(len(choice.medoids))],
        "scale": s,
        "weights": w,
        "tol": float(tol),
        "target": [int(target[0]), int(target[1])],
        "seed": int(seed),
        "method": method,
    }
    for row in report["table"]:
        for key in ("sc", "s", "score"):
            if row.get(key) is not None and not math.isfinite(row[key]):
                row[key] = None  # inf is not JSON
    return indices, report
