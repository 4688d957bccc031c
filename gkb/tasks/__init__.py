"""gkb's tasks: what one run of the app does, chosen by ``task=NAME``."""

from __future__ import annotations

from collections.abc import Callable

from omegaconf import DictConfig

from gkb.errors import BackendError, ConfigError, GkbError, one_line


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
    try:
        return tasks[name](cfg)
    except GkbError:
        raise
    except Exception as exc:
        failed = _backend_failure(exc)
        if failed is None:
            raise  # gkb's own bug: its traceback
        raise failed from exc


def _backend_failure(exc: Exception):
    """A one-line BackendError for an exception a backend's code raised (a plugin's bug or its
    engine's failure: the run names the backend and where, as it does bad input), or None
    when no backend's code is in the traceback."""
    import traceback

    from gkb.plugins import backends

    packages = {b.cls.__module__.split(".")[0]: n for n, b in backends().items() if b.cls is not None}
    for frame, line in reversed(list(traceback.walk_tb(exc.__traceback__))):
        name = packages.get(str(frame.f_globals.get("__name__", "")).split(".")[0])
        if name is not None:
            where = f"{frame.f_code.co_filename}:{line}"
            text = one_line(exc) or "(no message)"
            return BackendError(f"backend '{name}' failed: {type(exc).__name__}: {text} (at {where}; "
                                "hydra.verbose=true shows the traceback)")
    return None


def _decompose_limits(cfg: DictConfig) -> None:
    """``decompose.memory_gib`` / ``decompose.timeout_s``, when set, for the CoACD child
    processes of this run (``gkb.coacd_worker`` reads them from the environment)."""
    import os

    limits = cfg.get("decompose") or {}
    for key, var in (("memory_gib", "GKB_COACD_MEMORY"), ("timeout_s", "GKB_COACD_TIMEOUT")):
        if limits.get(key) is not None:
            os.environ[var] = repr(float(limits[key]))
