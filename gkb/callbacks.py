"""Hydra callbacks of the gkb app."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger(__name__)


class CrossvalCallback(Callback):
    """At the end of a ``task=validate`` sweep, compare the jobs' backends pair by pair and
    write ``crossval.md`` and ``crossval.json`` to the sweep directory. The sweep's task
    config is checked before any job runs."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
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
        from gkb.hands import get_hand
        from gkb.validation import compare, format_table, write_report

        sweep_dir = Path(config.hydra.sweep.dir)
        runs = []
        for path in sorted(sweep_dir.glob("**/validate.json")):
            runs.append(json.loads(path.read_text()))
        if not runs:
            log.warning("crossval: no validate.json under %s", sweep_dir)
            return
        report = compare(runs, get_hand(runs[0].get("hand", "barrett")))
        write_report(report, sweep_dir)
        print("\ncross-simulator validation\n" + format_table(report) + f"\nreport: {sweep_dir / 'crossval.md'}")
