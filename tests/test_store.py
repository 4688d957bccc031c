"""The SQLite grasp store (gkb.store): round trips, transactions, concurrency, bad files."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sqlite3

import numpy as np
import pytest

from gkb.errors import GkbError
from gkb.gkbtypes import ForceTable, ObjectType, absorb
from gkb.grasp import Grasp
from gkb.store import SCHEMA_VERSION, GraspStore, StoreError


def make_grasps(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        X = np.eye(4)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        X[:3, :3] = q
        X[:3, 3] = rng.normal(scale=0.1, size=3)
        joints = None if i == 1 else rng.uniform(0, 2, 8)
        out.append(Grasp(X, float(rng.uniform(0, 3)), rng.uniform(1, 10, 3), joints, float(rng.uniform()), float(rng.uniform())))
    return out


def make_type(i=0, n_grasps=5):
    rng = np.random.default_rng(100 + i)
    feats = {
        "length": float(rng.uniform(0.08, 0.2)),
        "width": float(rng.uniform(0.04, 0.08)),
        "height": float(rng.uniform(0.01, 0.04)),
        "size": float(rng.uniform(0.1, 0.9)),
        "weight": float(rng.uniform(0.05, 0.6)),
    }
    return ObjectType.from_training_object(
        feats, ["wood", "metal", "glass", "plastic"][i % 4], make_grasps(n_grasps, i), rng=i, name=f"type {i}",
        n_good_grasps=100 + i,
    )


def assert_same_type(a: ObjectType, b: ObjectType):
    """Equal to the bit: every array compared exactly (NaN where NaN)."""
    assert (a.name, a.material, a.n_objects, a.n_good_grasps) == (b.name, b.material, b.n_objects, b.n_good_grasps)
    for x, y in (
        (a.shape_mean, b.shape_mean),
        (a.shape_cov, b.shape_cov),
        (a.samples, b.samples),
        (a.objects, b.objects),
        (np.array([a.size_mean, a.size_std, a.weight_mean, a.weight_std]),
         np.array([b.size_mean, b.size_std, b.weight_mean, b.weight_std])),
    ):
        assert x.dtype == y.dtype == np.float64
        assert np.array_equal(x, y, equal_nan=True)
    assert len(a.pregrasps) == len(b.pregrasps)
    for g, h in zip(a.pregrasps, b.pregrasps):
        assert np.array_equal(g.X_OH, h.X_OH) and np.array_equal(g.forces, h.forces)
        assert (g.joints is None) == (h.joints is None)
        if g.joints is not None:
            assert np.array_equal(g.joints, h.joints)
        assert (g.spread, g.epsilon, g.volume) == (h.spread, h.epsilon, h.volume)


def table_counts(path):
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return {t: con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("types", "pregrasps", "type_samples", "runs", "force_table")}
    finally:
        con.close()


# ----------------------------------------------------------------------------------------
# round trips


def test_new_store_schema(tmp_path):
    path = tmp_path / "gkb.db"
    with GraspStore(path) as store:
        assert store.schema_version == SCHEMA_VERSION
        meta = store.meta()
        assert meta["application"] == "gkb" and meta["schema_version"] == str(SCHEMA_VERSION)
        assert store.con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.con.execute("PRAGMA busy_timeout").fetchone()[0] >= 1000
        assert store.types() == [] and len(store.force_table()) == 0
    # any SQLite client reads it
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.close()


def test_types_round_trip_exactly(tmp_path):
    path = tmp_path / "gkb.db"
    t0, t1 = make_type(0), make_type(1)
    absorb(t1, (0.1, 0.05, 0.03), 0.3, None)  # unknown weight: NULL in the store, NaN back
    with GraspStore(path) as store:
        id0, id1 = store.add_type(t0), store.add_type(t1)
        assert (id0, id1) == (1, 2) and t0.id is None  # the argument is left alone
    with GraspStore(path) as store:
        back = store.types()
        assert [t.id for t in back] == [1, 2]
        assert_same_type(back[0], t0)
        assert_same_type(back[1], t1)
        assert_same_type(store.get_type(2), t1)
        assert store.count_types() == 2


def test_replace_and_delete(tmp_path):
    with GraspStore(tmp_path / "gkb.db") as store:
        t = make_type(0)
        t.id = store.add_type(t)
        other = store.add_type(make_type(1))
        absorb(t, (0.1, 0.05, 0.03), 0.3, 0.2, pregrasps=make_grasps(2, 9))
        store.replace_type(t)
        assert_same_type(store.get_type(t.id), t)
        assert len(store.get_type(t.id).pregrasps) == 2
        store.delete_type(t.id)
        assert [x.id for x in store.types()] == [other]
        assert table_counts(store.path)["pregrasps"] == 5  # cascaded
        with pytest.raises(StoreError, match="no object type"):
            store.get_type(t.id)
        with pytest.raises(StoreError, match="no object type"):
            store.delete_type(t.id)
        with pytest.raises(StoreError, match="no object type"):
            store.replace_type(t)
        with pytest.raises(StoreError, match="has no id"):
            store.replace_type(make_type(3))
        assert store.add_type(make_type(2)) == 3  # ids are not reused


def test_invalid_type_is_refused(tmp_path):
    with GraspStore(tmp_path / "gkb.db") as store:
        t = make_type(0)
        t.shape_mean = np.array([np.nan, 0.1, 0.1])
        with pytest.raises(StoreError, match="invalid"):
            store.add_type(t)
        assert store.types() == []


def test_force_table_runs_and_summary(tmp_path):
    path = tmp_path / "gkb.db"
    with GraspStore(path) as store:
        ft = ForceTable.learn([(0.03, "wood", 2.0), (0.3, "glass", 9.1), (0.35, "glass", 9.8)])
        store.set_force_table(ft)
        run = store.start_run(task="train", backend="pybullet", hand="barrett", source="box.yaml", config={"seed": 0})
        store.add_type(make_type(0), run_id=run)
        store.finish_run(run)
    with GraspStore(path, readonly=True) as store:
        assert store.force_table() == ft
        assert store.force_table().lookup(0.32, "glass") == (pytest.approx(9.45), "bin")
        (r,) = store.runs()
        assert (r["id"], r["backend"], r["config"], r["pid"]) == (run, "pybullet", {"seed": 0}, os.getpid())
        assert r["finished"] is not None
        (row,) = store.summary_rows()
        assert row["n_good_grasps"] == 100 and row["n_pregrasps"] == 5 and len(row["forces"]) == 3
        json.dumps(store.summary_rows(), allow_nan=False)
        with pytest.raises(StoreError, match="read-only"):
            store.add_type(make_type(1))


def test_export_import_round_trip(tmp_path):
    src = tmp_path / "a.db"
    with GraspStore(src) as store:
        run = store.start_run(backend="mujoco")
        for i in range(3):
            store.add_type(make_type(i), run_id=run if i else None)
        store.delete_type(1)  # ids 2, 3 remain
        store.set_force_table(ForceTable.learn([(0.1, "metal", 4.7)]))
        out = store.export_json(tmp_path / "gkb.json")
        original = store.to_dict()
    doc = json.loads(out.read_text())
    assert doc["format"] == "gkb-store" and [t["id"] for t in doc["types"]] == [2, 3]
    assert not list(tmp_path.glob(".gkb.json.*"))  # no temporary file left
    with GraspStore(tmp_path / "b.db") as copy:
        assert copy.import_json(out, replace=True) == [2, 3]
        again = copy.to_dict()
        for key in ("exported", "created"):
            again.pop(key), original.pop(key, None)
        assert again == original
        for a, b in zip(GraspStore(src).types(), copy.types()):
            assert_same_type(a, b)
        # by default the types the store has by name are skipped, their evidence not counted again
        assert copy.import_json(out) == [] and copy.count_types() == 2 and len(copy.runs()) == 1
        assert copy.force_table().cells()[("metal", 2)] == [4.7]
        # existing='add' adds them anyway with new ids, runs renumbered, force results pooled
        assert copy.import_json(out, existing="add") == [4, 5]
        assert copy.count_types() == 4 and len(copy.runs()) == 2
        assert copy.force_table().cells()[("metal", 2)] == [4.7, 4.7]
        assert copy.get_type(5).to_dict()["samples"] == copy.get_type(3).to_dict()["samples"]


@pytest.mark.parametrize(
    "content, match",
    [
        ("not json {", "not JSON"),
        ('{"format": "something else"}', "not a gkb store export"),
        ('{"format": "gkb-store", "schema_version": 99, "types": []}', "newer"),
        ('{"format": "gkb-store", "schema_version": 2, "types": {}}', "'types' must be a list"),
        ("BAD_GRASP", "type id 1 .type 0."),
        ("BAD_RUN", "run_id"),
    ],
)
def test_bad_import_leaves_the_store_unchanged(tmp_path, content, match):
    path = tmp_path / "gkb.db"
    with GraspStore(path) as store:
        store.add_type(make_type(0))
        store.export_json(tmp_path / "good.json")
        before = store.to_dict()
        doc = json.loads((tmp_path / "good.json").read_text())
        if content == "BAD_GRASP":
            bad = json.loads(json.dumps(doc["types"][0]))
            bad["pregrasps"][3]["X_OH"] = [[1, 0, 0], [0, 1, 0]]
            doc["types"].append(bad)
            content = json.dumps(doc)
        elif content == "BAD_RUN":
            doc["types"][0]["run_id"] = 42
            content = json.dumps(doc)
        (tmp_path / "bad.json").write_text(content)
        with pytest.raises(StoreError, match=match) as err:
            store.import_json(tmp_path / "bad.json", replace=True)
        assert "bad.json" in str(err.value) and "\n" not in str(err.value)
        after = store.to_dict()
        before.pop("exported"), after.pop("exported")
        assert after == before


# ----------------------------------------------------------------------------------------
# transactions


class _Boom(RuntimeError):
    pass


def test_failure_mid_add_type_writes_nothing(tmp_path, monkeypatch):
    import gkb.store as store_mod

    path = tmp_path / "gkb.db"
    with GraspStore(path) as store:
        store.add_type(make_type(0))
        before = table_counts(path)
        real = store_mod._pregrasp_row
        calls = []

        def failing(*args):
            calls.append(1)
            if len(calls) == 3:  # the type row is in, two pregrasps built: fail
                raise _Boom("simulated failure")
            return real(*args)

        monkeypatch.setattr(store_mod, "_pregrasp_row", failing)
        with pytest.raises(_Boom):
            store.add_type(make_type(1))
        assert table_counts(path) == before
        t = store.get_type(1)
        t.name = "changed"
        calls.clear()
        with pytest.raises(_Boom):
            store.replace_type(t)
        assert store.get_type(1).name == "type 0" and table_counts(path) == before
        monkeypatch.setattr(store_mod, "_pregrasp_row", real)
        assert store.add_type(make_type(1)) == 2  # the store still works


def _killed_mid_write(path):
    import gkb.store as store_mod

    real = store_mod._pregrasp_row

    def die(type_id, rank, g):
        if rank == 3:
            os._exit(3)  # killed with the transaction open: no rollback, no close
        return real(type_id, rank, g)

    store_mod._pregrasp_row = die
    store = GraspStore(path)
    store.add_type(make_type(7))


def test_kill_mid_add_type_leaves_the_store_as_it_was(tmp_path):
    path = tmp_path / "gkb.db"
    with GraspStore(path) as store:
        store.add_type(make_type(0))
    before = table_counts(path)
    # the killed writer is the store's only connection: its -wal and -shm files stay behind
    p = mp.get_context("spawn").Process(target=_killed_mid_write, args=(str(path),))
    p.start()
    p.join(60)
    assert p.exitcode == 3
    assert (tmp_path / "gkb.db-wal").exists()
    assert table_counts(path) == before
    with GraspStore(path, readonly=True) as store:
        assert [t.name for t in store.types()] == ["type 0"]
    with GraspStore(path) as store:  # reopens cleanly, and writes
        assert store.con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert [t.name for t in store.types()] == ["type 0"]
        assert store.add_type(make_type(1)) == 2


# ----------------------------------------------------------------------------------------
# concurrency


def _writer(path, worker, n, barrier):
    barrier.wait(60)  # all at once: they race to create the store, then to write
    with GraspStore(path) as store:
        for i in range(n):
            t = make_type(worker * 100 + i, n_grasps=12)
            t.name = f"w{worker}-{i}"
            store.add_type(t)


def test_concurrent_writers_lose_nothing(tmp_path):
    path = str(tmp_path / "sweep.db")  # not created beforehand: the writers race to create it
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(4)
    procs = [ctx.Process(target=_writer, args=(path, w, 5, barrier)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    with GraspStore(path) as store:
        types = store.types()
        names = sorted(t.name for t in types)
        assert names == sorted(f"w{w}-{i}" for w in range(4) for i in range(5))
        assert len({t.id for t in types}) == 20
        assert all(len(t.pregrasps) == 12 and t.samples.shape == (10, 5) for t in types)
        assert table_counts(path)["pregrasps"] == 240


# ----------------------------------------------------------------------------------------
# bad store files


def _gkb_store_bytes(tmp_path) -> bytes:
    p = tmp_path / "valid.db"
    with GraspStore(p) as store:
        for i in range(6):
            store.add_type(make_type(i, n_grasps=15))
    return p.read_bytes()


def _foreign_db(path):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT)")
    con.execute("INSERT INTO notes (text) VALUES ('mine')")
    con.commit()
    con.close()


def _newer(path, tmp_path):
    path.write_bytes(_gkb_store_bytes(tmp_path))
    con = sqlite3.connect(path)
    con.execute("PRAGMA user_version = 99")
    con.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    con.commit()
    con.execute("PRAGMA journal_mode = DELETE")
    con.close()


def _foreign_meta(path):
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT)")
    con.execute("INSERT INTO meta VALUES ('application', 'someone-else')")
    con.commit()
    con.close()


def _truncated(path, tmp_path):
    data = _gkb_store_bytes(tmp_path)
    path.write_bytes(data[: len(data) // 2])


def _corrupt(path, tmp_path):
    data = bytearray(_gkb_store_bytes(tmp_path))
    rng = np.random.default_rng(0)
    page = 4096
    for start in range(page, len(data), 2 * page):  # every other page after the first
        data[start : start + page] = rng.integers(0, 256, min(page, len(data) - start), dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def _corrupt_header(path, tmp_path):
    data = bytearray(_gkb_store_bytes(tmp_path))
    data[16:100] = b"\xff" * 84  # page size, counts, schema cookie: garbage
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda p, t: p.write_text("types:\n  - box\n"), "not an SQLite database"),
        (lambda p, t: p.write_bytes(b"SQLite format 3\x00" + b"\x00" * 20), "not an SQLite database"),
        (lambda p, t: _foreign_db(p), "not a gkb store.*without gkb's meta"),
        (lambda p, t: _foreign_meta(p), "not a gkb store.*someone-else"),
        (_newer, "schema version 99, newer"),
        (_truncated, "damaged"),
        (_corrupt, "damaged"),
        (_corrupt_header, "damaged|not a database"),
    ],
    ids=["text", "short-header", "foreign-sqlite", "foreign-meta", "newer", "truncated", "corrupt", "corrupt-header"],
)
def test_bad_store_files_raise_and_stay_untouched(tmp_path, make, match):
    path = tmp_path / "store.db"
    make(path, tmp_path)
    before = path.read_bytes()
    for kwargs in ({}, {"readonly": True}):
        with pytest.raises(StoreError, match=match) as err:
            GraspStore(path, **kwargs)
        message = str(err.value)
        assert str(path) in message and "\n" not in message
        assert isinstance(err.value, GkbError)
    assert path.read_bytes() == before
    assert not (tmp_path / "store.db-journal").exists()


def test_foreign_db_gets_no_gkb_tables(tmp_path):
    path = tmp_path / "theirs.db"
    _foreign_db(path)
    with pytest.raises(StoreError):
        GraspStore(path)
    con = sqlite3.connect(path)
    assert [r[0] for r in con.execute("SELECT name FROM sqlite_master")] == ["notes"]
    con.close()


def test_missing_store(tmp_path):
    with pytest.raises(StoreError, match="does not exist"):
        GraspStore(tmp_path / "none.db", create=False)
    with pytest.raises(StoreError, match="does not exist"):
        GraspStore(tmp_path / "none.db", readonly=True)
    assert not (tmp_path / "none.db").exists()
    with pytest.raises(StoreError, match="not a file"):
        GraspStore(tmp_path)


def test_foreign_meta_table_of_another_shape(tmp_path):
    path = tmp_path / "theirs.db"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE meta (name TEXT, created TEXT)")
    con.commit()
    con.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="meta table is not gkb's"):
        GraspStore(path)
    assert path.read_bytes() == before


def test_a_store_path_and_a_type_id_of_the_wrong_kind_are_store_errors(tmp_path):
    with pytest.raises(StoreError, match="a gkb store is a file path, not 5"):
        GraspStore(5)
    with GraspStore(tmp_path / "kb.sqlite") as store:
        with pytest.raises(StoreError, match="object type ids are whole numbers, not 'a'"):
            store.get_type("a")
