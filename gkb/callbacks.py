"""Hydra callbacks of the gkb app."""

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

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._started = time.time()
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

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if (config.get("task") or {}).get("name") != "validate":
            return
        from gkb.validation import compare, format_table, write_report

        sweep_dir = Path(config.hydra.sweep.dir)
        # when this sweep started, on the file system's own clock (a file server's may differ
        # from this machine's): Hydra writes multirun.yaml into the sweep dir as it starts
        try:
            started = (sweep_dir / "multirun.yaml").stat().st_mtime
        except OSError:
            started = self._started
        runs, stale = [], []
        for path in sweep_dir.glob("**/validate.json"):
            # written before this sweep started (with a margin for coarse file times): an
            # earlier sweep's into the same directory
            if started is not None and path.stat().st_mtime < started - 2.0:
                stale.append(path)
                continue
            run = json.loads(path.read_text())
            run["path"] = str(path.parent.relative_to(sweep_dir))
            runs.append(run)
        if stale:
            log.warning("crossval: ignoring %d validate.json of an earlier sweep in %s", len(stale), sweep_dir)
        if not runs:
            log.warning("crossval: no validate.json under %s", sweep_dir)
            return

        def order(run):
            job = run.get("job")
            return (0, job, run["path"]) if isinstance(job, int) else (1, 0, run["path"])

        runs.sort(key=order)
        report = compare(runs)
        write_report(report, sweep_dir)
        print("\ncross-simulator validation\n" + format_table(report) + f"\nreport: {sweep_dir / 'crossval.md'}")
