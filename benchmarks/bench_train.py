"""Cost of training the knowledge base: per object type, per backend, and in a sweep.

Parts (all by default; pick with the flags):

- ``--types``: every object of the paper's training set (conf/train/paper.yaml) trained with
  :func:`gkb.train.train_object` on each backend (default search, hold test and clustering
  settings): training time (search + clustering + condensing + seeding), grasps executed per
  second, good grasps (Table III), pregrasps, time to the first good grasp, hold tests;
- ``--warm``: hold tests with and without the warm start of the least-force search (MuJoCo);
- ``--calibrate``: the epsilon threshold's calibration: every force-closure grasp of the
  search (threshold 0, no hold check) re-executed and hold-tested at the largest force;
  the hold pass rate of the grasps at or above epsilon percentiles and fixed thresholds;
- ``--sweep``: ``gkb -m task=train hydra/launcher=joblib`` over the four Table II types with
  1 and with 2 workers into a fresh store each; wall time, speed-up, and the store checked
  for exactly the four types (none lost, none duplicated) and, with 2 workers, for the very
  types of the 1-worker store before it (the jobs share their searches: gkb/share.py).

    PYTHONPATH=. /work/venv/bin/python benchmarks/bench_train.py [--types] [--warm] [--calibrate] [--sweep]
        [--backends mujoco,pybullet,dart] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from gkb.catalog import build_object
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import available_backends, create_simulator
from gkb.resources import conf_dir
from gkb.search import SearchConfig, search
from gkb.store import GraspStore
from gkb.train import ClusterConfig, train_object, training_specs

TABLE2 = ["type1_plastic_box", "type2_wood_box", "type3_metal_cylinder", "type4_glass_box"]


def machine() -> str:
    model = ""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next((l.split(":", 1)[1].strip() for l in out.splitlines() if l.startswith("Model name")), "")
    except OSError:
        pass
    return f"{model or platform.processor()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def paper_objects(hand, names=None):
    doc = yaml.safe_load((conf_dir() / "train" / "paper.yaml").read_text())
    specs = training_specs(doc["objects"])
    specs = [s for s in specs if names is None or s.name in names]
    return [build_object(s, hand) for s in specs]


def bench_types(hand, objects, backends):
    rows = []
    for b in backends:
        with create_simulator(b, hand, {}) as sim:
            for i, obj in enumerate(objects):
                r = train_object(sim, obj, SearchConfig(), HoldConfig(), ClusterConfig(), rng=np.random.default_rng([0, i]))
                rows.append({
                    "backend": b, "object": obj.name, "train_s": r.train_s, "search_s": r.search_s,
                    "condense_s": r.condense_s, "executed": r.executed, "throughput": r.throughput,
                    "good": r.n_good, "pregrasps": len(r.type.pregrasps) if r.type else 0,
                    "k": r.condense["k"] if r.condense else None, "m": r.condense["m"] if r.condense else None,
                    "first_good_s": r.first_good_s, "hold_tests": r.hold_tests, "force": r.force,
                })
                print(f"  {b:<8} {obj.name:<22} {r.train_s:6.1f} s  {r.n_good:4d} good  {r.executed:5d} executed  "
                      f"{r.throughput:5.0f}/s", file=sys.stderr, flush=True)
    return rows


def bench_warm(hand, objects):
    rows = []
    with create_simulator("mujoco", hand, {}) as sim:
        for obj in objects:
            sim.load_object(obj)
            out = {}
            for warm in (False, True):
                t = time.perf_counter()
                r = search(sim, obj, SearchConfig(hold_warm_start=warm))
                out[warm] = (r.hold_tests, len(r.grasps), time.perf_counter() - t)
            rows.append({"object": obj.name, "tests_bisect": out[False][0], "tests_warm": out[True][0],
                         "good_bisect": out[False][1], "good_warm": out[True][1],
                         "time_bisect": out[False][2], "time_warm": out[True][2]})
            print(f"  warm start {obj.name}: {out[False][0]} -> {out[True][0]} hold tests", file=sys.stderr, flush=True)
    return rows


def bench_calibrate(hand, objects, backend="mujoco"):
    hold = HoldConfig()
    fmax = SearchConfig().force_max
    pairs = {}
    with create_simulator(backend, hand, {}) as sim:
        for obj in objects:
            sim.load_object(obj)
            r = search(sim, obj, SearchConfig(epsilon_threshold=1e-12, hold_check=False))
            res = []
            for g in r.grasps:
                o = sim.execute(sim.X_WO @ g.X_OH, g.spread, np.full(3, fmax))
                res.append((float(o.epsilon), bool(sim.hold(o, np.full(3, fmax), hold).held)))
            pairs[obj.name] = res
            print(f"  calibrate {obj.name}: {len(res)} force-closure grasps of {r.executed}", file=sys.stderr, flush=True)
    allp = np.array([p for v in pairs.values() for p in v])
    eps, held = allp[:, 0], allp[:, 1].astype(bool)

    def row(th):
        m = eps >= th
        return {"threshold": float(th), "grasps": int(m.sum()), "pass": float(held[m].mean()) if m.any() else None}

    pct = [{"percentile": q, **row(np.percentile(eps, q))} for q in (0, 10, 25, 50, 75, 90)]
    fixed = [row(t) for t in (0.01, 0.02, 0.03, 0.04, 0.05, 0.06)]
    th = SearchConfig().epsilon_threshold
    per = []
    for name, v in pairs.items():
        a = np.array(v) if v else np.zeros((0, 2))
        m = a[:, 0] >= th if len(a) else np.zeros(0, bool)
        per.append({"object": name, "force_closure": len(a), "pass_all": float(a[:, 1].mean()) if len(a) else None,
                    "at_threshold": int(m.sum()), "pass_at_threshold": float(a[m, 1].mean()) if m.any() else None})
    return {"backend": backend, "n": int(len(eps)), "percentiles": pct, "fixed": fixed, "per_object": per,
            "threshold": th}


def _spin(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t


def parallel_capacity(n: int = 10_000_000) -> float:
    """How much faster two processes spinning the CPU finish than one after the other, now:
    2.0 on two idle cores, less when other work holds a core (the ceiling of the sweep's
    speed-up at this moment)."""
    import multiprocessing as mp

    one = _spin(n)
    with mp.get_context("fork").Pool(2) as pool:
        t = time.perf_counter()
        pool.map(_spin, [n, n])
        two = time.perf_counter() - t
    return 2 * one / two


def busy_others() -> list[str]:
    """Other processes using a core's worth of CPU or more right now (they slow the sweep)."""
    try:
        out = subprocess.run(["ps", "-eo", "pid,ppid,pcpu,args", "--sort=-pcpu"], capture_output=True, text=True).stdout
    except OSError:
        return []
    mine = {os.getpid()}
    rows = []
    for line in out.splitlines()[1:]:
        pid, ppid, pcpu, args = line.split(None, 3)
        if float(pcpu) >= 50 and int(pid) not in mine and int(ppid) not in mine:
            rows.append(f"{args[:60]} ({pcpu} %)")
    return rows


def _sweep(workers: int, folder: Path) -> dict:
    cmd = [sys.executable, "-m", "gkb", "-m", "+sim=mujoco", "task=train", "hydra/launcher=joblib",
           f"hydra.launcher.n_jobs={workers}", "train.only=" + ",".join(TABLE2), "train.progress=log",
           f"hydra.sweep.dir={folder / 'sweep'}", f"store.path={folder / 'kb.sqlite'}"]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=folder)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"sweep with {workers} workers failed:\n{r.stderr[-2000:]}")
    with GraspStore(folder / "kb.sqlite", readonly=True) as s:
        names = [t.name for t in s.types()]
        runs = len(s.runs())
        contents = {}  # each type without its id, run, times and statistics: equal whatever the worker count
        for t in s.types():
            d = t.to_dict()
            for k in ("id", "created", "updated", "run_id", "stats"):
                d.pop(k, None)
            contents[t.name] = json.dumps(d, sort_keys=True, default=str)
    jobs = [json.loads(p.read_text())["objects"][0]["time_s"]["train"] for p in sorted(folder.glob("sweep/*/train.json"))]
    return {"workers": workers, "wall_s": wall, "types": names, "runs": runs, "job_train_s": jobs,
            "ok": sorted(names) == sorted(TABLE2) and len(names) == len(set(names)), "contents": contents}


def bench_sweep(repeat: int = 1):
    out = []
    with tempfile.TemporaryDirectory() as d:
        for rep in range(repeat):
            for w in (1, 2):
                folder = Path(d) / f"r{rep}w{w}"
                folder.mkdir()
                others = busy_others()
                cap = parallel_capacity()
                out.append({**_sweep(w, folder), "busy_others": others, "capacity": cap})
                print(f"  sweep {w} worker(s): {out[-1]['wall_s']:.1f} s, types {out[-1]['types']}, "
                      f"others busy: {others}, 2-process capacity {cap:.2f}x", file=sys.stderr, flush=True)
    best = {w: min(r["wall_s"] for r in out if r["workers"] == w) for w in (1, 2)}
    pairs = [a["wall_s"] / b["wall_s"] for a, b in zip(out[0::2], out[1::2])]
    for a, b in zip(out[0::2], out[1::2]):
        b["same_as_1"] = a["contents"] == b["contents"]
    return {"runs": out, "speedup": best[1] / best[2], "pairs": pairs}


def report(res: dict) -> str:
    lines = [f"Machine: {res['machine']}; load average {res['load_start']} at the start, {res['load_end']} at the end", ""]
    if "types" in res:
        lines += ["| backend | object | train s | search s | condense s | executed | grasps/s | good | pregrasps (K x M) | first good s | hold tests |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in res["types"]:
            first = "-" if r["first_good_s"] is None else f"{r['first_good_s']:.2f}"
            km = f"{r['pregrasps']} ({r['k']} x {r['m']})" if r["k"] else "0 (no type)"
            lines.append(f"| {r['backend']} | {r['object']} | {r['train_s']:.1f} | {r['search_s']:.1f} | "
                         f"{1000 * r['condense_s']:.0f} ms | {r['executed']} | {r['throughput']:.0f} | {r['good']} | {km} | "
                         f"{first} | {r['hold_tests']} |")
        lines.append("")
        lines += ["| backend | median train s (all 8) | median (Table II types) | max | median grasps/s | median good |",
                  "|---|---:|---:|---:|---:|---:|"]
        for b in dict.fromkeys(r["backend"] for r in res["types"]):
            rs = [r for r in res["types"] if r["backend"] == b]
            t2 = [r["train_s"] for r in rs if r["object"] in TABLE2]
            lines.append(f"| {b} | {statistics.median(r['train_s'] for r in rs):.1f} | "
                         f"{statistics.median(t2) if t2 else float('nan'):.1f} | {max(r['train_s'] for r in rs):.1f} | "
                         f"{statistics.median(r['throughput'] for r in rs):.0f} | {statistics.median(r['good'] for r in rs):.0f} |")
        lines.append("")
    if "warm" in res:
        lines += ["| object | hold tests, bisection | warm start | good grasps (bisection / warm) | search s (bisection / warm) |",
                  "|---|---:|---:|---:|---:|"]
        for r in res["warm"]:
            lines.append(f"| {r['object']} | {r['tests_bisect']} | {r['tests_warm']} | {r['good_bisect']} / {r['good_warm']} | "
                         f"{r['time_bisect']:.1f} / {r['time_warm']:.1f} |")
        tb = sum(r["tests_bisect"] for r in res["warm"])
        tw = sum(r["tests_warm"] for r in res["warm"])
        lines += [f"| all | {tb} | {tw} ({100 * (1 - tw / tb):.0f} % fewer) | | |", ""]
    if "calibrate" in res:
        c = res["calibrate"]
        lines += [f"Calibration on {c['backend']}: {c['n']} force-closure grasps, hold test at the largest force", "",
                  "| epsilon percentile | threshold | grasps at or above | hold pass rate |", "|---:|---:|---:|---:|"]
        for r in c["percentiles"]:
            lines.append(f"| p{r['percentile']} | {r['threshold']:.4f} | {r['grasps']} | {100 * r['pass']:.1f} % |")
        lines += ["", "| threshold | grasps at or above | hold pass rate |", "|---:|---:|---:|"]
        for r in c["fixed"]:
            rate = "-" if r["pass"] is None else f"{100 * r['pass']:.1f} %"
            lines.append(f"| {r['threshold']:.2f} | {r['grasps']} | {rate} |")
        lines += ["", f"| object | force-closure grasps | pass rate (all) | at threshold {c['threshold']} | pass rate there |",
                  "|---|---:|---:|---:|---:|"]
        for r in c["per_object"]:
            pa = "-" if r["pass_all"] is None else f"{100 * r['pass_all']:.0f} %"
            pt = "-" if r["pass_at_threshold"] is None else f"{100 * r['pass_at_threshold']:.0f} %"
            lines.append(f"| {r['object']} | {r['force_closure']} | {pa} | {r['at_threshold']} | {pt} |")
        lines.append("")
    if "sweep" in res:
        s = res["sweep"]
        lines += ["| workers | wall s | each job's training s | types in the store | runs | exactly the 4 types, once "
                  "| the types of the 1-worker store | 2-process capacity before | other busy processes |",
                  "|---:|---:|---|---|---:|---|---|---:|---|"]
        for r in s["runs"]:
            jobs = ", ".join(f"{t:.1f}" for t in r["job_train_s"])
            same = "-" if "same_as_1" not in r else ("identical" if r["same_as_1"] else "DIFFERENT")
            lines.append(f"| {r['workers']} | {r['wall_s']:.1f} | {jobs} | {', '.join(sorted(r['types']))} | {r['runs']} | "
                         f"{'yes' if r['ok'] else 'NO'} | {same} | {r['capacity']:.2f}x | {'; '.join(r['busy_others']) or 'none'} |")
        lines += ["", f"Speed-up of 2 workers over 1 (best wall times): {s['speedup']:.2f}x; pair by pair: "
                  + ", ".join(f"{p:.2f}x" for p in s["pairs"]) + f" (median {statistics.median(s['pairs']):.2f}x)", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--types", action="store_true")
    ap.add_argument("--warm", action="store_true")
    ap.add_argument("--calibrate", action="store_true")
    ap.add_argument("--sweep", action="store_true")
    ap.add_argument("--backends", default="mujoco,pybullet,dart")
    ap.add_argument("--repeat", type=int, default=1, help="sweeps of each size, alternating")
    ap.add_argument("--objects", default=None, help="comma-separated names (default: the whole paper set)")
    ap.add_argument("--json", help="write the raw figures here")
    a = ap.parse_args(argv)
    every = not (a.types or a.warm or a.calibrate or a.sweep)
    hand = get_hand("barrett")
    names = a.objects.split(",") if a.objects else None
    objects = paper_objects(hand, names)
    avail = set(available_backends())
    backends = [b for b in a.backends.split(",") if b in avail]
    res = {"machine": machine(), "load_start": load()}
    if every or a.types:
        res["types"] = bench_types(hand, objects, backends)
    if every or a.warm:
        res["warm"] = bench_warm(hand, objects)
    if every or a.calibrate:
        res["calibrate"] = bench_calibrate(hand, objects)
    if every or a.sweep:
        res["sweep"] = bench_sweep(a.repeat)
    res["load_end"] = load()
    print(report(res))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
