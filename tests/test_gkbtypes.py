"""Object types (gkb.gkbtypes): seeding, classification, joining, the force table."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gkb.grasp import Grasp
from gkb.gkbtypes import (
    DEFAULT_THRESHOLDS,
    FEATURES,
    ForceTable,
    ObjectType,
    absorb,
    features_of,
    join_check,
    nearest_type,
    seed_deviations,
    shape_distance,
    size_distance,
    would_join,
)
from gkb.materials import get_material

BOX = {"length": 0.10, "width": 0.06, "height": 0.04, "size": 0.22, "weight": 0.30}


def handmade(name, lwh, size, *, shape_std=(0.01, 0.01, 0.01), size_std=0.05, weight=0.2, material="wood"):
    return ObjectType(
        name=name,
        material=material,
        shape_mean=np.array(lwh, float),
        shape_cov=np.diag(np.square(shape_std)),
        size_mean=size,
        size_std=size_std,
        weight_mean=weight,
        weight_std=0.02,
    )


def grasps(n=3, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        X = np.eye(4)
        X[:3, 3] = rng.normal(size=3)
        out.append(Grasp(X, float(rng.uniform(0, 3)), rng.uniform(1, 10, 3), rng.uniform(0, 2, 8), 0.12, 0.03))
    return out


# ----------------------------------------------------------------------------------------
# seeding


def test_seed_deviations_within_the_range():
    mean = [0.10, 0.06, 0.04, 0.22, 0.30]
    ranges = {"length": 0.3, "width": {"absolute": 0.01}, "height": {"relative": 0.5}, "size": 0.2, "weight": 0.1}
    half = np.array([0.03, 0.01, 0.02, 0.044, 0.03])
    stds = []
    for seed in range(200):
        std, samples = seed_deviations(mean, ranges, rng=seed)
        assert samples.shape == (10, 5)
        assert np.all(np.abs(samples - mean) <= half + 1e-15)
        # a sample std of 10 values in [m - a, m + a] is at most a * sqrt(10 / 9)
        assert np.all(std <= half * math.sqrt(10 / 9) + 1e-15) and np.all(std > 0)
        stds.append(std)
    # on average close to the uniform's a / sqrt(3)
    np.testing.assert_allclose(np.mean(stds, axis=0), half / math.sqrt(3), rtol=0.08)
    a, _ = seed_deviations(mean, ranges, rng=5)
    b, _ = seed_deviations(mean, ranges, rng=np.random.default_rng(5))
    assert np.array_equal(a, b)


def test_seed_deviations_rejects_bad_ranges():
    with pytest.raises(ValueError, match="reaches 0"):
        seed_deviations([0.1, 0.06, 0.04, 0.2, 0.3], {"height": {"absolute": 0.05}})
    with pytest.raises(ValueError, match="unknown feature"):
        seed_deviations([0.1, 0.06, 0.04, 0.2, 0.3], {"colour": 0.1})
    with pytest.raises(ValueError):
        seed_deviations([0.1, 0.06, 0.04, 0.2, 0.3], {"size": -0.1})


def test_from_training_object():
    feats = dict(BOX, length=0.04, height=0.10)  # unsorted: sorted into l >= w >= h
    t = ObjectType.from_training_object(feats, "wood", grasps(), rng=1, name="box")
    np.testing.assert_array_equal(t.shape_mean, [0.10, 0.06, 0.04])
    assert (t.size_mean, t.weight_mean, t.material, t.n_objects) == (0.22, 0.30, "wood", 1)
    assert t.samples.shape == (10, 5) and t.objects.shape == (1, 5)
    np.testing.assert_allclose(t.stds(), np.std(t.samples, axis=0, ddof=1))
    np.testing.assert_allclose(t.shape_cov, np.cov(t.samples[:, :3], rowvar=False))
    assert len(t.pregrasps) == 3
    with pytest.raises(Exception, match="unknown material"):
        ObjectType.from_training_object(BOX, "cheese", [], rng=1)


def test_from_a_grasp_object():
    from gkb.objects import box_mesh, make_object

    obj = make_object(box_mesh((0.05, 0.12, 0.03)), name="plank", weight=0.2, material="metal", max_volume=1.1e-3)
    f = features_of(obj)
    assert [f["length"], f["width"], f["height"]] == pytest.approx([0.12, 0.05, 0.03])
    t = ObjectType.from_training_object(obj, rng=0)
    assert t.material == "metal" and t.name == "plank" and t.size_mean == pytest.approx(obj.size)


def test_to_dict_round_trip():
    t = ObjectType.from_training_object(BOX, "glass", grasps(4), rng=2, name="g", n_good_grasps=120)
    absorb(t, (0.11, 0.05, 0.04), 0.21, None)  # unknown weight: NaN in the rows
    d = t.to_dict()
    text = json.dumps(d, allow_nan=False)
    back = ObjectType.from_dict(json.loads(text))
    assert back.to_dict() == d
    assert np.array_equal(back.samples, t.samples, equal_nan=True)
    assert np.array_equal(back.pregrasps[2].X_OH, t.pregrasps[2].X_OH)
    assert back.n_good_grasps == 120
    for bad in (
        {**d, "shape_cov": [[1, 0], [0, 1]]},
        {**d, "material": "cheese"},
        {**d, "size_mean": "big"},
        {**d, "pregrasps": [{"X_OH": [0] * 15, "spread": 0, "forces": [1]}]},
        {k: v for k, v in d.items() if k != "shape_mean"},
        {**d, "samples": [[1, 2, 3]]},
    ):
        with pytest.raises(ValueError):
            ObjectType.from_dict(bad)


# ----------------------------------------------------------------------------------------
# classification


def test_shape_and_size_distances():
    t = handmade("a", (0.1, 0.05, 0.04), 0.2, shape_std=(0.01, 0.02, 0.005), size_std=0.05)
    # Mahalanobis with a diagonal covariance: the root of the summed squared z-scores
    assert shape_distance(t, (0.12, 0.05, 0.04)) == pytest.approx(2.0)
    assert shape_distance(t, (0.045, 0.07, 0.11)) == pytest.approx(math.sqrt(3))  # sorted first
    assert shape_distance(t, (0.1, 0.05, 0.04)) == 0.0
    assert size_distance(t, 0.3) == pytest.approx(2.0)
    # a correlated covariance: moving along the correlation costs less
    c = handmade("c", (0.1, 0.05, 0.04), 0.2)
    c.shape_cov = np.array([[1.0, 0.9, 0], [0.9, 1.0, 0], [0, 0, 1.0]]) * 1e-4
    assert shape_distance(c, (0.11, 0.06, 0.04)) < shape_distance(c, (0.11, 0.04, 0.04))


def test_nearest_type_shape_first_then_size():
    a = handmade("a", (0.10, 0.05, 0.05), 0.20)
    b = handmade("b", (0.10, 0.05, 0.05), 0.50)
    c = handmade("c", (0.20, 0.10, 0.02), 0.20)
    types = [a, b, c]
    # same shape as a and b: the size decides
    r = nearest_type(types, (0.10, 0.05, 0.05), 0.45)
    assert r.type is b and r.index == 1 and r.size_distance == pytest.approx(1.0)
    assert [x["shape_close"] for x in r.candidates] == [True, True, False]
    # c's shape, a's size: shape comes first
    r = nearest_type(types, (0.19, 0.10, 0.02), 0.20)
    assert r.type is c
    # a and b within the margin of each other in shape: size picks b
    r = nearest_type(types, (0.105, 0.05, 0.05), 0.5)
    assert r.type is b and r.shape_distance == pytest.approx(0.5)
    a2 = handmade("a2", (0.11, 0.05, 0.05), 0.5)
    r0 = nearest_type([a, a2], (0.102, 0.05, 0.05), 0.5, shape_margin=0.0)
    assert r0.type is a  # margin 0: the nearest shape, however the sizes are
    assert nearest_type([a, a2], (0.102, 0.05, 0.05), 0.5).type is a2
    assert nearest_type([], (0.1, 0.05, 0.05), 0.2) is None


# ----------------------------------------------------------------------------------------
# joining and absorbing


def test_would_join_close_object_and_absorb():
    t = ObjectType.from_training_object(BOX, "wood", grasps(), rng=3)
    ok, stds = would_join(t, (0.105, 0.058, 0.041), 0.23, 0.31)
    assert ok
    assert set(stds) == set(FEATURES)
    before = t.stds()
    absorb(t, (0.105, 0.058, 0.041), 0.23, 0.31)
    assert t.n_objects == 2 and t.samples.shape == (11, 5) and t.objects.shape == (2, 5)
    np.testing.assert_allclose(t.shape_mean, [0.1025, 0.059, 0.0405])
    assert t.weight_mean == pytest.approx(0.305) and t.size_mean == pytest.approx(0.225)
    np.testing.assert_allclose(t.stds(), [stds[f] for f in FEATURES])  # what would_join said
    np.testing.assert_allclose(t.stds(), np.std(t.samples, axis=0, ddof=1))
    assert np.all(np.abs(t.stds() - before) < 0.5 * before)


def test_outlier_does_not_join_and_makes_a_new_type():
    t = ObjectType.from_training_object(BOX, "wood", grasps(), rng=3)
    lwh, size, weight = (0.30, 0.06, 0.04), 0.66, 0.9
    check = join_check(t, lwh, size, weight)
    assert not check.joins
    assert check.ratios[check.worst] > 1.0 and check.worst in ("length", "size", "weight")
    ok, stds = would_join(t, lwh, size, weight)
    assert not ok and stds["length"] > DEFAULT_THRESHOLDS["length"] * check.means["length"]
    new = ObjectType.from_training_object(
        {"length": lwh[0], "width": lwh[1], "height": lwh[2], "size": size, "weight": weight}, "wood", [], rng=4
    )
    np.testing.assert_array_equal(new.shape_mean, lwh)
    assert (new.size_mean, new.weight_mean, new.n_objects) == (size, weight, 1)
    assert nearest_type([t, new], (0.29, 0.06, 0.04), 0.65).type is new


def test_join_rules():
    t = ObjectType.from_training_object(BOX, "wood", [], rng=3)
    close = ((0.1, 0.06, 0.04), 0.22)
    assert would_join(t, *close, 0.3)[0]
    assert not would_join(t, *close, 0.3, material="metal")[0]
    assert would_join(t, *close, 0.3, material="Wood")[0]
    # an unknown weight is left out of the test, a very different one fails it
    assert would_join(t, *close, None)[0]
    assert not would_join(t, *close, 3.0)[0]
    # absolute thresholds, in the features' units
    assert not would_join(t, *close, 0.3, {"length": {"absolute": 1e-4}})[0]
    assert would_join(t, *close, 3.0, {"weight": {"absolute": 10.0}})[0]
    with pytest.raises(ValueError, match="unknown feature"):
        would_join(t, *close, 0.3, {"colour": 0.1})


def test_join_a_handmade_type_without_samples():
    t = handmade("h", (0.10, 0.05, 0.04), 0.2, shape_std=(0.01, 0.005, 0.004), size_std=0.02, weight=0.2)
    ok, stds = would_join(t, (0.10, 0.05, 0.04), 0.2, 0.2)
    assert ok and stds["length"] < 0.01  # an object at the mean narrows the distribution
    assert not would_join(t, (0.2, 0.05, 0.04), 0.4, 0.2)[0]
    absorb(t, (0.12, 0.05, 0.04), 0.2, 0.2)
    assert t.n_objects == 2 and t.shape_mean[0] == pytest.approx(0.11)


# ----------------------------------------------------------------------------------------
# force table


def test_force_table_bins_and_fallbacks():
    ft = ForceTable.learn(
        [(0.03, "wood", 2.0), (0.04, "wood", 4.0), (0.045, "wood", 3.0), (0.5, "wood", 9.0), (0.15, "glass", 6.0)]
    )
    assert ft.lookup(0.02, "wood") == (3.0, "bin")  # median of 2, 4, 3
    # wood bin [0.1, 0.2) is empty: the nearest wood bins are [0, .05) (2 away) and [.4, .8)
    # (2 away): the heavier wins the tie
    assert ft.lookup(0.15, "wood") == (9.0, "nearest bin")
    assert ft.lookup(0.07, "wood") == (3.0, "nearest bin")
    # no metal at all: the other materials in the same bin, scaled by friction
    f, source = ft.lookup(0.15, "metal")
    assert source == "other material"
    assert f == pytest.approx(6.0 * get_material("glass").friction / get_material("metal").friction)
    # no material in the bin: the nearest bin any material has
    f, source = ft.lookup(1.5, "rubber")
    assert source == "other material"
    assert f == pytest.approx(9.0 * get_material("wood").friction / get_material("rubber").friction)
    assert ForceTable(default_force=7.5).lookup(0.1, "wood") == (7.5, "default")
    assert ft.bin_of(0.05) == 1 and ft.bin_of(100.0) == ft.n_bins - 1


def test_force_table_dict_round_trip_and_errors():
    ft = ForceTable([0.0, 0.1, 1.0], default_force=5.0)
    ft.add(0.05, "plastic", 3.3)
    ft.add(5.0, "metal", 12.0)
    d = json.loads(json.dumps(ft.to_dict(), allow_nan=False))
    back = ForceTable.from_dict(d)
    assert back == ft and back.edges == (0.0, 0.1, 1.0)
    inf = ForceTable()
    assert ForceTable.from_dict(json.loads(json.dumps(inf.to_dict(), allow_nan=False))).edges[-1] == math.inf
    for bad in (
        {"edges": [0.0, 0.0]},
        {"edges": [0.0, 1.0], "cells": [{"material": "wood", "bin": 3, "forces": [1.0]}]},
        {"edges": [0.0, 1.0], "cells": [{"material": "wood", "bin": 0, "forces": [-1.0]}]},
        {"edges": [0.0, 1.0], "cells": [{"material": "cheese", "bin": 0, "forces": [1.0]}]},
        {"cells": []},
    ):
        with pytest.raises(ValueError):
            ForceTable.from_dict(bad)
    with pytest.raises(ValueError):
        ft.add(0.1, "wood", float("nan"))


def test_default_thresholds_sit_above_the_seeding_level():
    # an object identical to the training object joins its type whatever the seeding draws
    for seed in range(100):
        t = ObjectType.from_training_object(BOX, "wood", [], rng=seed)
        assert would_join(t, (0.10, 0.06, 0.04), 0.22, 0.30)[0], seed
