"""Benchmark of the Ferrari-Canny epsilon (gkb.quality) against a full Qhull hull.

For 4, 6, 10, 20 and 30 contacts (8 friction-cone edges each) it draws seeded random
grasps, half with contacts on a sphere and half on a box, and measures the median time of
one ``ferrari_canny`` call (inputs checked, wrenches built, epsilon found) with the numba
search and with the pure-numpy one, and of the same computation by
``scipy.spatial.ConvexHull`` (wrenches built, full hull, smallest facet offset).  It prints
a markdown table with the largest relative difference from Qhull over the grasps and
the number of grasps on which the two searches return the very same float.

    /work/venv/bin/python benchmarks/bench_quality.py [--repeat 200] [--grasps 20]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np
from scipy.spatial import ConvexHull, QhullError

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from gkb import quality  # noqa: E402
from gkb.quality import contact_wrenches, ferrari_canny  # noqa: E402

BOX = np.array([1.0, 0.6, 0.4])  # half extents


def sphere_grasp(rng, n):
    """Contacts uniform on the unit sphere; the normals (inward) pass through the centre."""
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    return p, -p, 1.0


def box_grasp(rng, n):
    """Contacts uniform on the faces of a 2 x 1.2 x 0.8 box, inward face normals."""
    axis = rng.integers(0, 3, size=n)
    sign = rng.choice([-1.0, 1.0], size=n)
    p = rng.uniform(-1.0, 1.0, size=(n, 3)) * BOX
    p[np.arange(n), axis] = sign * BOX[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = -sign
    return p, normals, float(np.linalg.norm(BOX))


def grasps(seed, n, count):
    rng = np.random.default_rng([seed, n])
    out = []
    for k in range(count):
        p, normals, radius = (sphere_grasp if k % 2 == 0 else box_grasp)(rng, n)
        mu = rng.uniform(0.2, 1.0, size=n)
        out.append((p, normals, mu, np.zeros(3), radius))
    return out


def qhull_epsilon(p, normals, mu, center, radius, edges):
    W = contact_wrenches(p, normals, mu, center, radius, edges)
    try:
        eps = float(np.min(-ConvexHull(W).equations[:, -1]))
    except QhullError:
        return 0.0
    return eps if eps > 1e-12 * np.sqrt((W**2).sum(axis=1).max()) else 0.0


def median_ms(func, cases, repeat):
    times = []
    for case in cases:
        for _ in range(repeat):
            t0 = time.perf_counter()
            func(*case)
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def use(path):
    """Select the numba search (path='numba') or the pure-numpy one."""
    if path == "numpy":
        quality._ACCEL.update(tried=True, expand=None)
    else:
        quality._ACCEL.update(tried=False, expand=None)
        if quality._numba_expand() is None:
            return False
    return True


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=200, help="timed calls per grasp (default 200)")
    ap.add_argument("--hull-repeat", type=int, default=3,
                    help="timed Qhull calls per grasp (default 3)")
    ap.add_argument("--grasps", type=int, default=20, help="random grasps per size (default 20)")
    ap.add_argument("--contacts", type=int, nargs="+", default=[4, 6, 10, 20, 30])
    ap.add_argument("--edges", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    have_numba = use("numba")  # imports numba, compiles the search or loads it from the cache
    first_call = time.perf_counter() - t0

    rows = []
    for n in args.contacts:
        cases = [case + (args.edges,) for case in grasps(args.seed, n, args.grasps)]
        reference = [qhull_epsilon(*case) for case in cases]
        timings, errors, values = {}, 0.0, {}
        for path in ("numba", "numpy"):
            if path == "numba" and not have_numba:
                continue
            use(path)
            values[path] = [ferrari_canny(*case) for case in cases]
            for got, want in zip(values[path], reference):
                if want > 0:
                    errors = max(errors, abs(got - want) / want)
                elif got != 0.0:
                    errors = float("inf")
            timings[path] = median_ms(ferrari_canny, cases, args.repeat)
        hull_ms = median_ms(qhull_epsilon, cases, args.hull_repeat)
        closure = sum(r > 0 for r in reference)
        same = (sum(a == b for a, b in zip(values["numba"], values["numpy"]))
                if have_numba else None)
        rows.append((n, n * args.edges, closure, len(cases), timings, hull_ms, errors, same))

    load = f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    versions = f"python {platform.python_version()}, numpy {np.__version__}"
    if have_numba:
        versions += f", numba {__import__('numba').__version__}"
    print(f"machine: {os.cpu_count()} cores, {cpu_model()}{load}; {versions}")
    print(f"first call (numba import + compile or cache load): {first_call:.2f} s" if have_numba
          else "numba not installed or disabled: numpy search only")
    print(f"median of {args.repeat} calls x {args.grasps} grasps; Qhull {args.hull_repeat} calls "
          "x grasps; max rel. diff. from Qhull over both paths\n")
    print("| contacts | wrenches | force closure | numba ms | numpy ms | Qhull ms | Qhull / numba "
          "| Qhull / numpy | max rel. diff. | numba == numpy |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, m, closure, count, timings, hull_ms, errors, same in rows:
        npy = timings["numpy"]
        if "numba" in timings:
            nb, nb_ratio = f"{timings['numba']:.3f}", f"{hull_ms / timings['numba']:.0f}x"
        else:
            nb = nb_ratio = "-"
        same = "-" if same is None else f"{same}/{count}"
        print(f"| {n} | {m} | {closure}/{count} | {nb} | {npy:.3f} | {hull_ms:.2f} | "
              f"{nb_ratio} | {hull_ms / npy:.0f}x | {errors:.1e} | {same} |")


if __name__ == "__main__":
    main()
