"""gkb's plugin manager and the registry of simulator backends.

Plugins are found through the ``gkb.backends`` entry-point group and registered with pluggy
under their entry-point name; each one's ``gkb_backends`` hook returns
:class:`BackendSpec` objects. A plugin module that raises on import is recorded as broken
(with the reason) and the others still load. ``GKB_DISABLE_PLUGINS=a,b`` blocks plugins by
entry-point name. Tests add throw-away plugins with :func:`register` / :func:`unregister`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import pluggy

from gkb import hookspecs
from gkb.errors import BackendError

if TYPE_CHECKING:  # pragma: no cover
    from gkb.hand import HandModel
    from gkb.sim import Simulator

ENTRY_POINT_GROUP = "gkb.backends"
DISABLE_ENV = "GKB_DISABLE_PLUGINS"

hookimpl = pluggy.HookimplMarker("gkb")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BackendSpec:
    """A simulator backend a plugin provides.

    ``load`` imports the engine and returns the :class:`gkb.sim.Simulator` subclass; an
    exception from it makes the backend unavailable, with the exception as the reason and
    ``install_hint`` as what to do about it.
    """

    name: str
    load: Callable[[], type[Simulator]]
    install_hint: str = ""
    description: str = ""
    requires: tuple[str, ...] = ()


@dataclass
class BackendInfo:
    """A registered backend and whether it can run here."""

    spec: BackendSpec
    plugin: str
    available: bool | None = None  # None: not probed yet
    reason: str = ""
    cls: type | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return self.spec.name

    def probe(self) -> bool:
        """Import the engine once; remember whether it worked and why not."""
        if self.available is None:
            try:
                self.cls = self.spec.load()
                self.available = True
            except Exception as exc:  # an engine failing to import must not break the others
                self.available = False
                self.reason = f"{type(exc).__name__}: {exc}".strip()
        return bool(self.available)


@dataclass
class BrokenPlugin:
    name: str
    reason: str


class _Registry:
    def __init__(self) -> None:
        self.pm: pluggy.PluginManager | None = None
        self.broken: list[BrokenPlugin] = []
        self._backends: dict[str, BackendInfo] | None = None


_reg = _Registry()


def plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager, with every installed plugin loaded."""
    if _reg.pm is None:
        pm = pluggy.PluginManager("gkb")
        pm.add_hookspecs(hookspecs)
        blocked = {n.strip() for n in os.environ.get(DISABLE_ENV, "").split(",") if n.strip()}
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.name in blocked or pm.get_plugin(ep.name) is not None:
                continue
            try:
                plugin = ep.load()
            except Exception as exc:
                _reg.broken.append(BrokenPlugin(ep.name, f"{type(exc).__name__}: {exc}"))
                log.warning("gkb plugin '%s' failed to import: %s", ep.name, exc)
                continue
            pm.register(plugin, name=ep.name)
        pm.check_pending()
        _reg.pm = pm
    return _reg.pm


def reload_plugins() -> None:
    """Forget every loaded plugin; the next call finds and loads them again."""
    _reg.pm = None
    _reg.broken = []
    _reg._backends = None


def register(plugin: Any, name: str | None = None) -> None:
    """Register a plugin object or module by hand (tests, notebooks)."""
    plugin_manager().register(plugin, name=name)
    _reg._backends = None


def unregister(plugin: Any = None, name: str | None = None) -> None:
    plugin_manager().unregister(plugin, name=name)
    _reg._backends = None


def broken_plugins() -> list[BrokenPlugin]:
    plugin_manager()
    return list(_reg.broken)


def backends() -> dict[str, BackendInfo]:
    """Every registered backend by name. Two plugins registering one name is an error."""
    if _reg._backends is None:
        pm = plugin_manager()
        found: dict[str, BackendInfo] = {}
        for impl in pm.hook.gkb_backends.get_hookimpls():
            plugin_name = pm.get_name(impl.plugin) or repr(impl.plugin)
            for spec in impl.function() or []:
                if spec.name in found:
                    raise BackendError(
                        f"backend '{spec.name}' is registered twice: by plugins '{found[spec.name].plugin}' "
                        f"and '{plugin_name}'"
                    )
                found[spec.name] = BackendInfo(spec, plugin_name)
        _reg._backends = dict(sorted(found.items()))
    return _reg._backends


def available_backends() -> list[str]:
    return [n for n, b in backends().items() if b.probe()]


def get_backend(name: str) -> BackendInfo:
    """The backend called ``name``, available here, or a one-line error saying why not."""
    table = backends()
    if name not in table:
        known = ", ".join(table) or "none (install gkb-sim-mujoco, gkb-sim-pybullet or gkb-sim-dart)"
        raise BackendError(f"unknown backend '{name}'; installed: {known}")
    info = table[name]
    if not info.probe():
        hint = f"; install it with: {info.spec.install_hint}" if info.spec.install_hint else ""
        raise BackendError(f"backend '{name}' is unavailable ({info.reason}){hint}")
    return info


def create_simulator(name: str, hand: HandModel, options: dict[str, Any] | None = None) -> Simulator:
    """A new simulator of backend ``name`` running ``hand``."""
    return get_backend(name).cls(hand, options)


def config_search_paths() -> list[str]:
    paths: list[str] = []
    for group in plugin_manager().hook.gkb_config_search_paths():
        paths += list(group or [])
    return paths


def plugin_hands() -> dict[str, Callable[[], HandModel]]:
    out: dict[str, Callable[[], HandModel]] = {}
    for group in plugin_manager().hook.gkb_hands():
        out.update(group or {})
    return out
