"""Benchmark of gkb's CoACD decomposition on pybullet_data's meshes.

For each mesh: seconds to decompose with the cache off, the number of pieces, the excess
volume (sum of piece volumes / mesh volume - 1), the mesh volume no piece covers and the
pieces' volume outside the mesh (Monte Carlo), whether a second run gives the same pieces,
the time to load the pieces from the cache, and what ``simplify_hull(piece, 16)`` keeps.

    PYTHONPATH=. python benchmarks/bench_coacd.py [--alternatives] [--samples N]

``--alternatives`` also runs the mug with CoACD's default settings and with the settings
gkb rejected (about 80 s more). Prints Markdown tables and the machine they ran on.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import os
import platform
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from gkb.decompose import CoacdParams, coverage, decompose, repair_mesh, simplify_hull, surface_error
from gkb.objects import load_mesh, mug_mesh_path



def _cpu() -> float:
    """CPU seconds of this process and its finished children (CoACD runs in a child)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system

def _meshes():
    import pybullet_data

    data = Path(pybullet_data.getDataPath())
    # the scales are those of the meshes' URDFs in pybullet_data, which put them in metres
    return [
        ("objects/mug.obj", Path(mug_mesh_path()), 1.0),
        ("duck.obj", data / "duck.obj", 0.05),
        ("random_urdfs/000", data / "random_urdfs/000/000.obj", 0.015),
        ("random_urdfs/010", data / "random_urdfs/010/010.obj", 0.015),
        ("random_urdfs/022", data / "random_urdfs/022/022.obj", 0.015),
        ("objects/mug_col.obj (non-manifold)", data / "objects/mug_col.obj", 1.0),
    ]


def _machine() -> str:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores; "
        f"Python {platform.python_version()}, coacd {version('coacd')}, "
        f"trimesh {version('trimesh')}, numpy {version('numpy')}"
    )


def _same(a, b) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(p.vertices, q.vertices) and np.array_equal(p.faces, q.faces)
        for p, q in zip(a, b)
    )


def bench(samples: int) -> list[str]:
    rows = [
        "| mesh | faces | closed as loaded | s (cache off) | CPU s | pieces | excess vol | missed | "
        "outside | same twice | cached load ms | simplify16: vol kept | max surface err mm |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    print("\n".join(rows), flush=True)
    with tempfile.TemporaryDirectory() as cache:
        for label, path, scale in _meshes():
            mesh = load_mesh(path, scale=scale)
            t0, c0 = time.perf_counter(), _cpu()
            pieces = decompose(mesh, use_cache=False, name=label)
            seconds, cpu = time.perf_counter() - t0, _cpu() - c0
            again = decompose(mesh, cache_dir=cache, name=label)  # computes and writes
            t0 = time.perf_counter()
            cached = decompose(mesh, cache_dir=cache, name=label)
            load_ms = 1000 * (time.perf_counter() - t0)
            assert _same(again, cached)
            stats = coverage(mesh, pieces, samples=samples)
            simple = [simplify_hull(p, 16) for p in pieces]
            kept = sum(s.volume for s in simple) / sum(p.volume for p in pieces)
            err = max(surface_error(p, s) for p, s in zip(pieces, simple))
            rows.append(
                f"| {label} | {len(mesh.faces)} | {'yes' if mesh.is_watertight else 'no'} | "
                f"{seconds:.2f} | {cpu:.2f} | {len(pieces)} | {100 * stats['excess']:.1f} % | "
                f"{100 * stats['missed']:.1f} % | {100 * stats['spill']:.1f} % | "
                f"{'yes' if _same(pieces, again) else 'no'} | {load_ms:.1f} | "
                f"{100 * kept:.1f} % | {1000 * err:.1f} |"
            )
            print(rows[-1], flush=True)
    return rows


def alternatives(samples: int) -> list[str]:
    """The mug with CoACD's defaults and with the settings gkb rejected."""
    import coacd
    import trimesh

    mug = load_mesh(mug_mesh_path())
    solid = repair_mesh(mug)
    rows = [
        "| mug with | s | CPU s | pieces | excess vol | missed | outside |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    print("\n".join(rows), flush=True)
    coacd.set_log_level("error")
    t0, c0 = time.perf_counter(), _cpu()
    parts = coacd.run_coacd(coacd.Mesh(mug.vertices, mug.faces))  # CoACD's own defaults
    seconds, cpu = time.perf_counter() - t0, _cpu() - c0
    pieces = [trimesh.convex.convex_hull(v) for v, _ in parts]
    cases = [("CoACD defaults, unrepaired mesh (preprocess auto)", seconds, cpu, pieces)]
    for label, params in [
        ("gkb's CoacdParams()", CoacdParams()),
        ("preprocess_mode='on'", CoacdParams(preprocess_mode="on")),
        ("max_convex_hull=8", CoacdParams(max_convex_hull=8)),
        ("threshold=0.2", CoacdParams(threshold=0.2)),
        ("decimate=True, max_ch_vertex=16", CoacdParams(decimate=True, max_ch_vertex=16)),
    ]:
        t0, c0 = time.perf_counter(), _cpu()
        pieces = decompose(mug, params, use_cache=False)
        cases.append((label, time.perf_counter() - t0, time.process_time() - c0, pieces))
    for label, seconds, cpu, pieces in cases:
        stats = coverage(solid, pieces, samples=samples)
        rows.append(
            f"| {label} | {seconds:.1f} | {cpu:.1f} | {len(pieces)} | {100 * stats['excess']:.1f} % | "
            f"{100 * stats['missed']:.1f} % | {100 * stats['spill']:.1f} % |"
        )
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alternatives", action="store_true", help="also try other settings on the mug")
    parser.add_argument("--samples", type=int, default=20000, help="Monte-Carlo points per mesh")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    print(f"date: {datetime.date.today().isoformat()}")
    print(f"machine: {_machine()}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print()
    bench(args.samples)
    if args.alternatives:
        print()
        alternatives(args.samples)


if __name__ == "__main__":
    main()
