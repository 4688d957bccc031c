"""What tasks share: the run directory, the chosen backend and its options, JSON output."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from gkb.fileio import atomic_write


def output_dir() -> Path:
    """The run's output directory (Hydra's), or the working directory outside Hydra."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return Path(HydraConfig.get().runtime.output_dir)
    except Exception:
        return Path(os.getcwd())


def sim_choice(cfg: DictConfig) -> tuple[str, dict[str, Any]]:
    """The backend name and its options: ``+sim=NAME`` when given, else ``default_sim``."""
    sim = cfg.get("sim")
    if sim is None:
        return str(cfg.default_sim), {}
    options = OmegaConf.to_container(sim, resolve=True)
    name = options.pop("name", None) or str(cfg.default_sim)
    return str(name), options


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_json(path: Path, data: dict) -> Path:
    """Write ``data`` as JSON atomically (a temp file renamed over the target)."""
    with atomic_write(path) as f:
        f.write(json.dumps(data, indent=2, default=_jsonable) + "\n")
    return path
