"""``task=validate`` (one backend per sweep job) and ``task=crossval`` (all in one process)."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from gkb.catalog import spec_from_mapping
from gkb.errors import BackendError, ConfigError
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.tasks.common import config_dirs, output_dir, sim_choice, write_json
from gkb.validation import (
    GraspSetConfig,
    build_objects,
    check_set_size,
    compare,
    default_grasp_set,
    format_table,
    grasp_set_fingerprint,
    run_grasp_set,
    write_report,
)

log = logging.getLogger(__name__)


def _plain(x):
    return OmegaConf.to_container(x, resolve=True) if isinstance(x, (DictConfig, ListConfig)) else x


def set_settings(cfg: DictConfig) -> GraspSetConfig:
    """``task.set`` as a :class:`GraspSetConfig` (unknown keys are an error)."""
    given = _plain(cfg.task.get("set")) or {}
    if not isinstance(given, dict):
        raise ConfigError(f"task.set must be a mapping of the grasp set's settings, got {given!r}")
    known = set(GraspSetConfig.__dataclass_fields__)
    unknown = sorted(set(given) - known)
    if unknown:
        raise ConfigError(f"task.set: unknown keys {unknown}; known: {', '.join(sorted(known))}")
    return GraspSetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in given.items()})


def _object_entries(cfg: DictConfig) -> list:
    """``task.objects``, or the command line's object alone when the command line selects one
    (``object=NAME`` or ``object.*=...``, e.g. ``object.mesh=PATH``) and no ``task.objects``."""
    from gkb.tasks.common import _task_overrides

    objects = _plain(cfg.task.get("objects"))
    keys = [o.split("=", 1)[0].lstrip("+~") for o in (_task_overrides() or [])]
    if "task.objects" not in keys and any(k == "object" or k.startswith("object.") for k in keys):
        return ["object"]
    return objects


def _object_spec(cfg: DictConfig, entry, dirs: list):
    """The ObjectSpec of one entry of ``task.objects``: ``object`` (the object the config
    selects, as ``task=execute`` takes it), the name of an object config in one of ``dirs``'
    ``object/`` (:func:`gkb.tasks.common.config_dirs`), the path of a mesh file, or a mapping of object
    settings (``{mesh: PATH, scale: 0.001, material: wood}``; ``conf/object/mesh.yaml``'s
    defaults for the rest)."""
    import trimesh

    from gkb.tasks.common import launch_dir, mesh_defaults, object_spec

    here = launch_dir()  # a relative mesh path is the command line's: from where gkb started
    if isinstance(entry, dict):
        return spec_from_mapping({**(mesh_defaults() if entry.get("mesh") else {}), **entry}, base_dir=here)
    if entry == "object":
        return object_spec(cfg)
    for d in dirs:
        path = d / "object" / f"{entry}.yaml"
        if path.is_file():  # a relative mesh path is taken from the config's folder, as a training file's
            return spec_from_mapping(OmegaConf.to_container(OmegaConf.load(path), resolve=True), base_dir=path.parent)
    if Path(entry).suffix.lower().lstrip(".") in trimesh.available_formats() or (here / entry).is_file():
        return spec_from_mapping({**mesh_defaults(), "mesh": entry}, base_dir=here)
    where = ", ".join(str(d / "object") for d in dirs if (d / "object").is_dir())
    raise ConfigError(f"task.objects: '{entry}' is no object config (looked in {where}) and no mesh file")


def check_task(cfg: DictConfig) -> list:
    """A one-line :class:`ConfigError` for the first value of ``task`` (validate or crossval)
    no grasp set can be built or run with, before any object is built or backend started;
    the specs of the task's objects when there is none."""
    task = cfg.task
    objects = _object_entries(cfg)
    ok = (lambda o: (isinstance(o, str) and o.strip()) or (isinstance(o, dict) and o))
    if not isinstance(objects, list) or not objects or not all(ok(o) for o in objects):
        raise ConfigError(f"task.objects must be a non-empty list of object config names, mesh paths or "
                          f"mappings of object settings, got {objects!r}")
    names = [o for o in objects if isinstance(o, str)]
    twice = sorted({o for o in names if names.count(o) > 1})
    if twice:
        raise ConfigError(f"task.objects lists {', '.join(twice)} more than once")
    dirs = config_dirs(cfg)
    specs = [_object_spec(cfg, o, dirs) for o in objects]
    named = [s.name or (Path(s.mesh).stem if s.mesh else s.shape) for s in specs]
    twice = sorted({n for n in named if named.count(n) > 1})
    if twice:
        raise ConfigError(f"task.objects: two objects are named {', '.join(twice)}: give one a name "
                          "(e.g. {mesh: PATH, name: other})")
    try:
        check_set_size(task.get("per_object"), task.get("seed"), task.get("clearance"))
    except ConfigError as exc:  # name the config key
        raise ConfigError(str(exc).replace("grasp set: ", "task.", 1)) from None
    try:
        set_settings(cfg).validate(get_hand(cfg.hand.name))
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("grasp set: ", "task.set.", 1)) from None
    if task.get("name") == "crossval" and task.get("sims") is not None:
        sims = _plain(task.sims)
        if not isinstance(sims, list) or not sims or not all(isinstance(s, str) and s.strip() for s in sims):
            raise ConfigError(f"task.sims must be null (every backend) or a non-empty list of backend names, "
                              f"got {sims!r}")
        twice = sorted({s for s in sims if sims.count(s) > 1})
        if twice:
            raise ConfigError(f"task.sims lists {', '.join(twice)} more than once")
    return specs


def grasp_set_from(cfg: DictConfig, hand):
    """The task's objects and grasp set, and the set's record for ``validate.json``: its
    settings and :func:`gkb.validation.grasp_set_fingerprint`."""
    specs = check_task(cfg)
    objects = build_objects(specs, hand, cfg.cache_dir)
    settings = set_settings(cfg)
    cases = default_grasp_set(objects, int(cfg.task.per_object), int(cfg.task.seed), float(cfg.task.clearance),
                              hand=hand, config=settings)
    hold = OmegaConf.to_container(cfg.hold, resolve=True)
    record = {"fingerprint": grasp_set_fingerprint(objects, cases, hand, hold), "hand": hand.name, "hold": hold,
              "objects": [o.name for o in objects], "per_object": int(cfg.task.per_object), "seed": int(cfg.task.seed),
              "clearance": float(cfg.task.clearance), "set": _plain(cfg.task.get("set")) or {}, "grasps": len(cases)}
    return objects, cases, record


def _job() -> dict:
    """This job's number and command-line overrides (what tells it from the sweep's others)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        hc = HydraConfig.get()
        return {"job": hc.job.get("num"), "overrides": [str(o) for o in hc.overrides.task]}
    except Exception:
        return {"job": None, "overrides": []}


def run_validate(cfg: DictConfig) -> dict:
    from gkb.plugins import OWN_BACKENDS, backends, get_backend

    hand = get_hand(cfg.hand.name)
    name, options = sim_choice(cfg)
    if name not in backends() and name not in OWN_BACKENDS:  # a mistake, not a backend missing here
        try:
            get_backend(name)
        except BackendError as exc:
            raise ConfigError(str(exc)) from None
    objects, cases, record = grasp_set_from(cfg, hand)
    run = run_grasp_set(name, hand, objects, cases, HoldConfig(**OmegaConf.to_container(cfg.hold)), options)
    job = _job()
    # the backend's options too: two jobs of one backend may differ only in them
    write_json(output_dir() / "validate.json", {"hand": hand.name, **job, "grasp_set": record,
                                                "sim_options": options, **run})
    if _in_sweep():  # what tells this job's line from the others' (task.seed=1, say)
        swept = _swept_keys()
        own = [o for o in job["overrides"] if not o.lstrip("+~").startswith(("sim=", "task="))
               and (swept is None or o.split("=", 1)[0].lstrip("+~") in swept)]
        name = f"{name} ({' '.join(own)})" if own else name
    if run["available"]:
        held = sum(g["held"] for g in run["grasps"])
        print(f"gkb validate: {name}: {held}/{len(run['grasps'])} grasps held ({run['time_s']:.1f} s)")
    elif not _in_sweep():  # a sweep's report names it; a run of its own validated nothing
        raise BackendError(f"validate: {name} not run: {run['reason']}")
    else:
        print(f"gkb validate: {name} not run: {run['reason']}")
    return run


def _swept_keys() -> set[str] | None:
    """The keys the sweep's command line sweeps (``task.seed=0,1``: task.seed), read from its
    ``multirun.yaml``; None when that cannot be read (every override then labels the job)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.core.override_parser.overrides_parser import OverridesParser

        sweep = OmegaConf.load(Path(HydraConfig.get().sweep.dir) / "multirun.yaml")
        given = [str(o) for o in sweep.hydra.overrides.task]
        return {o.key_or_group for o in OverridesParser.create().parse_overrides(given) if o.is_sweep_override()}
    except Exception:
        return None


def _in_sweep() -> bool:
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except Exception:  # outside Hydra: as a run of its own
        return False


def run_crossval(cfg: DictConfig) -> dict:
    from gkb.plugins import OWN_BACKENDS, backends, get_backend

    hand = get_hand(cfg.hand.name)
    objects, cases, record = grasp_set_from(cfg, hand)
    # every installed backend, and gkb's own that are not (named in the report as not run)
    sims = list(cfg.task.sims) if cfg.task.get("sims") else [*backends(), *(b for b in OWN_BACKENDS if b not in backends())]
    for s in sims:  # a name no plugin registers, and none of gkb's own backends, is a mistake
        if str(s) not in backends() and str(s) not in OWN_BACKENDS:
            try:
                get_backend(str(s))
            except BackendError as exc:
                raise ConfigError(f"task.sims: {exc}") from None
    hold = HoldConfig(**OmegaConf.to_container(cfg.hold))
    # the backend chosen with +sim=NAME runs with its sim.* options, the others with their defaults
    chosen, options = sim_choice(cfg) if cfg.get("sim") is not None else (None, {})
    runs = [{"hand": hand.name, "grasp_set": record,
             **run_grasp_set(s, hand, objects, cases, hold, options if s == chosen else None)} for s in sims]
    report = compare(runs, hand)
    js, md = write_report(report, output_dir())
    print(format_table(report))
    print(f"report: {md}")
    if not report["backends"]:
        raise BackendError("crossval: no backend ran the grasp set: " + "; ".join(
            f"{n}: {why}" for n, why in report["unavailable"].items()))
    return report
