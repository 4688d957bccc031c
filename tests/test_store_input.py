"""The grasp store against bad input and unusual files: damaged stores, read-only folders and
files, exports that cannot be written, imports of values training would refuse, importing
one export twice, file permissions, missing folders, bad timeouts. Every failure is one
line naming the input and leaves the store byte-identical."""

from __future__ import annotations

import json
import math
import os
import shutil
import sqlite3
import stat
import subprocess
import sys

import numpy as np
import pytest

from gkb.errors import GkbError
from gkb.fileio import atomic_write
from gkb.gkbtypes import ForceTable
from gkb.store import GraspStore, StoreError, copy_store

from clihelp import gkb, one_line_error
from test_store import make_type, table_counts


def one_line(err, *needles) -> str:
    message = str(err.value)
    assert isinstance(err.value, GkbError) and "\n" not in message, message
    for needle in needles:
        assert needle in message, (needle, message)
    return message


def files(folder) -> dict:
    """Every file in ``folder`` with its bytes, but for the -shm file and empty -wal file a
    reader of a store in WAL mode leaves beside it (SQLite's, holding no data)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not p.name.endswith("-shm") and not (p.name.endswith("-wal") and not p.stat().st_size)}


def small_store(path, n=2, runs=True):
    with GraspStore(path) as store:
        run = store.start_run(task="train", backend="mujoco", hand="barrett") if runs else None
        for i in range(n):
            store.add_type(make_type(i), run_id=run)
        store.set_force_table(ForceTable.learn([(0.1, "metal", 4.7), (0.3, "wood", 6.1), (0.32, "wood", 6.3)]))
        if run is not None:
            store.finish_run(run)
    return path


@pytest.fixture
def lock():
    """``lock(path)`` makes a folder or file unwritable for this process: chmod, and where
    that does not stop the process (root) the immutable attribute (chattr +i); skips the
    test when neither does. Undone after the test."""
    undo = []

    def make(path):
        mode = stat.S_IMODE(path.stat().st_mode)
        os.chmod(path, 0o555 if path.is_dir() else 0o444)
        undo.append(lambda: os.chmod(path, mode))
        if os.access(path, os.W_OK) and shutil.which("chattr"):
            if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0:
                undo.append(lambda: subprocess.run(["chattr", "-i", str(path)], check=True))
        if os.access(path, os.W_OK):
            pytest.skip(f"cannot make {path} read-only here (chmod has no effect and chattr +i is not available)")
        return path

    yield make
    for fn in reversed(undo):
        fn()


# ----------------------------------------------------------------------------------------
# 1. a damaged store: one line


def _damage_pregrasps_root(path):
    """Zero the header of the pregrasps table's root page: SQLite's quick_check then answers
    rows of several lines ('*** in database main ***', 'Page N: btreeInitPage() ...')."""
    con = sqlite3.connect(path)
    root = con.execute("SELECT rootpage FROM sqlite_master WHERE name = 'pregrasps'").fetchone()[0]
    page = con.execute("PRAGMA page_size").fetchone()[0]
    con.close()
    data = bytearray(path.read_bytes())
    data[(root - 1) * page : (root - 1) * page + 100] = b"\x00" * 100
    path.write_bytes(bytes(data))


def test_a_damaged_store_is_one_line_naming_the_problems(tmp_path):
    path = small_store(tmp_path / "corrupt.sqlite", n=6)
    _damage_pregrasps_root(path)
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    rows = [r[0] for r in con.execute("PRAGMA quick_check(5)")]
    con.close()
    assert any("\n" in r for r in rows)  # what the message must fold into one line
    before = files(tmp_path)
    for kwargs in ({}, {"readonly": True}):
        with pytest.raises(StoreError) as err:
            GraspStore(path, **kwargs)
        message = one_line(err, str(path), "is damaged: ", "btreeInitPage")
        assert "***" not in message and "  " not in message
    assert files(tmp_path) == before


def test_a_damaged_store_on_the_command_line(tmp_path):
    _damage_pregrasps_root(small_store(tmp_path / "corrupt.sqlite", n=6))
    before = files(tmp_path)
    r = gkb("task=show", "store.path=corrupt.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "is damaged: ")
    assert files(tmp_path) == before


# ----------------------------------------------------------------------------------------
# 2. an export that cannot be written


def _no_temp_files(folder):
    return not [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def test_export_to_a_folder_is_one_line(tmp_path):
    path = small_store(tmp_path / "kb.sqlite")
    (tmp_path / "out").mkdir()
    before = files(tmp_path)
    with GraspStore(path, readonly=True) as store:
        with pytest.raises(StoreError) as err:
            store.export_json(tmp_path / "out")
    one_line(err, str(tmp_path / "out"), "is a folder")
    assert files(tmp_path) == before and _no_temp_files(tmp_path) and not list((tmp_path / "out").iterdir())


def test_export_into_a_read_only_folder_is_one_line(tmp_path, lock):
    path = small_store(tmp_path / "kb.sqlite")
    ro = tmp_path / "ro"
    ro.mkdir()
    lock(ro)
    with GraspStore(path, readonly=True) as store:
        with pytest.raises(StoreError) as err:
            store.export_json(ro / "kb.json")
    one_line(err, str(ro / "kb.json"), f"its folder '{ro}'")
    assert not list(ro.iterdir())


def test_export_over_an_unwritable_file_is_one_line(tmp_path, lock):
    path = small_store(tmp_path / "kb.sqlite")
    target = tmp_path / "kb.json"
    target.write_text("mine\n")
    lock(target)
    with GraspStore(path, readonly=True) as store:
        with pytest.raises(StoreError) as err:
            store.export_json(target)
    one_line(err, str(target), "not writable")
    assert target.read_text() == "mine\n" and _no_temp_files(tmp_path)


def test_an_os_error_while_exporting_is_one_line_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = small_store(tmp_path / "kb.sqlite")
    target = tmp_path / "kb.json"

    def full(*args, **kw):
        raise OSError(28, "No space left on device")

    with GraspStore(path, readonly=True) as store:
        monkeypatch.setattr(os, "fsync", full)
        with pytest.raises(StoreError) as err:
            store.export_json(target)
    one_line(err, str(target), "No space left on device")
    assert not target.exists() and _no_temp_files(tmp_path)


def test_export_to_a_folder_on_the_command_line(tmp_path):
    small_store(tmp_path / "gkb.sqlite")
    (tmp_path / "out").mkdir()
    before = files(tmp_path)
    r = gkb("task=export", "path=out", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "is a folder")
    assert files(tmp_path) == before and not list((tmp_path / "out").iterdir())


@pytest.mark.parametrize("suffix", ["-wal", "-shm", "-journal", ".learn-lock"])
def test_export_to_one_of_the_stores_own_files_is_refused(tmp_path, suffix):
    """SQLite deletes or overwrites its -wal, -shm and -journal files (a JSON written to -wal
    was lost at the next open; a -journal made every task fail as if read-only)."""
    small_store(tmp_path / "gkb.sqlite")
    before = files(tmp_path)
    r = gkb("task=export", f"path=gkb.sqlite{suffix}", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, f"gkb store export '{tmp_path / ('gkb.sqlite' + suffix)}' is the store's own file or one "
                      "of those beside it")
    assert files(tmp_path) == before


@pytest.mark.parametrize("name", ["kb.sqlite", "kb.sqlite-wal", "kb.sqlite-journal"])
def test_export_json_refuses_the_stores_own_files(tmp_path, name):
    """The library call, not only task=export: writing the JSON over the store destroyed it."""
    path = small_store(tmp_path / "kb.sqlite", n=1)
    before = path.read_bytes()
    with GraspStore(path) as store:
        with pytest.raises(StoreError, match="is the store's own file or one of those beside it"):
            store.export_json(tmp_path / name)
    assert path.read_bytes() == before and not (tmp_path / "kb.sqlite-journal").exists()


# ----------------------------------------------------------------------------------------
# 3. a store in a read-only folder


def test_a_store_in_a_read_only_folder_is_read(tmp_path, lock):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = small_store(folder / "kb.sqlite")
    with GraspStore(path) as store:  # the last writer to close removes the -wal and -shm files
        expected = store.to_dict()
    assert sorted(p.name for p in folder.iterdir()) == ["kb.sqlite"]
    before = files(folder)
    lock(folder)
    with GraspStore(path, readonly=True) as store:
        got = store.to_dict()
        assert [t.name for t in store.types()] == ["type 0", "type 1"]
        assert store.export_json(tmp_path / "kb.json").exists()
    for key in ("exported",):
        got.pop(key), expected.pop(key)
    assert got == expected
    # opened for writing, it reads, and refuses writes saying why
    with GraspStore(path) as store:
        assert store.readonly and store.count_types() == 2
        with pytest.raises(StoreError) as err:
            store.add_type(make_type(5))
        one_line(err, str(path), "cannot be written", f"its folder '{folder}' is not writable")
        with pytest.raises(StoreError) as err:
            store.check_writable()
        one_line(err, "is not writable")
    assert files(folder) == before and sorted(p.name for p in folder.iterdir()) == ["kb.sqlite"]


def test_a_store_in_a_read_only_folder_is_copied(tmp_path, lock):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = small_store(folder / "kb.sqlite")
    before = files(folder)
    lock(folder)
    copy_store(path, tmp_path / "run" / "kb.sqlite")
    with GraspStore(tmp_path / "run" / "kb.sqlite") as copy:
        assert [t.name for t in copy.types()] == ["type 0", "type 1"]
        assert copy.add_type(make_type(4)) == 3
    assert files(folder) == before and sorted(p.name for p in folder.iterdir()) == ["kb.sqlite"]


def test_a_store_with_unmerged_writes_in_a_read_only_folder(tmp_path, lock):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = small_store(tmp_path / "kb.sqlite")
    writer = sqlite3.connect(path, isolation_level=None)
    writer.execute("PRAGMA wal_autocheckpoint = 0")
    writer.execute("UPDATE types SET name = 'renamed' WHERE id = 1")  # in the -wal file only
    shutil.copy(path, folder / "kb.sqlite")
    shutil.copy(tmp_path / "kb.sqlite-wal", folder / "kb.sqlite-wal")
    writer.close()
    assert (folder / "kb.sqlite-wal").stat().st_size > 0
    before = files(folder)
    lock(folder)
    for kwargs in ({"readonly": True}, {}):
        with pytest.raises(StoreError) as err:
            GraspStore(folder / "kb.sqlite", **kwargs)
        message = one_line(err, str(folder / "kb.sqlite"), "read-only", "unmerged writes", "writable folder")
        assert "damaged" not in message
    assert files(folder) == before


def test_a_store_open_in_a_writer_is_not_read_immutable(tmp_path, lock):
    """A writer that opened the store before its folder became read-only (or may write it)
    keeps writing through its -wal: a reader here must not read the file as immutable and
    miss those writes; it says why it cannot read instead."""
    folder = tmp_path / "ro"
    folder.mkdir()
    path = small_store(folder / "kb.sqlite")
    writer = GraspStore(path)
    try:
        writer.check_writable()  # opened: its -wal and -shm files are beside the store
        assert (folder / "kb.sqlite-shm").exists()
        lock(folder)
        with pytest.raises(StoreError) as err:
            GraspStore(path, readonly=True)
        one_line(err, str(path), "read-only", "may be open in another process", "writable folder")
        writer.add_type(make_type(7))  # the writer goes on
        assert writer.count_types() == 3
    finally:
        writer.close()


def test_a_store_in_a_read_only_folder_on_the_command_line(tmp_path, lock):
    folder = tmp_path / "ro"
    folder.mkdir()
    small_store(folder / "kb.sqlite")
    before = files(folder)
    lock(folder)
    r = gkb("task=show", "store.path=ro/kb.sqlite", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "type 1" in r.stdout, r.stderr
    r = gkb("task=export", "store.path=ro/kb.sqlite", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert len(json.loads((tmp_path / "kb.json").read_text())["types"]) == 2
    r = gkb("task=import", "store.path=ro/kb.sqlite", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "is not writable")
    assert files(folder) == before


# ----------------------------------------------------------------------------------------
# 4. an import of values training would refuse


def _bad_scale(t):
    t["pregrasps"][2]["X_OH"] = [[2 * v for v in row[:3]] + [row[3]] for row in t["pregrasps"][2]["X_OH"][:3]] + [
        t["pregrasps"][2]["X_OH"][3]
    ]


def _set(key, value):
    def f(t):
        t[key] = value

    return f


def _pregrasp(key, value):
    def f(t):
        t["pregrasps"][1][key] = value

    return f


BAD_VALUES = [
    (_set("weight_mean", -1), "weight_mean"),
    (_set("shape_mean", [0.1, -0.05, 0.02]), "shape_mean"),
    (_set("size_mean", -5), "size_mean"),
    (_set("name", ""), "name"),
    (_set("name", "  "), "name"),
    (_pregrasp("forces", [2.0, -1.0, 3.0]), "pregrasp 1 forces"),
    (_bad_scale, "pregrasp 2 X_OH"),
    (_pregrasp("spread", 7.0), "pregrasp 1 spread"),
    (_pregrasp("spread", -0.5), "pregrasp 1 spread"),
]


def _export_with(tmp_path, change) -> tuple:
    src = small_store(tmp_path / "src.sqlite", n=1)
    with GraspStore(src, readonly=True) as store:
        doc = store.to_dict()
    change(doc["types"][0])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    return bad, doc


@pytest.mark.parametrize("change, field", BAD_VALUES, ids=[f for _, f in BAD_VALUES])
def test_an_import_of_values_training_refuses_changes_nothing(tmp_path, change, field):
    bad, _ = _export_with(tmp_path, change)
    path = small_store(tmp_path / "kb.sqlite", n=2)
    before = path.read_bytes()
    for replace in (False, True):
        with GraspStore(path) as store:
            with pytest.raises(StoreError) as err:
                store.import_json(bad, replace=replace, spread_limits=(0.0, math.pi))
        one_line(err, str(bad), "type id 1", field)
    assert path.read_bytes() == before and table_counts(path)["types"] == 2


def test_a_store_refuses_a_type_training_could_not_make(tmp_path):
    with GraspStore(tmp_path / "kb.sqlite") as store:
        t = make_type(0)
        t.weight_mean = -1.0
        with pytest.raises(StoreError) as err:
            store.add_type(t)
        one_line(err, "'type 0' is invalid", "weight_mean")
        t = make_type(0)
        t.pregrasps[0].X_OH = t.pregrasps[0].X_OH @ np.diag([2.0, 2.0, 2.0, 1.0])
        with pytest.raises(StoreError) as err:
            store.save_type(t)
        one_line(err, "pregrasp 0 X_OH")
        assert store.count_types() == 0


def test_an_import_with_a_spread_beyond_the_hand_on_the_command_line(tmp_path):
    bad, _ = _export_with(tmp_path, _pregrasp("spread", 7.0))
    small_store(tmp_path / "gkb.sqlite")
    before = files(tmp_path)
    r = gkb("task=import", f"path={bad.name}", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "pregrasp 1 spread 7 rad is outside the hand's spread limits [0, 3.14159]")
    assert files(tmp_path) == before


@pytest.mark.parametrize("key, value, expected", [
    ("forces", [5.0, 5.0], "pregrasp 1 has 2 finger forces; the barrett hand has 3 fingers"),
    ("forces", [500.0, 5.0, 5.0], "pregrasp 1 forces [500.0, 5.0, 5.0] N exceed the barrett hand's 20 N a finger"),
    ("joints", [0.1, 0.2, 0.3], "pregrasp 1 has 3 joint values; the barrett hand has 8 joints"),
])
def test_an_import_of_grasps_another_hand_made_is_refused_on_the_command_line(tmp_path, key, value, expected):
    bad, _ = _export_with(tmp_path, _pregrasp(key, value))
    small_store(tmp_path / "gkb.sqlite")
    before = files(tmp_path)
    r = gkb("task=import", f"path={bad.name}", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, expected)
    assert files(tmp_path) == before


# ----------------------------------------------------------------------------------------
# 5. importing one export twice


def _force_values(store) -> int:
    return sum(len(v) for v in store.force_table().cells().values())


def test_importing_an_export_twice_skips_the_types_the_store_has(tmp_path):
    src = small_store(tmp_path / "src.sqlite", n=3)
    with GraspStore(src) as store:
        out = store.export_json(tmp_path / "kb.json")
    with GraspStore(tmp_path / "kb.sqlite") as store:
        first = store.import_json_report(out)
        assert first.ids == [1, 2, 3] and first.skipped == [] and first.runs == 1 and first.forces == 3
        after_first = store.to_dict()
        again = store.import_json_report(out)
        assert again.ids == [] and again.skipped == ["type 0", "type 1", "type 2"]
        assert (again.runs, again.forces) == (0, 0)
        now = store.to_dict()
        now.pop("exported"), after_first.pop("exported")
        assert now == after_first  # one type per name, the force table's evidence once
        assert store.force_table().cells()[("wood", 3)] == [6.1, 6.3]
        # add: as before, every type again and the evidence counted twice
        added = store.import_json_report(out, existing="add")
        assert added.ids == [4, 5, 6] and added.skipped == [] and added.runs == 1
        assert store.count_types() == 6 and len(store.runs()) == 2 and _force_values(store) == 6


def test_importing_a_force_table_alone_twice_adds_its_values_once(tmp_path):
    src = small_store(tmp_path / "src.sqlite", n=2)
    with GraspStore(src, readonly=True) as store:
        doc = store.to_dict()
    doc["types"], doc["runs"] = [], []
    table = tmp_path / "table.json"
    table.write_text(json.dumps(doc))
    with GraspStore(tmp_path / "kb.sqlite") as store:
        first = store.import_json_report(table)
        n = _force_values(store)
        assert first.ids == [] and first.forces == n > 0
        again = store.import_json_report(table)
        assert again.forces == 0 and _force_values(store) == n


def test_an_import_adds_only_the_new_types_and_their_evidence(tmp_path):
    a = small_store(tmp_path / "a.sqlite", n=1)  # type 0, its wood and metal evidence
    with GraspStore(a) as store:
        first = store.export_json(tmp_path / "first.json")
    b = tmp_path / "b.sqlite"
    with GraspStore(b) as store:
        store.import_json(first)
        run = store.start_run(task="train", backend="mujoco")
        store.save_type(make_type(1), force_sample=(0.31, "wood", 7.0), run_id=run)
        second = store.export_json(tmp_path / "second.json")
    with GraspStore(a) as store:
        report = store.import_json_report(second)
        assert report.skipped == ["type 0"] and report.ids == [2] and report.runs == 1
        assert [t.name for t in store.types()] == ["type 0", "type 1"] and len(store.runs()) == 2
        # the table does not say which value is whose: all are added, and the report says so
        assert report.forces == 4 and report.force_overlap  # type 0's three values again, and 7.0
        assert sorted(store.force_table().cells()[("wood", 3)]) == [6.1, 6.1, 6.3, 6.3, 7.0]


def test_an_imported_types_evidence_equal_to_the_stores_is_kept(tmp_path):
    """A new type whose least holding force equals a value the store holds (forces come on a
    1 N grid) brings its own evidence: an equal value is not a duplicate."""
    a = small_store(tmp_path / "a.sqlite", n=1)  # wood evidence 6.1 and 6.3
    b = tmp_path / "b.sqlite"
    with GraspStore(b) as store:
        run = store.start_run(task="train", backend="mujoco")
        store.save_type(make_type(1), force_sample=(0.31, "wood", 6.1), run_id=run)
        out = store.export_json(tmp_path / "b.json")
    with GraspStore(a) as store:
        report = store.import_json_report(out)
        assert report.ids == [2] and report.skipped == [] and report.forces == 1 and not report.force_overlap
        assert sorted(store.force_table().cells()[("wood", 3)]) == [6.1, 6.1, 6.3]


def test_an_unknown_existing_mode_is_refused(tmp_path):
    src = small_store(tmp_path / "kb.sqlite")
    with GraspStore(src) as store:
        out = store.export_json(tmp_path / "kb.json")
        with pytest.raises(StoreError) as err:
            store.import_json(out, existing="merge")
        one_line(err, "existing", "'merge'")


def test_importing_twice_on_the_command_line(tmp_path):
    small_store(tmp_path / "src.sqlite", n=2)
    r = gkb("task=export", "store.path=src.sqlite", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = gkb("task=import", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "added 2 object types" in r.stdout and "(2 types now)" in r.stdout, r.stderr
    before = files(tmp_path)
    r = gkb("task=import", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "added 0 object types" in r.stdout and "(2 types now)" in r.stdout, r.stderr
    assert "skipped 2" in r.stdout and "task.existing=add" in r.stdout
    assert "'type 0' already" in r.stderr + r.stdout  # the warning
    assert {k: v for k, v in files(tmp_path).items() if k.startswith("gkb.sqlite")} == {
        k: v for k, v in before.items() if k.startswith("gkb.sqlite")}
    r = gkb("task=import", "path=kb.json", "task.existing=add", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "(4 types now)" in r.stdout, r.stderr
    r = gkb("task=import", "path=kb.json", "task.replace=true", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "(2 types now)" in r.stdout, r.stderr
    r = gkb("task=import", "path=kb.json", "task.existing=merge", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "task.existing must be one of skip, add")


# ----------------------------------------------------------------------------------------
# 6. the permissions of written files


@pytest.fixture
def umask():
    def set_(mask):
        old = os.umask(mask)
        saved.append(old)

    saved = []
    yield set_
    if saved:
        os.umask(saved[0])


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_write_gives_the_mode_open_would(tmp_path, umask, mask, mode):
    umask(mask)
    with atomic_write(tmp_path / "result.json") as f:
        f.write("{}\n")
    assert stat.S_IMODE((tmp_path / "result.json").stat().st_mode) == mode
    path = small_store(tmp_path / "kb.sqlite")
    with GraspStore(path, readonly=True) as store:
        store.export_json(tmp_path / "kb.json")
    assert stat.S_IMODE((tmp_path / "kb.json").stat().st_mode) == mode


def test_atomic_write_keeps_the_mode_of_the_file_it_replaces(tmp_path, umask):
    umask(0o022)
    target = tmp_path / "train.json"
    target.write_text("old\n")
    os.chmod(target, 0o640)
    with atomic_write(target, fsync=True) as f:
        f.write("new\n")
    assert target.read_text() == "new\n" and stat.S_IMODE(target.stat().st_mode) == 0o640


def test_export_on_the_command_line_gives_the_mode_open_would(tmp_path):
    small_store(tmp_path / "gkb.sqlite")
    (tmp_path / "kept.json").write_text("{}")
    os.chmod(tmp_path / "kept.json", 0o604)
    for name, mode in (("new.json", 0o644), ("kept.json", 0o604)):
        r = subprocess.run(["sh", "-c", f"umask 022 && exec \"$0\" -m gkb task=export path={name} hydra.run.dir=run",
                            sys.executable], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == mode


# ----------------------------------------------------------------------------------------
# 7. a store whose folder does not exist


def test_a_store_in_a_missing_folder(tmp_path):
    path = tmp_path / "nodir" / "x" / "kb.sqlite"
    with pytest.raises(StoreError) as err:
        GraspStore(path)
    one_line(err, str(path), "cannot be created", "the folder of", "does not exist")
    assert not (tmp_path / "nodir").exists()
    (tmp_path / "file").write_text("")
    with pytest.raises(StoreError) as err:
        GraspStore(tmp_path / "file" / "kb.sqlite")
    one_line(err, "is not a folder")


def test_a_new_store_in_a_read_only_folder(tmp_path, lock):
    folder = tmp_path / "ro"
    folder.mkdir()
    lock(folder)
    with pytest.raises(StoreError) as err:
        GraspStore(folder / "kb.sqlite")
    one_line(err, str(folder / "kb.sqlite"), "cannot be created", "is not writable")
    assert not list(folder.iterdir())


# ----------------------------------------------------------------------------------------
# 8. the timeout


@pytest.mark.parametrize("timeout", [math.nan, -1, -0.001, math.inf, "soon", None, True])
def test_a_bad_timeout_is_one_line(tmp_path, timeout):
    small_store(tmp_path / "kb.sqlite")
    before = files(tmp_path)
    for path in (tmp_path / "kb.sqlite", tmp_path / "new.sqlite"):
        for kwargs in ({}, {"readonly": True}):
            with pytest.raises(StoreError) as err:
                GraspStore(path, timeout=timeout, **kwargs)
            one_line(err, "store.timeout must be a finite number of seconds >= 0", repr(timeout))
    assert files(tmp_path) == before


def test_a_long_timeout_is_accepted(tmp_path):
    with GraspStore(tmp_path / "kb.sqlite", timeout=1e12) as store:
        assert store.con.execute("PRAGMA busy_timeout").fetchone()[0] == 2**31 - 1
    with GraspStore(tmp_path / "kb.sqlite", timeout=0) as store:
        assert store.count_types() == 0


def test_a_bad_timeout_on_the_command_line(tmp_path):
    small_store(tmp_path / "gkb.sqlite")
    before = files(tmp_path)
    for value in ("nan", "-1"):
        r = gkb("task=show", f"store.timeout={value}", "hydra.run.dir=run", cwd=tmp_path)
        one_line_error(r, "store.timeout must be a finite number of seconds >= 0")
    assert files(tmp_path) == before


# ----------------------------------------------------------------------------------------
# 9. telling before long work whether a write would succeed


def test_check_writable(tmp_path, lock):
    path = small_store(tmp_path / "kb.sqlite")
    with GraspStore(path) as store:
        before = files(tmp_path)
        store.check_writable()  # a writable store: no error, nothing changed
        assert files(tmp_path) == before and not store.con.in_transaction
        assert store.add_type(make_type(3)) == 3
    with GraspStore(path, readonly=True) as store:
        with pytest.raises(StoreError) as err:
            store.check_writable()
        one_line(err, str(path), "read-only")
    lock(path)
    before = files(tmp_path)
    with GraspStore(path) as store:
        assert store.count_types() == 3  # read
        with pytest.raises(StoreError) as err:
            store.check_writable()
        one_line(err, str(path), "cannot be written", "the file is not writable")
    assert files(tmp_path) == before


def test_check_writable_asks_sqlite(tmp_path, lock, monkeypatch):
    """A file SQLite cannot write although the store took it for writable: SQLite grants
    BEGIN IMMEDIATE on a read-only file, the check must try a write."""
    import gkb.store as store_mod

    path = small_store(tmp_path / "kb.sqlite")
    lock(path)
    real = os.access
    monkeypatch.setattr(store_mod.os, "access", lambda p, mode, **kw: True if mode == os.W_OK else real(p, mode, **kw))
    before = files(tmp_path)
    with GraspStore(path) as store:
        with pytest.raises(StoreError) as err:
            store.check_writable()
        one_line(err, str(path), "cannot be written", "readonly")
        assert not store.con.in_transaction
    assert files(tmp_path) == before


# ----------------------------------------------------------------------------------------
# 10. an export holding numbers or fields no gkb store holds


def _type0(key, value):
    def f(doc):
        doc["types"][0][key] = value

    return f


def _run0(key, value):
    def f(doc):
        doc["runs"][0][key] = value

    return f


def _huge_run_id(doc):
    doc["runs"][0]["id"] = doc["types"][0]["run_id"] = 2**64


def _pregrasp_volume(doc):
    doc["types"][0]["pregrasps"][1]["volume"] = -1.0


def _pregrasp1(key, value):
    def f(doc):
        g = doc["types"][0]["pregrasps"][1]
        if value is None:
            del g[key]
        else:
            g[key] = value

    return f


def _far_palm(doc):
    doc["types"][0]["pregrasps"][1]["X_OH"][0][3] = 1e6


BAD_DOCS = [
    # types training could never make (a grasp with one said "every one of the 0 pregrasps is blocked")
    (_type0("pregrasps", []), "type 0", "pregrasps must not be empty"),
    (_type0("n_objects", 0), "type 0", "n_objects must be >= 1"),
    (_pregrasp1("epsilon", None), "type 0", "pregrasp 1 lacks 'epsilon'"),
    (_pregrasp1("epsilon", -1.0), "type 0", "pregrasp 1 epsilon must be >= 0"),
    (_far_palm, "type 0", "pregrasp 1 X_OH puts the palm 1e+06 m from the type's box"),
    (_type0("shape_mean", ["0.1", 0.05, 0.02]), "type 0", "shape_mean must be numbers"),
    (_type0("n_objects", 2**63), "type 0", "n_objects"),
    (_type0("n_good_grasps", 10**30), "type 0", "n_good_grasps"),
    (_type0("id", 2**63), "type 0", "id must be"),
    (_huge_run_id, "type 0", "run_id"),
    (_type0("shape_mean", [1e300, 1e300, 1e300]), "type 0", "shape_mean must be at most 2 m"),
    (_type0("created", 5), "type 0", "created"),
    (_pregrasp_volume, "type 0", "pregrasp 1 volume"),
    (_run0("pid", 10**30), "run 0", "pid"),
    (_run0("pid", "abc"), "run 0", "pid"),
    (_run0("task", [1, 2]), "run 0", "task"),
    (_run0("finished", 5), "run 0", "finished"),
    (_run0("config", [1]), "run 0", "config"),
    (lambda doc: doc["runs"].append(dict(doc["runs"][0])), "two runs have the same id", "two runs"),
]


@pytest.mark.parametrize("change, where, field", BAD_DOCS, ids=[f"{w}-{f}" for _, w, f in BAD_DOCS])
def test_an_import_of_numbers_or_fields_no_store_holds_changes_nothing(tmp_path, change, where, field):
    src = small_store(tmp_path / "src.sqlite", n=1)
    with GraspStore(src, readonly=True) as store:
        doc = store.to_dict()
    change(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    path = small_store(tmp_path / "kb.sqlite", n=2)
    before = path.read_bytes()
    for kwargs in ({}, {"existing": "add"}, {"replace": True}):
        with GraspStore(path) as store:
            with pytest.raises(StoreError) as err:
                store.import_json(bad, **kwargs)
        one_line(err, f"gkb store export '{bad}'", where, field)
    assert path.read_bytes() == before and table_counts(path)["types"] == 2


def test_an_import_of_a_huge_count_on_the_command_line(tmp_path):
    src = small_store(tmp_path / "src.sqlite", n=1)
    with GraspStore(src, readonly=True) as store:
        doc = store.to_dict()
    doc["types"][0]["n_good_grasps"] = 10**30
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    small_store(tmp_path / "gkb.sqlite")
    src.unlink()
    before = files(tmp_path)
    r = gkb("task=import", "path=bad.json", "task.existing=add", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "n_good_grasps must be an integer of at most 9223372036854775807")
    assert files(tmp_path) == before


def test_a_round_trip_keeps_the_types_times(tmp_path):
    src = small_store(tmp_path / "src.sqlite", n=2)
    with GraspStore(src) as store:
        t = store.get_type(2)
        t.n_good_grasps += 1
        store.replace_type(t)  # updated later than created
        store.export_json(tmp_path / "kb.json")

    def times(path):
        con = sqlite3.connect(path)
        try:
            return con.execute("SELECT name, created, updated FROM types ORDER BY id").fetchall()
        finally:
            con.close()

    original = times(src)
    assert original[1][1] < original[1][2]
    for kwargs in ({"replace": True}, {}):
        copy = tmp_path / f"copy{len(kwargs)}.sqlite"
        with GraspStore(copy) as store:
            store.import_json(tmp_path / "kb.json", **kwargs)
        assert times(copy) == original


# ----------------------------------------------------------------------------------------
# 11. a write that waits too long, a full disk: said as such


def test_a_write_that_waits_beyond_the_timeout_says_so(tmp_path):
    path = small_store(tmp_path / "kb.sqlite")
    holder = sqlite3.connect(path, isolation_level=None)  # another writer, holding its lock
    holder.execute("BEGIN IMMEDIATE")
    try:
        with GraspStore(path, timeout=0) as store:
            for write in (lambda: store.add_type(make_type(5)), store.check_writable):
                with pytest.raises(StoreError) as err:
                    write()
                one_line(err, str(path), "locked", "another process has been writing to it", "store.timeout")
    finally:
        holder.rollback()
        holder.close()
    assert table_counts(path)["types"] == 2


@pytest.fixture
def tiny_disk(tmp_path):
    """A 160 KiB tmpfs at ``tmp_path/disk`` (needs root and mount; skips otherwise)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a small file system needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=160k", "tmpfs", str(disk)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=True)


def _fill(folder):
    with open(folder / "fill", "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError:
            pass


def test_a_store_on_a_full_disk_is_not_called_damaged(tmp_path, tiny_disk):
    path = tiny_disk / "kb.sqlite"
    shutil.copy(small_store(tmp_path / "kb.sqlite"), path)
    before = path.read_bytes()
    _fill(tiny_disk)
    for readonly in (False, True):
        with pytest.raises(StoreError) as err:
            GraspStore(path, readonly=readonly)
        message = one_line(err, str(path), "cannot be opened", f"no space is left on the disk of '{tiny_disk}'")
        assert "damaged" not in message
    assert path.read_bytes() == before
    (tiny_disk / "fill").unlink()
    with GraspStore(path) as store:
        assert store.count_types() == 2


# ----------------------------------------------------------------------------------------
# importing into a store that does not exist yet


def _dead_pid() -> int:
    pid = 999_999
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except OSError:
            pass
        pid -= 1


def test_an_import_killed_midway_leaves_nothing_the_next_one_keeps(tmp_path):
    small_store(tmp_path / "src.sqlite", n=2)
    r = gkb("task=export", "store.path=src.sqlite", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    stale = tmp_path / f".gkb.sqlite.import-{_dead_pid()}"
    for f in (stale, stale.with_name(stale.name + "-wal")):
        f.write_bytes(b"half an import")
    alive = tmp_path / f".gkb.sqlite.import-{os.getpid()}"  # an import still running: left alone
    alive.write_bytes(b"")
    r = gkb("task=import", "path=kb.json", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0 and "(2 types now)" in r.stdout, r.stderr
    assert not stale.exists() and not stale.with_name(stale.name + "-wal").exists() and alive.exists()


def test_two_imports_creating_one_store_keep_both(tmp_path, monkeypatch):
    """The second import to finish building its new store finds the first's in place: it
    imports into that store instead of renaming its own over it."""
    from hydra import compose, initialize_config_dir

    import gkb.app  # noqa: F401  (registers the config schema and search path)
    import gkb.store
    from gkb.resources import conf_dir
    from gkb.tasks.train import run_import

    small_store(tmp_path / "src.sqlite", n=2)
    with GraspStore(tmp_path / "src.sqlite") as s:
        s.export_json(tmp_path / "kb.json")
    target = tmp_path / "kb.sqlite"
    real = gkb.store.GraspStore.import_json_report
    calls = []

    def racing(self, *args, **kwargs):
        if not calls:  # while this import builds its store, another one finishes
            small_store(target, n=3, runs=False)
        calls.append(self.path)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(gkb.store.GraspStore, "import_json_report", racing)
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["task=import", f"path={tmp_path / 'kb.json'}",
                                                       f"store.path={target}", "task.existing=add"])
    out = run_import(cfg)
    assert out["types"] == 5 and len(calls) == 2 and calls[1] == target
    with GraspStore(target, readonly=True) as s:
        assert s.count_types() == 5
    assert not list(tmp_path.glob(".kb.sqlite.import-*"))


def test_show_and_export_read_the_main_jobs_base_of_the_backend(tmp_path):
    """After the main job (gkb.mujoco.sqlite beside store.path), task=show and task=export read
    that base, as task=grasp does; with only another backend's base there, the error names it."""
    GraspStore(tmp_path / "gkb.mujoco.sqlite").close()
    r = gkb("task=show", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "run" / "show.json").read_text())["store"] == str(tmp_path / "gkb.mujoco.sqlite")
    r = gkb("task=export", "path=kb.json", "hydra.run.dir=run2", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "kb.json").exists(), r.stderr
    (tmp_path / "gkb.mujoco.sqlite").rename(tmp_path / "gkb.pybullet.sqlite")
    one_line_error(gkb("task=show", "hydra.run.dir=run3", cwd=tmp_path),
                   "does not exist (beside it: gkb.pybullet.sqlite; store.path=PATH reads one)")
