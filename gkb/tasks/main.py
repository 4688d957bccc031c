"""The main job (plain ``gkb``, or ``gkb +sim=NAME``): the paper's experiments end to end.

0. The novel set (``task.novel``: ``conf/novel/paper.yaml`` or a YAML file of the same format)
   is checked before anything runs, as training checks its set: every entry a mesh
   (``shape: mesh`` implied by ``mesh:``, a relative path taken from the set's file's folder)
   or a primitive, with a material and a weight; every object built (mesh read and checked,
   the hand able to grasp and hold it, convex pieces) and every scene built (its object one
   of the set's, clear of its obstacles). A bad set is a one-line error, the store untouched.
1. The paper's training set (``train``) is trained into the store unless it has every object
   of it already (Table IV's training times are then the stored ones). With
   ``task.store_per_sim=true`` (the default) the store is ``store.path`` with the backend's
   name before its suffix (``gkb.mujoco.sqlite``), so each backend of a sweep
   (``gkb -m +sim=pybullet,dart,mujoco``) trains and keeps its own base.
2. Each training object is searched from scratch in Algorithm 1's order up to its first good
   grasp: Table IV's "time to generate the first good grasp".
3. Each novel object (``conf/novel/paper.yaml``) is grasped with the knowledge base, with
   learning on (paper V and VI), and searched from scratch on the same simulator, so the
   grasp evaluations of the two can be compared. When the base gives no good grasp the
   object founds a new type from a fresh exhaustive search, whose best grasp is then the
   chosen one (the report says where each grasp came from).
4. Both obstacle scenes (Figs. 5 and 6: the phone and the mug beside a cube) are grasped with
   what the base knows by then (learning off: the objects were seen in 3). A scene with
   ``support: true`` stands on a table (the novel file's ``support.extents``).
5. The tables go to the terminal and to ``report.md`` / ``report.json`` in the run directory,
   with a picture of each chosen grasp (``<object>.png``, rendered headless).

With ``task.learn_into=run`` (the default) the learning goes into a copy of the store in the
run directory (``gkb.sqlite``), so every run starts from the trained base and the grown base
is kept with the run; ``task.learn_into=store`` updates ``store.path`` itself. The base is
only read (read-only, never created) to see what it has; only training writes it (creating it
when missing), and learning when it is ``task.learn_into=store``.
"""

from __future__ import annotations

import logging
import math
import statistics
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from gkb.errors import ConfigError

log = logging.getLogger(__name__)

#: The paper's figures (Curtis and Xiao, Tables IV-V, Figs. 5-6), shown beside gkb's.
PAPER = {
    "training_first_good_s": [1.54, 1.05, 1.89, 1.48],
    "training_time_s": [128, 73, 112, 146],
    "novel_grasping_time_s": [0.74, 1.03, 0.36, 0.46],
    "novel_adjustment_steps": [14, 23, 9, 12],
    "scenes": {"phone_cube": {"time_s": 1.73, "adjustment_steps": 163},
               "mug_cube": {"time_s": 3.03, "adjustment_steps": 286}},
    "new_types": 2,
}


NOVEL_SET_KEYS = ("name", "objects", "support", "scenes")


def load_novel(name: str) -> tuple[dict, Path]:
    """The novel set ``conf/novel/NAME.yaml`` (or a YAML file at the path ``name``, relative
    to the directory gkb was started in), and its path."""
    from gkb.resources import conf_dir
    from gkb.tasks.train import _cwd

    p = Path(str(name)).expanduser()
    if not p.suffix:
        p = conf_dir() / "novel" / f"{name}.yaml"
    elif not p.is_absolute():
        p = _cwd() / p
    if not p.is_file():
        raise ConfigError(f"task.novel: no novel set '{name}' ({p} does not exist)")
    try:
        doc = OmegaConf.to_container(OmegaConf.load(p), resolve=True)
    except Exception as exc:  # noqa: BLE001 - a file that is not YAML (or not OmegaConf's)
        raise ConfigError(f"task.novel: {p} is not readable YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), list):
        raise ConfigError(f"task.novel: {p} needs an 'objects:' list")
    if not doc["objects"]:
        raise ConfigError(f"task.novel: {p} has no objects")
    unknown = sorted(set(doc) - set(NOVEL_SET_KEYS))
    if unknown:
        raise ConfigError(f"task.novel: {p}: unknown keys {unknown}; known: {', '.join(NOVEL_SET_KEYS)}")
    return doc, p


def novel_specs(doc: dict, path: Path) -> list:
    """The checked :class:`~gkb.catalog.ObjectSpec` of every object of a novel set: a
    training file's format and checks (:func:`gkb.train.training_specs`: a mesh, its
    relative path taken from the set's file's folder, or a primitive with its dimensions, a
    material and a weight each, unique names). The first bad entry is a one-line
    :class:`ConfigError` naming it."""
    from gkb.train import training_specs

    return training_specs(doc["objects"], base_dir=path.parent, source=str(path), kind="novel")


def build_novel_objects(specs, path: Path, hand, *, min_length: float, cache_dir=None) -> list:
    """``[(object, seconds its building and decomposition took)]``: every novel object built
    and checked as training builds and checks its set (:func:`gkb.train.build_training_objects`:
    the mesh, the hand able to grasp and hold it, convex pieces) before anything runs; the
    first failure is a one-line :class:`ConfigError` naming the entry."""
    from gkb.train import build_training_objects

    seconds: list[float] = []
    objs = build_training_objects(specs, hand, cache_dir=cache_dir, source=str(path), kind="novel",
                                  min_length=min_length, seconds=seconds)
    return list(zip(objs, seconds))


def novel_scenes(doc: dict, path: Path, objects: dict, hand, cache_dir=None) -> list:
    """``[(scene entry, Scene)]``: every obstacle scene of a novel set built and checked (its
    object one of the set's, its obstacles, the object clear of them) before anything runs."""
    from gkb.tasks.grasp import build_scene

    scenes = doc.get("scenes") or []
    if not isinstance(scenes, list):
        raise ConfigError(f"{path}: scenes must be a list of scenes, not {scenes!r}")
    support = doc.get("support") or {}
    out, seen = [], set()
    for i, sc in enumerate(scenes):
        if not isinstance(sc, dict) or not sc.get("name") or not sc.get("object"):
            raise ConfigError(f"{path}: scene {i + 1} needs a name and an object (name: NAME, object: OBJECT)")
        if sc["name"] in seen:
            raise ConfigError(f"{path}: scene '{sc['name']}' is named twice")
        seen.add(sc["name"])
        obj = objects.get(sc["object"])
        if obj is None:
            raise ConfigError(f"{path}: scene '{sc['name']}' names object '{sc['object']}', not in objects "
                              f"({', '.join(objects)})")
        scene = build_scene(obj, sc.get("pose"), sc.get("obstacles"), support=bool(sc.get("support", False)),
                            support_extents=support.get("extents", [0.6, 0.6, 0.3]), hand=hand,
                            cache_dir=cache_dir, what=f"scene {sc['name']}")
        out.append((sc, scene))
    return out


def _median(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return statistics.median(xs) if xs else None


def run_main(cfg: DictConfig) -> dict:
    from gkb.hands import get_hand
    from gkb.hold import HoldConfig
    from gkb.novel import grasp_novel, learn
    from gkb.plugins import create_simulator
    from gkb.quality import warm_up
    from gkb.scene import Scene
    from gkb.search import SearchConfig, search
    from gkb.store import GraspStore, copy_store
    from gkb.tasks.common import output_dir, run_config, sim_choice, write_json
    from gkb.tasks.grasp import learning_lock
    from gkb.tasks.grasp import grasp_settings, honest_result, picture, picture_title
    from gkb.tasks.train import _cwd, make_progress, per_sim_path, store_path
    from gkb.train import build_training_objects, load_training_set, train_set

    t_start = time.perf_counter()
    task = cfg.task
    if task.learn_into not in ("run", "store"):
        raise ConfigError(f"task.learn_into must be 'run' or 'store', got {task.learn_into!r}")
    hand = get_hand(cfg.hand.name)
    backend, options = sim_choice(cfg)
    settings = grasp_settings(cfg)
    settings.learn = True
    search_cfg = SearchConfig(**OmegaConf.to_container(cfg.search, resolve=True))
    hold_cfg = HoldConfig(**OmegaConf.to_container(cfg.hold, resolve=True))
    train_settings = OmegaConf.to_object(cfg.train)
    out_dir = output_dir()
    base = store_path(cfg)
    if task.store_per_sim:  # gkb.sqlite -> gkb.mujoco.sqlite: a sweep's backends keep their own bases
        base = per_sim_path(base, backend)

    # 0. the novel set and its scenes, every object built and checked (mesh, weight, material,
    # the hand able to grasp it) before anything is trained, grasped or learned: a bad set is
    # a one-line error with the store as it was
    novel_doc, novel_path = load_novel(str(task.novel))
    novel_objs = build_novel_objects(novel_specs(novel_doc, novel_path), novel_path, hand,
                                     min_length=settings.min_length, cache_dir=cfg.cache_dir)
    objects = {o.name: o for o, _ in novel_objs}
    scenes = novel_scenes(novel_doc, novel_path, objects, hand, cache_dir=cfg.cache_dir)
    warm_up()

    def new_sim():
        return create_simulator(backend, hand, options)

    # 1. the training set, trained unless the store has it
    specs, train_settings, _ = load_training_set(train_settings, cwd=_cwd())
    only = train_settings.only_names()
    specs = [sp for sp in specs if only is None or sp.name in only]
    train_objs = build_training_objects(specs, hand, cache_dir=cfg.cache_dir)
    have = set()
    other: list[str] = []  # the settings the base's training differs from this run's in
    settings_now = run_config(cfg, backend, options)
    if base.exists() and (not base.is_file() or base.stat().st_size > 0):  # only read here: never created
        with GraspStore(base, create=False, readonly=True, timeout=float(cfg.store.timeout)) as st:
            have = {t.name for t in st.types()}
            other = _trained_otherwise(st.runs(), settings_now) if have else []
        if other:
            log.warning("the base %s was trained with other settings (%s); its types are used as they are "
                        "(delete it, or give another store.path, to train them with this run's)", base,
                        ", ".join(other))
    missing = [o.name for o in train_objs if o.name not in have]
    trained_now = []
    if missing:
        print(f"gkb: training {len(missing)} object type{'' if len(missing) == 1 else 's'} into {base} on {backend} "
              "(once; later runs reuse them)")
        train_settings.existing = "skip"
        res = train_set(train_settings, backend=backend, hand=hand, store_path=base, search_cfg=search_cfg,
                        hold_cfg=hold_cfg, sim_options=options, cache_dir=cfg.cache_dir,
                        progress=make_progress(train_settings.progress, train_settings.log_every_s),
                        run_config={"task": "main", **settings_now}, store_timeout=float(cfg.store.timeout),
                        cwd=_cwd())
        trained_now = [r.name for r in res.results if r.type_id is not None]
    kb = out_dir / "gkb.sqlite" if task.learn_into == "run" else base
    if kb != base:
        copy_store(base, kb)

    with GraspStore(kb, timeout=float(cfg.store.timeout)) as store:
        store.check_hand(hand)
        types = store.types()
        n_types_start = len(types)
        ids_start = {t.id for t in types}
        by_name = {t.name: t for t in types}

        # 2. training objects: the first good grasp from scratch
        training_rows = []
        for obj in train_objs:
            with new_sim() as sim:
                sim.load_object(obj)
                r = search(sim, obj, search_cfg, hold_cfg, stop_at_first=True)
            t = by_name.get(obj.name)
            st = (t.stats if t is not None else {}) or {}
            training_rows.append({
                "name": obj.name, "type_id": None if t is None else t.id, "size": obj.size, "weight": obj.weight,
                "material": obj.material.name, "first_good_s": r.time_to_first_good_s,
                "evaluations_to_first_good": r.evaluations_to_first_good, "train_s": st.get("train_s"),
                "n_good_grasps": None if t is None else t.n_good_grasps, "trained_now": obj.name in trained_now,
            })

        # 3. novel objects, learning on
        novel_rows = []
        for i, (obj, t_dec) in enumerate(novel_objs):
            # a store other processes may learn into: types read, grasped with and learned into
            # by one process at a time (gkb.tasks.grasp.learning_lock)
            with learning_lock(kb) if task.learn_into == "store" else nullcontext():
                types = store.types()
                table = store.force_table()
                scene = Scene()
                with new_sim() as sim:
                    sim.load_object(obj)
                    res = grasp_novel(sim, obj, types, scene, settings=settings, hold=hold_cfg,
                                      epsilon_threshold=search_cfg.epsilon_threshold, force_table=table)
                    scratch = search(sim, obj, search_cfg, hold_cfg, stop_at_first=True) if task.from_scratch else None
                    png = None
                    if task.pictures and res.good:
                        png = picture(out_dir / f"{obj.name}.png", sim, res.outcome, obj, scene,
                                      f"{obj.name} {backend} eps {res.epsilon:.3f} kb")
                learned = learn(store, res, obj, types, hand=hand, train_sim=new_sim, settings=settings,
                                search_cfg=search_cfg, hold_cfg=hold_cfg, cluster=train_settings.cluster,
                                ranges=train_settings.ranges, thresholds=train_settings.thresholds,
                                rng=np.random.default_rng([int(cfg.seed), 1000 + i]),
                                run={"task": "main", "backend": backend, "hand": hand.name,
                                     "config": run_config(cfg, backend, options, "grasp")})
                res.learned = learned
            row = honest_result(res.to_dict())
            row.update({"decompose_s": t_dec, "grasp_source": "knowledge base" if res.good else None,
                        "scratch_evaluations": None if scratch is None else scratch.evaluations_to_first_good,
                        "scratch_first_good_s": None if scratch is None else scratch.time_to_first_good_s,
                        "picture": None if png is None else png.name})
            if not res.good and learned.get("type_id") is not None:
                # the chosen grasp is the new type's best pregrasp, executed and hold-tested again
                row.update(_new_type_grasp(store.get_type(learned["type_id"]), obj, new_sim, hold_cfg, out_dir,
                                           backend, task.pictures))
            novel_rows.append(row)
            log.info("novel %s: %s", obj.name, row["grasp_source"])

        # 4. the obstacle scenes, with what the base knows now
        scene_rows = []
        types = store.types()
        table = store.force_table()
        for sc, scene in scenes:
            obj = objects[sc["object"]]
            with new_sim() as sim:
                sim.load_object(obj, scene.X_WO)
                for o in scene.obstacles:
                    sim.add_obstacle(o)
                res = grasp_novel(sim, obj, types, scene, settings=settings, hold=hold_cfg,
                                  epsilon_threshold=search_cfg.epsilon_threshold, force_table=table)
                png = None
                if task.pictures and res.outcome is not None:
                    png = picture(out_dir / f"{sc['name']}.png", sim, res.outcome, obj, scene,
                                  picture_title(sc["name"], backend, res))
            row = honest_result(res.to_dict())
            row.update({"scene": sc["name"], "obstacles": [o.name for o in scene.obstacles],
                        "picture": None if png is None else png.name})
            scene_rows.append(row)
        final_types = store.types()

    report = _report(backend, hand, base, kb, training_rows, novel_rows, scene_rows, final_types, ids_start, other,
                     time.perf_counter() - t_start)
    write_json(out_dir / "report.json", report)
    md = format_report(report)
    from gkb.fileio import atomic_write

    with atomic_write(out_dir / "report.md") as f:
        f.write(md + "\n")
    print(md)
    print(f"\nreport: {out_dir / 'report.md'}")
    return report


#: what a base's training ran with that changes its types (the rest, e.g. progress, does not)
_TRAINED_WITH = ("sim", "search", "hold")


def _trained_otherwise(runs: list[dict], now: dict) -> list[str]:
    """The settings (``sim.kp``, ``search.epsilon_threshold``, ...) in which a training run
    recorded in a base differs from this run's ``now`` (:func:`gkb.tasks.common.run_config`);
    runs that recorded none (other tools, older gkb) are not compared, nor a backend option
    only one side names (a run without ``+sim=NAME`` records none: the backend's defaults)."""
    import json

    now = json.loads(json.dumps(now, default=str))  # as the store keeps a run's config
    out: list[str] = []
    for r in runs:
        cfg = r.get("config") or {}
        if r.get("task") != "train" or not all(isinstance(cfg.get(g), dict) for g in _TRAINED_WITH):
            continue
        for g in _TRAINED_WITH:
            mine = now.get(g, {})
            keys = set(cfg[g]) & set(mine) if g == "sim" else set(cfg[g]) | set(mine)
            for key in sorted(keys):
                if cfg[g].get(key) != mine.get(key) and f"{g}.{key}" not in out:
                    out.append(f"{g}.{key}")
    return out


def _new_type_grasp(t, obj, new_sim, hold_cfg, out_dir: Path, backend: str, pictures: bool) -> dict:
    """The new type's best pregrasp on its object: executed and hold-tested again."""
    from gkb.scene import Scene
    from gkb.tasks.grasp import picture

    g = max(t.pregrasps, key=lambda g: g.epsilon)
    X_OH = np.asarray(obj.obb.X_OB) @ g.X_OH
    with new_sim() as sim:
        sim.load_object(obj)
        t0 = time.perf_counter()
        out = sim.execute(sim.X_WO @ X_OH, g.spread, g.forces)
        h = sim.hold(out, g.forces, hold_cfg)
        dt = time.perf_counter() - t0
        png = None
        if pictures:
            png = picture(out_dir / f"{obj.name}.png", sim, out, obj, Scene(),
                          f"{obj.name} {backend} eps {out.epsilon:.3f} new type")
    return {"grasp_source": "new type's search", "epsilon": float(out.epsilon), "held": bool(h.held),
            "hold": h.to_dict(), "replay_s": dt, "picture": None if png is None else png.name,
            "grasp": {"X_OH": X_OH.tolist(), "spread": float(g.spread),
                      "joints": [float(v) for v in out.joints], "forces": [float(v) for v in g.forces]}}


def _report(backend, hand, base, kb, training, novel, scenes, types, ids_start, trained_otherwise, total_s) -> dict:
    kb_novel = [r for r in novel if r["good"]]
    ratio = [r["scratch_evaluations"] / r["evaluations"] for r in kb_novel
             if r.get("scratch_evaluations") and r["evaluations"]]
    # the types this run founded (a base learned into before holds others made from novel objects)
    new_types = [t for t in types if (t.stats or {}).get("created_from") == "novel object" and t.id not in ids_start]
    founded = {(r["object"]["name"], (r.get("learned") or {}).get("new_type")) for r in novel}
    for sc in scenes:  # a scene's object grasped with the type this run founded from it: no novel object
        sc["type_founded_from_it"] = (sc["object"]["name"], (sc["type"] or {}).get("name")) in founded
    return {
        "task": "main", "sim": backend, "hand": hand.name, "store": str(base), "learned_store": str(kb),
        "time_s": total_s, "training": training, "novel": novel, "scenes": scenes,
        "base_trained_otherwise": list(trained_otherwise),
        "new_types": [{"id": t.id, "name": t.name, "material": t.material, "shape_mean": t.shape_mean.tolist(),
                       "shape_std": t.shape_std.tolist(), "size_mean": t.size_mean, "size_std": t.size_std,
                       "weight_mean": t.weight_mean, "weight_std": t.weight_std,
                       "distinguishing_feature": t.stats.get("distinguishing_feature"),
                       "reason": t.stats.get("reason")} for t in new_types],
        "summary": {
            "objects_seen": len(novel), "types_before": len(ids_start), "types_after": len(types),
            "novel_good_from_kb": len(kb_novel),
            "novel_held": sum(1 for r in novel if r["held"]),
            "median_time_s": _median([r["time_s"] for r in kb_novel]),
            "median_adjustment_steps": _median([r["adjustment_steps"] for r in kb_novel]),
            "median_evaluations": _median([r["evaluations"] for r in kb_novel]),
            "median_scratch_evaluations": _median([r.get("scratch_evaluations") for r in kb_novel]),
            "median_evaluation_ratio": _median(ratio),
            "scenes_held": sum(1 for r in scenes if r["held"]),
            "scene_median_adjustment_steps": _median([r["adjustment_steps"] for r in scenes if r["good"]]),
        },
        "paper": PAPER,
    }


def _f(v, fmt="{:.2f}", none="-"):
    return none if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def _held(v) -> str:
    """A hold verdict for the tables: None when no hold test of the grasp ran."""
    return "not tested" if v is None else ("yes" if v else "NO")


def format_report(r: dict) -> str:
    s = r["summary"]
    out = [f"# gkb main job on {r['sim']} ({r['hand']} hand), {r['time_s']:.0f} s", ""]
    out.append("## Training objects: first good grasp from scratch, and training time (Table IV, top)")
    out.append("")
    out.append("| object | size | weight g | material | first good s | evaluations | training s | good grasps |")
    out.append("|---|---|---|---|---|---|---|---|")
    for t in r["training"]:
        out.append(f"| {t['name']} | {t['size']:.2f} | {1000 * t['weight']:.0f} | {t['material']} | "
                   f"{_f(t['first_good_s'])} | {_f(t['evaluations_to_first_good'], '{}')} | {_f(t['train_s'], '{:.1f}')} | "
                   f"{_f(t['n_good_grasps'], '{}')} |")
    p = r["paper"]
    out.append(f"| *paper, types 1-4* | | | | *{', '.join(map(str, p['training_first_good_s']))}* | | "
               f"*{', '.join(map(str, p['training_time_s']))}* | *120, 142, 98, 157* |")
    out.append("")
    out.append("## Novel objects, learning on (Table IV, bottom)")
    out.append("")
    out.append("| object | size | weight g | material | type | grasp from | time ms | adj. steps | evaluations | "
               "scratch evaluations | epsilon | held | learned |")
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in r["novel"]:
        o, t = n["object"], n["type"] or {}
        src = n.get("grasp_source") or "none"
        learned = n.get("learned") or {}
        what = learned.get("action", "-") + (f" {learned.get('type')}" if learned.get("type") else "")
        out.append(f"| {o['name']} | {o['size']:.2f} | {1000 * o['weight']:.0f} | {o['material']} | {t.get('name')} | "
                   f"{src}{' (' + t['grasp_from'] + ')' if t.get('grasp_from') and t.get('grasp_from') != t.get('name') else ''} | "
                   f"{1000 * n['time_s']:.1f} | {n['adjustment_steps']} | {n['evaluations']} | "
                   f"{_f(n.get('scratch_evaluations'), '{}')} | {n['epsilon']:.3f} | {_held(n['held'])} | {what} |")
    out.append(f"| *paper* | | | | | | *{', '.join(str(int(1000 * x)) for x in p['novel_grasping_time_s'])}* | "
               f"*{', '.join(map(str, p['novel_adjustment_steps']))}* | | | | | |")
    out.append("")
    out.append("## Obstacle scenes (Figs. 5-6)")
    out.append("")
    out.append("| scene | object | type | time ms | adj. steps | evaluations | blocked pregrasps | epsilon | held | paper |")
    out.append("|---|---|---|---|---|---|---|---|---|---|")
    for sc in r["scenes"]:
        pp = p["scenes"].get(sc["scene"], {})
        own = " (founded from it in this run)" if sc.get("type_founded_from_it") else ""
        out.append(f"| {sc['scene']} | {sc['object']['name']} | {(sc['type'] or {}).get('name')}{own} | "
                   f"{1000 * sc['time_s']:.1f} | {sc['adjustment_steps']} | {sc['evaluations']} | "
                   f"{sc['blocked']} of {sc['candidates']} | {sc['epsilon']:.3f} | {_held(sc['held'])} | "
                   f"*{_f(pp.get('time_s'), '{:.2f} s')}, {pp.get('adjustment_steps', '-')} steps* |")
    out.append("")
    out.append("## New object types (Table V)")
    out.append("")
    if not r["new_types"]:
        out.append("(none)")
    else:
        out.append("| type | name | material | shape l x w x h mm (std) | size (std) | weight g (std) | why |")
        out.append("|---|---|---|---|---|---|---|")
        for t in r["new_types"]:
            shape = " x ".join(f"{1000 * m:.0f}" for m in t["shape_mean"])
            std = ", ".join(f"{1000 * v:.1f}" for v in t["shape_std"])
            out.append(f"| {t['id']} | {t['name']} | {t['material']} | {shape} ({std}) | {t['size_mean']:.2f} "
                       f"({t['size_std']:.3f}) | {_f(1000 * t['weight_mean'], '{:.0f}')} "
                       f"({_f(1000 * t['weight_std'], '{:.1f}')}) | {t['reason']} |")
    out.append("")
    out.append("## Summary")
    out.append("")
    out.append(f"- objects seen: {s['objects_seen']}; types: {s['types_before']} before, {s['types_after']} after "
               f"(the paper: {p['new_types']} new types from 6 objects)")
    out.append(f"- novel objects grasped from the knowledge base: {s['novel_good_from_kb']} of {s['objects_seen']}; "
               f"chosen grasp held: {s['novel_held']} of {s['objects_seen']}")
    out.append(f"- medians over those: time to the first good grasp {_f(s['median_time_s'] and 1000 * s['median_time_s'], '{:.1f} ms')}, "
               f"adjustment steps {_f(s['median_adjustment_steps'], '{:g}')}, evaluations {_f(s['median_evaluations'], '{:g}')} "
               f"(from scratch: {_f(s['median_scratch_evaluations'], '{:g}')}; the objects' ratios of the two, median "
               f"{_f(s['median_evaluation_ratio'], '{:.1f}x')})")
    out.append(f"- scenes held: {s['scenes_held']} of {len(r['scenes'])}; median adjustment steps "
               f"{_f(s['scene_median_adjustment_steps'], '{:g}')}")
    out.append(f"- store: {r['store']}; learned into {r['learned_store']}")
    if r.get("base_trained_otherwise"):
        out.append(f"- the base was trained with other settings than this run's: "
                   f"{', '.join(r['base_trained_otherwise'])}")
    return "\n".join(out)
