"""The gkb plugin module of the DART backend: imports without dartpy.

The backend class is imported only when gkb probes the backend, so a machine without
dartpy lists ``dart`` as unavailable (with the install hint) instead of failing.
"""

from __future__ import annotations

from gkb.plugins import BackendSpec, hookimpl


def _load():
    from gkb_sim_dart.backend import DartSimulator  # noqa: PLC0415  (imports dartpy)

    return DartSimulator


@hookimpl
def gkb_backends():
    return [
        BackendSpec(
            name="dart",
            load=_load,
            install_hint="pip install dartpy",
            description="DART 6 (dartpy): ODE contacts on convex pieces, compiled convex distances for closing",
            requires=("dartpy",),
        )
    ]


@hookimpl
def gkb_config_search_paths():
    return ["pkg://gkb_sim_dart.conf"]
