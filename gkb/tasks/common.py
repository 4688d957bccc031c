"""What tasks share: the run directory, the chosen backend and its options, JSON output."""

from __future__ import annotations

import json
import math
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


def run_config(cfg: DictConfig, backend: str, options: dict[str, Any], *groups: str) -> dict:
    """What a run record keeps of the config: the search, hold and training settings (not
    the training objects), the backend with its options, and any other ``groups``."""
    out = {"search": OmegaConf.to_container(cfg.search, resolve=True),
           "hold": OmegaConf.to_container(cfg.hold, resolve=True),
           "train": {k: v for k, v in OmegaConf.to_container(cfg.train, resolve=True).items() if k != "objects"},
           "sim": {"name": backend, **options}}
    for g in groups:
        out[g] = OmegaConf.to_container(cfg[g], resolve=True)
    return out


def _task_overrides() -> list[str] | None:
    """The run's command-line overrides (Hydra's ``overrides.task``); None outside Hydra."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return list(HydraConfig.get().overrides.task)
    except Exception:
        return None


def mesh_defaults() -> dict:
    """``conf/object/mesh.yaml``: what a mesh object is when only its mesh is given."""
    from gkb.resources import conf_dir

    return OmegaConf.to_container(OmegaConf.load(conf_dir() / "object" / "mesh.yaml"), resolve=False)


def object_spec(cfg: DictConfig, overrides: list[str] | None = None):
    """The object of a run (``execute``, ``grasp``) as a :class:`gkb.catalog.ObjectSpec`.

    A spec with a mesh path is a mesh object (:func:`gkb.catalog.mesh_rule`). On the command
    line ``object.mesh=PATH`` without ``object=GROUP`` means the mesh group
    (``conf/object/mesh.yaml``) with the ``object.*`` values given, not the default box with
    a mesh path in it: the box's name, weight and material do not apply. With an explicit
    group (``object=cylinder object.mesh=PATH``) the group's values stay and the mesh wins
    over its shape. ``overrides``: the command line's (default: Hydra's, when running)."""
    from gkb.catalog import spec_from_mapping

    given = OmegaConf.to_container(cfg.object, resolve=True)
    if given.get("mesh"):
        overrides = _task_overrides() if overrides is None else overrides
        if overrides is not None and not any(o.split("=", 1)[0].lstrip("+~") == "object" for o in overrides):
            mine = {o.split("=", 1)[0].lstrip("+~")[len("object."):].split(".")[0] for o in overrides
                    if o.split("=", 1)[0].lstrip("+~").startswith("object.")}
            spec = mesh_defaults()
            spec.update({k: given[k] for k in mine if k in given})  # the values as Hydra parsed them
            spec["mesh"] = given["mesh"]
            return spec_from_mapping(spec)
    return spec_from_mapping(given)


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _strict(x):
    """``x`` with every non-finite float as None: strict JSON has no Infinity or NaN."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict(v) for v in x]
    return x


def write_json(path: Path, data: dict) -> Path:
    """Write ``data`` as strict JSON (a non-finite number is null) atomically (a temp file
    renamed over the target)."""
    text = json.dumps(_strict(data), indent=2, default=lambda x: _strict(_jsonable(x)), allow_nan=False)
    with atomic_write(path) as f:
        f.write(text + "\n")
    return path
