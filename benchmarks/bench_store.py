"""Cost of the grasp store and of condensing grasps.

Measures, on synthetic data: one ``add_type`` (a type with a 12-grasp pregrasp set), loading
every type, export and import of the whole store, several processes writing one store at
once (checking that none of their types is lost), and the condensing pipeline on a few
hundred grasps. Prints a markdown table; ``--json`` writes the raw figures.

    python benchmarks/bench_store.py --types 200 --procs 8 --per-proc 25
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

from gkb.cluster import condense_grasps
from gkb.gkbtypes import ObjectType
from gkb.grasp import Grasp
from gkb.store import GraspStore


def _grasps(n: int, seed: int) -> list[Grasp]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        X = np.eye(4)
        X[:3, :3], _ = np.linalg.qr(rng.normal(size=(3, 3)))
        X[:3, 3] = rng.normal(scale=0.1, size=3)
        out.append(Grasp(X, float(rng.uniform(0, 3)), rng.uniform(1, 10, 3), rng.uniform(0, 2, 8), 0.1, 0.01))
    return out


def _type(i: int) -> ObjectType:
    feats = {"length": 0.1 + 0.001 * i, "width": 0.06, "height": 0.04, "size": 0.22, "weight": 0.3}
    return ObjectType.from_training_object(feats, "wood", _grasps(12, i), rng=i, name=f"t{i}")


def _writer(path: str, worker: int, n: int, barrier) -> None:
    barrier.wait(120)
    with GraspStore(path) as store:
        for i in range(n):
            store.add_type(_type(worker * 10_000 + i))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--types", type=int, default=200)
    ap.add_argument("--procs", type=int, default=8)
    ap.add_argument("--per-proc", type=int, default=25)
    ap.add_argument("--grasps", type=int, default=500, help="grasps to condense")
    ap.add_argument("--json", help="write the raw figures here")
    args = ap.parse_args(argv)
    figures: dict = {"python": sys.version.split()[0], "machine": platform.machine(), "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.db")
        types = [_type(i) for i in range(args.types)]
        with GraspStore(path) as store:
            lat = []
            for t in types:
                t0 = time.perf_counter()
                store.add_type(t)
                lat.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            loaded = store.types()
            figures["load_all_s"] = time.perf_counter() - t0
            assert len(loaded) == args.types
            t0 = time.perf_counter()
            store.export_json(os.path.join(tmp, "bench.json"))
            figures["export_s"] = time.perf_counter() - t0
        figures["add_type_median_ms"] = 1e3 * statistics.median(lat)
        figures["store_bytes"] = os.path.getsize(path)
        figures["export_bytes"] = os.path.getsize(os.path.join(tmp, "bench.json"))
        t0 = time.perf_counter()
        with GraspStore(os.path.join(tmp, "copy.db")) as copy:
            copy.import_json(os.path.join(tmp, "bench.json"), replace=True)
        figures["import_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        GraspStore(path).close()
        figures["open_check_ms"] = 1e3 * (time.perf_counter() - t0)

        sweep = os.path.join(tmp, "sweep.db")
        ctx = mp.get_context("spawn")
        barrier = ctx.Barrier(args.procs + 1)
        procs = [ctx.Process(target=_writer, args=(sweep, w, args.per_proc, barrier)) for w in range(args.procs)]
        for p in procs:
            p.start()
        barrier.wait(120)
        t0 = time.perf_counter()
        for p in procs:
            p.join()
        wall = time.perf_counter() - t0
        with GraspStore(sweep) as store:
            n = store.count_types()
        expected = args.procs * args.per_proc
        figures["concurrent"] = {
            "procs": args.procs,
            "types": expected,
            "stored": n,
            "exit_codes": [p.exitcode for p in procs],
            "wall_s": wall,
            "types_per_s": expected / wall,
        }

    grasps = _grasps(args.grasps, 1)
    t0 = time.perf_counter()
    _, report = condense_grasps(grasps, 0.2)
    figures["condense"] = {"grasps": args.grasps, "seconds": time.perf_counter() - t0, "k": report["k"], "kept": len(report["indices"])}

    c = figures["concurrent"]
    rows = [
        ("add_type (12 grasps), median", f"{figures['add_type_median_ms']:.2f} ms"),
        (f"load {args.types} types", f"{figures['load_all_s'] * 1e3:.0f} ms"),
        (f"export {args.types} types", f"{figures['export_s'] * 1e3:.0f} ms ({figures['export_bytes'] / 1e6:.1f} MB)"),
        (f"import {args.types} types", f"{figures['import_s'] * 1e3:.0f} ms"),
        ("open + check a store", f"{figures['open_check_ms']:.1f} ms ({figures['store_bytes'] / 1e6:.1f} MB)"),
        (f"{c['procs']} processes x {args.per_proc} add_type", f"{c['wall_s']:.2f} s, {c['types_per_s']:.0f} types/s, {c['stored']}/{c['types']} stored"),
        (f"condense {args.grasps} grasps", f"{figures['condense']['seconds'] * 1e3:.0f} ms (K={report['k']}, kept {len(report['indices'])})"),
    ]
    sys.stdout.write("| what | cost |\n|---|---|\n")
    for what, cost in rows:
        sys.stdout.write(f"| {what} | {cost} |\n")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)
    return 0 if c["stored"] == c["types"] and all(e == 0 for e in c["exit_codes"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
