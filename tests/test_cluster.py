"""Clustering and condensing grasps (gkb.cluster): features, K-medoids, SC/S, K and M."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from gkb.cluster import (
    FEATURE_BLOCKS,
    choose_k,
    choose_m,
    condense,
    condense_grasps,
    grasp_distance_matrix,
    grasp_features,
    kmedoids,
    partition_index,
    separation_index,
    validity_indices,
)
from gkb.grasp import Grasp


def _frame(z, x):
    z = np.asarray(z, float) / np.linalg.norm(z)
    x = np.asarray(x, float) - z * np.dot(x, z)
    x /= np.linalg.norm(x)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    return X


def three_groups(n_per=50, seed=1, noise=0.08):
    """Grasps in 3 well-separated groups: from above, from +x, from -y, each its own roll,
    spread and closure (Barrett joint vectors: spread joints at the spread)."""
    rng = np.random.default_rng(seed)
    groups = [
        ((0, 0, -1.0), (1, 0, 0.0), 0.3, 1.0),
        ((1, 0, 0.0), (0, 1, 0.0), 1.3, 0.6),
        ((0, -1, 0.0), (0, 0, 1.0), 2.6, 1.6),
    ]
    grasps, truth = [], []
    for label, (a, x, spread, close) in enumerate(groups):
        for _ in range(n_per):
            z = np.array(a) + rng.normal(0, noise, 3)
            X = _frame(z, np.array(x) + rng.normal(0, noise, 3))
            X[:3, 3] = -0.12 * X[:3, 2] + rng.normal(0, 0.005, 3)
            s = float(np.clip(spread + rng.normal(0, 0.05), 0, np.pi))
            q = np.zeros(8)
            q[[0, 3]] = s
            q[[1, 4, 6]] = close + rng.normal(0, 0.05, 3)
            q[[2, 5, 7]] = q[[1, 4, 6]] / 3.0
            grasps.append(Grasp(X, s, np.array([5.0, 5.0, 5.0]), q, epsilon=0.1))
            truth.append(label)
    return grasps, np.array(truth)


# ----------------------------------------------------------------------------------------
# features


def test_feature_blocks_and_normalisation(hand):
    X = _frame((0, 0, 2.0), (3.0, 0, 0))  # not unit: normalised
    X[:3, 3] = (0.1, -0.2, 0.05)
    q = np.array([1.0, 0.5, 0.2, 1.0, 0.7, 0.1, 2.0, 0.4])
    g = Grasp(X, 1.0, np.ones(3), q)
    F = grasp_features([g], 0.5, hand=hand)
    # approach 3 + position 3 + roll 3 + spread 1 + 6 non-spread joints
    assert F.shape == (1, 16)
    np.testing.assert_allclose(F[0, 0:3], [0, 0, 1])
    np.testing.assert_allclose(F[0, 3:6], [0.2, -0.4, 0.1])
    np.testing.assert_allclose(F[0, 6:9], [1, 0, 0])
    np.testing.assert_allclose(F[0, 9], 1.0 / np.pi)
    keep = [1, 2, 4, 5, 6, 7]
    expected = (q[keep] - hand.lower()[keep]) / (hand.upper()[keep] - hand.lower()[keep]) / np.sqrt(6)
    np.testing.assert_allclose(F[0, 10:], expected)
    assert FEATURE_BLOCKS == ("approach", "position", "roll", "spread", "joints")


def test_roll_is_periodic_and_a_chord():
    def grasp(roll):
        x = (np.cos(roll), np.sin(roll), 0.0)
        return Grasp(_frame((0, 0, 1.0), x), 0.0, np.ones(3))

    F = grasp_features([grasp(0.1), grasp(0.1 + 2 * np.pi), grasp(0.1 + 0.8)], 1.0)
    D = grasp_distance_matrix(F)
    assert D[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert D[0, 2] == pytest.approx(2 * np.sin(0.4))  # chord of the roll angles


def test_feature_weights_and_errors():
    g = Grasp(_frame((0, 0, 1.0), (1, 0, 0.0)), 0.5, np.ones(3), np.zeros(8))
    F = grasp_features([g], 1.0, weights={"approach": 2.0, "joints": 0.0})
    assert F[0, 2] == pytest.approx(2.0) and np.all(F[0, 10:] == 0)
    with pytest.raises(ValueError, match="scale"):
        grasp_features([g], 0.0)
    with pytest.raises(ValueError, match="unknown block"):
        grasp_features([g], 1.0, weights={"colour": 1.0})
    bare = Grasp(g.X_OH, 0.5, np.ones(3))
    with pytest.raises(ValueError, match="some grasps have joints"):
        grasp_features([g, bare], 1.0)
    assert grasp_features([bare, bare], 1.0).shape == (2, 10)  # no joints block
    assert grasp_features([], 1.0).shape == (0, 10)


def test_distance_matrix():
    rng = np.random.default_rng(0)
    F = rng.normal(size=(30, 7))
    D = grasp_distance_matrix(F)
    ref = np.linalg.norm(F[:, None, :] - F[None, :, :], axis=2)
    np.testing.assert_allclose(D, ref, atol=1e-12)
    assert np.array_equal(D, D.T) and np.all(np.diag(D) == 0)


# ----------------------------------------------------------------------------------------
# K-medoids


def _cost(D, medoids):
    return D[:, medoids].min(axis=1).sum()


@pytest.mark.parametrize("method", ["pam", "alternate"])
def test_kmedoids_deterministic_and_finds_groups(method):
    grasps, truth = three_groups()
    D = grasp_distance_matrix(grasp_features(grasps, 0.2))
    a = kmedoids(D, 3, seed=0, method=method)
    b = kmedoids(D, 3, seed=0, method=method)
    c = kmedoids(D, 3, seed=7, method=method)  # no ties in this D: same for any seed
    for x, y in ((a, b), (a, c)):
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]) and x[2] == y[2]
    labels, medoids, cost = a
    assert list(medoids) == sorted(medoids)
    assert np.all(labels[medoids] == np.arange(3))
    assert cost == pytest.approx(_cost(D, medoids))
    # the partition is the true one, up to the label names
    for g in range(3):
        assert len(set(labels[truth == g])) == 1
    assert len(set(labels)) == 3


def test_pam_is_swap_optimal():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(40, 3))
    D = grasp_distance_matrix(F)
    _, medoids, cost = kmedoids(D, 4)
    for slot, h in itertools.product(range(4), range(40)):
        if h in medoids:
            continue
        trial = medoids.copy()
        trial[slot] = h
        assert _cost(D, trial) >= cost - 1e-9


def test_kmedoids_ties_follow_the_seed_deterministically():
    F = np.array([[0.0], [1.0], [2.0], [3.0]])  # k=1: points 1 and 2 tie as medoid
    D = grasp_distance_matrix(F)
    picks = {int(kmedoids(D, 1, seed=s)[1][0]) for s in range(20)}
    assert picks <= {1, 2}
    for s in range(5):
        assert np.array_equal(kmedoids(D, 1, seed=s)[1], kmedoids(D, 1, seed=s)[1])


def test_kmedoids_caps_k_and_handles_small_inputs():
    F = np.array([[0.0, 0], [0, 0], [1, 1]])  # two distinct points
    labels, medoids, cost = kmedoids(grasp_distance_matrix(F), 3)
    assert len(medoids) == 2 and cost == 0.0 and labels[0] == labels[1] != labels[2]
    labels, medoids, cost = kmedoids(np.zeros((0, 0)), 3)
    assert len(labels) == 0 and len(medoids) == 0
    with pytest.raises(ValueError):
        kmedoids(np.ones((2, 3)), 1)
    with pytest.raises(ValueError):
        kmedoids(-np.ones((2, 2)), 1)


# ----------------------------------------------------------------------------------------
# validity indices


def test_indices_on_a_hand_computed_case():
    # clusters {0, 1} and {10, 12} with centres 0 and 10:
    # SC = (0 + 1) / (2 * 100) + (0 + 4) / (2 * 100) = 0.025
    # S  = (1 + 4) / (4 * 100) = 0.0125
    X = np.array([[0.0], [1.0], [10.0], [12.0]])
    labels = np.array([0, 0, 1, 1])
    centres = X[[0, 2]]
    assert partition_index(X, labels, centres) == pytest.approx(0.025)
    assert separation_index(X, labels, centres) == pytest.approx(0.0125)


def test_indices_three_clusters_in_the_plane():
    # centres (0,0), (4,0), (0,3): |v1-v2|^2 = 16, |v1-v3|^2 = 9, |v2-v3|^2 = 25
    X = np.array([[0, 0], [1, 0], [4, 0], [4, 2], [0, 3], [0, 3]], float)
    labels = np.array([0, 0, 1, 1, 2, 2])
    V = X[[0, 2, 4]]
    sc = 1 / (2 * (16 + 9)) + 4 / (2 * (16 + 25)) + 0 / (2 * (9 + 25))
    s = (1 + 4 + 0) / (6 * 9)
    assert validity_indices(X, labels, V) == (pytest.approx(sc), pytest.approx(s))


def test_indices_degenerate():
    X = np.array([[0.0], [1.0]])
    assert math.isinf(separation_index(X, [0, 0], X[[0]]))
    assert math.isinf(partition_index(X, [0, 0], X[[0]]))
    assert math.isinf(separation_index(X, [0, 1], np.array([[0.0], [0.0]])))


# ----------------------------------------------------------------------------------------
# choosing K and M, condensing


def test_choose_k_finds_three_groups_and_condense_spreads(hand):
    grasps, truth = three_groups(n_per=60)
    F = grasp_features(grasps, 0.2, hand=hand)
    choice = choose_k(F)
    assert choice.k == 3
    assert [row["k"] for row in choice.table] == [2, 3, 4, 5, 6]
    row3 = choice.table[1]
    assert row3["score"] == min(r["score"] for r in choice.table)
    assert row3["s"] == min(r["s"] for r in choice.table)

    indices, report = condense_grasps(grasps, 0.2, hand=hand)
    assert report["k"] == 3 and report["m"] == 4
    assert 10 <= len(indices) <= 15 and len(set(indices.tolist())) == len(indices)
    assert sorted(set(truth[indices])) == [0, 1, 2]
    assert all(len(p) == 4 for p in report["per_cluster"])
    assert report["cluster_sizes"] == [60, 60, 60]
    json.dumps(report, allow_nan=False)  # JSON-safe


def test_choose_k_prefers_the_smaller_k_within_tol():
    grasps, _ = three_groups(n_per=30)
    F = grasp_features(grasps, 0.2)
    assert choose_k(F, tol=1e9).k == 2  # everything is "close": the smallest K
    assert choose_k(F, ks=[3, 6, 4]).k == 3  # order of ks does not matter


def test_choose_k_few_grasps():
    grasps, _ = three_groups(n_per=1)
    F = grasp_features(grasps, 0.2)
    choice = choose_k(F)
    assert [r["k"] for r in choice.table] == [2, 3]
    assert choice.k in (2, 3)
    one = choose_k(F[:1])
    assert one.k == 1 and list(one.labels) == [0] and list(one.medoids) == [0]
    same = choose_k(np.repeat(F[:1], 4, axis=0))
    assert same.k == 1 and list(same.labels) == [0, 0, 0, 0]
    none = choose_k(np.zeros((0, 10)))
    assert none.k == 0 and len(none.labels) == 0
    indices, report = condense_grasps(grasps[:2] + grasps[2:3], 0.2)
    assert sorted(indices.tolist()) == [0, 1, 2]  # a small set is kept whole
    indices, report = condense_grasps([], 0.2)
    assert len(indices) == 0 and report["k"] == 0


def test_choose_m():
    assert [choose_m(k) for k in range(2, 7)] == [5, 4, 3, 2, 2]
    assert [k * choose_m(k) for k in range(2, 7)] == [10, 12, 12, 10, 12]
    assert choose_m(1) == 10
    assert choose_m(8) == 2  # 8 or 16: 16 is closer to 10..15
    assert choose_m(20) == 1
    # small clusters give what they have: 2 + 2 + min(M, 30) reaches 10 at M = 6
    assert choose_m(3, sizes=[2, 2, 30]) == 6
    # fewer grasps than 10 in all: everything
    assert choose_m(3, sizes=[1, 2, 3]) == 3
    with pytest.raises(ValueError):
        choose_m(3, target=(15, 10))


def test_condense_takes_the_most_different():
    F = np.array([[0.0], [1.0], [2.0], [10.0], [100.0], [101.0], [103.0]])
    labels = np.array([0, 0, 0, 0, 1, 1, 1])
    idx = condense(F, labels, 2)
    # cluster 0: 10 is farthest from the rest, then 0; cluster 1: 103, then 100
    assert idx.tolist() == [3, 0, 6, 4]
    assert condense(F, labels, 10).tolist()[:4] == [3, 0, 1, 2]  # 83 > 69
    assert condense(F, labels, 0).tolist() == []
