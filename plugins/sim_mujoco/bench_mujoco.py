"""Cost of one grasp execution (close + contacts) and of one hold test on the MuJoCo backend.

Objects: a box 0.06 x 0.06 x 0.15 m, a cylinder r 0.03 h 0.15 m and pybullet_data's mug (its
CoACD pieces). Grasps: a fixed-seed set per object of hand poses that start free and close on
the object with at least three links touching (see :func:`grasp_set`). Each grasp is executed
``--repeat`` times and held ``--hold-repeat`` times (HoldConfig defaults, 10 N a finger).

Prints per object, for the execute (close + contacts + the core's quality metric) and the hold
test: the median and the 90th percentile of the wall-clock time over all runs, and the median
of the process's CPU time (``time.process_time``: what the code costs when the two cores are
shared with other work, which inflates wall-clock figures); the CPU median of the execute
without the quality metric (close + contacts); then the median number of close iterations,
how many grasps are force closure and how many held.

    python plugins/sim_mujoco/bench_mujoco.py
    python plugins/sim_mujoco/bench_mujoco.py --breakdown     # where an execute's time goes
    python plugins/sim_mujoco/bench_mujoco.py --profile mug   # cProfile of the executes
    python plugins/sim_mujoco/bench_mujoco.py --batched       # hold_many: ms per grasp, 1 and 2 threads
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import trimesh

from gkb.catalog import ObjectSpec, build_object
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import create_simulator
from gkb.transforms import axis_angle, look_at, make_pose

OBJECTS = {
    "box": ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], material="wood", weight=0.3),
    "cylinder": ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.15, material="metal", weight=0.15),
    "mug": ObjectSpec(name="mug", shape="mug", material="glass", weight=0.25),
}


def grasp_set(sim, obj, n: int = 20, seed: int = 0, tries: int = 20000) -> list[tuple[np.ndarray, float]]:
    """``n`` hand poses (X_WH, the object at the origin) and spreads that start free of the object
    and close with at least three links touching it, drawn with a fixed seed: the palm 2-5 cm
    before a random surface point, facing the object's centre within ~10 deg, a random roll
    and spread.

    Fixed approach sets do not suit this hand: the Barrett's knuckles stand 20 mm above the palm
    and its open distal links reach 37 mm inwards 95-125 mm out, so most poses along the
    objects' axes start in penetration.
    """
    rng = np.random.default_rng(seed)
    points, _ = trimesh.sample.sample_surface(obj.mesh, tries, seed=seed)
    centre = obj.obb.center
    out = []
    for p in points:
        a = centre - p
        a = a / max(np.linalg.norm(a), 1e-9) + 0.15 * rng.normal(size=3)
        a /= np.linalg.norm(a)
        R = look_at(a) @ axis_angle([0.0, 0.0, 1.0], rng.uniform(0.0, 2.0 * np.pi))
        X = make_pose(R, p - a * rng.uniform(0.02, 0.05))
        spread = float(rng.choice([0.0, 0.5, 1.0]))
        o = sim.execute(X, spread, np.full(3, 10.0))
        if o.failed or len({c.link for c in o.contacts}) < 3:
            continue
        out.append((X, spread))
        if len(out) >= n:
            break
    return out


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, 1e3 * (time.perf_counter() - w), 1e3 * (time.process_time() - c)


_QUALITY_SAVED: dict = {}


def _time_quality(restore: bool = False) -> list[float]:
    """Wrap gkb.quality's metrics to add their CPU time (s) to the returned cell; or unwrap."""
    import gkb.quality

    if restore:
        for k, fn in _QUALITY_SAVED.items():
            setattr(gkb.quality, k, fn)
        _QUALITY_SAVED.clear()
        return [0.0]
    spent = [0.0]
    for k in ("ferrari_canny", "gws_volume"):
        fn = _QUALITY_SAVED.setdefault(k, getattr(gkb.quality, k))

        def timed(*a, _fn=fn, **kw):
            t = time.process_time()
            try:
                return _fn(*a, **kw)
            finally:
                spent[0] += time.process_time() - t

        setattr(gkb.quality, k, timed)
    return spent


def _medians(wall: list[float], cpu: list[float]) -> tuple[float, float, float]:
    if not wall:
        return float("nan"), float("nan"), float("nan")
    return statistics.median(wall), float(np.percentile(wall, 90)), statistics.median(cpu)


def bench(obj, n: int, repeat: int, hold_repeat: int, forces, options=None) -> dict:
    hand = get_hand("barrett")
    cfg = HoldConfig()
    with create_simulator("mujoco", hand, options) as sim:
        sim.load_object(obj)
        grasps = grasp_set(sim, obj, n)
        ex_w, ex_c, cc_c, ho_w, ho_c = [], [], [], [], []
        spent = _time_quality()
        try:
            for _ in range(repeat):  # rounds over the set, so load spikes spread over grasps
                for X, s in grasps:
                    spent[0] = 0.0
                    _, w, c = _timed(lambda: sim.execute(X, s, forces))
                    ex_w.append(w)
                    ex_c.append(c)
                    cc_c.append(c - 1e3 * spent[0])
        finally:
            _time_quality(restore=True)
        outs = [sim.execute(X, s, forces) for X, s in grasps]
        for _ in range(hold_repeat):
            for out in outs:
                _, w, c = _timed(lambda: sim.hold(out, forces, cfg))
                ho_w.append(w)
                ho_c.append(c)
        held = [sim.hold(out, forces, cfg).held for out in outs]
    e_med, e_p90, e_cpu = _medians(ex_w, ex_c)
    cc_cpu = statistics.median(cc_c) if cc_c else float("nan")
    h_med, h_p90, h_cpu = _medians(ho_w, ho_c)
    return {
        "grasps": len(grasps),
        "execute_ms": e_med, "execute_p90_ms": e_p90, "execute_cpu_ms": e_cpu, "close_contacts_cpu_ms": cc_cpu,
        "iterations": statistics.median(o.iterations for o in outs) if outs else float("nan"),
        "hold_ms": h_med, "hold_p90_ms": h_p90, "hold_cpu_ms": h_cpu,
        "force_closure": sum(o.epsilon > 0 for o in outs), "held": sum(held),
    }


def breakdown(obj, n: int, repeat: int, forces) -> dict:
    """CPU time per execute (ms) spent in the backend's calls, in the quality metric and in the
    rest of the core's close loop, measured by wrapping the backend's methods."""
    import gkb.closing
    import gkb.quality

    hand = get_hand("barrett")
    acc = {"link_distances": 0.0, "set_hand": 0.0, "contacts": 0.0, "quality": 0.0}
    calls = {"link_distances": 0}

    def wrap(owner, name, key, count=False):
        fn = getattr(owner, name)

        def timed(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += time.process_time() - t
                if count:
                    calls[key] += 1

        setattr(owner, name, timed)
        return fn

    with create_simulator("mujoco", hand) as sim:
        sim.load_object(obj)
        grasps = grasp_set(sim, obj, n)
        wrap(sim, "link_distances", "link_distances", True)
        wrap(sim, "set_hand", "set_hand")
        wrap(sim, "contacts", "contacts")
        saved = {k: wrap(gkb.quality, k, "quality") for k in ("ferrari_canny", "gws_volume")}
        try:
            t = time.process_time()
            for _ in range(repeat):
                for X, s in grasps:
                    sim.execute(X, s, forces)
            total = time.process_time() - t
        finally:
            for k, fn in saved.items():
                setattr(gkb.quality, k, fn)
    runs = repeat * len(grasps)
    out = {k: 1e3 * v / runs for k, v in acc.items()}
    out["execute"] = 1e3 * total / runs
    out["core close loop"] = out["execute"] - sum(acc.values()) * 1e3 / runs
    out["queries"] = calls["link_distances"] / runs
    return out


def profile(obj, n: int, repeat: int, forces, hold: bool) -> None:
    import cProfile
    import pstats

    hand = get_hand("barrett")
    with create_simulator("mujoco", hand) as sim:
        sim.load_object(obj)
        grasps = grasp_set(sim, obj, n)
        outs = [sim.execute(X, s, forces) for X, s in grasps]
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(repeat):
            if hold:
                for out in outs:
                    sim.hold(out, forces)
            else:
                for X, s in grasps:
                    sim.execute(X, s, forces)
        pr.disable()
    pstats.Stats(pr, stream=sys.stdout).sort_stats("tottime").print_stats(18)


def batched(obj, n: int, repeat: int, forces, options=None, threads=(1, 2)) -> dict:
    """Throughput of :meth:`MujocoSimulator.hold_many` on the object's grasp set: the best and the
    median over ``repeat`` batches of the wall-clock time per grasp, per thread count; the
    sequential hold() per grasp for comparison; how many verdicts agree with hold()."""
    hand = get_hand("barrett")
    cfg = HoldConfig()
    with create_simulator("mujoco", hand, options) as sim:
        sim.load_object(obj)
        grasps = grasp_set(sim, obj, n)
        outs = [sim.execute(X, s, forces) for X, s in grasps]
        fl = [forces] * len(outs)
        ref = [sim.hold(o, forces, cfg) for o in outs]
        seq = [_timed(lambda: [sim.hold(o, forces, cfg) for o in outs])[1] / len(outs) for _ in range(repeat)]
        out = {"grasps": len(outs), "held": sum(r.held for r in ref), "hold_ms": statistics.median(seq)}
        for t in threads:
            sim.hold_many(outs, fl, cfg, threads=t)  # warm: model copies, thread pool
            ws = []
            for _ in range(repeat):
                res, w, _c = _timed(lambda: sim.hold_many(outs, fl, cfg, threads=t))
                ws.append(w / len(outs))
            out[f"best_{t}"], out[f"median_{t}"] = min(ws), statistics.median(ws)
            out[f"agree_{t}"] = sum((a.held, a.failed_phase) == (b.held, b.failed_phase) for a, b in zip(res, ref))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--grasps", type=int, default=20, help="grasps per object")
    ap.add_argument("--repeat", type=int, default=20, help="executes of every grasp")
    ap.add_argument("--hold-repeat", type=int, default=5, help="hold tests of every grasp")
    ap.add_argument("--force", type=float, default=10.0, help="finger force, N")
    ap.add_argument("--profile", default=None, metavar="OBJECT", help="cProfile the executes on OBJECT")
    ap.add_argument("--profile-hold", action="store_true", help="with --profile: the hold tests instead")
    ap.add_argument("--breakdown", action="store_true", help="where an execute's CPU time goes (means), per object")
    ap.add_argument("--batched", action="store_true",
                    help="hold_many throughput (ms per grasp) on 1 and 2 threads, --grasps grasps a batch")
    ap.add_argument("--set", "--option", dest="set", action="append", default=[], metavar="OPTION=VALUE",
                    help="a backend option (YAML value), e.g. --set multiccd=false")
    args = ap.parse_args(argv)
    import yaml

    options = {k: yaml.safe_load(v) for k, v in (o.split("=", 1) for o in args.set)}
    hand = get_hand("barrett")
    forces = np.full(3, args.force)
    if args.profile:
        profile(build_object(OBJECTS[args.profile], hand), args.grasps, args.repeat, forces, args.profile_hold)
        return 0
    if args.batched:
        print("| object | grasps | held | hold() ms/grasp | hold_many 1 thread ms/grasp: best | median "
              "| 2 threads: best | median | verdicts as hold() (1 / 2 threads) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in args.objects.split(","):
            r = batched(build_object(OBJECTS[name], hand), args.grasps, args.hold_repeat, forces, options)
            print(f"| {name} | {r['grasps']} | {r['held']} | {r['hold_ms']:.2f} | {r['best_1']:.2f} | {r['median_1']:.2f} "
                  f"| {r['best_2']:.2f} | {r['median_2']:.2f} | {r['agree_1']}/{r['grasps']} / {r['agree_2']}/{r['grasps']} |",
                  flush=True)
        return 0
    if args.breakdown:
        print("| object | execute (cpu ms) | link_distances | queries | set_hand | contacts | quality "
              "| core close loop | close + contacts (= execute - quality) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in args.objects.split(","):
            b = breakdown(build_object(OBJECTS[name], hand), args.grasps, args.repeat, forces)
            print(f"| {name} | {b['execute']:.3f} | {b['link_distances']:.3f} | {b['queries']:.1f} | {b['set_hand']:.3f} "
                  f"| {b['contacts']:.3f} | {b['quality']:.3f} | {b['core close loop']:.3f} "
                  f"| {b['execute'] - b['quality']:.3f} |", flush=True)
        return 0
    print("| object | grasps | execute ms: median | p90 | cpu median | close + contacts cpu median "
          "| close iterations | hold ms: median | p90 | cpu median | force closure | held |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.objects.split(","):
        r = bench(build_object(OBJECTS[name], hand), args.grasps, args.repeat, args.hold_repeat, forces, options)
        print(f"| {name} | {r['grasps']} | {r['execute_ms']:.3f} | {r['execute_p90_ms']:.3f} | {r['execute_cpu_ms']:.3f} "
              f"| {r['close_contacts_cpu_ms']:.3f} | {r['iterations']:.0f} | {r['hold_ms']:.2f} | {r['hold_p90_ms']:.2f} | {r['hold_cpu_ms']:.2f} "
              f"| {r['force_closure']}/{r['grasps']} | {r['held']}/{r['grasps']} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
