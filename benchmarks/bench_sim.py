"""Cost of one grasp execution (close + contacts) and of one hold test, per backend.

Objects: a box 0.06 x 0.06 x 0.15 m, a cylinder r 0.03 h 0.15 m and pybullet_data's mug
(CoACD pieces). Grasps: a fixed set of approaches (from above and from four sides) and
spreads. Every execution and every hold test runs ``--repeat`` times. Prints a markdown
table of medians over all runs, and for the hold test also the median over the grasps of
each grasp's fastest run (the least disturbed by other work on the machine), and a CPU
probe (a fixed pure-Python loop, the better of before and after the row) that tells the
rows measured in a slow moment of a shared machine; ``--json`` writes the raw figures.

    python benchmarks/bench_sim.py --sims pybullet,mujoco,dart --repeat 5
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

from gkb.approach import back_off, standoff_pose
from gkb.errors import ConfigError
from gkb.catalog import ObjectSpec, build_object
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import available_backends, backends, create_simulator

OBJECTS = {
    "box": ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], material="wood", weight=0.3),
    "cylinder": ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.15, material="metal", weight=0.15),
    "mug": ObjectSpec(name="mug", shape="mug", material="glass", weight=0.25),
}
APPROACHES = [(0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)]
SPREADS = [0.0, 0.5]


def grasp_set(sim, obj):
    """Approaches from above and four sides, two rolls, two spreads; each starts at the nearest
    distance where the open hand touches nothing (the Barrett's fingertips curl inwards)."""
    out = []
    for a in APPROACHES:
        for s in SPREADS:
            for roll in (0.0, np.pi / 2):
                X = standoff_pose(obj.mesh.vertices, a, 0.002, roll)
                try:
                    out.append((back_off(sim, X, s, step=0.002), s))
                except ConfigError:
                    continue
    return out


def bench(sim_name: str, obj, repeat: int, hold_cfg: HoldConfig, forces, options=None) -> dict:
    hand = get_hand("barrett")
    ex_ms, iters, held, fc = [], [], [], []
    with create_simulator(sim_name, hand, options) as sim:
        sim.load_object(obj)
        grasps = grasp_set(sim, obj)
        for X_OH, spread in grasps:  # warm-up
            sim.execute(X_OH, spread, forces)
        for _ in range(repeat):
            for X_OH, spread in grasps:
                t = time.perf_counter()
                out = sim.execute(X_OH, spread, forces)
                ex_ms.append(1e3 * (time.perf_counter() - t))
                iters.append(out.iterations)
        closed = []
        for X_OH, spread in grasps:
            out = sim.execute(X_OH, spread, forces)
            fc.append(out.epsilon > 0)
            if not (out.failed or not out.contacts):
                closed.append(out)
        per_grasp = [[] for _ in closed]  # every hold test is repeated: the machine is noisy
        for rep in range(max(repeat, 1)):
            for k, out in enumerate(closed):
                t = time.perf_counter()
                res = sim.hold(out, forces, hold_cfg)
                per_grasp[k].append(1e3 * (time.perf_counter() - t))
                if rep == 0:
                    held.append(res.held)
        hold_ms = [x for ms in per_grasp for x in ms]
    return {
        "execute_ms": statistics.median(ex_ms),
        "execute_p90_ms": float(np.percentile(ex_ms, 90)),
        "iterations": statistics.median(iters),
        "hold_ms": statistics.median(hold_ms) if hold_ms else float("nan"),
        # the median over the grasps of each grasp's fastest repetition: the least disturbed
        "hold_best_ms": statistics.median(min(ms) for ms in per_grasp) if per_grasp else float("nan"),
        "held": f"{sum(held)}/{len(held)}",
        "force_closure": f"{sum(fc)}/{len(fc)}",
        "grasps": len(fc),
    }


def cpu_probe_ms() -> float:
    """The fastest of three runs of a fixed pure-Python loop: how fast the machine is right
    now. On a shared machine it varies by 1.5x from one minute to the next; printed beside
    each row so that rows measured in a slow moment can be told apart."""
    def loop():
        s = 0
        for i in range(500_000):
            s += i * i
        return s

    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        loop()
        best = min(best, time.perf_counter() - t)
    return 1e3 * best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sims", default=",".join(backends()), help="comma-separated backends")
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--force", type=float, default=10.0)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="a backend option (YAML value), e.g. --option solver_iterations=10")
    args = ap.parse_args(argv)
    hand = get_hand("barrett")
    objs = {n: build_object(OBJECTS[n], hand) for n in args.objects.split(",")}
    avail = set(available_backends())
    import yaml

    options = {k: yaml.safe_load(v) for k, v in (o.split("=", 1) for o in args.option)}
    rows = []
    for s in args.sims.split(","):
        if s not in avail:
            print(f"skipping {s}: not available", file=sys.stderr)
            continue
        for n, obj in objs.items():
            probe = cpu_probe_ms()
            r = bench(s, obj, args.repeat, HoldConfig(), np.full(3, args.force), options)
            rows.append({"sim": s, "object": n, **r, "cpu_probe_ms": min(probe, cpu_probe_ms())})
            print(f"{s:9} {n:9} execute {r['execute_ms']:.2f} ms  hold {r['hold_ms']:.1f} ms", file=sys.stderr)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?") \
        if os.path.exists("/proc/cpuinfo") else platform.processor()
    print(f"\n{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}\n")
    print(f"load average {' / '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print("| backend | object | execute median (ms) | p90 | close iterations | hold test median (ms) "
          "| hold, best of each grasp (ms) | force closure | held | CPU probe (ms) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['sim']} | {r['object']} | {r['execute_ms']:.2f} | {r['execute_p90_ms']:.2f} | {r['iterations']:.0f} "
              f"| {r['hold_ms']:.1f} | {r['hold_best_ms']:.1f} | {r['force_closure']} | {r['held']} "
              f"| {r['cpu_probe_ms']:.1f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
