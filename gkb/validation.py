"""Cross-simulator validation: the same grasps in every backend, compared pair by pair.

A grasp set is a fixed, seeded list of grasps (object, hand pose ``X_OH``, spread, force).
:func:`run_grasp_set` executes and hold-tests each one on a backend and returns plain
records; :func:`compare` takes the records of several backends and reports, per grasp and
per pair of backends, whether the hold verdicts agree, the final joint angle difference,
the object displacement difference, the contact-centroid distance per link and the epsilon
of each; :func:`write_report` writes ``crossval.json`` and ``crossval.md``.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gkb.approach import back_off, standoff_pose
from gkb.catalog import ObjectSpec, build_object
from gkb.errors import BackendError, ConfigError
from gkb.hand import HandModel
from gkb.hold import HoldConfig

log = logging.getLogger(__name__)

DEFAULT_OBJECTS = [
    ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], material="wood", weight=0.3),
    ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.15, material="metal", weight=0.15),
    ObjectSpec(name="mug", shape="mug", material="glass", weight=0.25),
]


@dataclass
class GraspCase:
    id: str
    object: str
    X_OH: np.ndarray
    spread: float
    force: float


def default_grasp_set(objects, per_object: int = 8, seed: int = 0, clearance: float = 0.01) -> list[GraspCase]:
    """A seeded set of grasps: approaches along the four OBB axes across the object's length,
    tilted by up to 10 deg, the fingers closing across the shorter of the other two axes
    (turned by up to 10 deg), spread 0 or 30 deg plus up to 10, force in [1, 12] N: weak
    forces and tilts make some grasps fail, so the set tests agreement on both verdicts."""
    rng = np.random.default_rng(seed)
    cases = []
    for obj in objects:
        axes = obj.obb.X_OB[:3, :3]
        # approach across the object's length (along its width or height axis): the fingers
        # then wrap its cross-section, as most of the search's good grasps do
        for k in range(per_object):
            i = 1 + k % 2
            a = -axes[:, i] * (1 if (k // 2) % 2 == 0 else -1)
            tilt = rng.normal(size=3)
            tilt -= tilt @ a * a
            a = a + np.tan(np.deg2rad(rng.uniform(0, 10))) * tilt / max(np.linalg.norm(tilt), 1e-12)
            a /= np.linalg.norm(a)
            # roll: the fingers close across the shorter of the other two OBB axes, so the
            # hand's x axis lies along the longer one
            j_long = min(j for j in range(3) if j != i)  # OBB axes are sorted longest first
            other = axes[:, j_long]
            X0 = standoff_pose(obj.mesh.vertices, a, clearance, 0.0, through_O=obj.obb.center)
            x0 = X0[:3, 0]
            roll = float(np.arctan2(np.dot(np.cross(x0, other), a), np.dot(x0, other)))
            roll += np.deg2rad(rng.uniform(-10, 10))
            X_OH = standoff_pose(obj.mesh.vertices, a, clearance, roll, through_O=obj.obb.center)
            spread = np.deg2rad(float(rng.choice([0.0, 30.0])) + rng.uniform(0, 10))
            cases.append(GraspCase(f"{obj.name}-{k}", obj.name, X_OH, float(spread), float(rng.uniform(1, 12))))
    return cases


def _centroids(contacts) -> dict[str, list[float]]:
    by: dict[str, list] = {}
    for c in contacts:
        by.setdefault(c.link, []).append(c.point)
    return {l: np.mean(p, axis=0).tolist() for l, p in by.items()}


def run_grasp_set(sim_name: str, hand: HandModel, objects, cases: list[GraspCase], hold: HoldConfig,
                  options=None) -> dict:
    """Execute and hold-test every case on ``sim_name``. An unavailable backend gives a
    record saying so (with the reason) instead of raising."""
    from gkb.plugins import create_simulator

    try:
        sim = create_simulator(sim_name, hand, options)
    except BackendError as exc:
        return {"sim": sim_name, "available": False, "reason": str(exc), "grasps": []}
    records = []
    t0 = time.perf_counter()
    by_name = {o.name: o for o in objects}
    def failed(c, reason, phase):
        return {"id": c.id, "object": c.object, "failed": True, "reason": reason, "start": None, "held": False,
                "joints": None, "epsilon": 0.0, "displacement": None, "rotation": None, "failed_phase": phase,
                "centroids": {}}

    with sim:
        for name in dict.fromkeys(c.object for c in cases):
            group = [c for c in cases if c.object == name]
            try:
                sim.load_object(by_name[name])
            except Exception as exc:  # an object the engine cannot load fails its grasps, not the sweep
                log.warning("%s cannot load %s: %s", sim_name, name, exc)
                records += [failed(c, f"cannot load the object: {exc}", "load") for c in group]
                continue
            for c in group:
                forces = np.full(len(hand.fingers), c.force)
                try:  # the nearest start on a 5 mm grid where the open hand touches nothing
                    X_WH = back_off(sim, sim.X_WO @ c.X_OH, c.spread, step=0.005)
                except ConfigError as exc:
                    records.append(failed(c, str(exc), "start"))
                    continue
                try:
                    out = sim.execute(X_WH, c.spread, forces)
                    res = sim.hold(out, forces, hold)
                except Exception as exc:  # an engine error is this grasp's failure, never held
                    log.warning("%s failed on grasp %s: %s", sim_name, c.id, exc)
                    records.append(failed(c, f"{type(exc).__name__}: {exc}", "simulate"))
                    sim.reset()
                    continue
                records.append({
                    "id": c.id, "object": c.object, "start": (np.linalg.inv(sim.X_WO) @ X_WH).tolist(),
                    "failed": out.failed, "reason": out.reason or res.reason,
                    "joints": out.joints.tolist(), "epsilon": out.epsilon, "held": res.held,
                    "displacement": None if not np.isfinite(res.displacement) else res.displacement,
                    "rotation": None if not np.isfinite(res.rotation) else res.rotation,
                    "failed_phase": res.failed_phase, "centroids": _centroids(out.contacts),
                })
                sim.reset()
    return {"sim": sim_name, "available": True, "reason": "", "grasps": records,
            "time_s": time.perf_counter() - t0}


def compare(runs: list[dict], hand: HandModel) -> dict:
    """Pairwise comparison of the runs of several backends on the same grasp set."""
    finger_idx = [i for i, n in enumerate(hand.joint_names) if n not in hand.spread_joints]
    ok = [r for r in runs if r["available"]]
    report = {
        "backends": [r["sim"] for r in ok],
        "unavailable": {r["sim"]: r["reason"] for r in runs if not r["available"]},
        "pairs": {},
        "grasps": {},
    }
    for r in ok:
        for g in r["grasps"]:
            report["grasps"].setdefault(g["id"], {})[r["sim"]] = {
                "held": g["held"], "epsilon": g["epsilon"], "displacement": g["displacement"]}
    for a, b in itertools.combinations(sorted(ok, key=lambda r: r["sim"]), 2):
        ga = {g["id"]: g for g in a["grasps"]}
        gb = {g["id"]: g for g in b["grasps"]}
        both = [i for i in ga if i in gb and ga[i]["start"] is not None and gb[i]["start"] is not None]
        # engines measure distances slightly differently: a grasp whose free start differs
        # between the two is not the same grasp, and is counted apart
        ids = [i for i in both if np.allclose(ga[i]["start"], gb[i]["start"], atol=1e-9)]
        rows = []
        for i in ids:
            x, y = ga[i], gb[i]
            dq = np.rad2deg(np.abs(np.subtract(x["joints"], y["joints"])[finger_idx]))
            links = sorted(set(x["centroids"]) & set(y["centroids"]))
            dc = {l: float(np.linalg.norm(np.subtract(x["centroids"][l], y["centroids"][l]))) for l in links}
            dd = (abs(x["displacement"] - y["displacement"])
                  if x["displacement"] is not None and y["displacement"] is not None else None)
            rows.append({"id": i, "agree": x["held"] == y["held"], "held": [x["held"], y["held"]],
                         "joint_diff_deg": float(dq.max()), "joint_diff_median_deg": float(np.median(dq)),
                         "displacement_diff": dd, "centroid_distance": dc,
                         "epsilon": [x["epsilon"], y["epsilon"]]})
        key = f"{a['sim']}-{b['sim']}"
        report["pairs"][key] = {
            "agreement": float(np.mean([r["agree"] for r in rows])) if rows else None,
            "grasps": len(rows),
            "different_start": len(both) - len(ids),
            "joint_diff_median_deg": float(np.median([r["joint_diff_median_deg"] for r in rows])) if rows else None,
            "joint_diff_max_deg": float(np.max([r["joint_diff_deg"] for r in rows])) if rows else None,
            "displacement_diff_median": _median([r["displacement_diff"] for r in rows]),
            "centroid_distance_median": _median([d for r in rows for d in r["centroid_distance"].values()]),
            "rows": rows,
        }
    return report


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def format_table(report: dict) -> str:
    lines = ["| backends | grasps | hold verdicts agree | joint diff median (deg) | joint diff max (deg) "
             "| displacement diff median (mm) | contact centroid distance median (mm) |",
             "|---|---|---|---|---|---|---|"]
    for key, p in report["pairs"].items():
        def f(x, scale=1.0, fmt="{:.1f}"):
            return "n/a" if x is None else fmt.format(x * scale)
        lines.append(f"| {key} | {p['grasps']} | {f(p['agreement'], 100, '{:.0f} %')} | {f(p['joint_diff_median_deg'])} "
                     f"| {f(p['joint_diff_max_deg'])} | {f(p['displacement_diff_median'], 1e3)} "
                     f"| {f(p['centroid_distance_median'], 1e3)} |")
    if not report["pairs"]:
        lines.append("| (fewer than two backends ran) | | | | | | |")
    for name, why in report["unavailable"].items():
        lines.append(f"\nnot run: {name}: {why}")
    return "\n".join(lines)


def write_report(report: dict, out_dir: Path) -> tuple[Path, Path]:
    from gkb.tasks.common import write_json

    out_dir = Path(out_dir)
    js = write_json(out_dir / "crossval.json", report)
    md = out_dir / "crossval.md"
    per_grasp = ["", "| grasp | " + " | ".join(report["backends"]) + " |", "|---|" + "---|" * len(report["backends"])]
    for gid, by in report["grasps"].items():
        cells = []
        for s in report["backends"]:
            v = by.get(s)
            cells.append("-" if v is None else f"{'held' if v['held'] else 'dropped'} (eps {v['epsilon']:.3f})")
        per_grasp.append(f"| {gid} | " + " | ".join(cells) + " |")
    md.write_text("# Cross-simulator validation\n\n" + format_table(report) + "\n\n## Per grasp\n" + "\n".join(per_grasp) + "\n")
    return js, md


def build_objects(specs, hand, cache_dir=None):
    return [build_object(s, hand, cache_dir=cache_dir) for s in specs]
