"""``task=validate`` (one backend per sweep job) and ``task=crossval`` (all in one process)."""

from __future__ import annotations

import logging

from omegaconf import DictConfig, ListConfig, OmegaConf

from gkb.catalog import spec_from_mapping
from gkb.errors import ConfigError
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.resources import conf_dir
from gkb.tasks.common import output_dir, sim_choice, write_json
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


def check_task(cfg: DictConfig) -> None:
    """A one-line :class:`ConfigError` for the first value of ``task`` (validate or crossval)
    no grasp set can be built or run with, before any object is built or backend started."""
    task = cfg.task
    objects = _plain(task.get("objects"))
    if not isinstance(objects, list) or not objects or not all(isinstance(o, str) and o.strip() for o in objects):
        raise ConfigError(f"task.objects must be a non-empty list of object config names, got {objects!r}")
    twice = sorted({o for o in objects if objects.count(o) > 1})
    if twice:
        raise ConfigError(f"task.objects lists {', '.join(twice)} more than once")
    for name in objects:
        path = conf_dir() / "object" / f"{name}.yaml"
        if not path.is_file():
            raise ConfigError(f"task.objects: no object config '{name}' in {path.parent}")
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


def grasp_set_from(cfg: DictConfig, hand):
    """The task's objects and grasp set, and the set's record for ``validate.json``: its
    settings and :func:`gkb.validation.grasp_set_fingerprint`."""
    check_task(cfg)
    specs = []
    for name in cfg.task.objects:
        path = conf_dir() / "object" / f"{name}.yaml"
        specs.append(spec_from_mapping(OmegaConf.to_container(OmegaConf.load(path), resolve=True)))
    objects = build_objects(specs, hand, cfg.cache_dir)
    settings = set_settings(cfg)
    cases = default_grasp_set(objects, int(cfg.task.per_object), int(cfg.task.seed), float(cfg.task.clearance),
                              hand=hand, config=settings)
    record = {"fingerprint": grasp_set_fingerprint(objects, cases, hand), "hand": hand.name,
              "objects": list(cfg.task.objects), "per_object": int(cfg.task.per_object), "seed": int(cfg.task.seed),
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
    hand = get_hand(cfg.hand.name)
    name, options = sim_choice(cfg)
    objects, cases, record = grasp_set_from(cfg, hand)
    run = run_grasp_set(name, hand, objects, cases, HoldConfig(**OmegaConf.to_container(cfg.hold)), options)
    write_json(output_dir() / "validate.json", {"hand": hand.name, **_job(), "grasp_set": record, **run})
    if run["available"]:
        held = sum(g["held"] for g in run["grasps"])
        print(f"gkb validate: {name}: {held}/{len(run['grasps'])} grasps held ({run['time_s']:.1f} s)")
    else:
        print(f"gkb validate: {name} not run: {run['reason']}")
    return run


def run_crossval(cfg: DictConfig) -> dict:
    from gkb.plugins import backends

    hand = get_hand(cfg.hand.name)
    objects, cases, record = grasp_set_from(cfg, hand)
    sims = list(cfg.task.sims) if cfg.task.get("sims") else list(backends())
    hold = HoldConfig(**OmegaConf.to_container(cfg.hold))
    runs = [{"hand": hand.name, "grasp_set": record, **run_grasp_set(s, hand, objects, cases, hold)} for s in sims]
    report = compare(runs, hand)
    js, md = write_report(report, output_dir())
    print(format_table(report))
    print(f"report: {md}")
    return report
