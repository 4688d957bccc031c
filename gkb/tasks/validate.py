"""``task=validate`` (one backend per sweep job) and ``task=crossval`` (all in one process)."""

from __future__ import annotations

import logging

from omegaconf import DictConfig, OmegaConf

from gkb.catalog import spec_from_mapping
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.resources import conf_dir
from gkb.tasks.common import output_dir, sim_choice, write_json
from gkb.validation import (
    GraspSetConfig,
    build_objects,
    compare,
    default_grasp_set,
    format_table,
    run_grasp_set,
    write_report,
)

log = logging.getLogger(__name__)


def grasp_set_from(cfg: DictConfig, hand):
    from gkb.errors import ConfigError

    specs = []
    for name in cfg.task.objects:
        path = conf_dir() / "object" / f"{name}.yaml"
        if not path.is_file():
            raise ConfigError(f"task.objects: no object config '{name}' in {path.parent}")
        specs.append(spec_from_mapping(OmegaConf.to_container(OmegaConf.load(path), resolve=True)))
    objects = build_objects(specs, hand, cfg.cache_dir)
    given = OmegaConf.to_container(cfg.task.get("set") or {}, resolve=True)
    known = set(GraspSetConfig.__dataclass_fields__)
    unknown = sorted(set(given) - known)
    if unknown:
        raise ConfigError(f"task.set: unknown keys {unknown}; known: {', '.join(sorted(known))}")
    settings = GraspSetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in given.items()})
    settings.validate()
    cases = default_grasp_set(objects, int(cfg.task.per_object), int(cfg.task.seed), float(cfg.task.clearance),
                              hand=hand, config=settings)
    return objects, cases


def run_validate(cfg: DictConfig) -> dict:
    hand = get_hand(cfg.hand.name)
    name, options = sim_choice(cfg)
    objects, cases = grasp_set_from(cfg, hand)
    run = run_grasp_set(name, hand, objects, cases, HoldConfig(**OmegaConf.to_container(cfg.hold)), options)
    write_json(output_dir() / "validate.json", {"hand": hand.name, **run})
    if run["available"]:
        held = sum(g["held"] for g in run["grasps"])
        print(f"gkb validate: {name}: {held}/{len(run['grasps'])} grasps held ({run['time_s']:.1f} s)")
    else:
        print(f"gkb validate: {name} not run: {run['reason']}")
    return run


def run_crossval(cfg: DictConfig) -> dict:
    from gkb.plugins import backends

    hand = get_hand(cfg.hand.name)
    sims = list(cfg.task.sims) if cfg.task.get("sims") else list(backends())
    objects, cases = grasp_set_from(cfg, hand)
    hold = HoldConfig(**OmegaConf.to_container(cfg.hold))
    runs = [run_grasp_set(s, hand, objects, cases, hold) for s in sims]
    report = compare(runs, hand)
    js, md = write_report(report, output_dir())
    print(format_table(report))
    print(f"report: {md}")
    return report
