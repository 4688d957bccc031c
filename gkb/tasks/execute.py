"""``gkb task=execute``: execute one grasp on an object and judge whether it holds.

The object is ``object``: a group (``object=box``, ``object=mug``, ...) or a mesh file
(``object.mesh=PATH``, with or without ``object=mesh``: a spec with a mesh is a mesh object,
:func:`gkb.tasks.common.object_spec`)."""

from __future__ import annotations

import logging
import time

import numpy as np
from omegaconf import DictConfig, OmegaConf

from gkb.approach import back_off, standoff_pose
from gkb.catalog import build_object
from gkb.closing import grasp_volume
from gkb.hands import get_hand
from gkb.hold import HoldConfig
from gkb.plugins import create_simulator
from gkb.quality import warm_up
from gkb.tasks.common import object_spec, output_dir, sim_choice, write_json

log = logging.getLogger(__name__)


def run(cfg: DictConfig) -> dict:
    task = cfg.task
    hand = get_hand(cfg.hand.name)
    name, options = sim_choice(cfg)
    spec = object_spec(cfg)  # object.mesh=PATH alone: the mesh, not the default box
    t0 = time.perf_counter()
    obj = build_object(spec, hand, cache_dir=cfg.cache_dir)
    t_decompose = time.perf_counter() - t0
    hold_cfg = HoldConfig(**OmegaConf.to_container(cfg.hold, resolve=True))
    forces = np.full(len(hand.fingers), float(task.force))
    X_OH = standoff_pose(obj.mesh.vertices, list(task.approach), float(task.clearance), float(task.roll))
    warm_up()  # load the compiled quality code before timing
    with create_simulator(name, hand, options) as sim:
        sim.load_object(obj)
        t1 = time.perf_counter()
        X_WH = back_off(sim, sim.X_WO @ X_OH, float(task.spread), step=0.002)
        X_OH = np.linalg.inv(sim.X_WO) @ X_WH
        outcome = sim.execute(X_WH, float(task.spread), forces)
        t_exec = time.perf_counter() - t1
        outcome.volume = grasp_volume(sim, outcome)
        hold = None
        if task.hold:
            t2 = time.perf_counter()
            hold = sim.hold(outcome, forces, hold_cfg)
            t_hold = time.perf_counter() - t2
    from gkb.novel import graspable_problem

    problem = graspable_problem(obj, hand, float(cfg.grasp.min_length))  # a demonstration: noted, not refused
    result = {
        "task": "execute",
        "note": None if problem is None else problem[1],
        "sim": name,
        "hand": hand.name,
        "object": {
            "name": obj.name, "source": obj.source, "weight": obj.weight, "material": obj.material.name,
            "obb_extents": obj.obb.extents, "size": obj.size, "pieces": len(obj.pieces),
        },
        "grasp": {"X_OH": X_OH, "spread": float(task.spread), "forces": forces, "joints": outcome.joints},
        "failed": outcome.failed,
        "reason": outcome.reason,
        "contacts": [c.to_dict() for c in outcome.contacts],
        "epsilon": outcome.epsilon,
        "volume": outcome.volume,
        "held": None if hold is None else hold.held,
        "hold": None if hold is None else hold.to_dict(),
        "time_s": {"decompose": t_decompose, "execute": t_exec, "hold": t_hold if hold is not None else None},
    }
    path = write_json(output_dir() / "result.json", result)
    _summary(result, path)
    return result


def _summary(r: dict, path) -> None:
    lines = [f"gkb execute: {r['object']['name']} ({r['object']['material']}, {r['object']['weight']:.3f} kg, "
             f"size {r['object']['size']:.2f}) on {r['sim']}"]
    if r.get("note"):
        lines.append(f"  note: {r['note']}")
    if r["failed"]:
        lines.append(f"  grasp failed: {r['reason']}")
    else:
        links = sorted({c["link"] for c in r["contacts"]})
        lines.append(f"  contacts: {len(r['contacts'])} on {', '.join(links) or 'no link'}")
        lines.append(f"  epsilon: {r['epsilon']:.4f}" + ("  (force closure)" if r["epsilon"] > 0 else "  (no force closure)"))
    if r["hold"] is not None:
        h = r["hold"]
        verdict = "held" if h["held"] else f"not held ({h['failed_phase']}: {h['reason']})"
        settle = h.get("settle_displacement")
        lines.append(f"  hold test: {verdict}; worst displacement {1e3 * (h['displacement'] or 0):.1f} mm, "
                     f"rotation {np.rad2deg(h['rotation'] or 0):.1f} deg"
                     + (f" (after settling {1e3 * settle:.1f} mm from the executed pose)"
                        if settle is not None and np.isfinite(settle) else ""))
    t = r["time_s"]
    lines.append(f"  time: execute {1e3 * t['execute']:.2f} ms" + (f", hold {1e3 * t['hold']:.1f} ms" if t["hold"] else ""))
    lines.append(f"  result: {path}")
    print("\n".join(lines))
