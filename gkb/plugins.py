"""gkb's plugin manager and the registry of simulator backends.

Plugins are found through the ``gkb.backends`` entry-point group and registered with pluggy
under their entry-point name; each one's ``gkb_backends`` hook returns
:class:`BackendSpec` objects. A plugin module that raises on import, or whose hook raises or
returns something of the wrong type, is recorded as broken (with the reason, listed by
``gkb task=info`` and :func:`broken_plugins`) and the others still load. A backend name that
two plugins register is unusable (:func:`get_backend` says which plugins), the other
backends are not affected. ``GKB_DISABLE_PLUGINS=a,b`` blocks plugins by entry-point name.
Tests add throw-away plugins with :func:`register` / :func:`unregister`.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import pluggy

from gkb import hookspecs
from gkb.errors import BackendError, did_you_mean, one_line

if TYPE_CHECKING:  # pragma: no cover
    from gkb.hand import HandModel
    from gkb.sim import Simulator

ENTRY_POINT_GROUP = "gkb.backends"
DISABLE_ENV = "GKB_DISABLE_PLUGINS"

hookimpl = pluggy.HookimplMarker("gkb")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # a backend name Hydra reads unquoted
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

    def __post_init__(self) -> None:
        # the name is what ``+sim=NAME`` and ``default_sim=NAME`` take on the command line
        if not isinstance(self.name, str) or not _NAME.fullmatch(self.name):
            raise BackendError(f"BackendSpec.name must be letters, digits, '_', '.' or '-', starting with a "
                               f"letter or a digit (it is what +sim=NAME takes), got {self.name!r}")
        if not callable(self.load):
            raise BackendError(f"BackendSpec '{self.name}': load must be a function returning the "
                               f"gkb.sim.Simulator subclass, got {type(self.load).__name__}")


@dataclass
class BackendInfo:
    """A registered backend and whether it can run here."""

    spec: BackendSpec
    plugin: str
    available: bool | None = None  # None: not probed yet
    reason: str = ""
    cls: type | None = field(default=None, repr=False)
    also_by: tuple[str, ...] = ()  # the other plugins that register this name: it is unusable

    @property
    def name(self) -> str:
        return self.spec.name

    def probe(self) -> bool:
        """Import the engine once; remember whether it worked and why not."""
        if self.available is None:
            from gkb.sim import Simulator

            try:
                cls = self.spec.load()
            except Exception as exc:  # an engine failing to import must not break the others
                self.available = False
                self.reason = f"{type(exc).__name__}: {exc}".strip()
            else:
                if isinstance(cls, type) and issubclass(cls, Simulator) and getattr(cls, "name", None) != self.name:
                    self.available = False
                    self.reason = (f"the load function of plugin '{self.plugin}' returned {cls.__name__}, whose name "
                                   f"is {getattr(cls, 'name', None)!r}, not the backend's name '{self.name}'")
                elif isinstance(cls, type) and issubclass(cls, Simulator):
                    self.cls, self.available = cls, True
                else:
                    self.available = False
                    self.reason = (f"the load function of plugin '{self.plugin}' returned {cls!r}, "
                                   "not a gkb.sim.Simulator subclass")
        return bool(self.available)


@dataclass
class BrokenPlugin:
    """A plugin gkb could not use: its module raised on import, or one of its hooks raised or
    returned something else than the hook's specification says."""

    name: str
    reason: str


class _Registry:
    def __init__(self) -> None:
        self.pm: pluggy.PluginManager | None = None
        self.broken: list[BrokenPlugin] = []
        self._backends: dict[str, BackendInfo] | None = None


_reg = _Registry()


def _mark_broken(name: str, reason: str) -> None:
    reason = one_line(reason)
    if not any(b.name == name and b.reason == reason for b in _reg.broken):
        _reg.broken.append(BrokenPlugin(name, reason))
        log.warning("gkb plugin '%s' is broken: %s", name, reason)


def _answers(hook: str, check: Callable[[Any], Any]) -> list[tuple[str, Any]]:
    """Each plugin's answer to the no-argument hook ``hook``, checked by ``check`` (which
    returns the answer to use or raises), in pluggy's calling order (the plugin registered last
    first), by plugin name. A plugin whose hook raises, or whose answer ``check`` refuses, is
    recorded as broken and left out: one plugin's bug does not take the others down."""
    pm = plugin_manager()
    out: list[tuple[str, Any]] = []
    for impl in reversed(getattr(pm.hook, hook).get_hookimpls()):
        name = pm.get_name(impl.plugin) or repr(impl.plugin)
        try:
            answer = impl.function()
        except Exception as exc:
            _mark_broken(name, f"its {hook}() hook raised {type(exc).__name__}: {exc}")
            continue
        try:
            answer = check(answer)
        except Exception as exc:
            _mark_broken(name, f"its {hook}() hook returned what gkb cannot use: {exc}")
            continue
        out.append((name, answer))
    return out


def _list_of(kind: type, what: str) -> Callable[[Any], list]:
    def check(answer: Any) -> list:
        if answer is None:
            return []
        if not isinstance(answer, (list, tuple)) or not all(isinstance(a, kind) for a in answer):
            got = type(answer).__name__ if not isinstance(answer, (list, tuple)) else \
                f"a list holding {', '.join(sorted({type(a).__name__ for a in answer if not isinstance(a, kind)}))}"
            raise TypeError(f"it must return a list of {what}, got {got}")
        return list(answer)

    return check


def _blocked() -> set[str]:
    """The plugins :data:`DISABLE_ENV` names (comma-separated): not loaded."""
    return {n.strip() for n in os.environ.get(DISABLE_ENV, "").split(",") if n.strip()}


def disabled_plugins() -> list[str]:
    """The plugin names :data:`DISABLE_ENV` blocks, sorted (``gkb task=info`` lists them)."""
    return sorted(_blocked())


def plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager, with every installed plugin loaded."""
    if _reg.pm is None:
        pm = pluggy.PluginManager("gkb")
        pm.add_hookspecs(hookspecs)
        blocked = _blocked()
        eps = list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
        clashes = _name_clashes(eps)
        for name, reason in clashes.items():
            if name not in blocked:
                _reg.broken.append(BrokenPlugin(name, reason))
                log.warning("gkb plugin '%s' is broken: %s", name, reason)
        for ep in eps:
            if ep.name in blocked or ep.name in clashes or pm.get_plugin(ep.name) is not None:
                continue
            try:
                plugin = ep.load()
            except Exception as exc:
                _reg.broken.append(BrokenPlugin(ep.name, one_line(f"importing it raised {type(exc).__name__}: {exc}")))
                log.warning("gkb plugin '%s' failed to import: %s", ep.name, one_line(exc))
                continue
            try:
                pm.register(plugin, name=ep.name)
                _check_hooks(pm, plugin)
                _check_implements_some(pm, plugin)
            except Exception as exc:  # hooks pluggy refuses, or hooks gkb does not have
                if pm.is_registered(plugin):
                    pm.unregister(plugin)
                _reg.broken.append(BrokenPlugin(ep.name, one_line(f"{type(exc).__name__}: {exc}")))
                log.warning("gkb plugin '%s' cannot be registered: %s", ep.name, one_line(exc))
        pm.check_pending()
        _reg.pm = pm
    return _reg.pm


def _name_clashes(eps) -> dict[str, str]:
    """Plugin names that entry points of different modules claim (two packages declaring
    ``mujoco = ...``, say), with the reason: neither is loaded, since neither may silently
    stand in for the other. The same entry point found twice (one package seen on two paths)
    is one plugin."""
    claims: dict[str, dict[str, str]] = {}
    for ep in eps:
        dist = getattr(getattr(ep, "dist", None), "name", None) or "?"
        claims.setdefault(ep.name, {}).setdefault(str(getattr(ep, "value", None) or id(ep)), dist)
    return {name: (f"plugin name '{name}' is declared by {len(by)} packages "
                   f"({', '.join(f'{d}: {v}' for v, d in sorted(by.items(), key=lambda kv: kv[1]))}); "
                   "uninstall one of them")
            for name, by in claims.items() if len(by) > 1}


def _check_hooks(pm: pluggy.PluginManager, plugin: Any) -> None:
    """A plugin's hook implementations are all gkb hooks (a misspelt name is an error)."""
    unknown = sorted(c.name for c in pm.get_hookcallers(plugin) or [] if not c.has_spec())
    if unknown:
        known = ", ".join(n for n in dir(hookspecs) if n.startswith("gkb_"))
        raise BackendError(f"unknown hook {', '.join(unknown)} (gkb's hooks: {known})")


def _check_implements_some(pm: pluggy.PluginManager, plugin: Any) -> None:
    """An installed plugin implements at least one gkb hook: a ``gkb_backends`` function
    without ``@hookimpl`` is not one, and would leave the plugin silently empty."""
    if pm.get_hookcallers(plugin):
        return
    unmarked = sorted(n for n in dir(plugin) if n.startswith("gkb_") and callable(getattr(plugin, n, None)))
    hint = (f": {', '.join(unmarked)} must be marked with @gkb.plugins.hookimpl" if unmarked else
            " (gkb_backends, gkb_config_search_paths or gkb_hands, marked with @gkb.plugins.hookimpl)")
    raise BackendError(f"it implements none of gkb's hooks{hint}")


def reload_plugins() -> None:
    """Forget every loaded plugin; the next call finds and loads them again."""
    _reg.pm = None
    _reg.broken = []
    _reg._backends = None


def register(plugin: Any, name: str | None = None) -> None:
    """Register a plugin object or module by hand (tests, notebooks); a hook that is not one of
    gkb's (a misspelt name) is a :class:`BackendError` and the plugin is not registered."""
    pm = plugin_manager()
    pm.register(plugin, name=name)
    try:
        _check_hooks(pm, plugin)
    except BackendError:
        pm.unregister(plugin)
        raise
    _reg._backends = None


def unregister(plugin: Any = None, name: str | None = None) -> None:
    """Take out a plugin :func:`register` added (by the object or by its name)."""
    plugin_manager().unregister(plugin, name=name)
    _reg._backends = None


def broken_plugins() -> list[BrokenPlugin]:
    """The plugins that could not be used, with why (as ``gkb task=info`` lists them)."""
    backends()  # a hook that raises is found when it is called: call every one
    config_search_paths()
    plugin_hands()
    return list(_reg.broken)


def backends() -> dict[str, BackendInfo]:
    """Every registered backend by name, sorted. A name two plugins register is listed once,
    unavailable, its reason naming both plugins; :func:`get_backend` refuses it."""
    if _reg._backends is None:
        found: dict[str, BackendInfo] = {}
        owners: dict[str, list[str]] = {}
        answers = _answers("gkb_backends", _list_of(BackendSpec, "gkb.plugins.BackendSpec"))
        for plugin_name, specs in reversed(answers):  # in registration order
            for spec in specs:
                owners.setdefault(spec.name, []).append(plugin_name)
                if spec.name not in found:
                    found[spec.name] = BackendInfo(spec, plugin_name)
        for name, by in owners.items():
            if len(by) > 1:
                info = found[name]
                info.available, info.also_by = False, tuple(by[1:])
                info.reason = f"backend '{name}' is registered twice: by plugins {' and '.join(repr(p) for p in by)}"
        _reg._backends = dict(sorted(found.items()))
    return _reg._backends


def available_backends() -> list[str]:
    return [n for n, b in backends().items() if b.probe()]


#: the backends gkb's own plugin packages provide (gkb-sim-NAME): a name of these that no
#: plugin registers is a backend not installed here, any other such name a mistake
OWN_BACKENDS = ("mujoco", "pybullet", "dart")


def get_backend(name: str) -> BackendInfo:
    """The backend called ``name``, available here, or a one-line error saying why not."""
    table = backends()
    if name not in table:
        known = ", ".join(table) or "none (install gkb-sim-mujoco, gkb-sim-pybullet or gkb-sim-dart)"
        why = plugin_trouble(name) or ("; a backend's package must be installed (pip install), which registers "
                                       "its gkb.backends entry point" if not did_you_mean(name, table) else "")
        raise BackendError(f"unknown backend '{name}'{did_you_mean(name, table)}; installed: {known}{why}")
    info = table[name]
    if info.also_by:
        raise BackendError(f"{info.reason}: uninstall one of them, or block one with {DISABLE_ENV}=<plugin>")
    if not info.probe():
        hint = f"; install it with: {info.spec.install_hint}" if info.spec.install_hint else ""
        raise BackendError(f"backend '{name}' is unavailable ({info.reason}){hint}")
    return info


def plugin_trouble(name: str) -> str:
    """Why the plugin called ``name`` (gkb's own are named as their backends) provides nothing:
    " (plugin 'NAME' is broken: ...)" or " (... disabled by GKB_DISABLE_PLUGINS=...)"; else ""."""
    plugin_manager()
    broken = [b for b in _reg.broken if b.name == name]
    if broken:
        return f" (plugin '{name}' is broken: {broken[0].reason})"
    if name in _blocked():
        return f" (plugin '{name}' is disabled by {DISABLE_ENV}={os.environ.get(DISABLE_ENV)})"
    return ""


def create_simulator(name: str, hand: HandModel, options: dict[str, Any] | None = None) -> Simulator:
    """A new simulator of backend ``name`` running ``hand`` (a :class:`gkb.hand.HandModel`:
    ``gkb.hands.get_hand('barrett')``), with ``options`` (a mapping) for the backend."""
    from gkb.errors import ConfigError
    from gkb.hand import HandModel

    info = get_backend(name)
    if not isinstance(hand, HandModel):
        raise ConfigError(f"create_simulator: the hand must be a gkb.hand.HandModel (gkb.hands.get_hand(name) "
                          f"makes one), got {hand!r}")
    if options is not None and not isinstance(options, Mapping):
        raise ConfigError(f"create_simulator: the options of backend '{name}' must be a mapping, got {options!r}")
    return info.cls(hand, options)


def config_search_paths() -> list[str]:
    """Every plugin's Hydra search-path entries (``gkb_config_search_paths``)."""
    paths: list[str] = []
    for _, group in _answers("gkb_config_search_paths", _list_of(str, "search-path strings (pkg://... or file://...)")):
        paths += group
    return paths


def _hand_table(answer: Any) -> dict:
    if answer is None:
        return {}
    if not isinstance(answer, dict) or not all(isinstance(k, str) and callable(v) for k, v in answer.items()):
        raise TypeError(f"it must return a dict of hand names to functions building a gkb.hand.HandModel, "
                        f"got {type(answer).__name__}")
    return answer


def plugin_hands() -> dict[str, Callable[[], HandModel]]:
    """Every plugin's hands by name (``gkb_hands``)."""
    out: dict[str, Callable[[], HandModel]] = {}
    for _, group in _answers("gkb_hands", _hand_table):
        out.update(group)
    return out
