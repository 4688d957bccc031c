"""gkb's tasks: what one run of the app does, chosen by ``task=NAME``."""

from __future__ import annotations

from collections.abc import Callable

from omegaconf import DictConfig

from gkb.errors import ConfigError


def _tasks() -> dict[str, Callable[[DictConfig], object]]:
    from gkb.tasks import execute, grasp, info, main, train, validate

    return {"main": main.run_main, "grasp": grasp.run_grasp, "execute": execute.run, "info": info.run, "validate": validate.run_validate,
            "crossval": validate.run_crossval, "train": train.run_train, "show": train.run_show,
            "export": train.run_export, "import": train.run_import}


def run_task(cfg: DictConfig):
    from gkb.config import validate

    tasks = _tasks()
    name = (cfg.task or {}).get("name")
    if name not in tasks:
        raise ConfigError(f"unknown task '{name}'; known: {', '.join(sorted(tasks))}")
    if name != "info":
        validate(cfg)
    _decompose_limits(cfg)
    return tasks[name](cfg)


def _decompose_limits(cfg: DictConfig) -> None:
    """``decompose.memory_gib`` / ``decompose.timeout_s``, when set, for the CoACD child
    processes of this run (``gkb.coacd_worker`` reads them from the environment)."""
    import os

    limits = cfg.get("decompose") or {}
    for key, var in (("memory_gib", "GKB_COACD_MEMORY"), ("timeout_s", "GKB_COACD_TIMEOUT")):
        if limits.get(key) is not None:
            os.environ[var] = repr(float(limits[key]))
