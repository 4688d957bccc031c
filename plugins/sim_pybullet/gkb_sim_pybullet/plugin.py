"""gkb plugin hooks of the pybullet backend.

This module must import without pybullet: the engine is imported only when the backend is
loaded, so a machine without pybullet reports the backend as unavailable (with the install
hint) instead of breaking the other backends.
"""

from __future__ import annotations

from gkb.plugins import BackendSpec, hookimpl


def _load():
    from gkb_sim_pybullet.backend import PybulletSimulator

    return PybulletSimulator


@hookimpl
def gkb_backends():
    return [
        BackendSpec(
            name="pybullet",
            load=_load,
            install_hint="pip install pybullet",
            description="pybullet (Bullet 3) in DIRECT mode: getClosestPoints distances, multibody hand, "
            "convex-piece object",
            requires=("pybullet",),
        )
    ]


@hookimpl
def gkb_config_search_paths():
    return ["pkg://gkb_sim_pybullet.conf"]
