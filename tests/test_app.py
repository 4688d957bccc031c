"""The gkb command: configs, tasks, outputs and one-line errors for bad input."""

import json
import os
import subprocess
import sys

import pytest
import trimesh
from hydra import compose, initialize_config_dir

from gkb import app
from gkb.config import register_schema
from gkb.plugins import available_backends
from gkb.resources import conf_dir
from gkb.searchpath import register as register_search_path

from clihelp import gkb, one_line_error


@pytest.fixture(scope="module")
def backend():
    avail = available_backends()
    assert avail, "no backend installed: pip install -e ./plugins/sim_pybullet (or sim_mujoco, sim_dart)"
    return "pybullet" if "pybullet" in avail else avail[0]


def _compose(overrides):
    register_schema()
    register_search_path()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def test_default_config_composes_with_the_groups():
    cfg = _compose([])
    assert cfg.hand.name == "barrett" and cfg.object.shape == "box" and cfg.task.name == "main"  # plain gkb: the main job
    assert cfg.hold.timestep > 0 and cfg.get("sim") is None


def test_every_backend_contributes_its_sim_config():
    for name in available_backends():
        cfg = _compose([f"+sim={name}"])
        assert cfg.sim.name == name


def test_structured_config_rejects_a_wrong_type():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException) as e:
        _compose(["object.weight=heavy"])
    assert "object.weight" in str(e.value.__cause__)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["object.weight=heavy"], "object.weight=heavy: Value 'heavy'"),
        (["object.material=null"], "object.material=null"),
        (["seed=abc"], "seed=abc"),
        (["nosuch=1"], "+nosuch=1"),
        (["hand=nosuch"], "unknown hand config 'nosuch' (hand=nosuch); available: barrett"),
        (["task=nosuch"], "unknown task config 'nosuch'"),
        (["store.path=~/kb.sqlite"], "cannot parse the override 'store.path=~/kb.sqlite'"),
    ],
)
def test_a_config_hydra_rejects_is_one_line_and_exit_2(tmp_path, overrides, needle):
    """Hydra's own errors (composition, types, the override grammar) come out as gkb's."""
    one_line_error(gkb(*overrides, cwd=tmp_path), needle)


def test_info_lists_backends_hands_materials_objects(tmp_path):
    r = gkb("task=info", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for word in ("backends:", "barrett", "wood", "metal", "plastic", "glass", "box", "mug"):
        assert word in r.stdout
    for name in available_backends():
        assert f"{name}" in r.stdout
    r = gkb("task=info", "decompose.timeout_s=30", "hydra.run.dir=run", cwd=tmp_path)
    assert "decomposition: CoACD" in r.stdout and "and 30 s a mesh" in r.stdout
    d = json.loads((tmp_path / "run" / "info.json").read_text())["decomposition"]
    assert d["timeout_s"] == 30.0 and d["memory_gib"] > 0 and d["cache_dir"]


def test_execute_on_a_box_writes_result_json(tmp_path, backend):
    r = gkb(f"+sim={backend}", "task=execute", "object=box", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "epsilon" in r.stdout and "hold test" in r.stdout
    res = json.loads((tmp_path / "run" / "result.json").read_text())
    assert res["sim"] == backend and res["object"]["name"] == "box"
    assert res["epsilon"] > 0 and res["held"] is True
    assert len(res["contacts"]) >= 3 and len(res["grasp"]["X_OH"]) == 4


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["object.weight=-1"], "object.weight"),
        (["object.material=unobtanium"], "unknown material 'unobtanium'"),
        (["task.force=-5"], "task.force"),
        (["default_sim=nope"], "unknown backend 'nope'"),
        (["object=mesh", "object.mesh=/no/such/mesh.obj"], "mesh.obj"),
        (["task.spread=nan"], "task.spread must be an angle in [0.000, 3.142] rad"),
        (["task.spread=5"], "task.spread"),
        (["task.roll=nan"], "task.roll"),
        (["task.approach=[1,0]"], "task.approach must be a direction of 3"),
        (["task.approach=[0,0,0]"], "task.approach"),
        (["object.extents=[0.06,0.06]"], "object 'box': box extents must be 3 lengths"),
        (["object=mesh", "object.mesh=."], "is a directory"),
        (["object.weight=["], "cannot parse the override 'object.weight=['"),
        (["+sim=bullet"], "unknown backend 'bullet' (sim=bullet) (did you mean 'pybullet'?)"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, overrides, needle):
    r = gkb("task=execute", *overrides, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_a_mesh_in_millimetres_is_caught(tmp_path):
    mesh = trimesh.creation.cylinder(radius=40.0, height=150.0)  # a 150 m "mug"
    path = tmp_path / "mug_mm.stl"
    mesh.export(path)
    r = gkb("task=execute", "object=mesh", f"object.mesh={path}", cwd=tmp_path)
    assert r.returncode == 2 and "millimetres" in r.stderr and "mug_mm.stl" in r.stderr, r.stderr


@pytest.mark.parametrize("args", [("+sim=nope",), ("-m", "+sim=mujoco,nope", "task=info")])
def test_an_unknown_backend_choice_names_the_installed_ones(tmp_path, args):
    r = gkb(*args, cwd=tmp_path)
    one_line_error(r, "unknown backend 'nope' (sim=nope); installed: ")
    for name in available_backends():
        assert name in r.stderr


def test_a_text_file_named_as_a_mesh_is_not_a_mesh(tmp_path):
    (tmp_path / "notes.stl").write_text("not a mesh\n")
    one_line_error(gkb("task=execute", "object=mesh", "object.mesh=notes.stl", cwd=tmp_path),
                   "mesh 'notes.stl' has no faces: it is not a .stl mesh")


@pytest.mark.parametrize("args", [("task=execute", "object.weight=-1"), ("object.weight=heavy",)])
def test_verbose_shows_the_traceback_with_the_same_exit_code(tmp_path, args):
    r = gkb(*args, "hydra.verbose=true", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" in r.stderr, r.stderr


@pytest.mark.parametrize("sig, code, line", [("SIGINT", 130, "gkb: interrupted"), ("SIGTERM", 143, "gkb: terminated")])
def test_ctrl_c_ends_a_run_with_one_line(tmp_path, sig, code, line):
    """Ctrl-C, and SIGTERM as a batch scheduler or timeout sends it: one line, the shell's
    code of the signal, the store as before."""
    import signal
    import time

    def defaults():
        # the signals as a terminal or a scheduler delivers them, whatever this test runs under:
        # a child inherits an ignored or a blocked signal (a shell's background job ignores
        # SIGINT; joblib's resource tracker, started by an earlier test in this process, blocks
        # SIGINT and SIGTERM while it spawns), and gkb keeps an ignored one ignored
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})

    p = subprocess.Popen([sys.executable, "-m", "gkb", "task=train", "train.only=[type4_glass_box]",
                          "store.path=kb.sqlite", "train.progress=none"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=defaults)
    time.sleep(4.0)  # in the search by now (or still starting: either way the same end)
    p.send_signal(getattr(signal, sig))
    out, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert err.strip().splitlines()[-1] == line and "Traceback" not in err, err
    from gkb.store import GraspStore

    if (tmp_path / "kb.sqlite").exists():
        with GraspStore(tmp_path / "kb.sqlite") as store:
            assert store.types() == []  # the type was being trained: not stored half


def test_ctrl_c_inside_compiled_code_is_still_an_interrupt():
    from gkb.errors import is_interrupt as _is_interrupt

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:  # as numba's dispatcher reports it
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from ki
    except SystemError as exc:
        assert _is_interrupt(exc)
    assert not _is_interrupt(SystemError("a real error"))


def test_help_runs(tmp_path):
    r = gkb("--help", cwd=tmp_path)
    assert r.returncode == 0 and "task" in r.stdout


def test_joblibs_tracker_warnings_are_silenced_for_the_processes_a_run_starts(monkeypatch):
    from gkb import app

    monkeypatch.setenv("PYTHONWARNINGS", "error::DeprecationWarning")
    app._quiet_joblib_tracker()
    app._quiet_joblib_tracker()  # once only
    assert os.environ["PYTHONWARNINGS"] == f"error::DeprecationWarning,{app._TRACKER_WARNINGS}"


def test_a_disabled_backend_chosen_with_plus_sim_says_it_is_disabled(tmp_path, monkeypatch):
    """Its plugin puts sim/dart.yaml on Hydra's search path: blocked, Hydra finds no config,
    and the line says the variable blocks it, not only that dart is unknown."""
    monkeypatch.setenv("GKB_DISABLE_PLUGINS", "dart")
    one_line_error(gkb("+sim=dart", "task=info", cwd=tmp_path),
                   "unknown backend 'dart' (sim=dart); installed: ")
    r = gkb("+sim=dart", "task=info", cwd=tmp_path)
    assert "(plugin 'dart' is disabled by GKB_DISABLE_PLUGINS=dart)" in r.stderr
    r = gkb("task=info", cwd=tmp_path)  # and task=info says what is disabled, not only what is there
    assert r.returncode == 0 and "  disabled by GKB_DISABLE_PLUGINS: dart\n" in r.stdout


def test_help_says_what_gkb_is_and_its_tasks(tmp_path):
    r = gkb("--help", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("gkb: grasp planning with a grasping knowledge base")
    tasks = sorted(p.stem for p in (conf_dir() / "task").glob("*.yaml"))
    listed = r.stdout.split("Tasks (task=NAME):", 1)[1].split("\n\n", 1)[0]
    assert all(f"  {t} " in listed or f" {t} reads" in listed for t in tasks), listed
    assert "== Config groups ==" in r.stdout and "powered by Hydra" not in r.stdout


def test_flags_hydra_cannot_combine_are_a_one_line_error(tmp_path):
    one_line_error(gkb("-m", "+sim=mujoco,pybullet", "task=validate", "--cfg", "job", cwd=tmp_path),
                   "Only one of --run, --multirun, --cfg, --info and --shell_completion can be specified "
                   "(--cfg job shows one run's config: drop -m)")


def test_a_sweep_worker_that_died_ends_the_sweep_with_one_line(monkeypatch, capsys):
    """joblib's executor raises when a worker is killed (kill -9, out of memory): one line, no
    traceback, exit 1."""
    from joblib.externals.loky.process_executor import TerminatedWorkerError

    def dies():
        raise TerminatedWorkerError("A worker process managed by the executor was unexpectedly terminated. "
                                    "The exit codes of the workers are {SIGKILL(-9)}")

    monkeypatch.setattr(app, "_hydra_main", dies)
    monkeypatch.setattr(sys, "argv", ["gkb", "-m", "+sim=mujoco,pybullet", "hydra/launcher=joblib"])
    with pytest.raises(SystemExit) as e:
        app.main()
    err = capsys.readouterr().err
    assert e.value.code == 1 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("gkb: error: a worker process of the sweep died and the sweep stopped (A worker process "
                          "managed by the executor was unexpectedly terminated. The exit codes of the workers are "
                          "{SIGKILL(-9)}); the jobs that finished have their results in their directories")


def test_a_sim_config_that_names_no_backend_is_refused(tmp_path):
    """+sim=X whose yaml lacks 'name: X' ran the default backend with X's options."""
    (tmp_path / "conf" / "sim").mkdir(parents=True)
    (tmp_path / "conf" / "sim" / "noname.yaml").write_text("iterations: 30\n")
    one_line_error(gkb("+sim=noname", "task=info", f"hydra.searchpath=[file://{tmp_path / 'conf'}]", cwd=tmp_path),
                   "sim/noname.yaml must say which backend it configures ('name: noname' for backend noname's)")
    r = gkb("+sim.multiccd=false", "task=info", cwd=tmp_path)  # options of the default backend, no config chosen
    assert r.returncode == 0, r.stderr[-2000:]


def test_a_backend_option_without_its_backend_says_how_to_give_it(tmp_path):
    one_line_error(gkb("task=info", "sim.multiccd=false", cwd=tmp_path),
                   "a backend's options follow its choice: +sim=NAME sim.KEY=VALUE")
    # a sweep over backends composes its own config without one: ++sim.KEY=VALUE reaches every job
    one_line_error(gkb("-m", "+sim=mujoco,mujoco", "sim.multiccd=false", "task=info", cwd=tmp_path),
                   "in a sweep over backends (+sim=A,B) give a backend's options as ++sim.KEY=VALUE")
    r = gkb("-m", "+sim=mujoco,mujoco", "++sim.multiccd=false", "task=info", "hydra.sweep.dir=s", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
