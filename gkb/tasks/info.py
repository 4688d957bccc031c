"""``gkb task=info``: the installed backends (with availability), hands, materials, objects."""

from __future__ import annotations

from omegaconf import DictConfig

from gkb.hands import get_hand, hand_names
from gkb.materials import MATERIALS
from gkb.plugins import DISABLE_ENV, backends, broken_plugins, disabled_plugins
from gkb.resources import conf_dir
from gkb.tasks.common import output_dir, sim_choice, write_json


def run(cfg: DictConfig) -> dict:
    default, _ = sim_choice(cfg)
    rows = []
    for name, b in backends().items():
        ok = b.probe()
        rows.append({"name": name, "plugin": b.plugin, "available": ok, "reason": b.reason,
                     "install_hint": b.spec.install_hint, "description": b.spec.description,
                     "requires": list(b.spec.requires),
                     "twice": bool(b.also_by)})
    objects = sorted(p.stem for p in (conf_dir() / "object").glob("*.yaml"))
    decomposition = _decomposition(cfg)
    info = {
        "default_sim": default,
        "backends": rows,
        "broken_plugins": [{"name": p.name, "reason": p.reason} for p in broken_plugins()],
        "disabled_plugins": disabled_plugins(),
        "hands": {n: get_hand(n).description for n in hand_names()},
        "materials": {n: {"friction": m.friction, "density": m.density} for n, m in MATERIALS.items()},
        "objects": objects,
        "decomposition": decomposition,
    }
    selectable = _sim_configs()
    out = ["backends:"]
    for r in rows:
        mark = "available" if r["available"] else f"unavailable: {r['reason']}"
        r["sim_config"] = selectable is None or r["name"] in selectable
        if r["available"] and not r["sim_config"]:
            mark += f" (but its plugin has no config sim/{r['name']}.yaml: +sim={r['name']} cannot select it)"
        if not r["available"] and r["install_hint"] and r["install_hint"] not in mark and not r["twice"]:
            mark += f" (install: {r['install_hint']})"
        star = " (default)" if r["name"] == default else ""
        out.append(f"  {r['name']:<10} {mark}{star}")
    if not rows:
        out.append("  none installed: pip install ./plugins/sim_mujoco (or sim_pybullet, sim_dart)")
    for p in info["broken_plugins"]:
        out.append(f"  plugin '{p['name']}' is broken: {p['reason']}")
    if info["disabled_plugins"]:
        out.append(f"  disabled by {DISABLE_ENV}: {', '.join(info['disabled_plugins'])}")
    out.append("hands:")
    out += [f"  {n:<10} {d}" for n, d in info["hands"].items()]
    out.append("materials (friction against the finger pads, density kg/m^3):")
    out += [f"  {n:<10} mu {m['friction']:.2f}  {m['density']:.0f}" for n, m in info["materials"].items()]
    out.append("objects: " + ", ".join(objects) + "   (object=mesh object.mesh=PATH for any mesh)")
    d = decomposition
    limits = d.get("error") or f"at most {d['memory_gib']:.3g} GiB and {d['timeout_s']:.0f} s a mesh"
    out.append(f"decomposition: CoACD {d['coacd']}, cache {d['cache_dir']}, {limits}")
    print("\n".join(out))
    write_json(output_dir() / "info.json", info)
    return info


def _sim_configs() -> set[str] | None:
    """The names ``+sim=NAME`` can take (the sim configs on Hydra's search path); None
    outside a Hydra run."""
    try:
        from hydra.core.global_hydra import GlobalHydra

        return set(GlobalHydra.instance().config_loader().get_group_options("sim"))
    except Exception:
        return None


def _decomposition(cfg: DictConfig) -> dict:
    """CoACD's version, where its pieces are cached, and the limits of its child process."""
    from gkb import coacd_worker
    from gkb.decompose import coacd_version, default_cache_dir
    from gkb.errors import DecompositionError

    out = {"coacd": coacd_version(), "cache_dir": str(cfg.get("cache_dir") or default_cache_dir())}
    try:  # the config's limits are in the environment already (gkb.tasks.run_task)
        out["memory_gib"] = coacd_worker.memory_budget() / 1024**3
        out["timeout_s"] = coacd_worker.time_limit()
    except DecompositionError as exc:
        out["error"] = str(exc)
    return out
