"""Training jobs of a sweep share their grasp searches.

A sweep that trains several types on fewer workers than types ends with idle workers while
the last, longest searches run (joblib hands the jobs out in the sweep's order). Here a
training job publishes its search's units (:func:`gkb.search.search_units`: an approach
and a roll each) on a *board*, an SQLite file beside the store (``STORE.search-board``),
and runs them in Algorithm 1's order; a job that has finished its own objects takes units
of the searches still running, from the other end, and posts their results. The owner
combines all the units' results in order, so the search gives the same result however its
units were shared (units are independent: :func:`gkb.search.run_unit`; every backend
shipped gives bit-identical units whatever ran before them: the contract kit checks it,
``gkb.testing.BackendContract.test_a_search_unit_is_the_same_after_other_work``).

A job helps only searches of its own backend, backend options and hand (it runs them on
its own simulator). The owner puts its object on the board as it built it (mesh, convex
pieces, weight, centre of mass, material, bounding box: :func:`object_to_dict`), so a
helper never decomposes a mesh again; it checks the copy against the owner's fingerprint
before it searches. A unit taken by a process that died (same host) or that has not finished
within ``stale_s`` is run by the owner itself; the board forgets a search when its owner
ends, or when a later process finds its owner dead.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import sqlite3
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

TODO, TAKEN, DONE = 0, 1, 2
BOARD_VERSION = 1  # the board file's PRAGMA user_version

_SCHEMA = """
CREATE TABLE searches (
    id INTEGER PRIMARY KEY AUTOINCREMENT, token TEXT NOT NULL, key TEXT NOT NULL, spec TEXT NOT NULL,
    n_units INTEGER NOT NULL, owner_pid INTEGER NOT NULL, owner_host TEXT NOT NULL, created REAL NOT NULL);
CREATE TABLE units (
    search INTEGER NOT NULL, idx INTEGER NOT NULL, state INTEGER NOT NULL,
    pid INTEGER, host TEXT, taken REAL, result TEXT, PRIMARY KEY (search, idx))
"""


def board_path(store: Path | str) -> Path:
    """The board of the store at ``store``: a file beside it, as its ``-wal`` file is."""
    store = Path(store)
    return store.with_name(store.name + ".search-board")


def _alive(pid: int, host: str) -> bool:
    """False only for a process of this host that is gone."""
    if host != socket.gethostname():
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def fingerprint(obj) -> str:
    """What a helper checks before it searches the owner's object: its mesh, convex pieces,
    weight, centre of mass and material."""
    h = hashlib.sha256()
    for a in (obj.mesh.vertices, obj.mesh.faces, *[p.vertices for p in (obj.pieces or [])]):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(np.asarray([float(obj.weight), *np.asarray(obj.com, dtype=float).ravel()]).tobytes())
    h.update(str(obj.material).encode())
    return h.hexdigest()


def _code_digest(sim) -> str:
    """A digest of the code that computes a unit (gkb's search, close, hold and quality, and
    the backend's module), so that two installs of different code never share units."""
    import inspect

    import gkb
    from gkb import closing, hold, quality, search

    h = hashlib.sha256(str(gkb.__version__).encode())
    mods = [search, closing, hold, quality] + ([inspect.getmodule(type(sim))] if sim is not None else [])
    for m in mods:
        try:
            h.update(Path(inspect.getsourcefile(m)).read_bytes())
        except (OSError, TypeError):
            h.update(str(getattr(m, "__name__", m)).encode())
    return h.hexdigest()[:16]


def share_key(backend: str, sim_options: dict | None, hand, sim=None) -> str:
    """Jobs help each other only when they would simulate alike: one backend, its options, one
    hand, the same code (``sim``'s backend module among it)."""
    return json.dumps([backend, sim_options or {}, hand.name, hand.n_joints, _code_digest(sim)],
                      sort_keys=True, default=str)


class Board:
    """The board's file: published searches and their units' states and results.

    A search is known by its id (never reused) and a random token; a helper's claims and
    results name both, so a helper that stalled past its search's end cannot write into a
    later one."""

    def __init__(self, path: Path | str, timeout: float = 30.0):
        self.path = Path(path)
        self.pid, self.host = os.getpid(), socket.gethostname()
        self.con = sqlite3.connect(str(self.path), timeout=timeout, isolation_level=None)
        try:
            def refuse(version):
                return sqlite3.DatabaseError(f"it is not a search board of this gkb (version {version}, this gkb "
                                             f"writes {BOARD_VERSION}); delete it when no gkb runs")

            version = self.con.execute("PRAGMA user_version").fetchone()[0]  # before anything is written
            if version not in (0, BOARD_VERSION):
                raise refuse(version)
            self.con.execute("PRAGMA synchronous=OFF")  # scratch: a lost board only costs sharing
            with self._tx() as con:
                version = con.execute("PRAGMA user_version").fetchone()[0]
                tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                if version == 0 and not tables & {"searches", "units"}:
                    for stmt in _SCHEMA.strip().split(";"):
                        con.execute(stmt)
                    con.execute(f"PRAGMA user_version = {BOARD_VERSION}")
                elif version != BOARD_VERSION:
                    raise refuse(version)
            self.con.execute("PRAGMA journal_mode=WAL")
        except BaseException:
            self.con.close()
            raise

    def close(self) -> None:
        self.con.close()

    def __enter__(self) -> "Board":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @contextmanager
    def _tx(self):
        self.con.execute("BEGIN IMMEDIATE")
        try:
            yield self.con
        except BaseException:
            self.con.execute("ROLLBACK")
            raise
        self.con.execute("COMMIT")

    # -- the owner ---------------------------------------------------------------------------
    def publish(self, key: str, spec: dict, n_units: int) -> int:
        import uuid

        with self._tx() as con:
            self._forget_dead(con)
            cur = con.execute("INSERT INTO searches (token, key, spec, n_units, owner_pid, owner_host, created) "
                              "VALUES (?, ?, ?, ?, ?, ?, ?)",
                              (uuid.uuid4().hex, key, json.dumps(spec), int(n_units), self.pid, self.host, time.time()))
            sid = int(cur.lastrowid)
            con.executemany("INSERT INTO units (search, idx, state) VALUES (?, ?, ?)",
                            [(sid, i, TODO) for i in range(int(n_units))])
        return sid

    def claim(self, sid: int, last: bool = False, token: str | None = None) -> int | None:
        """Take the first (``last``: the last) unit of ``sid`` nobody has taken; None when none
        is left. A helper gives the search's ``token``: None too when that search is gone or
        its owner died."""
        order = "DESC" if last else "ASC"
        with self._tx() as con:
            if token is not None:
                row = con.execute("SELECT owner_pid, owner_host FROM searches WHERE id = ? AND token = ?",
                                  (sid, token)).fetchone()
                if row is None or not _alive(*row):
                    return None
            row = con.execute(f"SELECT idx FROM units WHERE search = ? AND state = ? ORDER BY idx {order} LIMIT 1",
                              (sid, TODO)).fetchone()
            if row is None:
                return None
            con.execute("UPDATE units SET state = ?, pid = ?, host = ?, taken = ? WHERE search = ? AND idx = ?",
                        (TAKEN, self.pid, self.host, time.time(), sid, row[0]))
        return int(row[0])

    def take_over(self, sid: int, stale_s: float) -> list[int]:
        """The units of ``sid`` taken by others that died or have had them longer than
        ``stale_s``: now taken by this process."""
        now = time.time()
        with self._tx() as con:
            rows = con.execute("SELECT idx, pid, host, taken FROM units WHERE search = ? AND state = ? AND pid != ?",
                               (sid, TAKEN, self.pid)).fetchall()
            out = [int(i) for i, pid, host, taken in rows if now - taken > stale_s or not _alive(pid, host)]
            con.executemany("UPDATE units SET pid = ?, host = ?, taken = ? WHERE search = ? AND idx = ?",
                            [(self.pid, self.host, now, sid, i) for i in out])
        return out

    def results(self, sid: int, skip: set[int] | frozenset = frozenset()) -> dict[int, dict]:
        """The results others posted for ``sid``, by unit, except those in ``skip``."""
        rows = self.con.execute("SELECT idx, result FROM units WHERE search = ? AND state = ? AND result IS NOT NULL",
                                (sid, DONE)).fetchall()
        return {int(i): json.loads(r) for i, r in rows if int(i) not in skip}

    def retract(self, sid: int) -> None:
        with self._tx() as con:
            con.execute("DELETE FROM units WHERE search = ?", (sid,))
            con.execute("DELETE FROM searches WHERE id = ?", (sid,))

    # -- helpers -----------------------------------------------------------------------------
    def open_searches(self, key: str) -> list[tuple[int, str, dict]]:
        """(id, token, spec) of the searches of ``key`` by other live processes that still have
        units nobody took, oldest first."""
        with self._tx() as con:
            self._forget_dead(con)
            rows = con.execute(
                "SELECT s.id, s.token, s.spec FROM searches s WHERE s.key = ? "
                "AND NOT (s.owner_pid = ? AND s.owner_host = ?) "
                "AND EXISTS (SELECT 1 FROM units u WHERE u.search = s.id AND u.state = ?) ORDER BY s.id",
                (key, self.pid, self.host, TODO)).fetchall()
        return [(int(i), str(token), json.loads(spec)) for i, token, spec in rows]

    def post(self, sid: int, idx: int, result: dict, token: str | None = None) -> bool:
        """A unit's result, written only while this process still holds the unit of that search
        (not when the owner has taken it over or ended the search). Whether it was written."""
        with self._tx() as con:
            cur = con.execute(
                "UPDATE units SET state = ?, result = ? WHERE search = ? AND idx = ? AND state = ? AND pid = ? "
                "AND host = ? AND EXISTS (SELECT 1 FROM searches WHERE id = ? AND (? IS NULL OR token = ?))",
                (DONE, json.dumps(result), sid, idx, TAKEN, self.pid, self.host, sid, token, token))
            return cur.rowcount > 0

    def release(self, sid: int, idx: int) -> None:
        """Give a taken unit back (a helper that cannot run it)."""
        with self._tx() as con:
            con.execute("UPDATE units SET state = ?, pid = NULL, host = NULL, taken = NULL "
                        "WHERE search = ? AND idx = ? AND state = ? AND pid = ?", (TODO, sid, idx, TAKEN, self.pid))

    def _forget_dead(self, con) -> None:
        for sid, pid, host in con.execute("SELECT id, owner_pid, owner_host FROM searches").fetchall():
            if not _alive(pid, host):
                con.execute("DELETE FROM units WHERE search = ?", (sid,))
                con.execute("DELETE FROM searches WHERE id = ?", (sid,))


def shared_runner(board: Board, key: str, spec: dict, *, stale_s: float = 30.0, poll_s: float = 0.005,
                  name: str = "") -> Callable:
    """A ``runner`` for :func:`gkb.search.search` that publishes the units on ``board``.

    The owner runs its units in order until none is left untaken, then collects the others'
    results, running any unit whose taker died or overran ``stale_s`` itself."""
    from gkb.search import UnitResult

    def runner(units: Sequence, run: Callable, tick: Callable[[], None]) -> list:
        n = len(units)
        got: dict[int, Any] = {}
        remote = 0
        sid = None
        try:
            sid = board.publish(key, spec, n)
            while (i := board.claim(sid)) is not None:
                got[i] = run(units[i])
            poll = poll_s
            while len(got) < n:
                for i, d in board.results(sid, skip=set(got)).items():
                    got[i] = UnitResult.from_dict(d)
                    remote += 1
                    tick()
                for i in board.take_over(sid, stale_s):
                    if i not in got:
                        log.warning("%s: search unit %d run here: the job helping with it died or held it over "
                                    "%g s", name, i, stale_s)
                        got[i] = run(units[i])
                if len(got) < n:
                    time.sleep(poll)
                    poll = min(2 * poll, 0.05)
        except sqlite3.Error as exc:  # the board is scratch: its failure only ends the sharing
            log.warning("%s: the search board %s failed (%s): searching on alone", name, board.path, exc)
        finally:
            if sid is not None:
                try:
                    board.retract(sid)
                except sqlite3.Error:
                    pass
        for i in range(n):  # what the board did not bring, when it failed
            if i not in got:
                got[i] = run(units[i])
        runner.remote = remote  # units run by other processes, for the log
        return [got[i] for i in range(n)]

    runner.remote = 0
    return runner


def object_to_dict(obj) -> dict:
    """The object exactly as built (floats survive JSON exactly), for a helper to search."""
    def mesh(m):
        return {"vertices": np.asarray(m.vertices, dtype=float).tolist(), "faces": np.asarray(m.faces).tolist()}

    return {"name": obj.name, "mesh": mesh(obj.mesh), "pieces": [mesh(p) for p in obj.pieces or []],
            "weight": float(obj.weight), "material": asdict(obj.material),
            "com": np.asarray(obj.com, dtype=float).tolist(),
            "obb": {"X_OB": np.asarray(obj.obb.X_OB).tolist(), "extents": np.asarray(obj.obb.extents).tolist()},
            "size": float(obj.size), "max_radius": float(obj.max_radius), "source": obj.source}


def object_from_dict(d: dict):
    """The object :func:`object_to_dict` wrote."""
    import trimesh

    from gkb.materials import Material
    from gkb.objects import OBB, GraspObject

    def mesh(m):
        return trimesh.Trimesh(np.asarray(m["vertices"], dtype=float), np.asarray(m["faces"], dtype=np.int64),
                               process=False)

    return GraspObject(name=d["name"], mesh=mesh(d["mesh"]), weight=float(d["weight"]),
                       material=Material(**d["material"]), com=np.asarray(d["com"], dtype=float),
                       obb=OBB(np.asarray(d["obb"]["X_OB"], dtype=float), np.asarray(d["obb"]["extents"], dtype=float)),
                       size=float(d["size"]), max_radius=float(d["max_radius"]),
                       pieces=[mesh(p) for p in d["pieces"]], source=d.get("source"))


def search_spec(obj, search_cfg, hold_cfg, volumes: bool) -> dict:
    """What a helper needs to search the owner's object: the object, its fingerprint, the
    search and hold settings."""
    return {"object": object_to_dict(obj), "fingerprint": fingerprint(obj), "search": asdict(search_cfg),
            "hold": asdict(hold_cfg), "volumes": bool(volumes), "name": obj.name}


def help_searches(board: Board, key: str, sim) -> dict[str, tuple[int, float]]:
    """Run units of the other jobs' open searches of ``key`` on ``sim`` until none is left;
    returns, per object name, the units run and the seconds spent. A search whose spec this
    gkb cannot read, or whose object does not match its fingerprint, is left to its owner; a
    search whose owner died or ended is left at once."""
    from gkb.hold import HoldConfig
    from gkb.search import SearchConfig, run_unit, search_units

    built: dict[tuple[int, str], tuple | None] = {}
    done: dict[str, tuple[int, float]] = {}
    while True:
        todo = [(sid, token, spec) for sid, token, spec in board.open_searches(key) if built.get((sid, token), ()) is not None]
        if not todo:
            break
        sid, token, spec = todo[0]
        if (sid, token) not in built:
            try:
                obj = object_from_dict(spec["object"])
                cfg, hold = SearchConfig(**spec["search"]), HoldConfig(**spec["hold"])
                built[(sid, token)] = (obj, cfg, hold, search_units(obj, cfg), bool(spec["volumes"])) \
                    if fingerprint(obj) == spec["fingerprint"] else None
            except (KeyError, TypeError, ValueError) as exc:
                log.info("not helping with %s: its search cannot be read here (%s)", spec.get("name"), exc)
                built[(sid, token)] = None
            continue
        obj, cfg, hold, units, volumes = built[(sid, token)]
        if getattr(sim, "obj", None) is not obj:
            sim.load_object(obj)
        t = time.perf_counter()
        k = 0
        while (i := board.claim(sid, last=True, token=token)) is not None:
            try:
                r = run_unit(sim, obj, cfg, hold, units[i], volumes=volumes)
            except BaseException:
                board.release(sid, i)
                raise
            k += board.post(sid, i, r.to_dict(), token=token)
        if k:
            n, s = done.get(obj.name, (0, 0.0))
            done[obj.name] = (n + k, s + time.perf_counter() - t)
    return done
