"""The ``gkb`` command: a Hydra app whose tasks run headless, alone or in sweeps.

``gkb`` runs the main job on the default backend; ``gkb +sim=NAME`` chooses a backend;
``gkb -m +sim=a,b`` sweeps backends; ``gkb task=info`` lists what is installed. Bad input
ends with a one-line error and exit code 2 (``hydra.verbose=true`` shows the traceback).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from concurrent.futures import BrokenExecutor

import hydra
from omegaconf import DictConfig

from gkb.config import register_schema
from gkb.errors import SIGINT_SEEN, ConfigError, GkbError, did_you_mean, is_interrupt, one_line
from gkb.resources import conf_dir
from gkb.searchpath import register as register_search_path

log = logging.getLogger("gkb")

register_schema()
register_search_path()


def _verbose() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig

        return bool(HydraConfig.get().verbose)
    except Exception:
        return False


def _verbose_argv(argv: list[str]) -> bool:
    """``hydra.verbose=...`` on the command line, read before Hydra has a config (true, a
    logger's name or a list of them: anything but false and an empty list)."""
    for a in argv:
        if a.lstrip("+~").startswith("hydra.verbose="):
            return a.split("=", 1)[1].strip().lower() not in ("false", "[]", "", "null")
    return False


_GROUP_WORDS = {"sim": "backend"}


def _unparsable_override() -> str | None:
    """The first command-line override Hydra's grammar rejects, if any."""
    try:
        from hydra.core.override_parser.overrides_parser import OverridesParser

        parser = OverridesParser.create()
    except Exception:
        return None
    for a in sys.argv[1:]:
        if a.startswith("-"):
            continue
        try:
            parser.parse_override(a)
        except Exception:
            return a
    return None


def config_error_line(exc: BaseException) -> str:
    """One line for an error Hydra or OmegaConf raises on the command line's config (an
    unknown backend or config option, a value of the wrong type, an override that does not
    parse): what Hydra prints over several lines, without its search path."""
    from hydra.errors import MissingConfigException, OverrideParseException

    if isinstance(exc, MissingConfigException) and exc.missing_cfg_file and "/" in exc.missing_cfg_file:
        group, name = exc.missing_cfg_file.rsplit("/", 1)
        if group == "sim" and name in _backend_names():
            return (f"backend '{name}' is installed but its plugin has no config sim/{name}.yaml on Hydra's "
                    "search path (its gkb_config_search_paths hook, and the file in the package's data)")
        what = _GROUP_WORDS.get(group, f"{group} config")
        line = f"unknown {what} '{name}' ({group}={name}){did_you_mean(name, exc.options)}"
        if exc.options:
            line += f"; {'installed' if group == 'sim' else 'available'}: {', '.join(sorted(exc.options))}"
        if group == "sim":  # its plugin, which puts the config on the search path, may be blocked
            line += _plugin_trouble(name)
        return line
    lines = str(exc).splitlines()
    if isinstance(exc, OverrideParseException) and len(lines) >= 2 and lines[1].strip() == "^" and ": " in lines[0]:
        override = lines[0].split(": ", 1)[1]
        at = lines[0][lines[1].index("^"):]
        key, _, value = override.partition("=")
        line = f"cannot parse the override '{override}' at '{at}'"
        if value and value.endswith(at):  # in the value: quoting it helps
            line += f": quote the value for Hydra, as in '{key}=\"{value}\"'"
        return line
    if isinstance(exc, OverrideParseException):  # no caret: find the override Hydra cannot read
        bad = _unparsable_override()
        if bad is not None:
            return f"cannot parse the override '{bad}': {lines[0] if lines else exc}"
    parts: list[str] = []
    key = ""
    for e in (exc, exc.__cause__):
        if e is None:
            continue
        for raw in str(e).splitlines():
            text = raw.strip()
            if text.startswith(("Config search path", "See https://", "Available options")):
                break
            if text.startswith("full_key:"):
                key = text.split(":", 1)[1].strip()
                continue
            if text and not text.startswith(("object_type=", "reference_type=")) and text not in parts:
                parts.append(text)
    if parts and parts[0].startswith("Error merging override "):
        return f"{parts[0][len('Error merging override '):]}: {'; '.join(parts[1:]) or 'invalid value'}"
    line = ""
    for text in parts:
        line += (" " if line.endswith(".") else "; ") + text if line else text
    if key and key not in line:
        line += f" ({key})"
    if line.startswith("Could not override 'sim.") and _sweeps_backends():
        # Hydra composes a sweep's own config without the swept +sim=A,B: no sim node yet
        line += "; in a sweep over backends (+sim=A,B) give a backend's options as ++sim.KEY=VALUE"
    elif line.startswith("Could not override 'sim."):  # sim.KEY=VALUE without a backend chosen
        line += ("; a backend's options follow its choice: +sim=NAME sim.KEY=VALUE (or +sim.KEY=VALUE for the "
                 "default backend's)")
    return line or type(exc).__name__


def _sweeps_backends() -> bool:
    """Whether the command line is a sweep (-m) over several backends (+sim=A,B or a range)."""
    args = sys.argv[1:]
    multirun = any(a in ("-m", "--multirun") for a in args)
    return multirun and any(a.lstrip("+").startswith("sim=") and ("," in a or "(" in a) for a in args)


def _plugin_trouble(name: str) -> str:
    try:
        from gkb.plugins import plugin_trouble

        return plugin_trouble(name)
    except Exception:
        return ""


def _backend_names() -> set[str]:
    try:
        from gkb.plugins import backends

        return set(backends())
    except Exception:
        return set()


def _config_errors() -> tuple[type[BaseException], ...]:
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return HydraException, OmegaConfBaseException


_in_task: list[bool] = [False]  # a task is running: a Hydra or OmegaConf error now is gkb's own bug


_TERMINATED: list[bool] = [False]


def _on_sigint(signum, frame):
    SIGINT_SEEN[0] = True
    signal.default_int_handler(signum, frame)


def _on_sigterm(signum, frame):
    """SIGTERM (a batch scheduler, ``timeout``, ``kill``) ends the run as Ctrl-C does: what
    is being written is kept or dropped whole, one line, exit code 143."""
    _TERMINATED[0] = True
    _on_sigint(signal.SIGINT, frame)


@hydra.main(version_base="1.3", config_path=str(conf_dir()), config_name="config")
def _hydra_main(cfg: DictConfig):
    from gkb.tasks import run_task

    _in_task[0] = True  # left set when the task raises: main() tells its errors from the config's
    try:
        result = run_task(cfg)
    except GkbError as exc:
        from gkb.callbacks import record_job_error

        if _verbose():
            raise
        if record_job_error(exc) is not None:
            _in_task[0] = False
            return None  # a job of a sweep fails alone: the sweep names it at its end and exits 2
        sys.stderr.write(f"gkb: error: {exc}\n")
        sys.stderr.flush()
        sys.exit(exc.exit_code)
    _in_task[0] = False
    return result


def main() -> None:
    """Console entry point.

    Hydra reports a bad config (``+sim=nosuch``, ``object.weight=abc``) over several lines
    and exits 1; gkb lets Hydra raise such errors instead and reports them as its own bad
    input: one line, exit code 2 (``hydra.verbose=true`` or ``HYDRA_FULL_ERROR=1`` shows
    the traceback). Ctrl-C ends a run with one line and exit code 130.
    """
    user_full = os.environ.get("HYDRA_FULL_ERROR", "") not in ("", "0")
    verbose = user_full or _verbose_argv(sys.argv[1:])
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises instead of printing and exiting 1
    _quiet_joblib_tracker()
    _in_task[0] = False
    SIGINT_SEEN[0] = False
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.default_int_handler:
        signal.signal(signal.SIGINT, _on_sigint)
    previous_term = signal.getsignal(signal.SIGTERM)
    _TERMINATED[0] = False
    if previous_term == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        _hydra_main()
    except BaseException as exc:
        if isinstance(exc, SystemExit) or not is_interrupt(exc):
            _report(exc, verbose)
            raise
        if _TERMINATED[0]:
            sys.stderr.write("gkb: terminated\n")
            sys.exit(143)
        sys.stderr.write("gkb: interrupted\n")
        sys.exit(130)
    finally:
        if previous is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous)
        if previous_term == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, previous_term)
        if not user_full:
            os.environ.pop("HYDRA_FULL_ERROR", None)


#: joblib's resource tracker (a process a joblib sweep starts) warns at its exit about
#: temporary folders that joblib itself removed first, a known race of joblib's that ends
#: a sweep's output with a stray line after gkb's last
_TRACKER_WARNINGS = "ignore::UserWarning:joblib.externals.loky.backend.resource_tracker"


def _quiet_joblib_tracker() -> None:
    """Silence those warnings in the processes this run starts (they inherit the environment)."""
    given = os.environ.get("PYTHONWARNINGS", "")
    if _TRACKER_WARNINGS not in given.split(","):
        os.environ["PYTHONWARNINGS"] = f"{given},{_TRACKER_WARNINGS}" if given else _TRACKER_WARNINGS


def _report(exc: BaseException, verbose: bool) -> None:
    """Ends the run on a gkb or config error with its one line and exit code; returns for
    anything else (the caller re-raises it, with its traceback)."""
    if not _in_task[0] and not verbose:
        line = _launch_error_line(exc)
        if line is not None:
            sys.stderr.write(f"gkb: error: {line}\n")
            sys.exit(1 if isinstance(exc, BrokenExecutor) else 2)
    if isinstance(exc, (GkbError, *_config_errors())):  # a GkbError comes here when verbose
        if _in_task[0] and not isinstance(exc, GkbError):
            return  # raised by a task's code, not by the command line's config: a traceback
        if verbose:
            import traceback

            traceback.print_exc()
        else:
            sys.stderr.write(f"gkb: error: {exc if isinstance(exc, GkbError) else config_error_line(exc)}\n")
        sys.exit(exc.exit_code if isinstance(exc, GkbError) else ConfigError.exit_code)


def _launch_error_line(exc: BaseException) -> str | None:
    """The line for what Hydra's command line or a launcher raised outside any task: flags
    Hydra cannot combine (``-m`` with ``--cfg``), a sweep's worker process that died (killed,
    out of memory); None for anything else."""
    if isinstance(exc, ValueError) and str(exc).startswith("Only one of --run, --multirun"):
        return f"{exc} (--cfg job shows one run's config: drop -m)"
    if isinstance(exc, AttributeError) and "full_key:" in str(exc):  # OmegaConf failing to merge an override
        key = str(exc).split("full_key:", 1)[1].split()[0]
        return f"cannot set {key} to the value given ({one_line(str(exc).splitlines()[0])})"
    if isinstance(exc, BrokenExecutor):
        why = one_line(exc)
        return (f"a worker process of the sweep died and the sweep stopped ({why}); the jobs that "
                "finished have their results in their directories")
    return None


if __name__ == "__main__":
    main()
