"""Learning shows: a stream of objects through the knowledge base, learning on (paper V-VI).

The base is the paper's training set (conf/train/paper.yaml) trained into a store as the
main job trains it (``--store PATH`` is reused when it has every training type; by default
a fresh one in a temporary directory), then copied with SQLite's backup API, so every run
starts from the same trained base. The stream is the novel set (conf/novel/paper.yaml,
objects only), in its order, then variations of each of its objects, shuffled with
``--seed``; ``--repeats N`` runs N passes over the same objects (named ``NAME@2``, ... in
later passes; each pass the novel set first, then the variations reshuffled). Each object is
grasped with :func:`gkb.novel.grasp_novel` and the base learns from it with
:func:`gkb.novel.learn`, exactly as in the main job (gkb/tasks/main.py): it joins its type,
or founds a new type from a fresh exhaustive search. As in the main job, object ``i`` seeds
a new type's deviations with ``default_rng([seed, 1000 + i])``, so the seed changes those
draws as well as the order.

Variations (``--variations``, comma-separated; one feature changed at a time, the rest as
in conf/novel/paper.yaml):

- ``scaleF``: the mesh scaled by F (ObjectSpec.scale times F, and a given centre of mass
  with it); the weight is kept, so only the shape and size change;
- ``weightF``: the weight times F;
- ``material``: another material, :data:`MATERIAL_SWAP`: plastic <-> wood, glass <-> metal,
  and ceramic -> metal (a steel mug: the paper's Table IV has a 180 g metal object); the
  weight is kept.

Per object it records the type it was classified to, whether the base gave a good grasp
(epsilon past the threshold and held), the grasp evaluations, adjustment steps and time to
that grasp, what learning did and the number of types after it; for a new type, the other
types of the base the object would have joined (same material, every deviation under its
threshold) had it been classified to them. "To first good" is the cost
of the object's first good grasp: the base's evaluations (and time) when the base gave one,
else the base's spent evaluations plus the fresh search's evaluations up to its first good
grasp (Algorithm 1's order: the search that founds the new type).

The control (``--baseline``, on by default; ``--no-baseline``): the same objects, in the same
order, grasped from the trained base with learning off, and searched from scratch up to the
first good grasp when the base gives none: what the stream costs without learning.

    PYTHONPATH=. /work/venv/bin/python benchmarks/bench_learning.py [--sim mujoco|pybullet|dart]
        [--seed 0] [--repeats 1] [--variations scale0.9,scale1.1,weight0.8,weight1.25,material]
        [--store PATH] [--learned PATH] [--out results.json] [--plot learning.svg]
        [--window 7] [--no-baseline] [--set KEY=VALUE ...]

``--set`` passes Hydra overrides of gkb's config (``--set search.max_steps=13``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: ``material`` variations: a documented swap of each material for another one.
MATERIAL_SWAP = {"plastic": "wood", "wood": "plastic", "glass": "metal", "metal": "glass", "ceramic": "metal",
                 "cardboard": "plastic", "rubber": "plastic"}
DEFAULT_VARIATIONS = "scale0.9,scale1.1,weight0.8,weight1.25,material"


# ----------------------------------------------------------------------------------------
# Set-up


sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import load, machine  # noqa: E402


def source() -> dict:
    """Where gkb was imported from, and its git commit and uncommitted files when it is a checkout."""
    import gkb

    root = Path(gkb.__file__).resolve().parent.parent
    out = {"path": str(root), "commit": None, "modified": None}
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
        if head.returncode == 0:
            out["commit"] = head.stdout.strip()
            st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "gkb", "conf", "plugins",
                                 "assets"], capture_output=True, text=True).stdout
            out["modified"] = [l[3:] for l in st.splitlines()]
    except OSError:
        pass
    return out


def compose_config(sim: str, overrides: list[str]):
    """gkb's Hydra config with ``+sim=SIM`` and the overrides, as the gkb command composes it."""
    from hydra import compose, initialize_config_dir

    from gkb.config import register_schema, validate
    from gkb.resources import conf_dir
    from gkb.searchpath import register

    register_schema()
    register()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"+sim={sim}", *overrides])
    validate(cfg)
    return cfg


def parse_variations(text: str) -> list[tuple[str, float | None]]:
    out = []
    for item in [t.strip() for t in text.split(",") if t.strip()]:
        if item in ("none", "-"):
            continue
        if item == "material":
            out.append(("material", None))
            continue
        for kind in ("scale", "weight"):
            if item.startswith(kind):
                try:
                    f = float(item[len(kind):])
                except ValueError:
                    f = float("nan")
                if not (math.isfinite(f) and f > 0):
                    raise SystemExit(f"--variations: '{item}' needs a factor > 0, e.g. {kind}0.9")
                out.append((kind, f))
                break
        else:
            raise SystemExit(f"--variations: unknown '{item}' (scaleF, weightF, material)")
    return out


def vary(spec, kind: str, f: float | None):
    """``(spec, label)``: the object spec with one feature changed."""
    if kind == "scale":
        com = None if spec.com is None else [float(c) * f for c in spec.com]
        return dataclasses.replace(spec, name=f"{spec.name}_s{f:g}", scale=spec.scale * f, com=com), f"scale x{f:g}"
    if kind == "weight":
        if spec.weight is None:
            raise SystemExit(f"object '{spec.name}': a weight variation needs its weight given")
        return dataclasses.replace(spec, name=f"{spec.name}_w{f:g}", weight=spec.weight * f), f"weight x{f:g}"
    m = MATERIAL_SWAP.get(spec.material)
    if m is None:
        raise SystemExit(f"no material swap for '{spec.material}' (MATERIAL_SWAP)")
    return dataclasses.replace(spec, name=f"{spec.name}_{m}", material=m), f"{spec.material} -> {m}"


def make_stream(specs, variations, seed: int, repeats: int) -> list[dict]:
    """The objects in the order they are seen: each pass the novel set, then its variations
    shuffled (one Generator seeded with ``seed`` for every pass)."""
    rng = np.random.default_rng(seed)
    stream = []
    for p in range(repeats):
        tag = "" if p == 0 else f"@{p + 1}"
        var = [(vary(s, k, f), s.name) for s in specs for k, f in variations]
        order = rng.permutation(len(var))
        items = [(dataclasses.replace(s, name=s.name + tag), "original", s.name) for s in specs]
        items += [(dataclasses.replace(var[i][0][0], name=var[i][0][0].name + tag), var[i][0][1], var[i][1])
                  for i in order]
        stream += [{"pass": p + 1, "spec": sp, "variation": lab, "of": of} for sp, lab, of in items]
    return stream


# ----------------------------------------------------------------------------------------
# The stream


class Bench:
    def __init__(self, cfg):
        from omegaconf import OmegaConf

        from gkb.hands import get_hand
        from gkb.hold import HoldConfig
        from gkb.search import SearchConfig
        from gkb.tasks.common import sim_choice
        from gkb.tasks.grasp import grasp_settings

        self.cfg = cfg
        self.hand = get_hand(cfg.hand.name)
        self.backend, self.options = sim_choice(cfg)
        self.settings = grasp_settings(cfg)
        self.settings.learn = True
        self.search_cfg = SearchConfig(**OmegaConf.to_container(cfg.search, resolve=True))
        self.hold_cfg = HoldConfig(**OmegaConf.to_container(cfg.hold, resolve=True))
        self.train_settings = OmegaConf.to_object(cfg.train)

    def new_sim(self):
        from gkb.plugins import create_simulator

        return create_simulator(self.backend, self.hand, self.options)

    def train_base(self, path: Path) -> dict:
        """Train the training set into ``path`` unless it has every type (as the main job)."""
        from gkb.store import GraspStore
        from gkb.train import build_training_objects, load_training_set, train_set

        specs, ts, _ = load_training_set(self.train_settings, cwd=Path.cwd())
        self.train_settings = ts
        only = ts.only_names()
        specs = [sp for sp in specs if only is None or sp.name in only]
        objs = build_training_objects(specs, self.hand, cache_dir=self.cfg.cache_dir)
        with GraspStore(path) as st:
            have = {t.name for t in st.types()}
        missing = [o.name for o in objs if o.name not in have]
        t0 = time.perf_counter()
        trained = []
        if missing:
            print(f"training {len(missing)} type(s) into {path} on {self.backend}", file=sys.stderr, flush=True)
            ts.existing = "skip"
            res = train_set(ts, backend=self.backend, hand=self.hand, store_path=path, search_cfg=self.search_cfg,
                            hold_cfg=self.hold_cfg, sim_options=self.options, cache_dir=self.cfg.cache_dir,
                            run_config={"task": "bench_learning"}, cwd=Path.cwd())
            trained = [r.name for r in res.results if r.type_id is not None]
            for w in res.warnings:
                print(f"  warning: {w}", file=sys.stderr, flush=True)
        with GraspStore(path, readonly=True) as st:
            names = [t.name for t in st.types()]
        return {"path": str(path), "types": names, "trained_now": trained, "train_s": time.perf_counter() - t0}

    def build(self, stream: list[dict]) -> None:
        """Build every object of the stream (mesh, convex pieces) before the first grasp."""
        from gkb.catalog import build_object
        from gkb.errors import ConfigError
        from gkb.novel import check_graspable

        for item in stream:
            t0 = time.perf_counter()
            obj = build_object(item["spec"], self.hand, cache_dir=self.cfg.cache_dir)
            item["decompose_s"] = time.perf_counter() - t0
            item["obj"] = obj
            try:
                check_graspable(obj, self.hand, self.settings.min_length)
                item["refused"] = None
            except ConfigError as exc:
                item["refused"] = str(exc)

    def grasp(self, obj, types, table, *, scratch_if_failed: bool):
        from gkb.novel import grasp_novel
        from gkb.scene import Scene
        from gkb.search import search

        with self.new_sim() as sim:
            sim.load_object(obj)
            res = grasp_novel(sim, obj, types, Scene(), settings=self.settings, hold=self.hold_cfg,
                              epsilon_threshold=self.search_cfg.epsilon_threshold, force_table=table)
            scratch = None
            if scratch_if_failed and not res.good:
                scratch = search(sim, obj, self.search_cfg, self.hold_cfg, stop_at_first=True)
        return res, scratch

    def would_join(self, obj, types, classified_id) -> list[str]:
        """The types other than the one it was classified to that the object would have
        joined (same material, every deviation under its threshold)."""
        from gkb.gkbtypes import features_of, join_check

        f = features_of(obj)
        lwh = (f["length"], f["width"], f["height"])
        limits = self.train_settings.thresholds or self.settings.thresholds
        return [t.name for t in types if t.id != classified_id
                and join_check(t, lwh, obj.size, obj.weight, limits, material=obj.material.name).joins]

    def run_stream(self, kb: Path, stream: list[dict], seed: int, learning: bool) -> list[dict]:
        from gkb.novel import learn
        from gkb.store import GraspStore

        rows = []
        with GraspStore(kb, readonly=not learning) as store:
            n0 = store.count_types()
            for i, item in enumerate(stream):
                obj = item["obj"]
                row = {"index": i + 1, "pass": item["pass"], "name": obj.name, "of": item["of"],
                       "variation": item["variation"], "size": obj.size, "weight": obj.weight,
                       "material": obj.material.name, "decompose_s": item["decompose_s"]}
                if item["refused"]:
                    row.update({"refused": item["refused"], "n_types": store.count_types()})
                    rows.append(row)
                    print(f"  {i + 1:3d} {obj.name:<22} refused: {item['refused'][:90]}", file=sys.stderr, flush=True)
                    continue
                types = store.types()
                table = store.force_table()
                res, scratch = self.grasp(obj, types, table, scratch_if_failed=not learning)
                t = res.type or {}
                row.update({"refused": None, "type": t.get("name"), "grasp_from": t.get("grasp_from"),
                            "shape_distance": t.get("shape_distance"), "good": bool(res.good), "held": bool(res.held),
                            "epsilon": res.epsilon, "evaluations": res.evaluations, "hold_tests": res.hold_tests,
                            "adjustment_steps": res.adjustment_steps, "time_s": res.time_s,
                            "force_source": res.force_source, "message": res.message})
                search_evals = search_s = None
                if learning:
                    t0 = time.perf_counter()
                    learned = learn(store, res, obj, types, hand=self.hand, train_sim=self.new_sim,
                                    settings=self.settings, search_cfg=self.search_cfg, hold_cfg=self.hold_cfg,
                                    cluster=self.train_settings.cluster, ranges=self.train_settings.ranges,
                                    thresholds=self.train_settings.thresholds,
                                    rng=np.random.default_rng([int(seed), 1000 + i]))
                    row["learn_s"] = time.perf_counter() - t0
                    row["learned"] = {k: v for k, v in learned.items() if k not in ("ratios",)}
                    row["join_ratios"] = learned.get("ratios")
                    if learned["action"] == "new type":
                        row["would_join"] = self.would_join(obj, types, t.get("id"))
                        st = store.get_type(learned["type_id"]).stats or {}
                        search_evals, search_s = st.get("evaluations_to_first_good"), learned.get("first_good_s")
                elif scratch is not None:
                    search_evals, search_s = scratch.evaluations_to_first_good, scratch.time_to_first_good_s
                if res.good:
                    row["to_good_evaluations"], row["to_good_s"] = res.evaluations, res.time_s
                elif search_evals is not None:
                    row["to_good_evaluations"] = res.evaluations + search_evals
                    row["to_good_s"] = res.time_s + (search_s or 0.0)
                else:
                    row["to_good_evaluations"] = row["to_good_s"] = None
                row["search_evaluations"] = search_evals
                row["n_types"] = store.count_types()
                rows.append(row)
                print(f"  {'learn' if learning else 'base '} {i + 1:3d} {obj.name:<22} -> {str(row['type']):<22} "
                      f"{'good' if res.good else 'NOT '} {res.evaluations:4d} ev  {action(row):<32} "
                      f"{row['n_types']} types",
                      file=sys.stderr, flush=True)
        for r in rows:
            r["n_types_before_stream"] = n0
        return rows


def action(row: dict) -> str:
    lr = row.get("learned")
    if row.get("refused"):
        return "refused"
    if not lr:
        return "-"
    if lr["action"] == "joined":
        return f"joined {lr['type']}"
    if lr["action"] == "new type":
        why = lr.get("reason") or ""
        if not row.get("good"):
            return "new type (no grasp from the base)"
        if "material" in why:
            return "new type (material)"
        return f"new type ({lr.get('distinguishing_feature')})"
    return "none"


# ----------------------------------------------------------------------------------------
# Figures


def median(xs):
    xs = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return statistics.median(xs) if xs else None


def running_median(values: list, window: int) -> list:
    out = []
    for k in range(len(values)):
        out.append(median(values[max(0, k + 1 - window): k + 1]))
    return out


def halves(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    seen = [r for r in rows if not r.get("refused")]
    h = len(seen) // 2
    return seen[:h], seen[h:]


def half_summary(part: list[dict]) -> dict:
    return {
        "objects": len(part),
        "from_base": sum(1 for r in part if r["good"]),
        "fraction_from_base": (sum(1 for r in part if r["good"]) / len(part)) if part else None,
        "median_to_good_evaluations": median([r["to_good_evaluations"] for r in part]),
        "median_to_good_ms": median([None if r["to_good_s"] is None else 1000 * r["to_good_s"] for r in part]),
        "median_base_evaluations": median([r["evaluations"] for r in part]),
        "median_base_evaluations_when_good": median([r["evaluations"] for r in part if r["good"]]),
        "median_time_ms_when_good": median([1000 * r["time_s"] for r in part if r["good"]]),
        "median_steps_when_good": median([r["adjustment_steps"] for r in part if r["good"]]),
        "never_grasped": sum(1 for r in part if r["to_good_evaluations"] is None),
        "joined": sum(1 for r in part if (r.get("learned") or {}).get("action") == "joined"),
        "new_types": sum(1 for r in part if (r.get("learned") or {}).get("action") == "new type"),
    }


def summarise(rows, base_rows) -> dict:
    a, b = halves(rows)
    seen = [r for r in rows if not r.get("refused")]
    out = {"objects_in_stream": len(rows), "objects_seen": len(seen),
           "refused": [r["name"] for r in rows if r.get("refused")],
           "types_before": rows[0]["n_types_before_stream"] if rows else None,
           "types_after": rows[-1]["n_types"] if rows else None,
           "first_half": half_summary(a), "second_half": half_summary(b),
           "learn_s": sum(r.get("learn_s") or 0.0 for r in seen)}
    why = {}
    for r in seen:
        if (r.get("learned") or {}).get("action") == "new type":
            k = action(r)[len("new type ("):-1]
            why[k] = why.get(k, 0) + 1
    out["new_type_reasons"] = why
    out["new_types_with_a_type_to_join"] = [(r["name"], r["would_join"]) for r in seen if r.get("would_join")]
    if base_rows:
        ba, bb = halves(base_rows)
        out["baseline_first_half"], out["baseline_second_half"] = half_summary(ba), half_summary(bb)
        pairs = [(r, q) for r, q in zip(rows, base_rows) if not r.get("refused")]
        out["fewer_with_learning"] = sum(1 for r, q in pairs if r["to_good_evaluations"] is not None
                                         and q["to_good_evaluations"] is not None
                                         and r["to_good_evaluations"] < q["to_good_evaluations"])
        out["more_with_learning"] = sum(1 for r, q in pairs if r["to_good_evaluations"] is not None
                                        and q["to_good_evaluations"] is not None
                                        and r["to_good_evaluations"] > q["to_good_evaluations"])
    return out


def _f(v, fmt="{:.0f}", none="-"):
    return none if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def table(rows, base_rows) -> str:
    head = ("| # | object | variation | type | good | evaluations | time ms | steps | to first good | "
            "learned | n_types |" + (" learning off: good, to first good |" if base_rows else ""))
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for k, r in enumerate(rows):
        q = base_rows[k] if base_rows else None
        if r.get("refused"):
            lines.append(f"| {r['index']} | {r['name']} | {r['variation']} | refused (too large for the hand) "
                         "| | | | | "
                         f"| | {r['n_types']} |" + (" |" if q else ""))
            continue
        typ = r["type"] + (f" (grasp from {r['grasp_from']})" if r.get("grasp_from") and r["grasp_from"] != r["type"]
                           else "")
        lines.append(f"| {r['index']} | {r['name']} | {r['variation']} | {typ} | {'yes' if r['good'] else 'NO'} | "
                     f"{r['evaluations']} | {1000 * r['time_s']:.1f} | {r['adjustment_steps']} | "
                     f"{_f(r['to_good_evaluations'])} | {action(r)} | {r['n_types']} |"
                     + (f" {'yes' if q['good'] else 'NO'}, {_f(q['to_good_evaluations'])} |" if q else ""))
    return "\n".join(lines)


def summary_text(s: dict, base: bool) -> str:
    a, b = s["first_half"], s["second_half"]
    lines = [
        f"objects seen: {s['objects_seen']} (of {s['objects_in_stream']}; "
        f"refused: {', '.join(s['refused']) or 'none'}); "
        f"types: {s['types_before']} before, {s['types_after']} after "
        f"({s['types_after'] - s['types_before']} new from {s['objects_seen']} objects)",
        "",
        "| | first half | second half |" + (" first half, learning off | second half, learning off |" if base else ""),
        "|---|---:|---:|" + ("---:|---:|" if base else ""),
    ]
    keys = [("objects", "objects", "{}"), ("grasped from the base", "from_base", "{}"),
            ("fraction grasped from the base", "fraction_from_base", "{:.2f}"),
            ("median evaluations to the first good grasp", "median_to_good_evaluations", "{:g}"),
            ("median ms to the first good grasp", "median_to_good_ms", "{:.0f}"),
            ("median evaluations on the base (all)", "median_base_evaluations", "{:g}"),
            ("median evaluations on the base (when good)", "median_base_evaluations_when_good", "{:g}"),
            ("median ms on the base (when good)", "median_time_ms_when_good", "{:.1f}"),
            ("median adjustment steps (when good)", "median_steps_when_good", "{:g}"),
            ("no good grasp at all (base nor search)", "never_grasped", "{}"),
            ("joined a type", "joined", "{}"), ("new types", "new_types", "{}")]
    for label, k, fmt in keys:
        cells = [a[k], b[k]]
        if base:
            cells += [s["baseline_first_half"][k], s["baseline_second_half"][k]]
        if base and k in ("joined", "new_types"):
            cells[2:] = [None, None]
        lines.append(f"| {label} | " + " | ".join(_f(c, fmt) for c in cells) + " |")
    if base:
        lines += ["", f"objects whose first good grasp took fewer evaluations with learning than without: "
                      f"{s['fewer_with_learning']}; more: {s['more_with_learning']}"]
    lines.append(f"time spent learning (joins and new types' searches): {s['learn_s']:.1f} s")
    if "new_type_reasons" in s:
        lines.append("new types, why: " + ", ".join(f"{k} {v}" for k, v in s["new_type_reasons"].items()))
        j = s["new_types_with_a_type_to_join"]
        lines.append(f"new types whose object would have joined another type of the base: {len(j)}"
                     + ("".join(f"\n  {n}: {', '.join(ts)}" for n, ts in j)))
    return "\n".join(lines)


def plot(path: Path, rows, base_rows, window: int, title: str, budget: int) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from plot import Chart

    seen = [r for r in rows if not r.get("refused")]
    xs = [r["index"] for r in seen]
    ch = Chart(title, x_label="object seen (stream index)", x_min=0.5, x_max=len(rows) + 0.5)
    top = ch.panel("grasp evaluations to the first good grasp", log=True, height=300, y_min=0.7)
    if base_rows:
        bq = [base_rows[r["index"] - 1] for r in seen]
        top.add(xs, [q["to_good_evaluations"] for q in bq], kind="markers", marker="cross", size=3.0,
                color="#9a9a9a", label="learning off")
        top.add(xs, running_median([q["to_good_evaluations"] for q in bq], window), kind="line", color="#9a9a9a",
                dash="6,4", width=2, label=f"median of last {window}, learning off")

    def sel(pred):
        return [r["to_good_evaluations"] if pred(r) else None for r in seen]

    def did(r) -> str:
        return (r.get("learned") or {}).get("action", "none")

    def markers(ys, **kw):
        if any(y is not None for y in ys):  # no legend entry for a kind the run did not have
            top.add(xs, ys, kind="markers", **kw)

    markers(sel(lambda r: r["good"] and did(r) == "joined"), marker="circle", color="#1f77b4",
            label="from the base, joined")
    markers(sel(lambda r: r["good"] and did(r) == "new type"), marker="square", color="#ff7f0e",
            label="from the base, new type")
    markers(sel(lambda r: r["good"] and did(r) == "none"), marker="diamond", fill=False, color="#1f77b4",
            label="from the base, not learned")
    markers(sel(lambda r: not r["good"]), marker="triangle", fill=False, color="#d62728",
            label="base failed + new search")
    never = [budget if r["to_good_evaluations"] is None else None for r in seen]
    markers(never, marker="cross", size=4.5, color="#d62728", label="no good grasp at all")
    top.add(xs, running_median([r["to_good_evaluations"] for r in seen], window), kind="line", color="#2ca02c",
            width=2.5, label=f"median of last {window}")
    bottom = ch.panel("object types in the base", height=170, integer=True)
    n0 = rows[0]["n_types_before_stream"]
    allx = [0] + [r["index"] for r in rows]
    bottom.add(allx, [n0 + x for x in allx], kind="line", color="#bbbbbb", dash="4,4", label="one type per object")
    bottom.add(allx, [n0] + [r["n_types"] for r in rows], kind="step", color="#9467bd", width=2.5, label="types")
    bottom.y_min = 0
    bottom.y_max = 5 * math.ceil((max(r["n_types"] for r in rows) + 1) / 5)
    a, _ = halves(rows)
    if a:
        ch.vline(a[-1]["index"] + 0.5, "second half")
    ch.note("Triangles: the base gave no good grasp; the value adds the new type's search up to its first good grasp. "
            "Not learned: the object could not join its type and the fresh search found no good grasp.")
    if any(v is not None for v in never):
        ch.note(f"Red crosses: neither the base nor a fresh search found a good grasp (drawn at the budget, {budget}; "
                "left out of the medians).")
    if base_rows:
        ch.note("Grey crosses: the same object from the trained base, learning off "
                "(a fresh search when it gives none).")
    ch.write(path)


# ----------------------------------------------------------------------------------------


def report(res: dict, plot_path, out_path) -> None:
    """The table, the summary and the types on stdout; the JSON and the chart when asked."""
    rows, base_rows = res["rows"], res["baseline_rows"]
    src = res.get("source") or {}
    where = src.get("path", "?") + (f" at {src['commit'][:10]}" if src.get("commit") else "")
    if src.get("modified"):
        where += f" (uncommitted: {', '.join(src['modified'])})"
    print(f"Machine: {res['machine']}; {res['sim']}; gkb from {where}; load average {res['load_start']} at the start, "
          f"{res['load_end']} at the end; {res['total_s']:.0f} s in all (stream {res['stream_s']:.0f} s"
          + (f", learning off {res['baseline_s']:.0f} s" if base_rows else "") + ")\n")
    print(table(rows, base_rows))
    print()
    print(summary_text(res["summary"], bool(base_rows)))
    print("\ntypes after the stream:")
    for t in res["final_types"]:
        extra = f"absorbed {', '.join(t['absorbed'])}" if t["absorbed"] else ""
        if t["created_from"]:
            extra = f"new, {t['reason']}" + (f"; {extra}" if extra else "")
        print(f"  {t['name']} ({t['material']}, {t['n_objects']} object(s), {t['n_pregrasps']} pregrasps) {extra}")
    if out_path:
        Path(out_path).write_text(json.dumps(res, indent=1, default=str))
    if plot_path:
        s = res["summary"]
        plot(Path(plot_path), rows, base_rows, int(res["window"]),
             f"gkb learning from a stream of objects ({res['sim']}, seed {res['seed']}): "
             f"{s['types_before']} -> {s['types_after']} types over {s['objects_seen']} objects",
             int(res.get("budget", 300)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", default="mujoco")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1, help="passes over the stream")
    ap.add_argument("--variations", default=DEFAULT_VARIATIONS,
                    help=f"comma-separated scaleF, weightF, material, or none (default {DEFAULT_VARIATIONS})")
    ap.add_argument("--novel", default=None, help="a novel set YAML (default conf/novel/paper.yaml)")
    ap.add_argument("--store", default=None, help="the trained base (trained when it lacks a type; default: temporary)")
    ap.add_argument("--learned", default=None, help="keep the grown base here (default: a temporary copy)")
    ap.add_argument("--out", default=None, help="JSON of every row and the summary")
    ap.add_argument("--plot", default=None, help="an SVG chart")
    ap.add_argument("--window", type=int, default=7, help="objects in the running median")
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="skip the control: the same stream with learning off")
    ap.add_argument("--from-json", default=None, help="print and plot the results of an earlier --out, run nothing")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="a Hydra override of gkb's config")
    a = ap.parse_args(argv)
    if a.repeats < 1 or a.window < 1:
        ap.error("--repeats and --window must be >= 1")

    from gkb.catalog import spec_from_mapping
    from gkb.quality import warm_up
    from gkb.store import copy_store
    from gkb.tasks.main import load_novel

    t_start = time.perf_counter()
    if a.from_json:
        res = json.loads(Path(a.from_json).read_text())
        report(res, a.plot, a.out)
        return 0
    res = {"machine": machine(), "source": source(), "load_start": load(), "sim": a.sim, "seed": a.seed,
           "repeats": a.repeats, "variations": a.variations, "window": a.window, "overrides": a.overrides}
    cfg = compose_config(a.sim, a.overrides)
    bench = Bench(cfg)
    warm_up()
    doc, novel_path = load_novel(a.novel or "paper")
    specs = [spec_from_mapping(e) for e in doc["objects"]]
    stream = make_stream(specs, parse_variations(a.variations), a.seed, a.repeats)
    with tempfile.TemporaryDirectory(prefix="gkb-learning-") as tmp:
        base = Path(a.store).expanduser().resolve() if a.store else Path(tmp) / "base.sqlite"
        base.parent.mkdir(parents=True, exist_ok=True)
        res["base"] = bench.train_base(base)
        print(f"base: {len(res['base']['types'])} types in {base}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        bench.build(stream)
        res["build_s"] = time.perf_counter() - t0
        kb = Path(a.learned).expanduser().resolve() if a.learned else Path(tmp) / "learned.sqlite"
        kb.parent.mkdir(parents=True, exist_ok=True)
        copy_store(base, kb)
        t0 = time.perf_counter()
        rows = bench.run_stream(kb, stream, a.seed, learning=True)
        res["stream_s"] = time.perf_counter() - t0
        base_rows = None
        if a.baseline:
            t0 = time.perf_counter()
            base_rows = bench.run_stream(base, stream, a.seed, learning=False)
            res["baseline_s"] = time.perf_counter() - t0
        from gkb.store import GraspStore

        with GraspStore(kb, readonly=True) as st:
            res["final_types"] = [{"id": t.id, "name": t.name, "material": t.material, "n_objects": t.n_objects,
                                   "n_pregrasps": len(t.pregrasps), "absorbed": (t.stats or {}).get("absorbed", []),
                                   "created_from": (t.stats or {}).get("created_from"),
                                   "reason": (t.stats or {}).get("reason")} for t in st.types()]
    res["rows"], res["baseline_rows"] = rows, base_rows
    res["summary"] = summarise(rows, base_rows)
    res["load_end"] = load()
    res["total_s"] = time.perf_counter() - t_start
    res["novel_set"] = str(novel_path)
    res["budget"] = bench.settings.budget
    report(res, a.plot, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
