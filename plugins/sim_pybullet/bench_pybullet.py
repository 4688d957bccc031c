"""Benchmark of the pybullet backend: medians per object of one grasp execution and one hold test.

    python plugins/sim_pybullet/bench_pybullet.py [--grasps N] [--repeats N] [--option KEY=VALUE ...]

For each object (the box 0.06 x 0.06 x 0.15 and the CoACD mug) it executes a fixed, seeded
set of grasps (see :func:`grasps`) and prints the medians over them: one execution (the
kinematic close and the contacts; and with the quality the core computes on them in
``execute``), the close's iterations, one hold test with the default HoldConfig (over
all grasps, and over those that held, which run every phase), and how many held.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np


def grasps(sim, obj, n: int, seed: int = 0):
    """``n`` hand poses and spreads around ``obj``: approach directions uniform on the sphere,
    a random roll about the approach, a spread in [0, pi/2], the palm facing the bounding
    box's centre from 22 mm outside it (the knuckles stand 20 mm proud of the palm), backed
    off in 4 mm steps until the open hand is clear. Seeded: the same poses on every run."""
    from gkb.transforms import look_at, make_pose

    rng = np.random.default_rng(seed)
    lo, hi = obj.mesh.bounds
    c, e = 0.5 * (lo + hi), 0.5 * (hi - lo)
    out = []
    while len(out) < n:
        z = rng.normal(size=3)
        z /= np.linalg.norm(z)
        R = look_at(z, up_hint=rng.normal(size=3))
        spread = float(rng.uniform(0.0, np.pi / 2))
        q = sim.hand.open_configuration(spread)
        for back in np.arange(0.022, 0.080, 0.004):  # back off until the open hand is clear
            X = make_pose(R, c - z * (float(np.abs(e) @ np.abs(z)) + back))
            if not sim.hand_in_collision(X, q):
                out.append((X, spread))
                break
    return out


def _contacts_only(sim, X_WH, spread, q, forces, settings, iterations=0, stopped=()):
    """Stands in for :func:`gkb.closing.finish_grasp` to time the close without the quality."""
    return sim.contacts(settings.contact_margin)


def bench(sim, obj, n: int, repeats: int, forces=(10.0, 10.0, 10.0)) -> dict:
    """Medians over ``n`` grasps of ``obj`` (each executed ``repeats`` times) and their hold tests."""
    import gkb.closing as closing
    from gkb.hold import HoldConfig

    sim.load_object(obj)
    forces = np.asarray(forces, float)
    t_exec, t_close, t_hold, t_held, iters, held, ok = [], [], [], [], [], 0, 0
    for X, spread in grasps(sim, obj, n):
        out = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = sim.execute(X, spread, forces)
            t_exec.append(time.perf_counter() - t0)
        finish, closing.finish_grasp = closing.finish_grasp, _contacts_only
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                closing.close_hand(sim, X, spread, forces)
                t_close.append(time.perf_counter() - t0)
        finally:
            closing.finish_grasp = finish
        iters.append(out.iterations)
        if out.failed:
            continue
        ok += 1
        t0 = time.perf_counter()
        res = sim.hold(out, forces, HoldConfig())
        t_hold.append(time.perf_counter() - t0)
        held += bool(res.held)
        if res.held:
            t_held.append(t_hold[-1])

    def med(v):
        return 1e3 * statistics.median(v) if v else float("nan")

    return {
        "close_contacts_ms": med(t_close),
        "execute_ms": med(t_exec),
        "iterations": statistics.median(iters),
        "hold_ms": med(t_hold),
        "held_ms": med(t_held),
        "held": f"{held}/{ok}",
    }


def _option(text: str):
    import yaml

    key, _, value = text.partition("=")
    return key, yaml.safe_load(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--repeats", "--repeat", dest="repeats", type=int, default=5)
    ap.add_argument("--option", action="append", type=_option, metavar="KEY=VALUE",
                    help="a backend option (sim.KEY), e.g. --option solver_iterations=50")
    args = ap.parse_args(argv)

    from gkb.catalog import ObjectSpec, build_object
    from gkb.hands import get_hand
    from gkb.plugins import create_simulator

    try:  # load the compiled quality code before timing (the core's, when it has it)
        from gkb.quality import warm_up

        warm_up()
    except ImportError:
        pass
    hand = get_hand("barrett")
    objects = [
        build_object(ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15]), hand),
        build_object(ObjectSpec(name="mug", shape="mug"), hand),
    ]
    with create_simulator("pybullet", hand, dict(args.option or [])) as sim:
        for obj in objects:
            r = bench(sim, obj, args.grasps, args.repeats)
            sys.stdout.write(
                f"{obj.name:4s} ({len(obj.pieces):2d} pieces): execute {r['close_contacts_ms']:.2f} ms "
                f"(close + contacts; {r['execute_ms']:.2f} ms with the core's quality), "
                f"iterations {r['iterations']:.0f}, hold {r['hold_ms']:.1f} ms "
                + (f"({r['held_ms']:.1f} ms for those that held, every phase run), " if not math.isnan(r["held_ms"]) else "(none held) ")
                + f"held {r['held']}\n"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
