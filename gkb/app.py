"""The ``gkb`` command: a Hydra app whose tasks run headless, alone or in sweeps.

``gkb`` runs the main job on the default backend; ``gkb +sim=NAME`` chooses a backend;
``gkb -m +sim=a,b`` sweeps backends; ``gkb task=info`` lists what is installed. Bad input
ends with a one-line error and exit code 2 (``hydra.verbose=true`` shows the traceback).
"""

from __future__ import annotations

import logging
import sys

import hydra
from omegaconf import DictConfig

from gkb.config import register_schema
from gkb.errors import GkbError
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


@hydra.main(version_base="1.3", config_path=str(conf_dir()), config_name="config")
def _hydra_main(cfg: DictConfig):
    from gkb.tasks import run_task

    try:
        return run_task(cfg)
    except GkbError as exc:
        if _verbose():
            raise
        sys.stderr.write(f"gkb: error: {exc}\n")
        sys.stderr.flush()
        sys.exit(exc.exit_code)


def main() -> None:
    """Console entry point."""
    _hydra_main()


if __name__ == "__main__":
    main()
