"""The gkb plugin module of the MuJoCo backend: it declares the backend and its configs.

It imports without MuJoCo; the engine is imported by :func:`_load` when the backend is
first asked for, so a machine without ``mujoco`` reports the backend as unavailable (with
the install hint) and every other backend keeps working.
"""

from __future__ import annotations

from gkb.plugins import BackendSpec, hookimpl


def _load():
    from gkb_sim_mujoco.backend import MujocoSimulator

    return MujocoSimulator


@hookimpl
def gkb_backends():
    return [
        BackendSpec(
            name="mujoco",
            load=_load,
            install_hint="pip install mujoco",
            description="MuJoCo: kinematic closing over mj_geomDistance, hold test on mj_step "
            "(elliptic cones, implicitfast), headless",
            requires=("mujoco",),
        )
    ]


@hookimpl
def gkb_config_search_paths():
    return ["pkg://gkb_sim_mujoco.conf"]
