"""The grasping knowledge base on disk: one SQLite file.

A store holds the object types (their feature distributions, the samples their deviations
come from, their pregrasp sets), the force look-up table and the runs that trained them.
It is an ordinary SQLite 3 database, readable with any SQLite client; numbers are REAL
columns or JSON arrays of numbers (never pickles), so a float64 comes back bit for bit.

Several processes may use one store at once (the jobs of a Hydra sweep): it is in WAL mode
(readers never wait for the writer), every write is one ``BEGIN IMMEDIATE`` transaction
(writers queue for up to ``timeout`` seconds rather than fail; beyond it the error says so),
and a write interrupted by an exception, by the process being killed or by a full disk leaves
the store as it was before. A disk too full for SQLite's ``-shm`` file is said as such, not
taken for a damaged store.

Opening checks the file first, read-only: a file that is not an SQLite database, an SQLite
database that is not a gkb store, a store written by a newer gkb, or a damaged file raises
:class:`StoreError` naming the file and the problem in one line, and the file is left as it
was (gkb never creates its tables in someone else's database). A store in a folder that is
not writable (where SQLite cannot create the ``-wal`` and ``-shm`` files WAL mode keeps
beside it) is read with SQLite's ``immutable`` flag, unless a non-empty ``-wal`` file holds
writes not yet merged into it (then a :class:`StoreError` says to copy it somewhere
writable); a store whose file or folder is not writable is opened read-only, and
:meth:`GraspStore.check_writable` tells before long work whether a write would succeed.

Schema, version 2 (``PRAGMA user_version`` = 2, and ``meta``)::

    meta(key TEXT PRIMARY KEY, value TEXT)
        application = 'gkb', schema_version = '2', created (UTC ISO 8601), gkb_version,
        force_edges (JSON, the force table's bin edges in kg, null for +inf),
        force_default (N)
    runs(id INTEGER PRIMARY KEY AUTOINCREMENT, started, finished, task, backend, hand,
         source, gkb_version, host, pid, config JSON)          -- what trained what, when
         (a training's run is written with its first type; finished NULL: still running,
         or stopped before its end (killed, interrupted), its committed types kept)
    types(id INTEGER PRIMARY KEY AUTOINCREMENT, name, material,
          length_mean, width_mean, height_mean REAL, shape_cov JSON (9 numbers, row-major),
          size_mean, size_std REAL, weight_mean, weight_std REAL (NULL: unknown),
          n_objects, n_good_grasps INTEGER, run_id -> runs(id), created, updated,
          stats JSON (how the type was made: training times, grasps executed, backend))
    pregrasps(type_id -> types(id) ON DELETE CASCADE, rank INTEGER, X_OH JSON (16 numbers,
              row-major: the hand pose in the type's box frame B, see gkb.gkbtypes),
              spread REAL, joints JSON or NULL, forces JSON, epsilon, volume REAL,
              PRIMARY KEY(type_id, rank))
    type_samples(type_id -> types(id) ON DELETE CASCADE, kind 'sample' | 'object', idx,
                 length, width, height, size REAL, weight REAL (NULL: unknown),
                 PRIMARY KEY(type_id, kind, idx))
    force_table(material, bin INTEGER, lower REAL, upper REAL (NULL: +inf), force REAL (the
                cell's median), n INTEGER, forces JSON, PRIMARY KEY(material, bin))

Version 1 kept pregrasps in the training object's mesh frame and had no ``stats``; such a
store is refused with a message to train it again (the grasps cannot be moved to the box
frame without the training meshes). Ids are never reused (AUTOINCREMENT). ``export_json`` writes the whole store as one JSON
document (``format: gkb-store``; each type with its ``run_id``, ``created`` and ``updated``,
which an import keeps) and ``import_json`` reads one back: checked as training
checks a type, and, like training, skipping the types whose name the store has already
(``existing='add'`` adds them anyway; ``replace=True`` makes the store a copy of the document).
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import math
import os
import socket
import sqlite3
import time
import urllib.parse
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

from gkb import __version__
from gkb.errors import GkbError, one_line, whole_number
from gkb.fileio import atomic_write
from gkb.gkbtypes import ForceTable, ObjectType, grasp_from_dict, grasp_to_dict
from gkb.transforms import is_rigid

__all__ = ["EXISTING", "EXPORT_FORMAT", "SCHEMA_VERSION", "GraspStore", "ImportReport", "StoreError", "copy_store",
           "type_problem"]

#: The schema version this gkb writes and reads (``PRAGMA user_version``).
SCHEMA_VERSION = 2

#: The ``format`` of an exported store.
EXPORT_FORMAT = "gkb-store"

#: What importing does with a type whose name the store has already: skip it, or add it.
EXISTING = ("skip", "add")

_SQLITE_MAGIC = b"SQLite format 3\x00"

_TABLES = ("meta", "runs", "types", "pregrasps", "type_samples", "force_table")

_SCHEMA = """
CREATE TABLE meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    started TEXT NOT NULL,
    finished TEXT,
    task TEXT NOT NULL DEFAULT '',
    backend TEXT NOT NULL DEFAULT '',
    hand TEXT NOT NULL DEFAULT '',
    source TEXT NOT NULL DEFAULT '',
    gkb_version TEXT NOT NULL DEFAULT '',
    host TEXT NOT NULL DEFAULT '',
    pid INTEGER,
    config TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE types (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    material TEXT NOT NULL,
    length_mean REAL NOT NULL,
    width_mean REAL NOT NULL,
    height_mean REAL NOT NULL,
    shape_cov TEXT NOT NULL,
    size_mean REAL NOT NULL,
    size_std REAL NOT NULL,
    weight_mean REAL,
    weight_std REAL,
    n_objects INTEGER NOT NULL,
    n_good_grasps INTEGER NOT NULL DEFAULT 0,
    run_id INTEGER REFERENCES runs(id) ON DELETE SET NULL,
    created TEXT NOT NULL,
    updated TEXT NOT NULL,
    stats TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE pregrasps (
    type_id INTEGER NOT NULL REFERENCES types(id) ON DELETE CASCADE,
    rank INTEGER NOT NULL,
    X_OH TEXT NOT NULL,
    spread REAL NOT NULL,
    joints TEXT,
    forces TEXT NOT NULL,
    epsilon REAL NOT NULL,
    volume REAL NOT NULL,
    PRIMARY KEY (type_id, rank)
);
CREATE TABLE type_samples (
    type_id INTEGER NOT NULL REFERENCES types(id) ON DELETE CASCADE,
    kind TEXT NOT NULL CHECK (kind IN ('sample', 'object')),
    idx INTEGER NOT NULL,
    length REAL NOT NULL,
    width REAL NOT NULL,
    height REAL NOT NULL,
    size REAL NOT NULL,
    weight REAL,
    PRIMARY KEY (type_id, kind, idx)
);
CREATE TABLE force_table (
    material TEXT NOT NULL,
    bin INTEGER NOT NULL,
    lower REAL NOT NULL,
    upper REAL,
    force REAL NOT NULL,
    n INTEGER NOT NULL,
    forces TEXT NOT NULL,
    PRIMARY KEY (material, bin)
);
"""


class StoreError(GkbError):
    """A grasp store cannot be opened, read or written: the message names the file."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")


def _json(value) -> str:
    return json.dumps(value, allow_nan=False, separators=(",", ":"))


def _real(v) -> float | None:
    """A float for a REAL column; NaN (unknown) is NULL."""
    v = float(v)
    return None if math.isnan(v) else v


def _nan(v) -> float:
    return math.nan if v is None else float(v)


def _type_label(d, k: int) -> str:
    """How an export's messages name its type ``d``, the ``k``-th of its list (from 0)."""
    if isinstance(d, dict):
        tid, name = d.get("id"), d.get("name")
        if tid is not None or name:
            return " ".join(x for x in (f"id {tid}" if tid is not None else "", f"'{name}'" if name else "") if x)
    return f"#{k + 1} of the list"


def _one_line(exc: BaseException) -> str:
    return one_line(exc) or type(exc).__name__


#: SQLite's busy timeout is a C int of milliseconds.
_MAX_BUSY_MS = 2**31 - 1

#: SQLite's primary result codes that mean "cannot open, lock or write", not "damaged":
#: SQLITE_PERM, _BUSY, _LOCKED, _NOMEM, _READONLY, _IOERR (a failing or full disk: SQLite
#: cannot make its -shm file), _FULL, _CANTOPEN, _AUTH.
_NOT_DAMAGE = frozenset({3, 5, 6, 7, 8, 10, 13, 14, 23})

#: SQLITE_BUSY and SQLITE_LOCKED: another connection holds the lock.
_BUSY = frozenset({5, 6})

#: The range of an SQLite INTEGER.
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def _code(exc: sqlite3.Error) -> int | None:
    code = getattr(exc, "sqlite_errorcode", None)
    return code & 0xFF if isinstance(code, int) else None


def _not_damage(exc: sqlite3.Error) -> bool:
    return _code(exc) in _NOT_DAMAGE


def _disk_full(folder: Path) -> bool:
    try:
        return os.statvfs(folder).f_bavail == 0
    except (OSError, AttributeError):
        return False


def _integer(v) -> bool:
    """An integer an SQLite INTEGER column can hold (not a bool)."""
    return isinstance(v, int) and not isinstance(v, bool) and _INT_MIN <= v <= _INT_MAX


def _problems(rows, n: int = 3) -> str:
    """SQLite's integrity-check rows (each may hold several lines) as one line: the first
    ``n`` problems joined by '; '."""
    lines = [" ".join(line.split()) for row in rows for line in str(row).splitlines()]
    found = [line for line in lines if line and not (line.startswith("***") and line.endswith("***"))]
    if not found:
        return "; ".join(lines) or "integrity check failed"
    more = f" (and {len(found) - n} more)" if len(found) > n else ""
    return "; ".join(found[:n]) + more


def _check_timeout(timeout, label: str) -> float:
    bad = StoreError(f"store.timeout must be a finite number of seconds >= 0, got {timeout!r} (gkb store '{label}')")
    if isinstance(timeout, bool):
        raise bad
    try:
        t = float(timeout)
    except (TypeError, ValueError):
        raise bad from None
    if not (math.isfinite(t) and t >= 0):
        raise bad
    return t


def _os_problem(exc: OSError, target: Path) -> str:
    """An OSError as one line, naming its file when that is not ``target``."""
    what = exc.strerror or (errno.errorcode.get(exc.errno, "") if exc.errno else "") or _one_line(exc)
    name = exc.filename
    if name is not None and str(name) != str(target):
        what = f"{what}: '{name}'"
    return " ".join(str(what).split())


def _pregrasp_row(type_id: int, rank: int, g) -> tuple:
    d = grasp_to_dict(g)
    return (
        type_id,
        rank,
        _json([v for row in d["X_OH"] for v in row]),
        d["spread"],
        None if d["joints"] is None else _json(d["joints"]),
        _json(d["forces"]),
        d["epsilon"],
        d["volume"],
    )


def _nums(a) -> list:
    return [round(float(v), 6) for v in np.asarray(a, dtype=np.float64).reshape(-1)]


def _holds(have: list, want: list) -> bool:
    """Whether the values ``have`` hold the values ``want``, repeats counted."""
    from collections import Counter

    return not (Counter(want) - Counter(have))


def type_problem(t: ObjectType, spread_limits: tuple[float, float] | None = None, hand=None) -> str | None:
    """What makes ``t`` a type training could not have made ("FIELD ...: PROBLEM"), or
    None: an empty name, a shape, size or weight (or a sample or object row) <= 0, a shape
    (or an object row) longer than the longest object training takes
    (:data:`gkb.objects.MAX_LENGTH`), counts beyond an SQLite INTEGER, no object or no
    pregrasp, a pregrasp whose X_OH is not a rigid transform or puts the palm more than twice
    that length from the box, or whose forces, volume or epsilon are negative, and, given the hand's
    ``spread_limits``, a pregrasp spread outside them; given the ``hand``
    (:class:`gkb.hand.HandModel`), also its spread limits, and a pregrasp whose forces are not
    one a finger or exceed the fingers' force limit, or whose joints are not one a joint."""
    from gkb.objects import MAX_LENGTH

    if not str(t.name).strip():
        return "name must not be empty"
    if not np.all(t.shape_mean > 0):
        return f"shape_mean must be > 0 m, not {_nums(t.shape_mean)}"
    if not np.all(t.shape_mean <= MAX_LENGTH):
        return f"shape_mean must be at most {MAX_LENGTH:g} m (the longest object training takes), not {_nums(t.shape_mean)}"
    for key in ("n_objects", "n_good_grasps"):
        if not _integer(getattr(t, key)):
            return f"{key} must be an integer of at most {_INT_MAX}, not {getattr(t, key)!r}"
    if t.n_objects < 1:
        return f"n_objects must be >= 1 (a type is made from an object), not {t.n_objects}"
    if not t.pregrasps:
        return "pregrasps must not be empty (a type holds the good grasps found on its objects)"
    if not t.size_mean > 0:
        return f"size_mean must be > 0, not {t.size_mean!r}"
    if not (math.isnan(t.weight_mean) or t.weight_mean > 0):
        return f"weight_mean must be > 0 kg or null (unknown), not {t.weight_mean!r}"
    for key, rows in (("samples", t.samples), ("objects", t.objects)):
        for i, row in enumerate(rows):
            if not (np.all(row[:4] > 0) and (math.isnan(row[4]) or row[4] > 0)):
                return f"{key} row {i} must be > 0 (only a weight may be null), not {_nums(row)}"
    for i, row in enumerate(t.objects):
        if not np.all(row[:3] <= MAX_LENGTH):
            return f"objects row {i} must be at most {MAX_LENGTH:g} m long, not {_nums(row)}"
    for k, g in enumerate(t.pregrasps):
        if not is_rigid(g.X_OH):
            return f"pregrasp {k} X_OH is not a rigid transform (a rotation and a translation; no scale, shear or mirror)"
        forces = np.asarray(g.forces, dtype=np.float64).reshape(-1)
        if np.any(forces < 0):
            return f"pregrasp {k} forces must be >= 0 N, not {_nums(forces)}"
        if not float(g.volume) >= 0:
            return f"pregrasp {k} volume must be >= 0, not {float(g.volume)!r}"
        if not (math.isfinite(float(g.epsilon)) and float(g.epsilon) >= 0):
            return f"pregrasp {k} epsilon must be >= 0, not {float(g.epsilon)!r}"
        reach = float(np.linalg.norm(np.asarray(g.X_OH, dtype=np.float64)[:3, 3]))
        if not reach <= 2.0 * MAX_LENGTH:
            return (f"pregrasp {k} X_OH puts the palm {reach:.6g} m from the type's box (more than "
                    f"{2.0 * MAX_LENGTH:g} m: no hand reaches an object from there)")
        if hand is not None:
            n, f_max = len(hand.fingers), max(float(f.force_limit) for f in hand.fingers)
            if len(forces) != n:
                return f"pregrasp {k} has {len(forces)} finger forces; the {hand.name} hand has {n} fingers"
            if np.any(forces > f_max + 1e-9):
                return f"pregrasp {k} forces {_nums(forces)} N exceed the {hand.name} hand's {f_max:g} N a finger"
            if g.joints is not None and len(np.asarray(g.joints).reshape(-1)) != hand.n_joints:
                return (f"pregrasp {k} has {len(np.asarray(g.joints).reshape(-1))} joint values; the {hand.name} hand "
                        f"has {hand.n_joints} joints")
        limits = spread_limits if spread_limits is not None else (None if hand is None else hand.spread_limits)
        if limits is not None:
            lo, hi = (float(v) for v in limits)
            if not (lo - 1e-9 <= float(g.spread) <= hi + 1e-9):
                return (f"pregrasp {k} spread {float(g.spread):.6g} rad is outside the hand's spread limits "
                        f"[{lo:.6g}, {hi:.6g}]")
    return None


@dataclass
class ImportReport:
    """What :meth:`GraspStore.import_json_report` did."""

    ids: list[int] = field(default_factory=list)  # the imported types' ids, in the document's order
    skipped: list[str] = field(default_factory=list)  # names of the types not imported: the store has them
    runs: int = 0  # runs added
    forces: int = 0  # force-table values added
    force_overlap: bool = False  # some types skipped, others imported: their force values all added


def copy_store(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """A consistent copy of the store ``src`` at ``dst`` (SQLite's backup API: safe while
    other processes write to ``src``), written to a temporary file and renamed over ``dst``.
    A ``src`` in a folder that is not writable is read as :class:`GraspStore` reads it there."""
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.copy-{os.getpid()}")
    tmp.unlink(missing_ok=True)
    reader = None
    try:
        if os.access(Path(src).absolute().parent, os.W_OK):
            a = sqlite3.connect(src)
        else:  # SQLite cannot make the -shm file a reader of a WAL store needs there
            reader = GraspStore(src, create=False, readonly=True)
            a = reader.con
        b = sqlite3.connect(tmp)
        try:
            a.backup(b)
        finally:
            b.close()
            a.close()
        tmp.replace(dst)
    except sqlite3.Error as exc:
        tmp.unlink(missing_ok=True)
        raise StoreError(f"cannot copy store '{src}' to '{dst}': {_one_line(exc)}") from None
    finally:
        if reader is not None:
            reader.close()
    return dst


class GraspStore:
    """A grasping knowledge base in an SQLite file (see the module docstring).

    Args:
        path: the store's file; created (with its tables) when missing or empty.
        create: when False a missing file is an error instead.
        readonly: open for reading only (writes raise :class:`StoreError`). A store whose
            file or folder is not writable is opened read-only whatever ``readonly`` says:
            reading works, and a write (or :meth:`check_writable`) raises :class:`StoreError`
            saying why.
        timeout: seconds (a finite number >= 0) a write waits for another process's write
            before it fails.

    Use as a context manager, or call :meth:`close`.

    Raises:
        StoreError: the file is not a gkb store, is of a newer schema, is damaged, or
            cannot be opened or created (its folder missing or not writable); the timeout
            is not a number >= 0; the message names the file and the problem.
    """

    def __init__(self, path: str | os.PathLike, *, create: bool = True, readonly: bool = False, timeout: float = 60.0):
        if not isinstance(path, (str, os.PathLike)) or not str(path):
            raise StoreError(f"a gkb store is a file path, not {path!r}")
        self.path = Path(path)
        self._con: sqlite3.Connection | None = None
        self._immutable = False  # opened with SQLite's immutable=1: the folder is not writable
        self._unwritable: str | None = None  # why writes are refused although readonly was not asked
        label = str(self.path)
        self.timeout = _check_timeout(timeout, label)
        self._busy_ms = min(int(self.timeout * 1000), _MAX_BUSY_MS)
        self.readonly = bool(readonly)
        exists = self.path.exists()
        if exists and not self.path.is_file():
            raise StoreError(f"gkb store '{label}' is not a file")
        if not exists and (not create or readonly):
            raise StoreError(f"gkb store '{label}' does not exist")
        if exists and self.path.stat().st_size > 0:
            self._check_access()
            self._inspect()
            self._con = self._connect(self.readonly)
        elif readonly:
            raise StoreError(f"gkb store '{label}' is empty")
        else:
            self._check_folder_for_new()
            self._con = self._connect(False)
            try:
                self._initialise()
            except BaseException:
                self.close()
                raise
        if not self.readonly:
            self._wal()

    # -- opening ---------------------------------------------------------------------------
    def _error(self, problem: str) -> StoreError:
        return StoreError(f"gkb store '{self.path}': {problem}")

    def _folder(self) -> Path:
        return self.path.absolute().parent

    def _check_folder_for_new(self) -> None:
        """A store to create: its folder must exist and be writable."""
        folder = self._folder()
        if not folder.exists():
            raise StoreError(f"gkb store '{self.path}' cannot be created: the folder of '{self.path}' does not exist")
        if not folder.is_dir():
            raise StoreError(f"gkb store '{self.path}' cannot be created: '{folder}' is not a folder")
        if not os.access(folder, os.W_OK):
            raise StoreError(f"gkb store '{self.path}' cannot be created: its folder '{folder}' is not writable")

    def _check_access(self) -> None:
        """An existing store: open it read-only when its folder or file is not writable.

        SQLite keeps a store in WAL mode with two files beside it (``-wal``, ``-shm``) that
        even a reader creates; in a folder where they cannot be created the store is opened
        ``immutable``, which takes no locks and reads no ``-wal``. That is safe only when
        no process has the store open: a writer (one that may write the folder, or opened
        the store before the folder became read-only) always has its ``-wal`` and ``-shm``
        files there, and a rollback ``-journal`` is a write in progress. So the store is read
        immutable when none of them is beside it, or on a read-only file system with no
        unmerged writes (nothing can write there); otherwise it is refused."""
        folder = self._folder()
        if not os.access(folder, os.W_OK):
            side = {ext: self.path.with_name(self.path.name + ext) for ext in ("-wal", "-shm", "-journal")}
            sizes = {ext: f.stat().st_size for ext, f in side.items() if f.exists()}
            try:
                read_only_fs = bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
            except (OSError, AttributeError):
                read_only_fs = False
            unmerged = sizes.get("-wal", 0) > 0 or "-journal" in sizes
            if unmerged or (sizes and not read_only_fs):
                what = (f"has unmerged writes in '{side['-wal'].name}'" if sizes.get("-wal", 0) > 0 else
                        f"has a write in progress ('{side['-journal'].name}')" if "-journal" in sizes else
                        f"may be open in another process (its {' and '.join(sorted(sizes))} files are beside it)")
                raise self._error(
                    f"cannot be read here: its folder '{folder}' is read-only and the store {what}: copy the store "
                    "with the files beside it to a writable folder and open it there"
                )
            self._immutable = True
            if not self.readonly:
                self.readonly = True
                self._unwritable = (f"its folder '{folder}' is not writable (SQLite needs to create the store's "
                                    "-wal and -shm files beside it): copy the store to a writable folder to change it")
        elif not self.readonly and not os.access(self.path, os.W_OK):
            self.readonly = True
            self._unwritable = "the file is not writable"

    def _ro_uri(self) -> str:
        query = "mode=ro&immutable=1" if self._immutable else "mode=ro"
        return "file:" + urllib.parse.quote(str(self.path.resolve())) + "?" + query

    def _inspect(self) -> None:
        """Check, read-only, that the file is a gkb store this gkb can use."""
        try:
            with open(self.path, "rb") as f:
                head = f.read(100)
        except OSError as exc:
            raise self._error(f"cannot be read: {_one_line(exc)}") from None
        if len(head) < 100 or head[:16] != _SQLITE_MAGIC:
            raise self._error("is not a gkb store: it is not an SQLite database")
        try:
            con = sqlite3.connect(self._ro_uri(), uri=True, timeout=self._busy_ms / 1000, isolation_level=None)
        except sqlite3.Error as exc:
            raise self._error(f"cannot be opened: {self._sqlite_problem(exc)}") from None
        try:
            con.execute(f"PRAGMA busy_timeout = {self._busy_ms}")
            self._check_schema(con)
            check = [r[0] for r in con.execute("PRAGMA quick_check(5)")]
            if check != ["ok"]:
                raise self._error(f"is damaged: {_problems(check)}")
        except StoreError:
            raise
        except sqlite3.DatabaseError as exc:
            if _not_damage(exc):
                raise self._error(f"cannot be opened: {self._sqlite_problem(exc)}") from None
            raise self._error(f"is damaged or not a database: {_one_line(exc)}") from None
        finally:
            con.close()

    def _sqlite_problem(self, exc: sqlite3.Error) -> str:
        """SQLite's error as one line, saying so when the disk is full or another process
        holds the lock."""
        what = _one_line(exc)
        if _code(exc) in (10, 13) and _disk_full(self._folder()):
            what += f" (no space is left on the disk of '{self._folder()}')"
        elif _code(exc) in _BUSY:
            what += (f" (another process has been writing to it for longer than the timeout, "
                     f"{self.timeout:g} s: store.timeout)")
        return what

    def _check_schema(self, con: sqlite3.Connection) -> None:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "meta" not in tables:
            what = "an empty SQLite database" if not tables else "an SQLite database without gkb's meta table"
            raise self._error(f"is not a gkb store: it is {what}")
        columns = {r[1] for r in con.execute("PRAGMA table_info(meta)")}
        if not {"key", "value"} <= columns:
            raise self._error("is not a gkb store: its meta table is not gkb's")
        meta = {str(k): str(v) for k, v in con.execute("SELECT key, value FROM meta")}
        if meta.get("application") != "gkb":
            raise self._error(f"is not a gkb store: its meta application is {meta.get('application')!r}, not 'gkb'")
        user_version = int(con.execute("PRAGMA user_version").fetchone()[0])
        try:
            meta_version = int(meta.get("schema_version", ""))
        except ValueError:
            raise self._error(f"is damaged: schema_version {meta.get('schema_version')!r} is not a number") from None
        if max(user_version, meta_version) > SCHEMA_VERSION:
            raise self._error(
                f"has schema version {max(user_version, meta_version)}, newer than this gkb's "
                f"{SCHEMA_VERSION}: upgrade gkb to use it"
            )
        if 1 <= user_version == meta_version < SCHEMA_VERSION:
            raise self._error(
                f"has schema version {user_version}, older than this gkb's {SCHEMA_VERSION} (its pregrasps are in "
                "the training objects' frames): train a new store, e.g. gkb task=train store.path=NEW.sqlite"
            )
        if user_version != meta_version or user_version < 1:
            raise self._error(
                f"is damaged: user_version {user_version} and meta schema_version {meta_version} disagree"
            )
        missing = [t for t in _TABLES if t not in tables]
        if missing:
            raise self._error(f"is damaged: it lacks the table(s) {', '.join(missing)}")

    def _connect(self, readonly: bool) -> sqlite3.Connection:
        try:
            if readonly:
                con = sqlite3.connect(self._ro_uri(), uri=True, timeout=self._busy_ms / 1000, isolation_level=None)
            else:
                con = sqlite3.connect(str(self.path), timeout=self._busy_ms / 1000, isolation_level=None)
            con.execute(f"PRAGMA busy_timeout = {self._busy_ms}")
            con.execute("PRAGMA foreign_keys = ON")
        except sqlite3.Error as exc:
            raise self._error(f"cannot be opened: {self._sqlite_problem(exc)}") from None
        return con

    def _wal(self) -> None:
        # Switching to WAL needs an exclusive lock, and SQLite does not wait for it (no busy
        # handler): the jobs of a sweep that create one store at once retry here.
        deadline = time.monotonic() + self.timeout
        delay = 0.02
        while True:
            try:
                mode = self._con.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                break
            except sqlite3.OperationalError as exc:
                if ("locked" not in str(exc) and "busy" not in str(exc)) or time.monotonic() > deadline:
                    raise self._error(f"cannot switch to WAL mode: {self._sqlite_problem(exc)}") from None
                time.sleep(delay)
                delay = min(2 * delay, 0.5)
            except sqlite3.Error as exc:
                raise self._error(f"cannot switch to WAL mode: {self._sqlite_problem(exc)}") from None
        if str(mode).lower() != "wal":
            raise self._error(f"cannot switch to WAL mode (journal mode is {mode})")

    def _initialise(self) -> None:
        """Create the tables of a new store, or check the store another process just made."""
        with self._write() as con:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables:
                self._check_schema(con)
                return
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    con.execute(statement)
            ft = ForceTable()
            meta = {
                "application": "gkb",
                "schema_version": str(SCHEMA_VERSION),
                "created": _now(),
                "gkb_version": __version__,
                "force_edges": _json([None if math.isinf(e) else e for e in ft.edges]),
                "force_default": repr(ft.default_force),
            }
            con.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", sorted(meta.items()))
            con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    # -- plumbing --------------------------------------------------------------------------
    @property
    def con(self) -> sqlite3.Connection:
        if self._con is None:
            raise self._error("is closed")
        return self._con

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._con is not None:
            try:
                self._con.close()
            finally:
                self._con = None

    def __enter__(self) -> "GraspStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction: ``BEGIN IMMEDIATE`` ... ``COMMIT``, rolled back on any error."""
        if self.readonly:
            raise self._read_only_error()
        con = self.con
        try:
            con.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            raise self._error(f"cannot start a write: {self._sqlite_problem(exc)}") from None
        try:
            yield con
        except BaseException:
            con.rollback()
            raise
        try:
            con.execute("COMMIT")
        except sqlite3.Error as exc:
            con.rollback()
            raise self._error(f"cannot commit: {self._sqlite_problem(exc)}") from None

    def _read_only_error(self) -> StoreError:
        return self._error(f"cannot be written: {self._unwritable}" if self._unwritable else "is open read-only")

    def check_writable(self) -> None:
        """Raise :class:`StoreError` now when a write to this store would fail (opened
        read-only, its file or folder not writable, the file immutable, another process
        holding the write lock beyond ``timeout``): a cheap check before long work. It
        begins a write transaction, touches nothing and rolls it back: the file is not
        changed."""
        if self.readonly:
            raise self._read_only_error()
        con = self.con
        try:
            con.execute("BEGIN IMMEDIATE")
            # SQLite grants BEGIN IMMEDIATE on a read-only file: only a write statement fails
            con.execute("UPDATE meta SET value = value WHERE key = 'application'")
        except sqlite3.Error as exc:
            raise self._error(f"cannot be written: {self._sqlite_problem(exc)}") from None
        finally:
            if con.in_transaction:
                con.rollback()

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        """A consistent snapshot for several selects."""
        con = self.con
        con.execute("BEGIN")
        try:
            yield con
        finally:
            con.rollback()

    def _sql(self, fn, *args):
        try:
            return fn(*args)
        except StoreError:
            raise
        except sqlite3.Error as exc:
            raise self._error(self._sqlite_problem(exc)) from None

    @property
    def schema_version(self) -> int:
        return int(self.con.execute("PRAGMA user_version").fetchone()[0])

    def meta(self) -> dict:
        """The ``meta`` table as a dict."""
        return dict(self.con.execute("SELECT key, value FROM meta").fetchall())

    # -- runs ------------------------------------------------------------------------------
    def start_run(
        self, *, task: str = "", backend: str = "", hand: str = "", source: str = "", config: Mapping | None = None
    ) -> int:
        """Record a run (what trains the store: task, backend, hand, the objects' source and
        the config as JSON) and return its id; types added with ``run_id`` point to it."""
        cfg = self._run_config(config)

        def go():
            with self._write() as con:
                return self._insert_run(con, task, backend, hand, source, cfg)

        return self._sql(go)

    def _run_config(self, config: Mapping | None) -> str:
        """A run's config as the JSON the ``runs`` table keeps; a one-line error if it is none."""
        try:
            return _json(dict(config or {}))
        except (TypeError, ValueError) as exc:
            raise self._error(f"run config is not JSON: {_one_line(exc)}") from None

    def _insert_run(self, con, task: str, backend: str, hand: str, source: str, cfg: str,
                    finished: bool = False, started: str | None = None) -> int:
        """Add a run record in the open transaction ``con`` (``cfg`` is its config's JSON);
        ``started`` defaults to now, ``finished`` stamps it finished now too."""
        now = _now()
        cur = con.execute(
            "INSERT INTO runs (started, finished, task, backend, hand, source, gkb_version, host, pid, config) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (started or now, now if finished else None, task, backend, hand, source, __version__,
             socket.gethostname(), os.getpid(), cfg),
        )
        return int(cur.lastrowid)

    def finish_run(self, run_id: int) -> None:
        """Stamp a run's finishing time."""

        def go():
            with self._write() as con:
                if con.execute("UPDATE runs SET finished = ? WHERE id = ?", (_now(), int(run_id))).rowcount != 1:
                    raise self._error(f"has no run {run_id}")

        self._sql(go)

    def check_hand(self, hand) -> None:
        """A :class:`StoreError` unless the store's types are the ``hand``'s
        (:class:`gkb.hand.HandModel`): every run that made types ran it, and every type's
        pregrasps fit it (a joint value a joint, a force a finger, within its spread and force
        limits), as an import checks them."""
        rows = self.con.execute(
            "SELECT DISTINCT r.hand FROM runs r JOIN types t ON t.run_id = r.id WHERE r.hand != ?",
            (str(hand.name),)).fetchall()
        others = sorted(str(r[0]) for r in rows if r[0])
        if others:
            raise self._error(f"its types were trained with hand {', '.join(repr(o) for o in others)}, "
                              f"not this run's '{hand.name}' (hand.name={others[0]})")
        for t in self.types():
            problem = type_problem(t, hand=hand)
            if problem:
                raise self._error(f"object type '{t.name}' does not fit hand '{hand.name}': {problem}")

    def runs(self) -> list[dict]:
        """Every run, oldest first."""
        cur = self.con.execute("SELECT * FROM runs ORDER BY id")
        names = [c[0] for c in cur.description]
        out = []
        for row in cur.fetchall():
            d = dict(zip(names, row))
            d["config"] = json.loads(d["config"])
            out.append(d)
        return out

    # -- types -----------------------------------------------------------------------------
    def _valid(self, t: ObjectType) -> ObjectType:
        if not isinstance(t, ObjectType):
            raise self._error(f"can store only ObjectType, not {type(t).__name__}")
        try:
            v = ObjectType.from_dict(t.to_dict())
        except (ValueError, TypeError) as exc:
            raise self._error(f"object type '{t.name}' is invalid: {_one_line(exc)}") from None
        problem = type_problem(v)
        if problem:
            raise self._error(f"object type '{t.name}' is invalid: {problem}")
        return v

    def _insert_rows(self, con: sqlite3.Connection, tid: int, t: ObjectType) -> None:
        con.executemany(
            "INSERT INTO pregrasps (type_id, rank, X_OH, spread, joints, forces, epsilon, volume) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [_pregrasp_row(tid, rank, g) for rank, g in enumerate(t.pregrasps)],
        )
        rows = [("sample", i, r) for i, r in enumerate(t.samples)] + [("object", i, r) for i, r in enumerate(t.objects)]
        con.executemany(
            "INSERT INTO type_samples (type_id, kind, idx, length, width, height, size, weight) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [(tid, kind, i, float(r[0]), float(r[1]), float(r[2]), float(r[3]), _real(r[4])) for kind, i, r in rows],
        )

    @staticmethod
    def _type_values(t: ObjectType) -> tuple:
        return (
            t.name,
            t.material,
            float(t.shape_mean[0]),
            float(t.shape_mean[1]),
            float(t.shape_mean[2]),
            _json([float(v) for v in np.asarray(t.shape_cov).reshape(9)]),
            float(t.size_mean),
            float(t.size_std),
            _real(t.weight_mean),
            _real(t.weight_std),
            int(t.n_objects),
            int(t.n_good_grasps),
            _json(t.stats),
        )

    def _insert_type(self, con, t: ObjectType, run_id, tid=None, created=None, updated=None) -> int:
        now = _now()
        cur = con.execute(
            "INSERT INTO types (id, name, material, length_mean, width_mean, height_mean, shape_cov, "
            "size_mean, size_std, weight_mean, weight_std, n_objects, n_good_grasps, stats, run_id, created, updated) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (tid, *self._type_values(t), run_id, created or now, updated or created or now),
        )
        new_id = int(cur.lastrowid)
        self._insert_rows(con, new_id, t)
        return new_id

    def add_type(self, t: ObjectType, *, run_id: int | None = None) -> int:
        """Store ``t`` as a new type (its ``id`` is ignored) in one transaction; return its id.

        ``t`` itself is not modified: set ``t.id`` from the answer to keep them together.
        """
        v = self._valid(t)
        return self._sql(lambda: self._add(v, run_id))

    def _add(self, t: ObjectType, run_id) -> int:
        with self._write() as con:
            return self._insert_type(con, t, run_id)

    def replace_type(self, t: ObjectType, *, run_id: int | None = None) -> None:
        """Overwrite the stored type ``t.id`` with ``t`` (features, samples, pregrasps) in one
        transaction. ``run_id`` None keeps the type's run."""
        if t.id is None:
            raise self._error(f"object type '{t.name}' has no id: add it first")
        self.save_type(t, run_id=run_id)

    def save_type(self, t: ObjectType, *, force_sample: tuple | None = None, run_id: int | None = None,
                  unless_named: bool = False, new_run: Mapping | None = None) -> int | None:
        """Store what one object taught the base, in one transaction; return the type's id.

        ``t`` is added as a new type when ``t.id`` is None and overwrites type ``t.id``
        otherwise. ``force_sample`` ``(weight kg, material, force N)`` is added to the force
        look-up table in the same transaction. With ``unless_named`` nothing is written and
        None returned when a type of ``t.name`` exists already (a sweep's jobs racing to
        train one object). ``new_run`` (``task``, ``backend``, ``hand``, ``source``, ``config``,
        as :meth:`start_run` takes them) records, in the same transaction, the run that made a
        new type (``run_id`` None), finished with it. ``t`` is not modified.
        """
        v = self._valid(t)
        run_cfg = None if new_run is None else self._run_config(new_run.get("config"))

        def go():
            with self._write() as con:
                if unless_named and con.execute("SELECT 1 FROM types WHERE name = ?", (v.name,)).fetchone():
                    return None
                if v.id is None:
                    rid = run_id
                    if rid is None and new_run is not None:
                        rid = self._insert_run(con, str(new_run.get("task", "")), str(new_run.get("backend", "")),
                                               str(new_run.get("hand", "")), str(new_run.get("source", "")),
                                               run_cfg, finished=True)
                    tid = self._insert_type(con, v, rid)
                else:
                    tid = self._update_type(con, v, run_id)
                if force_sample is not None:
                    self._add_force_sample(con, force_sample)
                return tid

        return self._sql(go)

    def _update_type(self, con, v: ObjectType, run_id: int | None) -> int:
        """Overwrite type ``v.id`` (checked) with ``v``; ``run_id`` None keeps its run."""
        row = con.execute("SELECT run_id FROM types WHERE id = ?", (int(v.id),)).fetchone()
        if row is None:
            raise self._error(f"has no object type {v.id}")
        tid = int(v.id)
        con.execute(
            "UPDATE types SET name = ?, material = ?, length_mean = ?, width_mean = ?, height_mean = ?, "
            "shape_cov = ?, size_mean = ?, size_std = ?, weight_mean = ?, weight_std = ?, n_objects = ?, "
            "n_good_grasps = ?, stats = ?, run_id = ?, updated = ? WHERE id = ?",
            (*self._type_values(v), row[0] if run_id is None else run_id, _now(), tid),
        )
        con.execute("DELETE FROM pregrasps WHERE type_id = ?", (tid,))
        con.execute("DELETE FROM type_samples WHERE type_id = ?", (tid,))
        self._insert_rows(con, tid, v)
        return tid

    def _add_force_sample(self, con, force_sample: tuple) -> None:
        weight, material, force = force_sample
        ft = self._load_force_table(con)
        ft.add(float(weight), str(material), float(force))
        self._write_force_table(con, ft)

    def modify_type(self, type_id: int, change, *, force_sample: tuple | None = None) -> ObjectType:
        """Read type ``type_id``, apply ``change`` (a function of the stored type that returns
        the new one, the same id) and write the result, all in one write transaction: a
        process that changes the type at the same time waits, and neither change is lost (an
        object joining a type while another joins it too). ``force_sample`` as in
        :meth:`save_type`. Returns the type as written."""

        def go():
            with self._write() as con:
                found = self._load_types(con, "WHERE id = ?", (int(type_id),))
                if not found:
                    raise self._error(f"has no object type {type_id}")
                new = change(found[0])
                new.id = int(type_id)
                v = self._valid(new)
                self._update_type(con, v, None)
                if force_sample is not None:
                    self._add_force_sample(con, force_sample)
                return new

        return self._sql(go)

    def delete_type(self, type_id: int) -> None:
        """Remove a type with its pregrasps and samples."""

        def go():
            with self._write() as con:
                if con.execute("DELETE FROM types WHERE id = ?", (int(type_id),)).rowcount != 1:
                    raise self._error(f"has no object type {type_id}")

        self._sql(go)

    def _load_types(self, con, where: str = "", args: tuple = ()) -> list[ObjectType]:
        rows = con.execute(
            "SELECT id, name, material, length_mean, width_mean, height_mean, shape_cov, size_mean, size_std, "
            f"weight_mean, weight_std, n_objects, n_good_grasps, stats FROM types {where} ORDER BY id",
            args,
        ).fetchall()
        out = []
        for r in rows:
            tid = int(r[0])
            try:
                grasps = []
                for g in con.execute(
                    "SELECT X_OH, spread, joints, forces, epsilon, volume FROM pregrasps WHERE type_id = ? ORDER BY rank",
                    (tid,),
                ):
                    grasps.append(
                        grasp_from_dict(
                            {
                                "X_OH": json.loads(g[0]),
                                "spread": g[1],
                                "joints": None if g[2] is None else json.loads(g[2]),
                                "forces": json.loads(g[3]),
                                "epsilon": g[4],
                                "volume": g[5],
                            }
                        )
                    )
                samples = {"sample": [], "object": []}
                for kind, *vals in con.execute(
                    "SELECT kind, length, width, height, size, weight FROM type_samples WHERE type_id = ? "
                    "ORDER BY kind, idx",
                    (tid,),
                ):
                    samples[kind].append([_nan(v) for v in vals])
                t = ObjectType(
                    id=tid,
                    name=r[1],
                    material=r[2],
                    shape_mean=np.array([r[3], r[4], r[5]], dtype=np.float64),
                    shape_cov=np.array(json.loads(r[6]), dtype=np.float64).reshape(3, 3),
                    size_mean=r[7],
                    size_std=r[8],
                    weight_mean=_nan(r[9]),
                    weight_std=_nan(r[10]),
                    pregrasps=grasps,
                    n_objects=int(r[11]),
                    n_good_grasps=int(r[12]),
                    stats=json.loads(r[13]),
                    samples=np.array(samples["sample"], dtype=np.float64).reshape(-1, 5),
                    objects=np.array(samples["object"], dtype=np.float64).reshape(-1, 5),
                )
            except (ValueError, TypeError, KeyError) as exc:
                raise self._error(f"object type {tid} is damaged: {_one_line(exc)}") from None
            out.append(t)
        return out

    def types(self) -> list[ObjectType]:
        """Every type, by id."""

        def go():
            with self._read() as con:
                return self._load_types(con)

        return self._sql(go)

    def get_type(self, type_id: int) -> ObjectType:
        """The type ``type_id``."""
        if not whole_number(type_id):
            raise self._error(f"object type ids are whole numbers, not {type_id!r}")

        def go():
            with self._read() as con:
                return self._load_types(con, "WHERE id = ?", (int(type_id),))

        found = self._sql(go)
        if not found:
            raise self._error(f"has no object type {type_id}")
        return found[0]

    def count_types(self) -> int:
        return int(self._sql(lambda: self.con.execute("SELECT COUNT(*) FROM types").fetchone()[0]))

    # -- force table -----------------------------------------------------------------------
    def _load_force_table(self, con) -> ForceTable:
        meta = dict(con.execute("SELECT key, value FROM meta WHERE key IN ('force_edges', 'force_default')"))
        try:
            edges = json.loads(meta["force_edges"])
            default = float(meta["force_default"])
            cells = [
                {"material": m, "bin": int(b), "forces": json.loads(f)}
                for m, b, f in con.execute("SELECT material, bin, forces FROM force_table ORDER BY material, bin")
            ]
            return ForceTable.from_dict({"edges": edges, "default_force": default, "cells": cells})
        except (KeyError, ValueError, TypeError) as exc:
            raise self._error(f"force table is damaged: {_one_line(exc)}") from None

    def force_table(self) -> ForceTable:
        """The force look-up table (empty, with the default bins, in a new store)."""

        def go():
            with self._read() as con:
                return self._load_force_table(con)

        return self._sql(go)

    def _write_force_table(self, con, ft: ForceTable) -> None:
        con.execute("DELETE FROM force_table")
        con.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES ('force_edges', ?)",
            (_json([None if math.isinf(e) else e for e in ft.edges]),),
        )
        con.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('force_default', ?)", (repr(ft.default_force),))
        con.executemany(
            "INSERT INTO force_table (material, bin, lower, upper, force, n, forces) VALUES (?, ?, ?, ?, ?, ?, ?)",
            [(r["material"], r["bin"], r["lower"], r["upper"], r["force"], r["n"], _json(r["forces"])) for r in ft.rows()],
        )

    def set_force_table(self, ft: ForceTable) -> None:
        """Replace the force table, in one transaction."""
        if not isinstance(ft, ForceTable):
            raise self._error(f"a force table must be a ForceTable, not {type(ft).__name__}")
        ft = ForceTable.from_dict(ft.to_dict())

        def go():
            with self._write() as con:
                self._write_force_table(con, ft)

        self._sql(go)

    # -- JSON ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The whole store as JSON-safe data (the document :meth:`export_json` writes)."""

        def go():
            with self._read() as con:
                types = self._load_types(con)
                run_ids = dict(con.execute("SELECT id, run_id FROM types").fetchall())
                times = {r[0]: (r[1], r[2]) for r in con.execute("SELECT id, created, updated FROM types")}
                ft = self._load_force_table(con)
                cur = con.execute("SELECT * FROM runs ORDER BY id")
                names = [c[0] for c in cur.description]
                runs = [dict(zip(names, row)) for row in cur.fetchall()]
                meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
            return types, run_ids, times, ft, runs, meta

        types, run_ids, times, ft, runs, meta = self._sql(go)
        for r in runs:
            r["config"] = json.loads(r["config"])
        docs = []
        for t in types:
            d = t.to_dict()
            d["run_id"] = run_ids.get(t.id)
            d["created"], d["updated"] = times[t.id]
            docs.append(d)
        return {
            "format": EXPORT_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "gkb_version": __version__,
            "exported": _now(),
            "created": meta.get("created"),
            "types": docs,
            "force_table": ft.to_dict(),
            "runs": runs,
        }

    def export_json(self, path: str | os.PathLike) -> Path:
        """Write the whole store to ``path`` as JSON, atomically (a temporary file in the same
        folder, renamed over ``path``, with the permissions ``open()`` would give); return the
        path. A ``path`` that is a folder or not writable, or a folder where no file can be
        made, raises :class:`StoreError` naming it, and no temporary file is left; so does the
        store's own file or one of SQLite's (``-wal``, ``-shm``, ``-journal``) or gkb's
        (``.learn-lock``) beside it, which the export would replace or SQLite delete."""
        target = Path(path)
        own = [self.path.name + suffix for suffix in ("", "-wal", "-shm", "-journal", ".learn-lock")]
        try:
            same_folder = target.absolute().parent.resolve() == self.path.absolute().parent.resolve()
        except OSError:
            same_folder = False
        if (target.name in own and same_folder) or (target.exists() and target.resolve() == self.path.resolve()):
            raise StoreError(f"gkb store export '{target}' is the store's own file or one of those beside it "
                             "(SQLite's, gkb's): give another name")
        doc = self.to_dict()
        try:
            text = json.dumps(doc, allow_nan=False, indent=1)
        except ValueError as exc:
            raise self._error(f"cannot be exported: {_one_line(exc)}") from None
        try:
            with atomic_write(target, fsync=True) as f:
                f.write(text)
                f.write("\n")
        except OSError as exc:
            raise StoreError(f"gkb store export '{target}' cannot be written: {_os_problem(exc, target)}") from None
        return target

    def _parse_export(self, source: str, doc, spread_limits=None,
                      hand=None) -> tuple[list, dict, ForceTable | None, list, dict]:
        def bad(problem: str) -> StoreError:
            return StoreError(f"gkb store export '{source}': {problem}")

        if not isinstance(doc, dict) or doc.get("format") != EXPORT_FORMAT:
            raise bad(f"is not a gkb store export (format must be '{EXPORT_FORMAT}')")
        version = doc.get("schema_version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise bad(f"schema_version must be an integer >= 1, not {version!r}")
        if version > SCHEMA_VERSION:
            raise bad(f"has schema version {version}, newer than this gkb's {SCHEMA_VERSION}")
        if version < SCHEMA_VERSION:
            raise bad(f"has schema version {version}, older than this gkb's {SCHEMA_VERSION} (its pregrasps are in the "
                      "training objects' frames): export it again from a store trained by this gkb")
        types_doc = doc.get("types")
        if not isinstance(types_doc, list):
            raise bad("'types' must be a list")
        types, run_of, times = [], {}, {}
        for k, d in enumerate(types_doc):
            # a type is named by its id and name in the messages (its place in the list, from 1,
            # when it has neither): "type 1" must not read as the id of another type
            i = _type_label(d, k)
            try:
                t = ObjectType.from_dict(d)
            except (ValueError, TypeError) as exc:
                raise bad(f"type {i}: {_one_line(exc)}") from None
            problem = type_problem(t, spread_limits, hand)
            if problem:
                raise bad(f"type {i}: {problem}")
            if t.id is not None and not (_integer(t.id) and t.id >= 1):
                raise bad(f"type {i}: id must be an integer from 1 to {_INT_MAX} or null, not {t.id!r}")
            run_id = d.get("run_id")
            if run_id is not None and not _integer(run_id):
                raise bad(f"type {i}: run_id must be an integer or null")
            stamps = (d.get("created"), d.get("updated"))
            if any(v is not None and not isinstance(v, str) for v in stamps):
                raise bad(f"type {i}: created and updated must be times (strings) or null, not {list(stamps)!r}")
            types.append(t)
            run_of[k] = run_id
            times[k] = stamps
        ids = [t.id for t in types if t.id is not None]
        if len(ids) != len(set(ids)):
            raise bad("two types have the same id")
        ft = None
        if doc.get("force_table") is not None:
            try:
                ft = ForceTable.from_dict(doc["force_table"])
            except (ValueError, TypeError) as exc:
                raise bad(f"force table: {_one_line(exc)}") from None
        runs = doc.get("runs", [])
        if not isinstance(runs, list):
            raise bad("'runs' must be a list")
        fields = ("started", "finished", "task", "backend", "hand", "source", "gkb_version", "host", "pid", "config")
        clean = []
        for i, r in enumerate(runs):
            if (not isinstance(r, dict) or not _integer(r.get("id")) or r["id"] < 1
                    or not isinstance(r.get("started"), str)):
                raise bad(f"run {i} needs an integer id from 1 to {_INT_MAX} and a started time")
            for k in ("finished", "task", "backend", "hand", "source", "gkb_version", "host"):
                if r.get(k) is not None and not isinstance(r[k], str):
                    raise bad(f"run {i}: {k} must be a string or null, not {r[k]!r}")
            if r.get("pid") is not None and not _integer(r["pid"]):
                raise bad(f"run {i}: pid must be an integer or null, not {r['pid']!r}")
            if r.get("config") is not None and not isinstance(r["config"], dict):
                raise bad(f"run {i}: config must be an object or null, not {type(r['config']).__name__}")
            try:
                cfg = _json(r.get("config") or {})
            except (TypeError, ValueError):
                raise bad(f"run {i}: config is not JSON") from None
            clean.append({"id": r["id"], **{k: r.get(k) for k in fields if k != "config"}, "config": cfg})
        known_runs = {r["id"] for r in clean}
        if len(known_runs) != len(clean):
            raise bad("two runs have the same id")
        for k, rid in run_of.items():
            i = _type_label(types_doc[k], k)
            if rid is not None and rid not in known_runs:
                raise bad(f"type {i}: run_id {rid} is not among the runs")
        return types, run_of, ft, clean, times

    def import_json(self, path: str | os.PathLike, *, replace: bool = False, existing: str = "skip",
                    spread_limits: tuple[float, float] | None = None, hand=None) -> list[int]:
        """Read a store export into this store, in one transaction; return the ids of the
        types imported (see :meth:`import_json_report`, which says what was skipped too)."""
        return self.import_json_report(path, replace=replace, existing=existing, spread_limits=spread_limits,
                                       hand=hand).ids

    def import_json_report(self, path: str | os.PathLike, *, replace: bool = False, existing: str = "skip",
                           spread_limits: tuple[float, float] | None = None, hand=None) -> ImportReport:
        """Read a store export into this store, in one transaction.

        The whole document is checked before anything is written (each type as training
        would make it, see :func:`type_problem`; a pregrasp's spread against
        ``spread_limits``, and its forces and joints against the ``hand``, when given); a bad
        document raises
        :class:`StoreError` and leaves the store as it was.

        ``replace=True`` makes the store a copy of the export, ids included. Otherwise the
        export is added to the store (types and runs get new ids; the force tables must have
        the same bins unless this one is empty), as training adds to it:

        - ``existing='skip'`` (the default): a type whose name the store has already is not
          imported (it is in the report's ``skipped``); a run the store has already (same
          start, host, process, task, backend, hand and source) is not copied again, and
          neither is a run only skipped types belong to. The force table does not record
          which type a value came from: when every type is skipped (one export imported
          twice) none of its values is added, so the second import changes nothing; when
          some are imported, all its values are (a skipped type's may then count twice: the
          report's ``force_overlap``), for a value equal to one the store holds may be an
          imported type's own evidence;
        - ``existing='add'``: every type, run and force-table value is added, whatever the
          store has (importing one export twice gives two types of each name and counts the
          force table's evidence twice).
        """
        if existing not in EXISTING:
            raise StoreError(f"import existing must be one of {', '.join(EXISTING)}, not {existing!r}")
        source = str(path)
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
        except OSError as exc:
            raise StoreError(f"gkb store export '{source}' cannot be read: {_one_line(exc)}") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise StoreError(f"gkb store export '{source}' is not JSON: {_one_line(exc)}") from None
        types, run_of, ft, runs, times = self._parse_export(source, doc, spread_limits, hand)
        cols = ("started", "finished", "task", "backend", "hand", "source", "gkb_version", "host", "pid", "config")
        ident = ("started", "task", "backend", "hand", "source", "host", "pid")
        skip = not replace and existing == "skip"

        def values(r) -> tuple:
            return tuple("" if r[c] is None and c not in ("finished", "pid") else r[c] for c in cols)

        def go():
            report = ImportReport()
            with self._write() as con:
                run_map = {}
                if replace:
                    for table in ("pregrasps", "type_samples", "types", "runs", "force_table"):
                        con.execute(f"DELETE FROM {table}")
                keep = list(range(len(types)))
                have_runs: dict[tuple, int] = {}
                if skip:
                    names = {str(r[0]) for r in con.execute("SELECT name FROM types")}
                    keep = [i for i, t in enumerate(types) if t.name not in names]
                    report.skipped = [t.name for i, t in enumerate(types) if t.name in names]
                    for row in con.execute(f"SELECT id, {', '.join(ident)} FROM runs"):
                        have_runs.setdefault(tuple(row[1:]), int(row[0]))
                referenced = {run_of[i] for i in range(len(types)) if run_of[i] is not None}
                needed = {run_of[i] for i in keep if run_of[i] is not None}
                for r in runs:
                    vals = values(r)
                    if replace:
                        con.execute(
                            f"INSERT INTO runs (id, {', '.join(cols)}) VALUES (?{', ?' * len(cols)})", (r["id"], *vals)
                        )
                        run_map[r["id"]] = r["id"]
                        report.runs += 1
                        continue
                    if skip:
                        if r["id"] in referenced and r["id"] not in needed:
                            continue  # only skipped types belong to it
                        key = tuple(vals[cols.index(c)] for c in ident)
                        if key in have_runs:
                            run_map[r["id"]] = have_runs[key]
                            continue
                    cur = con.execute(f"INSERT INTO runs ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})", vals)
                    run_map[r["id"]] = int(cur.lastrowid)
                    report.runs += 1
                for i in keep:
                    t = types[i]
                    rid = run_map.get(run_of[i]) if run_of[i] is not None else None
                    created, updated = times[i]
                    report.ids.append(self._insert_type(con, t, rid, tid=t.id if replace else None, created=created,
                                                        updated=updated))
                if ft is not None:
                    if replace:
                        self._write_force_table(con, ft)
                        report.forces = sum(len(v) for v in ft.cells().values())
                    else:
                        current = self._load_force_table(con)
                        if len(current) and current.edges != ft.edges:
                            raise StoreError(
                                f"gkb store export '{source}': its force table's bins {list(ft.edges)} differ "
                                f"from the store's {list(current.edges)}"
                            )
                        merged = ForceTable(ft.edges, current.default_force if len(current) else ft.default_force)
                        for (m, b), forces in current.cells().items():
                            merged._cells.setdefault((m, b), []).extend(forces)
                        # The table does not record which type a value came from: with every type
                        # skipped (the same file imported again) none of its values is new; with
                        # some, all are added (a skipped type's may then count twice, which the
                        # warning says), since dropping values equal to the store's would drop the
                        # evidence of imported types that happens to coincide (a 1 N grid).
                        take = not report.skipped or bool(keep)
                        if take and report.skipped:
                            report.force_overlap = True
                        if not types and take:  # a table alone: imported already if the store holds it all
                            have = current.cells()
                            take = not all(_holds(have.get(k, []), v) for k, v in ft.cells().items())
                        for (m, b), forces in ft.cells().items():
                            if not take:
                                break
                            merged._cells.setdefault((m, b), []).extend(forces)
                            report.forces += len(forces)
                        if merged.to_dict() != current.to_dict():
                            self._write_force_table(con, merged)
            return report

        return self._sql(go)

    # -- reports ---------------------------------------------------------------------------
    def summary_rows(self) -> list[dict]:
        """One row per type for the paper's Tables I-III: id, name, material, n_objects,
        shape mean and std (m), size mean and std, weight mean and std (kg), the finger
        forces of its first pregrasp (N, Table I), n_pregrasps and n_good_grasps (Table III)."""
        rows = []
        for t in self.types():
            rows.append(
                {
                    "id": t.id,
                    "name": t.name,
                    "material": t.material,
                    "n_objects": t.n_objects,
                    "shape_mean": [float(v) for v in t.shape_mean],
                    "shape_std": [float(v) for v in t.shape_std],
                    "size_mean": float(t.size_mean),
                    "size_std": float(t.size_std),
                    "weight_mean": None if math.isnan(t.weight_mean) else float(t.weight_mean),
                    "weight_std": None if math.isnan(t.weight_std) else float(t.weight_std),
                    "forces": [float(v) for v in t.pregrasps[0].forces] if t.pregrasps else [],
                    "n_pregrasps": len(t.pregrasps),
                    "n_good_grasps": t.n_good_grasps,
                }
            )
        return rows

    def __repr__(self) -> str:
        state = "closed" if self._con is None else ("read-only" if self.readonly else "open")
        return f"GraspStore('{self.path}', {state})"
