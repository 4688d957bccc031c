"""Building the knowledge base (gkb.train, the train/show/export/import tasks), on the real
MuJoCo backend with real meshes: the training set, the search into a store, bad input, a
failure mid-training, the CLI round trip and a sweep into one store."""

from __future__ import annotations

import json
import logging
import math
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from gkb.catalog import build_object
from gkb.errors import ConfigError
from gkb.hold import HoldConfig
from gkb.plugins import available_backends
from gkb.resources import conf_dir
from gkb.search import SearchConfig, least_holding_force, search
from gkb.store import SCHEMA_VERSION, GraspStore
from gkb.train import ClusterConfig, TrainConfig, load_training_set, train_object, train_set, training_specs

from clihelp import gkb, one_line_error
from test_store_input import lock  # noqa: F401  (a fixture)

pytestmark = pytest.mark.skipif("mujoco" not in available_backends(), reason="needs the MuJoCo backend")

#: A search about 4x cheaper than the default (every second retreat step, 30 deg spreads):
#: enough good grasps on the cube to cluster.
QUICK = ["search.retreat_step=0.01", "search.max_steps=13", "search.spread_step_deg=30"]


def quick_search(**kw) -> SearchConfig:
    return SearchConfig(retreat_step=0.01, max_steps=13, spread_step_deg=30.0, **kw)


def paper() -> dict:
    return yaml.safe_load((conf_dir() / "train" / "paper.yaml").read_text())


def write_blocks(folder: Path, entries: list[dict]) -> Path:
    """A user's training YAML of STL meshes (boxes of the given extents)."""
    objects = []
    for e in entries:
        e = dict(e)
        if "extents" in e:
            path = folder / f"{e['name']}.stl"
            trimesh.creation.box(extents=e.pop("extents")).export(path)
            e["mesh"] = path.name
        objects.append(e)
    path = folder / "objects.yaml"
    path.write_text(yaml.safe_dump({"objects": objects}))
    return path


def store_dump(path) -> dict:
    """Every row of every table (the store's whole content)."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")]
        return {t: con.execute(f"SELECT * FROM {t} ORDER BY 1, 2").fetchall() for t in tables}
    finally:
        con.close()


@pytest.fixture(scope="module")
def mujoco(hand):
    from gkb.plugins import create_simulator

    with create_simulator("mujoco", hand, {}) as sim:
        yield sim


@pytest.fixture(scope="module")
def cube(hand):
    spec = training_specs([e for e in paper()["objects"] if e["name"] == "fig3_wood_cube"])[0]
    return build_object(spec, hand)


# ----------------------------------------------------------------------------------------
# the training set


def test_paper_training_set_is_the_papers_and_fits_the_hand(hand):
    specs, settings, _ = load_training_set(TrainConfig(**{k: v for k, v in paper().items()}))
    by = {s.name: s for s in specs}
    assert len(specs) == 8
    inch = 0.0254
    t1, t2, t4 = by["type1_plastic_box"], by["type2_wood_box"], by["type4_glass_box"]
    assert np.allclose(t1.extents, np.array([2, 1, 5]) * inch) and (t1.material, t1.weight) == ("plastic", 0.152)
    assert np.allclose(t2.extents, np.array([2, 2, 7]) * inch) and (t2.material, t2.weight) == ("wood", 0.407)
    t3 = by["type3_metal_cylinder"]
    assert np.isclose(2 * t3.radius, 3 * inch) and np.isclose(t3.height, 4 * inch)
    assert (t3.material, t3.weight) == ("metal", 0.190)
    assert np.allclose(t4.extents, np.array([2, 2, 3]) * inch) and (t4.material, t4.weight) == ("glass", 0.260)
    fig3 = {n: (by[n].material, by[n].weight) for n in by if n.startswith("fig3")}
    assert fig3 == {"fig3_metal_cylinder": ("metal", 0.15), "fig3_wood_cube": ("wood", 0.3),
                    "fig3_glass_box": ("glass", 0.6), "fig3_plastic_rod": ("plastic", 0.05)}
    opening = hand.max_graspable_extents[0]
    for s in specs:  # the two smaller sides fit between the open pads
        lwh = sorted(s.extents) if s.shape == "box" else sorted([2 * s.radius, 2 * s.radius, s.height])
        assert lwh[1] < opening, s.name
    settings.validate()


def test_search_defaults_match_the_config():
    doc = yaml.safe_load((conf_dir() / "search" / "default.yaml").read_text())
    assert SearchConfig(**doc) == SearchConfig()


def test_user_yaml_of_meshes(tmp_path, hand):
    path = write_blocks(tmp_path, [{"name": "blk", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood",
                                    "com": [0.0, 0.0, 0.01], "scale": 1.0}])
    specs, _, source = load_training_set(TrainConfig(file=str(path)), cwd="/")
    assert source == str(path) and specs[0].shape == "mesh" and specs[0].mesh == str(tmp_path / "blk.stl")
    assert specs[0].com == [0.0, 0.0, 0.01]


@pytest.mark.parametrize(
    "entry, needle",
    [
        ({"name": "gone", "mesh": "nothere.obj", "weight": 0.2, "material": "wood"}, "mesh file"),
        ({"name": "odd", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "unobtanium"},
         "unknown material 'unobtanium'"),
        ({"name": "light", "extents": [0.05, 0.04, 0.09], "weight": 0, "material": "wood"}, "weight must be a number > 0"),
        ({"name": "neg", "extents": [0.05, 0.04, 0.09], "weight": -0.1, "material": "wood"}, "weight must be a number > 0"),
        ({"name": "unweighed", "extents": [0.05, 0.04, 0.09], "material": "wood"}, "needs a weight"),
        ({"name": "bare", "extents": [0.05, 0.04, 0.09], "weight": 0.2}, "needs a material"),
        ({"name": "typo", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood", "mass": 1}, "unknown keys"),
        ({"name": "blk", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood"}, "used by entry 1"),
        ({"name": "huge", "extents": [50, 40, 90], "weight": 0.2, "material": "wood"}, "millimetres"),
        ({"name": "crate", "extents": [0.5, 0.4, 0.3], "weight": 2.0, "material": "wood"},
         "larger than the barrett hand can grasp"),
        ({"name": "grain", "extents": [0.008, 0.006, 0.005], "weight": 0.001, "material": "wood"},
         "shorter than the 15 mm the barrett hand can hold"),
        ({"name": [1, 2], "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood"},
         "name must be a non-empty text, got [1, 2]"),
        ({"name": " ", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood"}, "name must be a non-empty"),
        ({"name": "here", "mesh": ".", "weight": 0.2, "material": "wood"}, "is a directory"),
        ({"name": "both", "shape": "cylinder", "radius": 0.02, "height": 0.1, "mesh": "blk.stl", "weight": 0.2,
          "material": "wood"}, "gives both shape 'cylinder' and a mesh: one or the other"),
    ],
)
def test_bad_training_yaml_fails_before_any_training(tmp_path, hand, monkeypatch, entry, needle):
    import gkb.search

    path = write_blocks(tmp_path, [{"name": "blk", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood"},
                                   entry])

    def no_search(*a, **k):
        raise AssertionError("a search ran")

    monkeypatch.setattr(gkb.search, "search", no_search)
    store = tmp_path / "kb.sqlite"
    with pytest.raises(ConfigError) as err:
        train_set(TrainConfig(file=str(path)), backend="mujoco", hand=hand, store_path=store)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg and "entry 2" in msg and str(path) in msg, msg
    assert not store.exists()


def test_a_store_that_cannot_be_written_fails_before_any_training(tmp_path, hand, monkeypatch, lock):
    import gkb.search
    from gkb.store import GraspStore, StoreError

    store = tmp_path / "kb.sqlite"
    GraspStore(store).close()
    before = store.read_bytes()
    lock(store)

    def no_search(*a, **k):
        raise AssertionError("a search ran")

    monkeypatch.setattr(gkb.search, "search", no_search)
    with pytest.raises(StoreError, match="kb.sqlite"):
        train_set([{"name": "blk", "shape": "box", "extents": [0.05, 0.04, 0.09], "weight": 0.2, "material": "wood"}],
                  backend="mujoco", hand=hand, store_path=store)
    assert store.read_bytes() == before


def test_bad_training_yaml_on_the_command_line(tmp_path):
    path = write_blocks(tmp_path, [{"name": "blk", "extents": [0.05, 0.04, 0.09], "weight": -1, "material": "wood"}])
    r = gkb("+sim=mujoco", "task=train", f"train.file={path}", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "training object 'blk' (entry 1")
    assert not (tmp_path / "gkb.sqlite").exists()
    r = gkb("+sim=mujoco", "task=train", "train.only=[nosuch]", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "train.only: no object 'nosuch'")
    r = gkb("task=train", "train.ranges.size=1.5", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "train.ranges.size")


# ----------------------------------------------------------------------------------------
# training


def test_least_holding_force_with_a_hint_is_the_same(mujoco, cube):
    mujoco.load_object(cube)
    r = search(mujoco, cube, quick_search(hold_check=False), stop_at_first=True)
    g = r.grasps[0]
    out = mujoco.execute(mujoco.X_WO @ g.X_OH, g.spread, np.full(3, 20.0))
    forces = SearchConfig().forces()
    hold = HoldConfig()
    plain, n_plain = least_holding_force(mujoco, out, forces, hold)
    assert plain is not None
    for hint in (0, 3, int(plain) - 1, 10, len(forces) - 1):
        f, n = least_holding_force(mujoco, out, forces, hold, hint)
        assert f == plain, hint
    right = int(np.searchsorted(forces, plain - 1e-9))
    assert least_holding_force(mujoco, out, forces, hold, right)[1] <= 2


def test_train_object_gives_a_type(mujoco, cube):
    res = train_object(mujoco, cube, SearchConfig(), HoldConfig(), ClusterConfig(), rng=0)
    t = res.type
    assert res.n_good == t.n_good_grasps and res.n_good >= 50  # Table III: 72 on this machine
    assert 10 <= len(t.pregrasps) <= 15 and res.condense["k"] * res.condense["m"] >= len(t.pregrasps)
    assert res.executed > 0 and res.throughput > 0 and 0 < res.first_good_s < res.search_s <= res.train_s
    assert t.material == "wood" and math.isclose(t.weight_mean, 0.3) and np.allclose(t.shape_mean, 0.07, atol=1e-6)
    assert t.samples.shape == (10, 5) and np.all(t.stds() > 0)
    # every pregrasp (kept in the box frame B) holds with its recorded (least) force, and one newton less does not
    hold = HoldConfig()
    for g in t.pregrasps[:3]:
        out = mujoco.execute(mujoco.X_WO @ cube.obb.X_OB @ g.X_OH, g.spread, np.full(3, 20.0))
        assert out.epsilon >= SearchConfig().epsilon_threshold
        assert mujoco.hold(out, g.forces, hold).held
        if g.forces[0] > 1.0:
            assert not mujoco.hold(out, g.forces - 1.0, hold).held
    assert res.force == float(np.median(res.least_forces))


def test_train_a_type_into_a_store_and_read_it_back(tmp_path, hand):
    path = write_blocks(tmp_path, [{"name": "block", "extents": [0.07, 0.05, 0.05], "weight": 0.25,
                                    "material": "wood"}])
    store = tmp_path / "kb.sqlite"
    res = train_set(TrainConfig(file=str(path)), backend="mujoco", hand=hand, store_path=store,
                    search_cfg=quick_search(), run_config={"note": "test"})
    [r] = res.results
    assert r.type_id == 1 and res.run_id == 1 and not res.warnings
    with GraspStore(store, readonly=True) as s:
        [t] = s.types()
        assert t.to_dict() == {**r.type.to_dict(), "id": 1}
        assert t.name == "block" and t.n_good_grasps == r.n_good and 10 <= len(t.pregrasps) <= 15
        ft = s.force_table()
        assert ft.lookup(0.25, "wood") == (r.force, "bin") and ft.cells() == {("wood", 3): [r.force]}
        [run] = s.runs()
        assert run["task"] == "train" and run["backend"] == "mujoco" and run["finished"] is not None
        assert run["source"] == str(path) and run["config"] == {"note": "test"}
        assert s.summary_rows()[0]["n_good_grasps"] == r.n_good
    # trained again: skipped by name (train.existing=skip), or added as a second type
    from gkb.train import LogProgress

    seen = []

    class Lines(logging.Handler):
        def emit(self, record):
            seen.append(record.getMessage())

    lines = logging.getLogger("gkb.test.progress")
    lines.addHandler(Lines())
    lines.setLevel(logging.INFO)
    again = train_set(TrainConfig(file=str(path)), backend="mujoco", hand=hand, store_path=store,
                      search_cfg=quick_search(), progress=LogProgress(logger=lines))
    assert again.results[0].skipped and again.run_id is None
    # one line for the skipped object, no "training" line before it
    assert seen == ["[1/1] block: the store has a type of this name already: not trained "
                    "(train.existing=add trains it again)"], seen
    more = train_set(TrainConfig(file=str(path), existing="add"), backend="mujoco", hand=hand, store_path=store,
                     search_cfg=quick_search())
    assert more.results[0].type_id == 2 and more.run_id == 2
    with GraspStore(store, readonly=True) as s:
        assert s.count_types() == 2 and s.force_table().cells() == {("wood", 3): [r.force, r.force]}


def test_an_object_without_a_good_grasp_warns_and_stores_nothing(tmp_path, hand, caplog):
    path = write_blocks(tmp_path, [{"name": "block", "extents": [0.07, 0.05, 0.05], "weight": 0.25,
                                    "material": "wood"}])
    store = tmp_path / "kb.sqlite"
    with GraspStore(store):
        pass
    before = store_dump(store)
    res = train_set(TrainConfig(file=str(path)), backend="mujoco", hand=hand, store_path=store,
                    search_cfg=quick_search(epsilon_threshold=10.0))
    assert res.results[0].type is None and res.run_id is None
    assert "no grasp of block passed epsilon >= 10" in res.warnings[0]
    assert any(r.levelname == "WARNING" and "no type stored" in r.getMessage() for r in caplog.records)
    assert store_dump(store) == before


class _Injected(RuntimeError):
    pass


def test_a_failure_after_the_search_leaves_the_store_as_it_was(tmp_path, hand, monkeypatch):
    import gkb.train as train_mod

    path = write_blocks(tmp_path, [{"name": "block", "extents": [0.07, 0.05, 0.05], "weight": 0.25, "material": "wood"},
                                   {"name": "slab", "extents": [0.08, 0.06, 0.03], "weight": 0.2, "material": "glass"}])
    store = tmp_path / "kb.sqlite"
    train_set(TrainConfig(file=str(path), only=["block"]), backend="mujoco", hand=hand, store_path=store,
              search_cfg=quick_search())
    before = store_dump(store)
    searched = []
    real_condense = train_mod.condense_grasps

    def boom(grasps, *a, **k):
        searched.append(len(grasps))
        raise _Injected("killed after the search")

    monkeypatch.setattr(train_mod, "condense_grasps", boom)
    with pytest.raises(_Injected):
        train_set(TrainConfig(file=str(path), existing="add"), backend="mujoco", hand=hand, store_path=store,
                  search_cfg=quick_search())
    assert searched and searched[0] > 0  # the search ran and found grasps
    assert store_dump(store) == before
    monkeypatch.setattr(train_mod, "condense_grasps", real_condense)
    with GraspStore(store) as s:
        assert s.con.execute("PRAGMA integrity_check").fetchone()[0] == "ok" and s.count_types() == 1


def test_a_training_killed_mid_search_keeps_only_whole_types(tmp_path):
    """SIGKILL while the second object is searched: the first type is whole, nothing else."""
    path = write_blocks(tmp_path, [{"name": "block", "extents": [0.07, 0.05, 0.05], "weight": 0.25, "material": "wood"},
                                   {"name": "slab", "extents": [0.08, 0.06, 0.03], "weight": 0.2, "material": "glass"}])
    cmd = [sys.executable, "-m", "gkb", "+sim=mujoco", "task=train", f"train.file={path}", "train.progress=log",
           "hydra.run.dir=run", *QUICK]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = []
    try:
        deadline = time.monotonic() + 240
        for line in p.stdout:
            seen.append(line)
            if "[2/2] training slab" in line:
                time.sleep(0.3)  # inside the search
                p.send_signal(signal.SIGKILL)
                break
            assert time.monotonic() < deadline
    finally:
        p.kill()
        p.wait(30)
    assert any("[2/2] training slab" in l for l in seen), "".join(seen)
    assert p.returncode == -signal.SIGKILL
    with GraspStore(tmp_path / "gkb.sqlite") as s:
        assert s.con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        [t] = s.types()
        assert t.name == "block" and 1 <= len(t.pregrasps) <= 15 and t.samples.shape == (10, 5)
        [run] = s.runs()
        assert run["finished"] is None  # the run is recorded with its first type, never finished
        assert len(s.force_table()) == 1


# ----------------------------------------------------------------------------------------
# the tasks on the command line


def _types(doc: dict) -> list[dict]:
    return [{k: v for k, v in t.items() if k not in ("id", "run_id")} for t in doc["types"]]


def test_train_show_export_import_round_trip(tmp_path):
    r = gkb("+sim=mujoco", "task=train", "train.only=[fig3_wood_cube]", "hydra.run.dir=run", *QUICK, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "fig3_wood_cube" in r.stdout and "1 type into" in r.stdout
    doc = json.loads((tmp_path / "run" / "train.json").read_text())
    [o] = doc["objects"]
    assert o["type_id"] == 1 and o["n_good_grasps"] > 0 and o["time_s"]["train"] > 0

    r = gkb("task=show", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for word in ("Table I", "Table II", "Table III", "fig3_wood_cube", "wood", "300", "2.76", "Force look-up table"):
        assert word in r.stdout, (word, r.stdout)  # 70 mm = 2.76 in
    assert str(o["n_good_grasps"]) in r.stdout

    r = gkb("task=export", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    exported = json.loads((tmp_path / "kb.json").read_text())
    assert exported["format"] == "gkb-store" and len(exported["types"]) == 1
    assert exported["force_table"]["cells"] and exported["types"][0]["pregrasps"]

    r = gkb("task=import", "path=kb.json", "store.path=copy.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = gkb("task=export", "path=copy.json", "store.path=copy.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    copy = json.loads((tmp_path / "copy.json").read_text())
    assert _types(copy) == _types(exported) and copy["force_table"] == exported["force_table"]

    r = gkb("task=import", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)  # into the same store: skipped
    assert r.returncode == 0 and "(1 type now); skipped 1 the store has by name already" in r.stdout, r.stderr
    r = gkb("task=import", "path=kb.json", "task.existing=add", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "added 1 object type from" in r.stdout and "(2 types now)" in r.stdout, r.stderr
    r = gkb("task=import", "path=kb.json", "task.replace=true", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "(1 type now)" in r.stdout, r.stderr


@pytest.mark.parametrize("content", [b"not a database at all" * 10, b"SQLite format 3\x00" + b"\x07" * 4000])
def test_a_bad_store_file_is_one_line_and_untouched(tmp_path, content):
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(content)
    (tmp_path / "kb.json").write_text(json.dumps({"format": "gkb-store", "schema_version": 1, "types": []}))
    for args in (["task=show"], ["task=export", "path=out.json"], ["task=import", "path=kb.json"],
                 ["+sim=mujoco", "task=train", "train.only=[fig3_wood_cube]"]):
        r = gkb(*args, "store.path=bad.sqlite", "hydra.run.dir=run", cwd=tmp_path)
        one_line_error(r, "gkb store")
        assert bad.read_bytes() == content and not (tmp_path / "out.json").exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.sqlite", "kb.json", "run"]


def test_a_newer_store_and_bad_exports(tmp_path):
    newer = tmp_path / "newer.sqlite"
    with GraspStore(newer) as s:
        s.con.execute("PRAGMA user_version = 99")
    content = newer.read_bytes()
    r = gkb("task=show", "store.path=newer.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "newer than this gkb")
    assert newer.read_bytes() == content
    r = gkb("task=show", "store.path=missing.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "does not exist")
    r = gkb("task=export", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "needs path=FILE")
    (tmp_path / "bad.json").write_text("{not json")
    r = gkb("task=import", "path=bad.json", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "is not JSON")
    assert not (tmp_path / "gkb.sqlite").exists()  # a failed import into a new store creates nothing


def test_a_sweep_of_two_workers_trains_one_store(tmp_path):
    r = gkb("-m", "+sim=mujoco", "task=train", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
            "train.only=fig3_wood_cube,type4_glass_box", "train.progress=auto", "hydra.sweep.dir=sweep", *QUICK,
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "|" not in r.stderr.replace("[HYDRA]", "")  # no progress bar in a sweep: log lines
    with GraspStore(tmp_path / "gkb.sqlite", readonly=True) as s:
        assert sorted(t.name for t in s.types()) == ["fig3_wood_cube", "type4_glass_box"]
        assert len(s.runs()) == 2 and all(run["finished"] for run in s.runs())
        assert {m for m, _ in s.force_table().cells()} == {"wood", "glass"}


def _open_at_once(path, barrier, q):
    from gkb.train import open_store

    barrier.wait(30)
    try:
        open_store(path, 20).close()
        q.put("ok")
    except Exception as exc:  # reported to the parent
        q.put(str(exc))


def test_sweep_jobs_racing_to_create_one_store_all_open_it(tmp_path):
    """SQLite answers "database is locked" at once (no busy wait) to a process switching a
    store to WAL mode while another creates it; open_store waits that out."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    for i in range(12):
        path = str(tmp_path / f"kb{i}.sqlite")
        barrier, q = ctx.Barrier(3), ctx.Queue()
        procs = [ctx.Process(target=_open_at_once, args=(path, barrier, q)) for _ in range(3)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(60)
        assert [q.get(timeout=10) for _ in procs] == ["ok"] * 3
        with GraspStore(path, readonly=True) as s:
            assert s.schema_version == SCHEMA_VERSION


def test_a_training_mesh_may_name_a_file_shipped_with_gkb():
    from gkb.resources import assets_dir
    from gkb.train import training_specs

    [spec] = training_specs([{"mesh": "assets://objects/novel/flask.obj", "weight": 0.25, "material": "glass"}])
    assert spec.name == "flask" and Path(spec.mesh) == (assets_dir() / "objects/novel/flask.obj").resolve()
    with pytest.raises(ConfigError, match="does not name a file in gkb's assets"):
        training_specs([{"mesh": "assets://../outside.obj", "weight": 0.25, "material": "glass"}])
