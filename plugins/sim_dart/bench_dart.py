"""Benchmark of the DART backend: one grasp execution (kinematic close + contacts) and one
hold test (HoldConfig defaults) on a box, a cylinder and pybullet_data's mug (CoACD pieces).

    python plugins/sim_dart/bench_dart.py [--repeats 30] [--option key=value ...]

Prints, per object, the medians (and p90) of the execution and the hold test, the close's
iterations, the contacts and the hold verdict. ``execute`` is ``sim.execute`` as the planner
calls it, i.e. including the core's quality metrics (Ferrari-Canny, GWS volume) on the
contacts; ``close+contacts`` is the same call with those metrics switched off, which is
what the backend costs. One thread, one process.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import yaml

from gkb.catalog import ObjectSpec, build_object
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import create_simulator
from gkb.transforms import make_pose


def side(face_x: float, clearance: float, z: float = 0.0) -> np.ndarray:
    """Palm facing -x of W, ``clearance`` from the face at x = face_x; fingers close along y."""
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    return make_pose(R, (face_x + clearance, 0.0, z))


def from_minus_y(face_y: float, clearance: float, z: float) -> np.ndarray:
    """Palm facing +y of W (the mug's handle is at +y), fingers closing along x."""
    R = np.column_stack([(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)])
    return make_pose(R, (0.0, face_y - clearance, z))


CASES = [
    ("box 0.06x0.06x0.15", ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15]), side(0.03, 0.02)),
    ("cylinder r0.03 h0.15", ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.15), side(0.03, 0.02)),
    ("mug (CoACD)", ObjectSpec(name="mug", shape="mug"), from_minus_y(-0.041, 0.02, 0.05)),
]


def close_and_contacts_ms(sim, X_WH, forces, repeats: int) -> float:
    """Median of ``sim.execute`` with the core's quality metrics switched off (ms): the
    kinematic close and the contacts, i.e. what the backend costs."""
    import gkb.quality as quality

    saved = quality.ferrari_canny
    quality.ferrari_canny = lambda *a, **k: 0.0  # epsilon 0: the GWS volume is skipped too
    try:
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            sim.execute(X_WH, 0.0, forces)
            ts.append(time.perf_counter() - t0)
    finally:
        quality.ferrari_canny = saved
    return float(np.median(ts) * 1e3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", "--repeat", dest="repeats", type=int, default=30)
    ap.add_argument("--force", type=float, default=15.0, help="finger force (N)")
    ap.add_argument("--option", action="append", default=[], help="a backend option key=value (YAML value)")
    args = ap.parse_args()
    options = {}
    for kv in args.option:
        k, v = kv.split("=", 1)
        options[k] = yaml.safe_load(v)
    hand = get_hand("barrett")
    forces = np.full(len(hand.fingers), args.force)
    print(f"DART backend, options {options or 'defaults'}, {args.repeats} repeats, medians (p90)")
    print(f"{'object':22s} {'pieces':>6s} {'execute ms':>16s} {'close+contacts':>14s} {'iters':>5s} {'contacts':>8s} "
          f"{'epsilon':>8s} {'hold ms':>16s} {'verdict':>8s} {'disp mm':>7s}")
    for label, spec, X_WH in CASES:
        obj = build_object(spec, hand)
        with create_simulator("dart", hand, options) as sim:
            sim.load_object(obj)
            out = sim.execute(X_WH, 0.0, forces)  # warm up (numba's cache, DART's first step)
            sim.hold(out, forces)
            t_exec, t_hold = [], []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                out = sim.execute(X_WH, 0.0, forces)
                t_exec.append(time.perf_counter() - t0)
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                res = sim.hold(out, forces, HoldConfig())
                t_hold.append(time.perf_counter() - t0)
            cc_ms = close_and_contacts_ms(sim, X_WH, forces, args.repeats)
        e = np.asarray(t_exec) * 1e3
        h = np.asarray(t_hold) * 1e3
        verdict = "held" if res.held else f"dropped ({res.failed_phase})"
        print(f"{label:22s} {len(obj.pieces):6d} {np.median(e):7.2f} ({np.percentile(e, 90):6.2f}) "
              f"{cc_ms:14.2f} {out.iterations:5d} "
              f"{len(out.contacts):8d} {out.epsilon:8.4f} {np.median(h):7.2f} ({np.percentile(h, 90):6.2f}) "
              f"{verdict:>8s} {res.displacement * 1e3:7.2f}")


if __name__ == "__main__":
    main()
