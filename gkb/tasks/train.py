"""The knowledge-base tasks: ``task=train``, ``task=show``, ``task=export``, ``task=import``.

- ``gkb +sim=mujoco task=train`` trains the configured training set (``train``: the paper's
  by default, ``train.file=my.yaml`` for your own meshes, ``train.only=[a,b]`` for some)
  into the store at ``store.path`` (default ``gkb.sqlite`` in the directory gkb is started
  in), one transaction per object type, and writes ``train.json`` into the run directory.
  A sweep trains one store from several processes:
  ``gkb -m task=train hydra/launcher=joblib hydra.launcher.n_jobs=2 train.only=a,b,c,d``.
- ``gkb task=show`` prints the store as the paper's Tables I-III and the force table.
- ``gkb task=export path=FILE`` writes the whole store as JSON; ``gkb task=import
  path=FILE`` reads such a file into the store, skipping the types whose names the store has
  already (``task.existing=add`` adds them anyway; ``task.replace=true`` replaces the store).

A store file that is not a gkb store, is of a newer schema or is damaged gives a one-line
error and is left as it was.
"""

from __future__ import annotations

import glob
import logging
import math
import os
import sys
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from gkb.errors import ConfigError
from gkb.tasks.common import launch_dir, output_dir, sim_choice, write_json
from gkb.tasks.common import run_config as common_run_config
from gkb.train import LogProgress, Progress, TrainResult

log = logging.getLogger(__name__)

INCH = 0.0254


_cwd = launch_dir


def _abs(path: str) -> Path:
    p = Path(os.path.expanduser(str(path)))
    return p if p.is_absolute() else _cwd() / p


def store_path(cfg: DictConfig) -> Path:
    return _abs(cfg.store.path)


def per_sim_path(path: Path, backend: str) -> Path:
    """The store of one backend beside ``path``: gkb.sqlite -> gkb.mujoco.sqlite (the main job's)."""
    return path.with_name(f"{path.stem}.{backend}{path.suffix or '.sqlite'}")


def stores_beside(path: Path) -> list[str]:
    """The names of the backends' stores beside ``path`` (gkb.mujoco.sqlite beside gkb.sqlite)."""
    suffix = path.suffix or ".sqlite"
    if not path.parent.is_dir():
        return []
    return sorted(q.name for q in path.parent.glob(f"{path.stem}.*{suffix}")
                  if q.is_file() and "." not in q.name[len(path.stem) + 1:-len(suffix)])


def readable_store(cfg: DictConfig) -> Path:
    """``store.path``, or, where no store is there, the main job's base of the run's backend
    beside it (gkb.mujoco.sqlite), as task=grasp reads it."""
    from gkb.tasks.common import sim_choice

    path = store_path(cfg)
    if not path.exists():
        per = per_sim_path(path, sim_choice(cfg)[0])
        if per.exists():
            return per
    return path


def _jobs_side_by_side() -> bool:
    """In a sweep whose launcher runs several jobs at once (not Hydra's basic launcher, which
    runs them one after the other, nor joblib with one worker): ``train.share=auto`` is on."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hc = HydraConfig.get()
        if hc.mode != RunMode.MULTIRUN:
            return False
        launcher = hc.launcher or {}
        if str(launcher.get("_target_", "")).endswith("BasicLauncher"):
            return False
        return str(launcher.get("n_jobs", "")) != "1"
    except Exception:
        return False


def _multirun() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except Exception:
        return False


# ----------------------------------------------------------------------------------------
# Progress on a terminal


class BarProgress(Progress):
    """A one-line progress bar on ``stream`` (stderr), redrawn at most every 0.1 s."""

    def __init__(self, stream=None, width: int = 28):
        self.stream = stream or sys.stderr
        self.width = width
        self._last = 0.0
        self._head = ""

    def _draw(self, text: str) -> None:
        self.stream.write("\r" + text[:160].ljust(100))
        self.stream.flush()

    def object_start(self, index: int, total: int, obj) -> None:
        self._head = f"[{index + 1}/{total}] {obj.name}"
        self._last = 0.0
        self._draw(f"{self._head}: starting")

    def search(self, done: int, total: int, elapsed: float) -> None:
        now = time.monotonic()
        if now - self._last < 0.1 and done < total:
            return
        self._last = now
        frac = done / total if total else 1.0
        fill = int(round(frac * self.width))
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        self._draw(f"{self._head} |{'#' * fill}{'.' * (self.width - fill)}| {done}/{total} approaches "
                   f"{elapsed:.0f} s, ~{eta:.0f} s left")

    def object_end(self, result: TrainResult) -> None:
        self._draw(f"{self._head}: {result.describe()}")
        self.stream.write("\n")
        self.stream.flush()


def make_progress(mode: str, every_s: float) -> Progress:
    if mode == "auto":
        tty = getattr(sys.stderr, "isatty", lambda: False)()
        mode = "bar" if tty and not _multirun() else "log"
    if mode == "bar":
        return BarProgress()
    if mode == "log":
        return LogProgress(every_s)
    return Progress()


# ----------------------------------------------------------------------------------------
# task=train


def run_train(cfg: DictConfig) -> dict:
    from gkb.hands import get_hand
    from gkb.hold import HoldConfig
    from gkb.search import SearchConfig
    from gkb.train import train_set

    hand = get_hand(cfg.hand.name)
    backend, options = sim_choice(cfg)
    settings = OmegaConf.to_object(cfg.train)
    search_cfg = SearchConfig(**OmegaConf.to_container(cfg.search, resolve=True))
    hold_cfg = HoldConfig(**OmegaConf.to_container(cfg.hold, resolve=True))
    path = store_path(cfg)
    run_config = common_run_config(cfg, backend, options)
    result = train_set(settings, backend=backend, hand=hand, store_path=path, search_cfg=search_cfg,
                       hold_cfg=hold_cfg, sim_options=options, cache_dir=cfg.cache_dir,
                       progress=make_progress(settings.progress, settings.log_every_s), run_config=run_config,
                       store_timeout=float(cfg.store.timeout), cwd=_cwd(),
                       share=settings.share is True or (settings.share == "auto" and _jobs_side_by_side()))
    doc = {
        "task": "train",
        "sim": backend,
        "hand": hand.name,
        "store": result.store,
        "run_id": result.run_id,
        "time_s": result.time_s,
        "objects": [r.summary() for r in result.results],
        "warnings": result.warnings,
    }
    out = write_json(output_dir() / "train.json", doc)
    print(format_train(doc, out))
    return doc


def _types(n: int) -> str:
    return f"{n} type" if n == 1 else f"{n} types"


def format_train(doc: dict, path) -> str:
    lines = [f"gkb train on {doc['sim']}: {_types(len([o for o in doc['objects'] if o['type_id'] is not None]))} "
             f"into {doc['store']} ({doc['time_s']:.1f} s)"]
    head = (f"  {'object':<22} {'type':>4} {'good':>5} {'pregr.':>6} {'K x M':>6} {'executed':>8} "
            f"{'grasps/s':>8} {'first good s':>12} {'train s':>8} {'force N':>7}")
    lines.append(head)
    for o in doc["objects"]:
        if o["type_id"] is None:
            lines.append(f"  {o['name']:<22} {'-':>4}  {o['warning']}")
            continue
        c = o["cluster"] or {}
        first = o["time_s"]["first_good"]
        lines.append(
            f"  {o['name']:<22} {o['type_id']:>4} {o['n_good_grasps']:>5} {o['n_pregrasps']:>6} "
            f"{str(c.get('k')) + ' x ' + str(c.get('m')):>6} {o['executed']:>8} {o['throughput']:>8.0f} "
            f"{'-' if first is None else f'{first:.2f}':>12} {o['time_s']['train']:>8.1f} {o['force']:>7.1f}"
        )
    lines.append(f"  result: {path}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------
# task=show


def _open_readonly(cfg: DictConfig):
    from gkb.store import GraspStore

    path = readable_store(cfg)
    if not path.exists():
        others = stores_beside(path)
        if others:
            raise ConfigError(f"gkb store '{path}' does not exist (beside it: {', '.join(others)}; "
                              "store.path=PATH reads one)")
    return GraspStore(path, create=False, readonly=True, timeout=float(cfg.store.timeout))


def _g(kg) -> str:
    return "-" if kg is None or (isinstance(kg, float) and math.isnan(kg)) else f"{1000 * kg:.0f}"


def format_tables(rows: list[dict], forces: list[dict], store: str) -> str:
    """The paper's Tables I-III (and the force table) as text."""
    out = [f"gkb store {store}: {len(rows)} object types"]
    if not rows:
        out.append("  (no object types: train some with gkb task=train)")
        return "\n".join(out)
    out.append("")
    out.append("Table I: representative objects of the object types; finger forces from one representative grasp")
    out.append(f"  {'type':>4}  {'name':<22} {'shape l x w x h (mm)':<22} {'weight (g)':>10} {'size':>5} "
               f"{'material':<9} finger forces (N)")
    for r in rows:
        shape = " x ".join(f"{1000 * v:.0f}" for v in r["shape_mean"])
        forces_s = "[" + ", ".join(f"{f:.1f}" for f in r["forces"]) + "]" if r["forces"] else "-"
        out.append(f"  {r['id']:>4}  {r['name']:<22} {shape:<22} {_g(r['weight_mean']):>10} {r['size_mean']:>5.2f} "
                   f"{r['material']:<9} {forces_s}")
    out.append("")
    out.append("Table II: object types (shape: the bounding box, inches as in the paper; mean and deviation)")
    out.append(f"  {'type':>4}  {'material':<9} {'mu l':>5} {'mu w':>5} {'mu h':>5} {'s l':>5} {'s w':>5} {'s h':>5}  "
               f"{'size mu':>7} {'s':>6}  {'weight mu (g)':>13} {'s':>6}  {'objects':>7}")
    for r in rows:
        m = [v / INCH for v in r["shape_mean"]]
        s = [v / INCH for v in r["shape_std"]]
        w_std = "-" if r["weight_std"] is None else f"{1000 * r['weight_std']:.2f}"
        out.append(f"  {r['id']:>4}  {r['material']:<9} {m[0]:>5.2f} {m[1]:>5.2f} {m[2]:>5.2f} {s[0]:>5.2f} {s[1]:>5.2f} "
                   f"{s[2]:>5.2f}  {r['size_mean']:>7.3f} {r['size_std']:>6.3f}  {_g(r['weight_mean']):>13} {w_std:>6}  "
                   f"{r['n_objects']:>7}")
    out.append("")
    out.append("Table III: number of good grasps found (and kept as the pregrasp set)")
    out.append("  " + f"{'object type':<12}" + "".join(f"{r['id']:>7}" for r in rows))
    out.append("  " + f"{'good grasps':<12}" + "".join(f"{r['n_good_grasps']:>7}" for r in rows))
    out.append("  " + f"{'pregrasps':<12}" + "".join(f"{r['n_pregrasps']:>7}" for r in rows))
    if forces:
        out.append("")
        out.append("Force look-up table (weight bin x material -> finger force)")
        for f in forces:
            hi = "inf" if f["upper"] is None else f"{1000 * f['upper']:.0f}"
            out.append(f"  {f['material']:<9} {1000 * f['lower']:>5.0f}-{hi:<5} g  {f['force']:>5.1f} N  "
                       f"({f['n']} object{'s' if f['n'] != 1 else ''})")
    return "\n".join(out)


def run_show(cfg: DictConfig) -> dict:
    with _open_readonly(cfg) as store:
        rows = store.summary_rows()
        forces = store.force_table().rows()
        path = str(store.path)
    print(format_tables(rows, forces, path))
    doc = {"task": "show", "store": path, "types": rows, "force_table": forces}
    write_json(output_dir() / "show.json", doc)
    return doc


# ----------------------------------------------------------------------------------------
# task=export, task=import


def _json_path(cfg: DictConfig, task: str) -> Path:
    p = cfg.get("path") or (cfg.task or {}).get("path")
    if not p:
        raise ConfigError(f"task={task} needs path=FILE (the JSON file to {'write' if task == 'export' else 'read'})")
    return _abs(p)


def run_export(cfg: DictConfig) -> dict:
    target = _json_path(cfg, "export")
    if not target.parent.is_dir():
        raise ConfigError(f"task=export: the folder of '{target}' does not exist")
    with _open_readonly(cfg) as store:
        n = store.count_types()
        store.export_json(target)  # with the permissions open() would give the file
        src = str(store.path)
    print(f"gkb export: {n} object types of {src} written to {target}")
    return {"task": "export", "store": src, "path": str(target), "types": n}


def run_import(cfg: DictConfig) -> dict:
    from gkb.hands import get_hand
    from gkb.store import EXISTING, GraspStore
    from gkb.train import open_store

    source = _json_path(cfg, "import")
    if source.is_dir():
        raise ConfigError(f"task=import: '{source}' is a folder, not a gkb store export (a .json file)")
    if not source.is_file():
        raise ConfigError(f"task=import: '{source}' does not exist")
    task = cfg.task or {}
    replace = bool(task.get("replace", False))
    existing = task.get("existing", "skip")
    if existing not in EXISTING:
        raise ConfigError(f"task.existing must be one of {', '.join(EXISTING)}, got '{existing}'")
    hand = get_hand(cfg.hand.name)
    spread_limits = tuple(float(v) for v in hand.spread_limits)
    path = store_path(cfg)
    timeout = float(cfg.store.timeout)
    report = total = None
    if not path.exists():
        # a new store: built beside it and linked into place, so a bad file creates nothing
        if not path.parent.is_dir():
            raise ConfigError(f"store.path: the folder of '{path}' does not exist")
        _remove_stale_imports(path)
        tmp = path.with_name(f".{path.name}.import-{os.getpid()}")
        try:
            with GraspStore(tmp, timeout=timeout) as store:
                report = store.import_json_report(source, replace=replace, existing=existing,
                                                  spread_limits=spread_limits, hand=hand)
                total = store.count_types()
                store.con.execute("PRAGMA journal_mode = DELETE")  # one file to link
            if not _link_new(tmp, path):
                report = None  # another process created the store meanwhile: import into it
        finally:
            for leftover in (tmp, tmp.with_name(tmp.name + "-wal"), tmp.with_name(tmp.name + "-shm")):
                if leftover.exists():
                    leftover.unlink()
        if report is not None:
            with GraspStore(path, timeout=timeout):
                pass  # back to WAL mode
    if report is None:
        from gkb.tasks.grasp import learning_lock

        with open_store(path, timeout) as store:
            store.check_writable()
            # not while a learner grasps with the types it read: replaced, their ids may name others
            with learning_lock(path, create=False):
                report = store.import_json_report(source, replace=replace, existing=existing,
                                                  spread_limits=spread_limits, hand=hand)
            total = store.count_types()
    for name in report.skipped:
        log.warning("task=import: the store has a type named '%s' already: not imported (task.existing=add "
                    "imports it anyway)", name)
    if report.force_overlap:
        log.warning("task=import: the force table keeps no record of which type each value came from: all of "
                    "%s's values were added, the skipped types' included (they may count twice)", source)
    print(format_import(report, source, path, total, replace))
    return {"task": "import", "store": str(path), "path": str(source), "type_ids": report.ids,
            "skipped": report.skipped, "types": total}


def _link_new(tmp: Path, path: Path) -> bool:
    """Put the built store ``tmp`` at ``path`` unless a file is there by now (two imports
    creating one store at once: the second must not replace the first's); False then. A file
    system without hard links gets a rename."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        return False
    except OSError:
        if path.exists():
            return False
        os.replace(tmp, path)
    return True


def _remove_stale_imports(path: Path) -> None:
    """Delete the half-built stores that killed imports into ``path`` left beside it (named
    ``.NAME.import-PID``, their process gone)."""
    prefix = f".{path.name}.import-"
    for f in path.parent.glob(glob.escape(prefix) + "*"):
        pid = f.name[len(prefix):].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
            continue  # still running
        except ProcessLookupError:
            pass
        except OSError:
            continue  # alive, another user's
        try:
            f.unlink()
        except OSError:
            pass


def format_import(report, source, path, total: int, replace: bool) -> str:
    verb = "replaced the store with" if replace else "added"
    line = f"gkb import: {verb} {_types(len(report.ids)).replace('type', 'object type')} from {source} into {path} ({_types(total)} now)"
    if report.skipped:
        line += (f"; skipped {len(report.skipped)} the store has by name already "
                 "(task.existing=add imports them anyway)")
    return line
