"""The plugin system: hooks, entry points, duplicates, unavailable and broken backends."""

import importlib.metadata
import types

import pytest

from gkb import plugins
from gkb.errors import BackendError
from gkb.plugins import BackendSpec, hookimpl
from gkb.sim import Simulator


class _Dummy(Simulator):
    name = "dummy"


def _plugin(*specs):
    mod = types.SimpleNamespace()

    @hookimpl
    def gkb_backends():
        return list(specs)

    mod.gkb_backends = gkb_backends
    return mod


@pytest.fixture(autouse=True)
def fresh_registry():
    plugins.reload_plugins()
    yield
    plugins.reload_plugins()


def test_a_registered_plugin_provides_its_backend():
    p = _plugin(BackendSpec("dummy", load=lambda: _Dummy, install_hint="pip install dummy"))
    plugins.register(p, name="dummy-plugin")
    info = plugins.get_backend("dummy")
    assert info.cls is _Dummy and info.plugin == "dummy-plugin"
    plugins.unregister(p)
    assert "dummy" not in plugins.backends()


def test_a_duplicate_backend_name_is_an_error():
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="a")
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="b")
    with pytest.raises(BackendError, match="backend 'dummy' is registered twice: by plugins 'a' and 'b'"):
        plugins.backends()


def test_a_missing_engine_makes_the_backend_unavailable_not_the_others():
    def load():
        import gkb_no_such_engine  # noqa: F401

    plugins.register(_plugin(BackendSpec("ghost", load=load, install_hint="pip install ghost-engine"),
                             BackendSpec("dummy", load=lambda: _Dummy)), name="mixed")
    with pytest.raises(BackendError) as e:
        plugins.get_backend("ghost")
    msg = str(e.value)
    assert "unavailable" in msg and "gkb_no_such_engine" in msg and "pip install ghost-engine" in msg
    assert "\n" not in msg
    assert plugins.get_backend("dummy").cls is _Dummy
    assert "ghost" not in plugins.available_backends()


def test_an_unknown_backend_lists_the_installed_ones():
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="d")
    with pytest.raises(BackendError, match=r"unknown backend 'nope'; installed: .*dummy"):
        plugins.get_backend("nope")


class _EP:
    def __init__(self, name, obj=None, exc=None):
        self.name, self._obj, self._exc = name, obj, exc

    def load(self):
        if self._exc:
            raise self._exc
        return self._obj


def test_a_plugin_that_raises_on_import_is_reported_and_the_others_load(monkeypatch):
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    eps = [_EP("broken", exc=RuntimeError("boom at import")), _EP("good", obj=good)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: eps if group == plugins.ENTRY_POINT_GROUP else [])
    assert "dummy" in plugins.backends()
    broken = plugins.broken_plugins()
    assert [b.name for b in broken] == ["broken"] and "boom at import" in broken[0].reason


def test_plugins_can_be_blocked_by_name(monkeypatch):
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [_EP("good", obj=good)])
    monkeypatch.setenv(plugins.DISABLE_ENV, "good")
    assert "dummy" not in plugins.backends()


def test_every_hook_is_prefixed_and_documented():
    from gkb import hookspecs

    hooks = [n for n in dir(hookspecs) if n.startswith("gkb_")]
    assert hooks == ["gkb_backends", "gkb_config_search_paths", "gkb_hands"]
    for n in hooks:
        assert getattr(hookspecs, n).__doc__
