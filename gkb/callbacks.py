"""Hydra callbacks of the gkb app, and what a job of a sweep does when its input is bad.

A job of a sweep (``gkb -m ...``) whose input is bad (a mesh that does not load, an object
config that does not exist) must not end the sweep: the other jobs still run and keep their
results. Such a job prints its one-line error, writes it to ``error.json`` in its directory
(:func:`record_job_error`) and returns; at the end of the sweep :class:`CrossvalCallback`
names every job that failed in one line and the sweep exits with the jobs' exit code (2).
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger(__name__)

#: A failed job's record in its directory: its number, overrides, error line and exit code.
JOB_ERROR = "error.json"


def _multirun_job() -> dict | None:
    """This job's number, overrides and directory when it is a job of a sweep, else None."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hc = HydraConfig.get()
        if hc.mode != RunMode.MULTIRUN:
            return None
        return {"job": hc.job.get("num"), "overrides": [str(o) for o in hc.overrides.task],
                "dir": hc.runtime.output_dir, "verbose": bool(hc.verbose)}
    except Exception:
        return None


def record_job_error(exc: BaseException) -> Path | None:
    """In a job of a sweep: print the one-line error of ``exc`` (a :class:`gkb.errors.GkbError`),
    write it to the job's ``error.json`` and return that path, so the job can end without
    ending the sweep (its exit code is the sweep's, at the end). Outside a sweep, or with
    ``hydra.verbose`` (the traceback wanted), None: the caller raises as usual."""
    job = _multirun_job()
    if job is None or job["verbose"]:
        return None
    from gkb.tasks.common import write_json

    code = int(getattr(exc, "exit_code", 2))
    sys.stderr.write(f"gkb: error: {exc}\n")
    sys.stderr.flush()
    # and in the job's app.log: its file handlers only (the console has the line above)
    record = log.makeRecord(log.name, logging.ERROR, __file__, 0, "%s", (exc,), None)
    for h in logging.getLogger().handlers:
        if isinstance(h, logging.FileHandler):
            h.handle(record)
    return write_json(Path(job["dir"]) / JOB_ERROR, {"job": job["job"], "overrides": job["overrides"],
                                                      "error": str(exc), "exit_code": code})


#: the files of a job that the end of a sweep reads
_JOB_FILES = (JOB_ERROR, "validate.json")


def _signature(path: Path) -> tuple:
    st = path.stat()
    return st.st_ino, st.st_mtime_ns, st.st_size


def _job_files(sweep_dir: Path) -> dict[str, tuple]:
    """Every job file in ``sweep_dir`` as it is now (its inode, time and size): what a sweep
    that starts finds there of earlier sweeps into the same directory."""
    out = {}
    for name in _JOB_FILES:
        for path in sweep_dir.glob(f"**/{name}"):
            try:
                out[str(path)] = _signature(path)
            except OSError:
                continue
    return out


def _this_sweeps(sweep_dir: Path, name: str, started: float | None,
                 before: dict[str, tuple] | None = None) -> tuple[list[Path], list[Path]]:
    """The files ``name`` in the jobs' directories of ``sweep_dir``: those this sweep wrote,
    and those an earlier sweep into the same directory left. With ``before`` (the files as
    the sweep found them at its start, :func:`_job_files`) a file is this sweep's when it is
    new or was rewritten since; without, when it is no older than the sweep's start (less a
    margin for coarse file times: an earlier sweep's file written within it counts)."""
    fresh, stale = [], []
    for path in sorted(sweep_dir.glob(f"**/{name}")):
        try:
            sig = _signature(path)
        except OSError:
            continue
        if before is not None:
            old = before.get(str(path)) == sig
        else:
            old = started is not None and sig[1] / 1e9 < started - 2.0
        (stale if old else fresh).append(path)
    return fresh, stale


class CrossvalCallback(Callback):
    """At the end of a ``task=validate`` sweep, compare the jobs pair by pair and write
    ``crossval.md`` and ``crossval.json`` to the sweep directory.

    Each job is one run of the report, named by its backend and, where several jobs ran one
    backend, by the overrides that tell it from the others (``mujoco (task.seed=1)``); only
    jobs that ran the same grasp set (the fingerprint in their ``validate.json``) are
    compared (:func:`gkb.validation.compare`). Only this sweep's jobs count: a
    ``validate.json`` left in the sweep directory by an earlier sweep is ignored."""

    def __init__(self) -> None:
        self._started: float | None = None
        self._before: dict[str, tuple] | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._started = time.time()
        try:  # what earlier sweeps left in the directory: not this sweep's, whatever its file times
            self._before = _job_files(Path(config.hydra.sweep.dir))
        except Exception:  # an unresolvable sweep dir: the file times decide
            self._before = None
        if (config.get("task") or {}).get("name") != "validate":
            return
        from gkb.errors import ConfigError
        from gkb.tasks.validate import check_task

        try:  # the sweep's shared task config, before any job runs (swept values: in each job)
            check_task(config)
        except ConfigError as exc:
            if config.hydra.get("verbose"):
                import traceback

                traceback.print_exc()
            sys.stderr.write(f"gkb: error: {exc}\n")
            sys.stderr.flush()
            sys.exit(exc.exit_code)
        try:  # an earlier sweep's report would outlive this sweep were it interrupted
            for name in ("crossval.md", "crossval.json"):
                (Path(config.hydra.sweep.dir) / name).unlink(missing_ok=True)
        except OSError:
            pass

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        # when this sweep started, on the file system's own clock (a file server's may differ
        # from this machine's): Hydra writes multirun.yaml into the sweep dir as it starts
        try:
            started = (sweep_dir / "multirun.yaml").stat().st_mtime
        except OSError:
            started = self._started
        errors = []
        for path in _this_sweeps(sweep_dir, JOB_ERROR, started, self._before)[0]:
            try:
                e = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            e["path"] = str(path.parent.relative_to(sweep_dir))
            errors.append(e)
        if (config.get("task") or {}).get("name") == "validate":
            report = self._crossval(sweep_dir, started, errors, str(config.get("default_sim")))
            if report is not None and not report["backends"] and not errors:  # every job: not run
                sys.stderr.write("gkb: error: no job of the sweep ran the grasp set: " + "; ".join(
                    f"{n}: {why}" for n, why in report["unavailable"].items()) + "\n")
                sys.stderr.flush()
                sys.exit(2)
        if errors:
            errors.sort(key=lambda e: (0, e["job"], e["path"]) if isinstance(e.get("job"), int) else (1, 0, e["path"]))
            what = "; ".join(f"job {e.get('job', e['path'])} ({' '.join(e.get('overrides') or [])}): {e.get('error')}"
                             for e in errors)
            sys.stderr.write(f"gkb: error: {len(errors)} job{'s' if len(errors) > 1 else ''} of the sweep "
                             f"failed (error.json in its directory): {what}\n")
            sys.stderr.flush()
            sys.exit(max(int(e.get("exit_code") or 2) for e in errors))

    def _crossval(self, sweep_dir: Path, started: float | None, errors: list[dict], default_sim: str) -> dict | None:
        from gkb.validation import compare, format_table, write_report

        runs = []
        found, stale = _this_sweeps(sweep_dir, "validate.json", started, self._before)
        for path in found:
            run = json.loads(path.read_text())
            run["path"] = str(path.parent.relative_to(sweep_dir))
            runs.append(run)
        ran = {r["path"] for r in runs}
        for e in errors:  # a job that failed before it ran the grasp set: not run, and why
            if e["path"] not in ran:
                runs.append({"sim": _backend_of(e.get("overrides") or [], default_sim), "job": e.get("job"),
                             "overrides": e.get("overrides") or [], "path": e["path"], "available": False,
                             "failed": True, "reason": f"failed: {e.get('error')}", "grasps": []})
        if stale:
            log.warning("crossval: ignoring %d validate.json of an earlier sweep in %s", len(stale), sweep_dir)
        if not runs:
            log.warning("crossval: no validate.json under %s", sweep_dir)
            return None

        def order(run):
            job = run.get("job")
            return (0, job, run["path"]) if isinstance(job, int) else (1, 0, run["path"])

        runs.sort(key=order)
        report = compare(runs)
        write_report(report, sweep_dir)
        print("\ncross-simulator validation\n" + format_table(report) + f"\nreport: {(sweep_dir / 'crossval.md').resolve()}")
        return report


def warm_worker(backend: str | None) -> int:
    """In a launcher's worker process, before its first job: import what a job imports
    (Hydra, gkb's tasks, the backend's engine) and load the compiled epsilon search, so that
    the first job starts at once. Returns the worker's pid."""
    import os

    import gkb.app  # noqa: F401  (Hydra, OmegaConf and the tasks' config)
    import gkb.catalog  # noqa: F401
    import gkb.decompose  # noqa: F401  (trimesh: half a second)
    import gkb.search  # noqa: F401
    import gkb.store  # noqa: F401
    import gkb.tasks.train  # noqa: F401
    import gkb.train  # noqa: F401
    from gkb import quality

    quality._numba_expand()
    if backend:
        from gkb.errors import GkbError
        from gkb.plugins import get_backend

        try:
            get_backend(backend).cls
        except GkbError:
            pass  # the job says why, in its own words
    return os.getpid()


_warming = None  # LauncherCallback's thread


class LauncherCallback(Callback):
    """Start a joblib sweep's worker processes while Hydra prepares the jobs.

    Hydra's joblib launcher starts its loky workers only when it hands out the first jobs;
    each then spends 1-2 s importing Hydra, gkb and the engine before it works. At the start
    of the sweep this starts the same reusable executor (joblib reuses it for the launcher's
    call, the arguments being the same) from a background thread and has every worker do
    those imports (:func:`warm_worker`), in parallel with Hydra composing the jobs' configs.
    At the end it stops the workers at once instead of at the interpreter's exit. (The
    thread is kept in a module global: the callbacks are pickled into every job.)"""

    @staticmethod
    def _joblib_args(config: DictConfig) -> dict | None:
        launcher = config.hydra.get("launcher") or {}
        if "joblib" not in str(launcher.get("_target_", "")):
            return None
        from omegaconf import OmegaConf

        args = {k: v for k, v in OmegaConf.to_container(launcher, resolve=True).items() if k != "_target_"}
        from hydra_plugins.hydra_joblib_launcher._core import process_joblib_cfg

        args["backend"] = "loky"  # as the launcher sets it
        process_joblib_cfg(args)
        return args

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        try:
            args = self._joblib_args(config)
        except Exception:  # no joblib launcher installed, or a config it refuses: it will say so
            return
        if not args:
            return
        import os
        import threading

        n = int(args.get("n_jobs") or 1)
        n = (os.cpu_count() or 1) if n < 0 else n
        if n <= 1:
            return
        sim = config.get("sim") or {}
        backend = sim.get("name") if hasattr(sim, "get") else None
        backend = backend or config.get("default_sim")

        def warm() -> None:
            from joblib import Parallel, delayed

            try:
                Parallel(**args)(delayed(warm_worker)(backend) for _ in range(n))
            except Exception as exc:  # the launcher's own call reports real trouble
                log.debug("warming the sweep's workers: %s", exc)

        global _warming
        _warming = threading.Thread(target=warm, name="gkb-warm-workers", daemon=True)
        _warming.start()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if _warming is None:
            return
        _warming.join(timeout=60)
        try:
            from joblib.externals.loky import reusable_executor

            executor = reusable_executor._executor  # the one the launcher used; None if gone
            if executor is not None:
                executor.shutdown(wait=False, kill_workers=True)
        except Exception as exc:
            log.debug("stopping the sweep's workers: %s", exc)


def _backend_of(overrides: list[str], default: str) -> str:
    """The backend a job's overrides chose (``+sim=NAME``, ``default_sim=NAME``), else
    ``default`` (the sweep's ``default_sim``)."""
    for o in overrides:
        key, _, value = o.partition("=")
        if key.lstrip("+~") in ("sim", "default_sim") and value:
            return value
    return default
