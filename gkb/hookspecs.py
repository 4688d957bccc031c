"""The hooks gkb plugins implement (pluggy). Every hook is prefixed ``gkb_``.

A plugin is a module (or object) with functions decorated by :data:`gkb.plugins.hookimpl`
and named after these specifications; it is found through the ``gkb.backends`` entry-point
group of its distribution, e.g. in its ``pyproject.toml``::

    [project.entry-points."gkb.backends"]
    mysim = "gkb_sim_mysim.plugin"

The built-in backends (pybullet, DART, MuJoCo) are plugins of exactly this kind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:  # pragma: no cover
    from collections.abc import Callable

    from gkb.hand import HandModel
    from gkb.plugins import BackendSpec

hookspec = pluggy.HookspecMarker("gkb")


@hookspec
def gkb_backends() -> list[BackendSpec]:
    """Return the simulator backends this plugin provides.

    Each :class:`gkb.plugins.BackendSpec` names a backend and says how to load its
    :class:`gkb.sim.Simulator` class. Loading must be lazy: the plugin module itself must
    import without the physics engine, so a missing engine is reported as unavailable
    (with the reason and the install hint) instead of breaking every other backend. Two
    backends with the same name are an error.
    """


@hookspec
def gkb_config_search_paths() -> list[str]:
    """Return Hydra search-path entries (``pkg://package.conf`` or ``file://dir``) holding this
    plugin's configs, e.g. ``sim/<name>.yaml`` with the backend's options under ``sim``."""


@hookspec
def gkb_hands() -> dict[str, Callable[[], HandModel]]:
    """Return hand descriptions by name (a function building the :class:`gkb.hand.HandModel`)."""
