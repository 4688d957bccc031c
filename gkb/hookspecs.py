"""The hooks gkb plugins implement (pluggy). Every hook is prefixed ``gkb_``.

A plugin is a module (or object) with functions decorated by :data:`gkb.plugins.hookimpl`
and named after these specifications; it is found through the ``gkb.backends`` entry-point
group of its distribution, e.g. in its ``pyproject.toml``::

    [project.entry-points."gkb.backends"]
    mysim = "gkb_sim_mysim.plugin"

The built-in backends (pybullet, DART, MuJoCo) are plugins of exactly this kind. Every hook
takes no arguments and a plugin implements any of them. A plugin whose module raises on
import, whose hook raises or returns something of another type than its specification
says, or that implements a ``gkb_`` function that is no hook here (a misspelt name) is
listed by ``gkb task=info`` as broken, with the reason, and the other plugins still work.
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
    (with the reason and the install hint) instead of breaking every other backend. The
    name is what ``+sim=NAME`` takes (no spaces, commas, quotes, ``=`` or ``/``) and the
    :attr:`gkb.sim.Simulator.name` of the loaded class. A name two plugins register cannot
    be used (asking for it says which plugins; the other backends are not affected).
    """


@hookspec
def gkb_config_search_paths() -> list[str]:
    """Return a list of Hydra search-path entries (``pkg://package.conf`` or ``file://dir``)
    holding this plugin's configs, e.g. ``sim/<name>.yaml`` (``name: <name>`` and the backend's
    options, which reach the simulator as its ``options``); ``gkb +sim=<name>`` selects it.
    The yaml files must be shipped as package data."""


@hookspec
def gkb_hands() -> dict[str, Callable[[], HandModel]]:
    """Return hand descriptions by name (a function building the :class:`gkb.hand.HandModel`)."""
