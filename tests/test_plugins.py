"""The plugin system: hooks, entry points, duplicates, unavailable and broken backends."""

import importlib.metadata
import os
import re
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


@pytest.fixture()
def no_installed_plugins(monkeypatch):
    """Only the plugins a test registers: none of the installed ones."""
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [])


def test_a_registered_plugin_provides_its_backend():
    p = _plugin(BackendSpec("dummy", load=lambda: _Dummy, install_hint="pip install dummy"))
    plugins.register(p, name="dummy-plugin")
    info = plugins.get_backend("dummy")
    assert info.cls is _Dummy and info.plugin == "dummy-plugin"
    plugins.unregister(p)
    assert "dummy" not in plugins.backends()


class _Other(Simulator):
    name = "other"


def test_a_duplicate_backend_name_is_an_error_for_that_name_only(no_installed_plugins):
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="a")
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy), BackendSpec("other", load=lambda: _Other)),
                     name="b")
    table = plugins.backends()  # listing the backends works: task=info shows the clash
    assert not table["dummy"].probe() and "registered twice: by plugins 'a' and 'b'" in table["dummy"].reason
    with pytest.raises(BackendError, match="backend 'dummy' is registered twice: by plugins 'a' and 'b'") as e:
        plugins.get_backend("dummy")
    assert plugins.DISABLE_ENV in str(e.value) and "\n" not in str(e.value)
    assert plugins.get_backend("other").cls is _Other  # the other backends are not affected
    assert plugins.available_backends() == ["other"]


def _raising(hook):
    mod = types.SimpleNamespace()

    @hookimpl
    def impl():
        raise RuntimeError(f"bug in {hook}")

    impl.__name__ = hook
    setattr(mod, hook, hookimpl(impl))
    return mod


@pytest.mark.parametrize("hook", ["gkb_backends", "gkb_config_search_paths", "gkb_hands"])
def test_a_hook_that_raises_breaks_its_plugin_only(hook, no_installed_plugins):
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    good.gkb_config_search_paths = hookimpl(lambda: ["pkg://good.conf"])
    good.gkb_hands = hookimpl(lambda: {"goodhand": lambda: None})
    plugins.register(good, name="good")
    plugins.register(_raising(hook), name="buggy")
    assert plugins.get_backend("dummy").cls is _Dummy
    assert plugins.config_search_paths() == ["pkg://good.conf"]
    assert list(plugins.plugin_hands()) == ["goodhand"]
    broken = plugins.broken_plugins()
    assert [(b.name, b.reason) for b in broken] == [("buggy", f"its {hook}() hook raised RuntimeError: bug in {hook}")]


@pytest.mark.parametrize("hook, answer, expected", [
    ("gkb_backends", BackendSpec("dummy", load=lambda: _Dummy), "must return a list of gkb.plugins.BackendSpec, got BackendSpec"),
    ("gkb_backends", [{"name": "dummy"}], "must return a list of gkb.plugins.BackendSpec, got a list holding dict"),
    ("gkb_config_search_paths", "pkg://mine.conf", "must return a list of search-path strings (pkg://... or file://...), got str"),
    ("gkb_hands", ["barrett2"], "must return a dict of hand names to functions"),
])
def test_a_hook_answer_of_the_wrong_type_breaks_its_plugin(hook, answer, expected, no_installed_plugins):
    mod = types.SimpleNamespace()
    setattr(mod, hook, hookimpl(lambda: answer))
    plugins.register(mod, name="wrong")
    assert plugins.backends() == {} and plugins.config_search_paths() == [] and plugins.plugin_hands() == {}
    (b,) = plugins.broken_plugins()
    assert b.name == "wrong" and f"its {hook}() hook returned what gkb cannot use: it {expected}" in b.reason, b.reason


@pytest.mark.parametrize("name", ["", "my sim", "a,b", "x=y", "my[sim]", "-x", "a:b", "s$", None])
def test_a_backend_name_the_command_line_cannot_take_is_refused(name):
    with pytest.raises(BackendError, match=r"BackendSpec.name must be letters, digits, '_', '.' or '-'.*got "):
        BackendSpec(name, load=lambda: _Dummy)


def test_a_backend_spec_needs_a_load_function():
    with pytest.raises(BackendError, match="BackendSpec 'dummy': load must be a function returning the gkb.sim.Simulator "
                                           "subclass, got NoneType"):
        BackendSpec("dummy", load=None)


def test_a_load_that_returns_no_simulator_class_makes_the_backend_unavailable(no_installed_plugins):
    def forgot_return():
        from gkb import sim  # noqa: F401

    plugins.register(_plugin(BackendSpec("dummy", load=forgot_return), BackendSpec("obj", load=lambda: object)), name="p")
    with pytest.raises(BackendError, match=r"backend 'dummy' is unavailable \(the load function of plugin 'p' returned "
                                           r"None, not a gkb.sim.Simulator subclass\)"):
        plugins.create_simulator("dummy", hand=None)
    assert not plugins.backends()["obj"].probe() and "returned <class 'object'>" in plugins.backends()["obj"].reason


def test_a_misspelt_hook_is_refused_and_breaks_its_plugin_only(monkeypatch):
    typo = types.SimpleNamespace(gkb_backend=hookimpl(lambda: []))  # gkb_backends, misspelt
    with pytest.raises(BackendError, match=r"unknown hook gkb_backend \(gkb's hooks: gkb_backends, "):
        plugins.register(typo, name="typo")
    assert plugins.plugin_manager().get_plugin("typo") is None
    plugins.reload_plugins()
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    eps = [_EP("typo", obj=typo), _EP("good", obj=good)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: eps if group == plugins.ENTRY_POINT_GROUP else [])
    assert plugins.get_backend("dummy").cls is _Dummy
    (b,) = plugins.broken_plugins()
    assert b.name == "typo" and "unknown hook gkb_backend" in b.reason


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


def test_create_simulator_refuses_a_hand_or_options_of_the_wrong_kind():
    from gkb.errors import ConfigError
    from gkb.hands import get_hand

    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="d")
    with pytest.raises(ConfigError, match="the hand must be a gkb.hand.HandModel .* got 'barrett'"):
        plugins.create_simulator("dummy", "barrett")
    with pytest.raises(ConfigError, match="the options of backend 'dummy' must be a mapping, got \\['kp'\\]"):
        plugins.create_simulator("dummy", get_hand("barrett"), ["kp"])


def test_an_unknown_backend_lists_the_installed_ones():
    plugins.register(_plugin(BackendSpec("dummy", load=lambda: _Dummy)), name="d")
    with pytest.raises(BackendError, match=r"unknown backend 'nope'; installed: .*dummy"):
        plugins.get_backend("nope")


class _EP:
    def __init__(self, name, obj=None, exc=None, value=None, dist=None):
        self.name, self._obj, self._exc = name, obj, exc
        self.value, self.dist = value or f"module_of_{name}", types.SimpleNamespace(name=dist or f"pkg-{name}")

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


def test_a_plugin_name_two_packages_declare_is_reported_and_neither_stands_in(monkeypatch):
    """A third party's entry point named as gkb's own (``mujoco = theirs.plugin``) would have
    silently replaced it (or been dropped): neither loads, and asking for the backend says why."""
    ours = _plugin(BackendSpec("mujoco", load=lambda: _Dummy))
    theirs = _plugin(BackendSpec("theirs", load=lambda: _Dummy))
    other = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    eps = [_EP("mujoco", obj=ours, value="gkb_sim_mujoco.plugin", dist="gkb-sim-mujoco"),
           _EP("mujoco", obj=theirs, value="theirs.plugin", dist="theirs"),
           _EP("mujoco", obj=ours, value="gkb_sim_mujoco.plugin", dist="gkb-sim-mujoco"),  # found on two paths
           _EP("good", obj=other)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: eps if group == plugins.ENTRY_POINT_GROUP else [])
    assert set(plugins.backends()) == {"dummy"}
    (b,) = plugins.broken_plugins()
    assert b.name == "mujoco" and b.reason == ("plugin name 'mujoco' is declared by 2 packages (gkb-sim-mujoco: "
                                               "gkb_sim_mujoco.plugin, theirs: theirs.plugin); uninstall one of them")
    with pytest.raises(BackendError, match=r"unknown backend 'mujoco'.*\(plugin 'mujoco' is broken: plugin name "
                                           r"'mujoco' is declared by 2 packages"):
        plugins.get_backend("mujoco")


def test_an_installed_plugin_without_a_marked_hook_is_reported(monkeypatch):
    """gkb_backends without @hookimpl is no hook: the plugin would have provided nothing,
    silently, and +sim=NAME said only that the backend must be installed."""
    bare = types.SimpleNamespace(gkb_backends=lambda: [BackendSpec("nodeco", load=lambda: _Dummy)])
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    eps = [_EP("nodeco", obj=bare), _EP("good", obj=good)]
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: eps if group == plugins.ENTRY_POINT_GROUP else [])
    assert set(plugins.backends()) == {"dummy"}
    (b,) = plugins.broken_plugins()
    assert b.name == "nodeco" and "gkb_backends must be marked with @gkb.plugins.hookimpl" in b.reason
    with pytest.raises(BackendError, match=r"plugin 'nodeco' is broken: .*must be marked with @gkb.plugins.hookimpl"):
        plugins.get_backend("nodeco")


def test_plugins_can_be_blocked_by_name(monkeypatch):
    good = _plugin(BackendSpec("dummy", load=lambda: _Dummy))
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [_EP("good", obj=good)])
    monkeypatch.setenv(plugins.DISABLE_ENV, "good")
    assert "dummy" not in plugins.backends()


def test_a_blocked_plugins_backend_asked_for_says_it_is_blocked(monkeypatch):
    """gkb's own plugins are named as their backends: +sim=dart with GKB_DISABLE_PLUGINS=dart
    says the variable blocks it, not that dart is not installed."""
    dart = _plugin(BackendSpec("dart", load=lambda: _Dummy))
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group=None: [_EP("dart", obj=dart)])
    monkeypatch.setenv(plugins.DISABLE_ENV, "dart")
    plugins.reload_plugins()
    with pytest.raises(BackendError, match=r"plugin 'dart' is disabled by GKB_DISABLE_PLUGINS=dart"):
        plugins.get_backend("dart")


def test_every_hook_is_prefixed_and_documented():
    from gkb import hookspecs

    hooks = [n for n in dir(hookspecs) if n.startswith("gkb_")]
    assert hooks == ["gkb_backends", "gkb_config_search_paths", "gkb_hands"]
    for n in hooks:
        assert getattr(hookspecs, n).__doc__


# -- the contract kit (gkb.testing) on backends that break it ------------------------------
_KIT_CASES = '''
import numpy as np
from gkb import plugins
from gkb.errors import ConfigError
from gkb.plugins import BackendSpec, hookimpl
from gkb.testing import BackendContract
from gkb_sim_mujoco.backend import MujocoSimulator


class Wrong(MujocoSimulator):
    name = "wrong"
    defect = ""

    def __init__(self, hand, options=None):
        options = dict(options or {})
        self.defect = options.pop("defect", "")
        if self.defect != "ignores_options":
            super().__init__(hand, options)
        else:
            super().__init__(hand, {})

    def load_object(self, obj, X_WO=None):
        if self.defect == "load_raises":
            raise RuntimeError("cannot load")
        super().load_object(obj, X_WO)

    def close(self):
        if self.defect == "load_raises":
            open(CLOSED, "a").write("closed\\n")
        super().close()

    def contacts(self, margin):
        cs = super().contacts(margin)
        if self.defect == "normals":
            for c in cs:
                c.normal = -np.asarray(c.normal)
        return cs

    def hold(self, outcome, forces, config=None):
        while self.defect == "endless_hold":
            pass
        return super().hold(outcome, forces, config)


class Plugin:
    @hookimpl
    def gkb_backends(self):
        return [BackendSpec("wrong", load=lambda: Wrong)]


plugins.register(Plugin(), name="wrong-plugin")


class TestNormals(BackendContract):
    backend, options = "wrong", {"defect": "normals"}


class TestEndlessHold(BackendContract):
    backend, options, time_limit = "wrong", {"defect": "endless_hold"}, 2


class TestIgnoresOptions(BackendContract):
    backend, options = "wrong", {"defect": "ignores_options"}


class TestLoadRaises(BackendContract):
    backend, options = "wrong", {"defect": "load_raises"}
'''


@pytest.fixture(scope="module")
def kit_run(tmp_path_factory):
    """The contract's cases that the defects below break, run by pytest in a child process."""
    import subprocess
    import sys

    pytest.importorskip("gkb_sim_mujoco.backend")
    d = tmp_path_factory.mktemp("kit")
    (d / "test_wrong.py").write_text(f"CLOSED = {str(d / 'closed.txt')!r}\n" + _KIT_CASES)
    cases = "Normals and (execute_closes or sim_config) or EndlessHold and firm_grasp " \
            "or IgnoresOptions and unknown_option or LoadRaises and palm_distance"
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-k", cases,
                        str(d / "test_wrong.py")], capture_output=True, text=True, cwd=d, timeout=300,
                       env={**os.environ, "COLUMNS": "1000"})
    return r.stdout + r.stderr, d


def test_kit_names_a_contact_whose_normal_points_out_of_the_object(kit_run):
    out, _ = kit_run
    assert re.search(r"AssertionError: contact of f\d_\w+ at \[.*\], normal \[.*\]: contact normals must point into "
                     r"the object", out), out[-3000:]


def test_kit_fails_a_hold_that_never_ends_instead_of_hanging(kit_run):
    out, _ = kit_run
    assert "backend 'wrong': test_firm_grasp_holds took more than 2 s (BackendContract.time_limit); " \
           "interrupted in Wrong.hold" in out, out[-3000:]


def test_kit_wants_the_backends_sim_config(kit_run):
    out, _ = kit_run
    assert "gkb +sim=wrong: no sim/wrong.yaml on gkb's config search path; plugin 'wrong-plugin' must return" in out, \
        out[-3000:]


def test_kit_wants_an_unknown_option_refused(kit_run):
    out, _ = kit_run
    assert "FAILED test_wrong.py::TestIgnoresOptions::test_an_unknown_option_is_a_one_line_error - Failed: backend " \
           "'wrong' took the unknown option no_such_option_xyz: its simulator must raise gkb.errors.ConfigError" in out, \
        out[-3000:]


def test_kit_closes_a_simulator_whose_load_object_raised(kit_run):
    out, d = kit_run
    assert "ERROR test_wrong.py::TestLoadRaises::test_palm_distance_matches_geometry - RuntimeError: cannot load" in out, \
        out[-3000:]
    assert (d / "closed.txt").read_text() == "closed\n"


def test_info_names_an_unavailable_backend_and_a_broken_plugin_plainly(tmp_path, monkeypatch, capsys):
    import sys

    import gkb.app

    def fails():
        raise ImportError("no module named 'nosuchengine'")

    plugins.register(_plugin(BackendSpec("ghost", load=fails)), name="ghost-plugin")  # no install hint
    plugins.register(_plugin(BackendSpec("hinted", load=fails, install_hint="pip install hinted")), name="hinted-plugin")

    class Buggy:
        @hookimpl
        def gkb_backends(self):
            raise RuntimeError("bug")

    plugins.register(Buggy(), name="buggy")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["gkb", "task=info", "hydra.run.dir=run"])
    gkb.app.main()
    out = capsys.readouterr().out
    ghost = next(line for line in out.splitlines() if line.strip().startswith("ghost"))
    assert "unavailable" in ghost and "nosuchengine" in ghost and "install:" not in ghost, ghost
    assert "(install: pip install hinted)" in out
    assert "plugin 'buggy' is broken: its gkb_backends() hook raised RuntimeError: bug" in out, out


def test_a_backend_without_its_sim_config_is_named_as_installed(tmp_path, monkeypatch, capsys):
    import sys

    import gkb.app

    plugins.register(_plugin(BackendSpec("ghost", load=lambda: _Dummy)), name="ghost-plugin")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["gkb", "+sim=ghost", "task=info", "hydra.run.dir=run"])
    with pytest.raises(SystemExit) as end:
        gkb.app.main()
    err = capsys.readouterr().err.strip()
    assert end.value.code == 2 and len(err.splitlines()) == 1, err
    assert "backend 'ghost' is installed but its plugin has no config sim/ghost.yaml" in err, err


def test_a_backend_whose_class_has_another_name_is_unavailable(no_installed_plugins):
    """+sim=NAME must run the backend NAME: a load function returning a class of another
    name (a copied plugin not renamed) makes the backend unavailable, saying so."""
    p = _plugin(BackendSpec("other", load=lambda: _Dummy))
    plugins.register(p, name="copy")
    try:
        with pytest.raises(BackendError, match=r"backend 'other' is unavailable \(the load function of plugin 'copy' "
                                               r"returned _Dummy, whose name is 'dummy', not the backend's name 'other'\)"):
            plugins.get_backend("other")
    finally:
        plugins.unregister(p)


def test_an_unknown_backend_named_like_a_broken_plugin_says_why(no_installed_plugins):
    mod = types.SimpleNamespace(gkb_backends=hookimpl(lambda: 1 / 0))
    plugins.register(mod, name="mysim")
    try:
        plugins.backends()
        with pytest.raises(BackendError, match=r"unknown backend 'mysim'.*\(plugin 'mysim' is broken: its gkb_backends\(\) "
                                               r"hook raised ZeroDivisionError"):
            plugins.get_backend("mysim")
    finally:
        plugins.unregister(mod)


def _installed_plugin(tmp_path, name: str, backend_body: str, sim_yaml: bool = True) -> dict:
    """A plugin ``name`` installed as a distribution in ``tmp_path`` (an entry point, as pip
    writes it), whose backend subclasses MuJoCo's with ``backend_body``; the environment that
    finds it."""
    import os
    import textwrap

    mod = tmp_path / "mods"
    (mod / "sim").mkdir(parents=True, exist_ok=True)
    if sim_yaml:
        (mod / "sim" / f"{name}.yaml").write_text(f"name: {name}\n")
    body = textwrap.indent(textwrap.dedent(backend_body), " " * 8)
    (mod / f"p_{name}.py").write_text(textwrap.dedent(f'''
        from gkb.plugins import BackendSpec, hookimpl

        def _load():
            from gkb_sim_mujoco.backend import MujocoSimulator

            class Mine(MujocoSimulator):
                name = "{name}"
        ''') + body + textwrap.dedent(f'''
            return Mine

        @hookimpl
        def gkb_backends():
            return [BackendSpec("{name}", load=_load)]

        @hookimpl
        def gkb_config_search_paths():
            return ["file://{mod}"]
        '''))
    dist = tmp_path / "site" / f"gkb_{name}-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: gkb-{name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[gkb.backends]\n{name} = p_{name}\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(mod),
                                                         os.environ.get("PYTHONPATH", "")])}


def test_an_exception_in_a_backend_is_one_line_naming_the_backend(tmp_path):
    """A third-party backend that raises something else than gkb's errors (its engine failed,
    its code has a bug): the run ends with one line naming the backend and where, exit 2."""
    import subprocess
    import sys

    env = _installed_plugin(tmp_path, "exploding", '''
        def execute(self, *a, **k):
            raise RuntimeError("engine exploded\\nin execute")
        ''')
    r = subprocess.run([sys.executable, "-m", "gkb", "+sim=exploding", "task=execute"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300, env=env)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("gkb: error: backend 'exploding' failed: RuntimeError: engine exploded in execute (at ")
    assert "p_exploding.py:" in lines[0], lines[0]


def test_info_says_when_sim_name_cannot_select_an_available_backend(tmp_path):
    import subprocess
    import sys

    env = _installed_plugin(tmp_path, "noyaml", "pass\n", sim_yaml=False)
    r = subprocess.run([sys.executable, "-m", "gkb", "task=info"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    assert "noyaml     available (but its plugin has no config sim/noyaml.yaml: +sim=noyaml cannot select it)" \
        in r.stdout, r.stdout
    assert "mujoco     available" in r.stdout and "cannot select" not in r.stdout.split("mujoco", 1)[1].splitlines()[0]
