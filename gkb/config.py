"""The structured config of the ``gkb`` app (the schema Hydra validates ``conf/`` against),
and the checks of values that types alone cannot catch."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Sequence
from typing import Any, Optional

from gkb.catalog import ObjectSpec
from gkb.errors import ConfigError, finite_number
from gkb.hold import HoldConfig
from gkb.search import SearchConfig
from gkb.train import StoreConfig, TrainConfig


@dataclass
class HandConfig:
    name: str = "barrett"


@dataclass
class DecomposeLimits:
    """Limits of the CoACD child process (``gkb.coacd_worker``); None: the environment's
    ``GKB_COACD_MEMORY`` / ``GKB_COACD_TIMEOUT``, else 4 GiB and 600 s."""

    memory_gib: Optional[float] = None
    timeout_s: Optional[float] = None


@dataclass
class GkbSchema:
    default_sim: str = "mujoco"
    seed: int = 0
    cache_dir: Optional[str] = None
    decompose: DecomposeLimits = field(default_factory=DecomposeLimits)
    hand: HandConfig = field(default_factory=HandConfig)
    object: ObjectSpec = field(default_factory=ObjectSpec)
    hold: HoldConfig = field(default_factory=HoldConfig)
    search: SearchConfig = field(default_factory=SearchConfig)  # the grasp search (Algorithm 1)
    train: TrainConfig = field(default_factory=TrainConfig)  # the training set and how it seeds types
    store: StoreConfig = field(default_factory=StoreConfig)  # the knowledge base's SQLite file
    path: Optional[str] = None  # the JSON file of task=export / task=import
    grasp: Any = None  # grasping novel objects (conf/grasp/default.yaml, gkb.novel.GraspSettings)
    task: Any = None
    sim: Any = None


def register_schema() -> None:
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="gkb_schema", node=GkbSchema)


_finite = finite_number


def _known(node, known, where: str) -> None:
    """A ConfigError for a key of ``node`` not in ``known`` (one added with ``+KEY=VALUE``,
    which Hydra takes into any config)."""
    if node is None or not hasattr(node, "keys"):
        return
    unknown = sorted(str(k) for k in node.keys() if str(k) not in known)
    if unknown:
        what = f"{where}.{unknown[0]}" if where else unknown[0]
        raise ConfigError(f"unknown config key {what} (+{what}=... adds it, but gkb reads no such key); "
                          f"known{' in ' + where if where else ''}: {', '.join(sorted(known))}")


def _check_keys(cfg) -> None:
    """Every key of the run's config is one gkb reads: the schema's, each settings class's,
    and for gkb's own tasks their config file's."""
    from dataclasses import fields

    from omegaconf import OmegaConf

    from gkb.resources import conf_dir
    from gkb.train import ClusterConfig

    names = lambda cls: {f.name for f in fields(cls)}  # noqa: E731
    _known(cfg, names(GkbSchema), "")
    for group, cls in (("decompose", DecomposeLimits), ("hand", HandConfig), ("hold", HoldConfig),
                       ("search", SearchConfig), ("train", TrainConfig), ("store", StoreConfig)):
        _known(cfg.get(group), names(cls), group)
    train = cfg.get("train")
    if train is not None and hasattr(train.get("cluster"), "keys"):
        _known(train.cluster, names(ClusterConfig), "train.cluster")
    task = cfg.get("task")
    name = task.get("name") if task is not None and hasattr(task, "get") else None
    own = conf_dir() / "task" / f"{name}.yaml"
    if name and own.is_file():
        _known(task, set(OmegaConf.load(own).keys()), "task")


def validate(cfg) -> None:
    """One-line :class:`ConfigError` for the first invalid value, before anything runs."""
    from gkb.materials import get_material

    _check_keys(cfg)
    obj = cfg.object
    if obj.weight is not None and not (_finite(obj.weight) and obj.weight > 0):
        raise ConfigError(f"object.weight must be a number > 0 kg, got {obj.weight}")
    if not (_finite(obj.scale) and obj.scale > 0):
        raise ConfigError(f"object.scale must be a number > 0, got {obj.scale}")
    get_material(obj.material)
    HoldConfig(**dict(cfg.hold)).validate()
    if cfg.get("search") is not None:
        from omegaconf import OmegaConf

        SearchConfig(**OmegaConf.to_container(cfg.search, resolve=True)).validate()
        if not (_finite(cfg.search.epsilon_threshold) and cfg.search.epsilon_threshold >= 0):
            raise ConfigError(f"search.epsilon_threshold must be a number >= 0, got {cfg.search.epsilon_threshold}")
    if cfg.get("train") is not None:
        from omegaconf import OmegaConf

        OmegaConf.to_object(cfg.train).validate()
    if cfg.get("grasp") is not None:
        from gkb.tasks.grasp import grasp_settings

        grasp_settings(cfg)
    if "hold" in (cfg.task or {}) and not isinstance(cfg.task.hold, bool):
        raise ConfigError(f"task.hold must be true or false, got {cfg.task.hold!r}")
    if cfg.get("store") is not None and not str(cfg.store.path or "").strip():
        raise ConfigError("store.path must name a file")
    limits = cfg.get("decompose") or {}
    for key, unit in (("memory_gib", "GiB"), ("timeout_s", "s")):
        v = limits.get(key)
        if v is not None and not (_finite(v) and v > 0):
            raise ConfigError(f"decompose.{key} must be a number > 0 {unit} or null, got {v}")
    task = cfg.task or {}
    if "clearance" in task and not (_finite(task.clearance) and 0 <= task.clearance <= 1.0):
        raise ConfigError(f"task.clearance must be a number from 0 to 1 m, got {task.clearance}")
    if "force" in task and not (_finite(task.force) and task.force > 0):
        raise ConfigError(f"task.force must be a number > 0 N, got {task.force}")
    if "roll" in task and not _finite(task.roll):
        raise ConfigError(f"task.roll must be a finite angle in rad, got {task.roll}")
    if "spread" in task:
        from gkb.hands import get_hand

        j = get_hand(cfg.hand.name).spread_limits
        if not (_finite(task.spread) and j[0] <= task.spread <= j[1]):
            raise ConfigError(f"task.spread must be an angle in [{j[0]:.3f}, {j[1]:.3f}] rad (the hand's spread), "
                              f"got {task.spread}")
    if "approach" in task:
        a = task.approach
        ok = isinstance(a, Sequence) and len(a) == 3 and all(_finite(v) for v in a)
        if not ok or math.sqrt(sum(float(v) ** 2 for v in a)) == 0.0:
            raise ConfigError(f"task.approach must be a direction of 3 finite numbers, not all 0, got "
                              f"{list(a) if isinstance(a, Sequence) else a}")
