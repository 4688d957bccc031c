"""Grasping novel objects with the knowledge base vs from scratch, per backend.

For each backend: the paper's training set (conf/train/paper.yaml) is trained into a store
(``--store``; trained once and reused, as the main job does), then every object of the novel
set (conf/novel/paper.yaml) is grasped with :func:`gkb.novel.grasp_novel` from that trained
base (learning off: every object meets the same base) and searched from scratch in Algorithm
1's order up to its first good grasp, on the same simulator. The obstacle scenes are run the
same way. Reported per object: the type, the time to the first good grasp (decomposition
apart; the median of ``--repeat`` runs), adjustment steps, grasp evaluations, hold tests,
epsilon, whether the chosen grasp holds, and the from-scratch evaluations and time; then the
medians and the issue's targets.

    PYTHONPATH=. /work/venv/bin/python benchmarks/bench_novel.py [--sims mujoco,pybullet,dart]
        [--store DIR] [--repeat 3] [--json out.json] [--learn]

``--learn`` runs the main job's setting: the novel objects in order, each grasped from the base
as it stands and then teaching it (a copy of the trained store), the scenes with the grown
base; an object the base does not grasp gets its new type's best grasp (held or not, said).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from gkb.catalog import build_object, spec_from_mapping
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.novel import GraspSettings, grasp_novel
from gkb.plugins import available_backends, create_simulator
from gkb.quality import warm_up
from gkb.scene import Scene
from gkb.search import SearchConfig, search
from gkb.store import GraspStore
from gkb.tasks.grasp import build_scene
from gkb.tasks.main import load_novel
from gkb.train import TrainConfig, train_set

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import load, machine  # noqa: E402


def median(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def trained_store(sim: str, folder: Path, hand) -> Path:
    path = folder / f"kb_{sim}.sqlite"
    t0 = time.perf_counter()
    from gkb.resources import conf_dir

    paper = yaml.safe_load((conf_dir() / "train" / "paper.yaml").read_text())
    res = train_set(TrainConfig(objects=paper["objects"], progress="none", ranges=paper["ranges"],
                                thresholds=paper["thresholds"]), backend=sim, hand=hand, store_path=path)
    done = [r.name for r in res.results if r.type_id is not None]
    if done:
        print(f"  trained {len(done)} types on {sim} in {time.perf_counter() - t0:.0f} s into {path}")
    return path


def run_one(sim_name, hand, obj, types, table, scene, settings, repeat, scratch: bool):
    hold = HoldConfig()
    times, res = [], None
    with create_simulator(sim_name, hand) as sim:
        sim.load_object(obj, scene.X_WO)
        for o in scene.obstacles:
            sim.add_obstacle(o)
        for _ in range(repeat):
            res = grasp_novel(sim, obj, types, scene, settings=settings, hold=hold, force_table=table)
            times.append(res.time_s)
        sr = search(sim, obj, SearchConfig(), hold, stop_at_first=True) if scratch else None
    return {
        "object": obj.name, "type": res.type["name"], "grasp_from": res.type.get("grasp_from"), "good": res.good,
        "held": res.held, "epsilon": res.epsilon, "time_s": median(times), "adjustment_steps": res.adjustment_steps,
        "evaluations": res.evaluations, "hold_tests": res.hold_tests, "blocked": res.blocked,
        "candidates": res.candidates,
        "scratch_evaluations": None if sr is None else sr.evaluations_to_first_good,
        "scratch_s": None if sr is None else sr.time_to_first_good_s,
    }


def learning_rows(sim_name, hand, path, objects, settings, repeat):
    """The novel objects in order, learning on (as the main job): each is grasped from the base
    as it stands, then updates a copy of it. Where the base gave no good grasp, the chosen grasp
    is the new type's best, executed and hold-tested again."""
    from gkb.novel import learn
    from gkb.store import copy_store
    from gkb.tasks.main import _new_type_grasp

    copy = copy_store(path, Path(tempfile.mkdtemp(prefix="gkb-bench-learn-")) / "kb.sqlite")
    rows = []
    with GraspStore(copy) as st:
        for i, obj in enumerate(objects.values()):
            types, table = st.types(), st.force_table()
            r = run_one(sim_name, hand, obj, types, table, Scene(), settings, repeat, True)
            with create_simulator(sim_name, hand) as sim:
                sim.load_object(obj)
                res = grasp_novel(sim, obj, types, settings=settings, hold=HoldConfig(), force_table=table)
            learned = learn(st, res, obj, types, hand=hand, train_sim=lambda: create_simulator(sim_name, hand),
                            settings=settings, rng=np.random.default_rng([0, 1000 + i]))
            r["learned"] = learned["action"]
            r["grasp_source"] = "base" if r["good"] else None
            if not r["good"] and learned.get("type_id") is not None:
                chosen = _new_type_grasp(st.get_type(learned["type_id"]), obj,
                                         lambda: create_simulator(sim_name, hand), HoldConfig(), copy.parent,
                                         sim_name, False)
                r["held"], r["grasp_source"] = chosen["held"], "new type's search"
            rows.append(r)
        return rows, st.types(), st.force_table()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", default="mujoco")
    ap.add_argument("--store", default=None, help="folder for the trained stores (default: a temporary one)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", default=None)
    ap.add_argument("--learn", action="store_true",
                    help="learning on, as the main job: each object teaches a copy of the base before the next")
    a = ap.parse_args()
    hand = get_hand("barrett")
    warm_up()
    doc, _ = load_novel("paper")
    print(f"machine: {machine()}; load {load()}")
    folder = Path(a.store) if a.store else Path(tempfile.mkdtemp(prefix="gkb-bench-novel-"))
    folder.mkdir(parents=True, exist_ok=True)
    objects = {}
    for entry in doc["objects"]:
        o = build_object(spec_from_mapping(entry), hand)
        objects[o.name] = o
    settings = GraspSettings()
    out = {"machine": machine(), "sims": {}}
    for sim in a.sims.split(","):
        if sim not in available_backends():
            print(f"{sim}: not installed, skipped")
            continue
        path = trained_store(sim, folder, hand)
        with GraspStore(path) as st:
            types, table = st.types(), st.force_table()
        if a.learn:
            rows, types, table = learning_rows(sim, hand, path, objects, settings, a.repeat)
        else:
            rows = [run_one(sim, hand, o, types, table, Scene(), settings, a.repeat, True) for o in objects.values()]
        scenes = []
        for sc in doc.get("scenes", []):
            obj = objects[sc["object"]]
            scene = build_scene(obj, sc.get("pose"), sc.get("obstacles"), support=bool(sc.get("support", False)),
                                support_extents=(doc.get("support") or {}).get("extents", [0.6, 0.6, 0.3]),
                                hand=hand, what=sc["name"])
            r = run_one(sim, hand, obj, types, table, scene, settings, a.repeat, False)
            r["scene"] = sc["name"]
            scenes.append(r)
        print(f"\n{sim}: {len(types)} types; novel objects "
              + ("with learning on (each teaches the base before the next)" if a.learn
                 else "from the trained base (learning off)") + f", median of {a.repeat} runs")
        print(f"  {'object':<14} {'type':<22} {'good':>4} {'held':>4} {'eps':>6} {'ms':>8} {'steps':>5} {'evals':>5} "
              f"{'holds':>5} {'scratch evals':>13} {'scratch ms':>10}")
        for r in rows + scenes:
            name = r.get("scene", r["object"])
            sc_ms = "-" if r["scratch_s"] is None else f"{1e3 * r['scratch_s']:.0f}"
            print(f"  {name:<14} {r['type']:<22} {str(r['good'])[0]:>4} {str(r['held'])[0]:>4} {r['epsilon']:>6.3f} "
                  f"{1e3 * r['time_s']:>8.1f} {r['adjustment_steps']:>5} {r['evaluations']:>5} {r['hold_tests']:>5} "
                  f"{str(r['scratch_evaluations'] or '-'):>13} {sc_ms:>10}")
        good = [r for r in rows if r["good"]]
        ratios = [r["scratch_evaluations"] / r["evaluations"] for r in good if r["scratch_evaluations"]]
        summ = {
            "grasped": f"{len(good)} of {len(rows)}",
            "median_time_ms": None if not good else 1e3 * median([r["time_s"] for r in good]),
            "median_steps": median([r["adjustment_steps"] for r in good]),
            "median_evaluations": median([r["evaluations"] for r in good]),
            "median_scratch_evaluations": median([r["scratch_evaluations"] for r in good]),
            "median_ratio": median(ratios),
            "scenes_grasped": f"{sum(1 for r in scenes if r['good'])} of {len(scenes)}",
            "scene_median_steps": median([r["adjustment_steps"] for r in scenes if r["good"]]),
            "held_all": all(r["held"] for r in rows),
        }
        print("  " + "; ".join(f"{k} {v if not isinstance(v, float) else round(v, 2)}" for k, v in summ.items()))
        out["sims"][sim] = {"types": len(types), "objects": rows, "scenes": scenes, "summary": summ}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
