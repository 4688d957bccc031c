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
