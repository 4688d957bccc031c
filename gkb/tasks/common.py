"""What tasks share: the run directory, the chosen backend and its options, JSON output."""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from gkb.errors import ConfigError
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
    name = options.pop("name", None)
    if name is None:
        chosen = _sim_choice_made()
        if chosen is not None:  # +sim=X whose config names no backend: not the default's options
            raise ConfigError(f"sim/{chosen}.yaml must say which backend it configures ('name: {chosen}' for "
                              f"backend {chosen}'s), it names none")
        name = cfg.default_sim  # +sim.KEY=VALUE alone: options of the default backend
    return str(name), options


def _sim_choice_made() -> str | None:
    """The ``sim`` config Hydra was told to use (``+sim=X``), or None (none, or outside Hydra)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        choice = HydraConfig.get().runtime.choices.get("sim")
    except Exception:
        return None
    return None if choice in (None, "") else str(choice)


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


def launch_dir() -> Path:
    """The directory gkb was started in (Hydra's original working directory: a job may run in
    its output directory, ``hydra.job.chdir=true``); relative paths given on the command line
    are taken from it."""
    try:
        from hydra.utils import get_original_cwd

        return Path(get_original_cwd())
    except Exception:
        return Path(os.getcwd())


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
            return spec_from_mapping(spec, base_dir=launch_dir())
        if given.get("shape") == "box":  # gkb.catalog.mesh_rule says so of the other primitives
            logging.getLogger("gkb.catalog").warning(
                "object '%s': shape 'box' ignored: a spec with a mesh (%s) is a mesh object (the group's name, "
                "weight and material still apply; without object=GROUP they do not)", given.get("name"), given["mesh"])
    return spec_from_mapping(given, base_dir=_group_dir(given, overrides) or launch_dir())


def config_dirs(cfg: DictConfig | None = None) -> list:
    """Where object configs are looked for: gkb's ``conf/``, then every directory of the run's
    config search path (``hydra.searchpath`` included): the job's, or that of ``cfg`` where it
    has its ``hydra`` node (a sweep's own config, before any job runs)."""
    import importlib.resources

    from gkb.resources import conf_dir

    dirs = [conf_dir()]
    try:
        hydra_node = cfg.get("hydra") if cfg is not None else None
        if hydra_node is not None:
            sources = list(hydra_node.runtime.config_sources)
        else:
            from hydra.core.hydra_config import HydraConfig

            sources = list(HydraConfig.get().runtime.config_sources)
    except Exception:  # outside a Hydra run
        sources = []
    for src in sources:
        try:
            if src.schema == "file":
                dirs.append(Path(src.path))
            elif src.schema == "pkg":
                dirs.append(Path(str(importlib.resources.files(src.path))))
        except Exception:  # a source that is not a folder on disk (a zip, a structured config)
            continue
    out = []
    for d in dirs:
        if d not in out:
            out.append(d)
    return out


def _group_dir(given: dict, overrides: list[str] | None):
    """The folder of the object config the run selected (``object=NAME``, found on the config
    search path) when the object's mesh path is the config's own and relative: such a path
    is taken from the config's folder, as in ``task.objects`` and a training file; a path
    given on the command line (``object.mesh=PATH``) from the working folder. None otherwise."""
    mesh = given.get("mesh")
    if not mesh or os.path.isabs(os.path.expanduser(str(mesh))) or "://" in str(mesh):
        return None
    overrides = _task_overrides() if overrides is None else overrides
    if overrides is None or any(o.split("=", 1)[0].lstrip("+~") == "object.mesh" for o in overrides):
        return None
    try:
        from hydra.core.hydra_config import HydraConfig

        choice = HydraConfig.get().runtime.choices.get("object")
    except Exception:  # outside a Hydra run
        return None
    for d in config_dirs():
        path = d / "object" / f"{choice}.yaml"
        if path.is_file():
            return path.parent
    return None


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
