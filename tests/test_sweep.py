"""Hydra sweeps over backends, end to end: the basic and the joblib launcher, and the
cross-simulator report the sweep callback writes."""

import json
import time

import pytest

from gkb.plugins import available_backends

from clihelp import gkb as run_gkb
from clihelp import one_line_error


def gkb(*args, cwd):
    return run_gkb(*args, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def two():
    avail = available_backends()
    assert len(avail) >= 2, f"a sweep needs two backends; installed: {avail}"
    prefer = [b for b in ("mujoco", "pybullet", "dart") if b in avail]
    return sorted(prefer[:2])


# a smaller set than the default's 24 grasps an object, to keep the test fast
SMALL = ["task=validate", "task.objects=[box,cylinder]", "task.per_object=3"]


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_a_two_backend_validate_sweep_writes_the_crossval_report(tmp_path, two, launcher):
    extra = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
    r = gkb("-m", f"+sim={','.join(two)}", *SMALL, *extra, "hydra.sweep.dir=sweep", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    pair = f"{two[0]}-{two[1]}"
    assert report["backends"] == two
    p = report["pairs"][pair]
    # the set is computed without a backend, and both start every grasp where it says
    assert p["grasps"] == 6 and p["different_start"] == 0
    assert 0.0 <= p["agreement"] <= 1.0
    assert set(report["held"]) == set(two) and all(h["grasps"] == 6 for h in report["held"].values())
    assert (tmp_path / "sweep" / "crossval.md").read_text().startswith("# Cross-simulator validation")
    assert "cross-simulator validation" in r.stdout
    starts = []
    for i in range(2):
        job = json.loads((tmp_path / "sweep" / str(i) / "validate.json").read_text())
        assert job["available"] and len(job["grasps"]) == 6
        assert sorted(g["kind"] for g in job["grasps"]) == ["palm"] * 4 + ["retreat"] * 2
        starts.append([g["start"] for g in job["grasps"]])
    assert starts[0] == starts[1]


def test_single_process_crossval_names_a_backend_that_is_not_installed(tmp_path, two, monkeypatch):
    """One of gkb's own backends that is not installed here (dart, its plugin blocked as if
    never installed) is named in the report, not dropped; a name that is no backend at all is
    a mistake (test_a_misspelt_backend_in_task_sims_is_a_one_line_error)."""
    monkeypatch.setenv("GKB_DISABLE_PLUGINS", "dart")
    other = next(b for b in two if b != "dart")
    r = gkb("task=crossval", f"task.sims=[{other},dart]", "task.objects=[box]", "task.per_object=2",
            "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads((tmp_path / "run" / "crossval.json").read_text())
    assert "dart" in report["unavailable"] and "unknown backend" in report["unavailable"]["dart"]
    assert "disabled by GKB_DISABLE_PLUGINS" in report["unavailable"]["dart"]
    assert "dart" in r.stdout
    r = gkb("task=crossval", "task.objects=[box]", "task.per_object=1", "hydra.run.dir=run2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]  # without task.sims: every backend, dart named as not run
    report = json.loads((tmp_path / "run2" / "crossval.json").read_text())
    assert "dart" in report["unavailable"] and "disabled by GKB_DISABLE_PLUGINS" in report["unavailable"]["dart"]


def test_a_run_that_validated_nothing_is_a_one_line_error(tmp_path):
    """Only an unknown backend asked for (a typo): nothing ran, exit 2, with a hint."""
    r = gkb("task=crossval", "task.sims=[mujoko]", "task.objects=[box]", "task.per_object=2",
            "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "task.sims: unknown backend 'mujoko' (did you mean 'mujoco'?)")
    r = gkb("default_sim=nosuch", "task=validate", "task.objects=[box]", "task.per_object=2",
            "hydra.run.dir=run2", cwd=tmp_path)
    one_line_error(r, "unknown backend 'nosuch'; installed: ")


def test_a_sweep_with_a_misspelt_backend_fails_that_job(tmp_path):
    """default_sim=NAME of no backend at all is that job's mistake (error.json, exit 2); the
    report still has the jobs that ran."""
    r = gkb("-m", "default_sim=mujoco,nosuch", "task=validate", "task.objects=[box]", "task.per_object=1",
            "hydra.sweep.dir=sweep", cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "1 job of the sweep failed" in r.stderr and "job 1 (default_sim=nosuch " in r.stderr
    assert "unknown backend 'nosuch'; installed: " in r.stderr
    assert json.loads((tmp_path / "sweep" / "1" / "error.json").read_text())["exit_code"] == 2
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    assert report["backends"] == ["mujoco"]


def test_a_sweep_in_which_no_job_ran_the_grasp_set_fails(tmp_path, monkeypatch):
    """Every backend one of gkb's own not installed here (blocked as if never installed):
    each job says so and the sweep, having validated nothing, exits 2."""
    monkeypatch.setenv("GKB_DISABLE_PLUGINS", "pybullet,dart")
    r = gkb("-m", "default_sim=pybullet,dart", "task=validate", "task.objects=[box]", "task.per_object=1",
            "hydra.sweep.dir=sweep", cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "gkb: error: no job of the sweep ran the grasp set: pybullet: unknown backend 'pybullet'" in r.stderr
    assert (tmp_path / "sweep" / "crossval.md").exists()


def test_an_engine_error_fails_the_grasp_not_the_run(two, monkeypatch):
    """A backend that raises while simulating one grasp reports that grasp as failed, not held."""
    from gkb.hands import get_hand
    from gkb.hold import HoldConfig
    from gkb.sim import Simulator
    from gkb.validation import DEFAULT_OBJECTS, build_objects, default_grasp_set, run_grasp_set

    hand = get_hand("barrett")
    objects = build_objects(DEFAULT_OBJECTS[:1], hand)
    cases = default_grasp_set(objects, per_object=3)
    calls = {"n": 0}
    real = Simulator.execute

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise RuntimeError("solver diverged")
        return real(self, *a, **k)

    monkeypatch.setattr(Simulator, "execute", flaky)
    run = run_grasp_set(two[0], hand, objects, cases, HoldConfig())
    bad = [g for g in run["grasps"] if g["failed_phase"] == "simulate"]
    assert len(run["grasps"]) == 3 and len(bad) == 1
    assert not bad[0]["held"] and "solver diverged" in bad[0]["reason"]


@pytest.fixture(scope="module")
def one_type_store(tmp_path_factory):
    """A store of one trained type (type3_metal_cylinder), for the grasp sweeps to copy."""
    d = tmp_path_factory.mktemp("kb")
    r = gkb("task=train", "train.only=[type3_metal_cylinder]", "store.path=kb.sqlite", "hydra.run.dir=train", cwd=d)
    assert r.returncode == 0, r.stderr[-3000:]
    return d / "kb.sqlite"


def mug_as(tmp_path, *names):
    import shutil

    from gkb.resources import assets_dir

    for name in names:
        shutil.copy(assets_dir() / "objects" / "novel" / "mug.obj", tmp_path / f"{name}.obj")


def test_jobs_learning_like_objects_side_by_side_found_one_type(tmp_path, one_type_store):
    """``gkb -m task=grasp object.mesh=a.obj,b.obj grasp.learn=true`` in two worker processes:
    the same mug twice makes one type of two objects, as one job after the other does (each job
    read the base before the other had written to it, and each founded a type of its own)."""
    import shutil
    import sqlite3

    shutil.copy(one_type_store, tmp_path / "kb.sqlite")
    mug_as(tmp_path, "a", "b")
    r = gkb("-m", "task=grasp", "object.mesh=a.obj,b.obj", "grasp.learn=true", "store.path=kb.sqlite",
            "task.picture=false", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "hydra.sweep.dir=sweep",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    learned = [json.loads((tmp_path / "sweep" / str(i) / "result.json").read_text())["learned"] for i in range(2)]
    assert sorted(L["action"] for L in learned) == ["joined", "new type"], learned
    assert learned[0]["type"] == learned[1]["type"]
    with sqlite3.connect(tmp_path / "kb.sqlite") as con:
        rows = con.execute("SELECT name, n_objects FROM types ORDER BY id").fetchall()
        runs = con.execute("SELECT task, source FROM runs WHERE task = 'grasp'").fetchall()
    assert [n for n, _ in rows] == ["type3_metal_cylinder", learned[0]["type"]] and rows[1][1] == 2, rows
    assert len(runs) == 1 and runs[0][1].endswith(f"{learned[0]['type']}.obj"), runs


def failed_sweep_line(r) -> str:
    """The sweep's last stderr line: the jobs that failed, one line, no traceback."""
    assert r.returncode == 2, (r.stdout[-2000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    return r.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_a_bad_mesh_fails_its_job_and_not_the_sweep(tmp_path, one_type_store, launcher):
    """One bad mesh among good ones: the other jobs run and keep their results, the bad job's
    error is in its directory and named at the end, and the sweep exits 2 (its job used to end
    the sweep: with the basic launcher the jobs after it never ran, with joblib the job beside
    it was cut off)."""
    extra = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
    mug_as(tmp_path, "good1", "good2")
    (tmp_path / "bad.stl").write_text("solid bad\nendsolid bad\n")
    r = gkb("-m", "task=grasp", "object.mesh=good1.obj,bad.stl,good2.obj", f"store.path={one_type_store}",
            "task.picture=false", *extra, "hydra.sweep.dir=sweep", cwd=tmp_path)
    line = failed_sweep_line(r)
    assert line.startswith("gkb: error: 1 job of the sweep failed") and "job 1 (" in line and "bad.stl" in line, line
    sweep = tmp_path / "sweep"
    for i in (0, 2):
        assert json.loads((sweep / str(i) / "result.json").read_text())["good"] is not None
    err = json.loads((sweep / "1" / "error.json").read_text())
    assert err["job"] == 1 and "bad.stl" in err["error"] and err["exit_code"] == 2
    assert not (sweep / "1" / "result.json").exists()


@pytest.mark.parametrize("task,bad,good", [("execute", "object.weight=-1", "object.weight=0.2"),
                                            ("show", "store.path=nosuch/kb.sqlite", "store.path=kb.sqlite")])
def test_any_tasks_job_with_bad_input_fails_alone(tmp_path, task, bad, good):
    """Every task, and the checks before a task runs: a bad job's one-line error is its own,
    the job after it still runs, and the sweep ends with one line and exit 2."""
    from gkb.store import GraspStore

    GraspStore(tmp_path / "kb.sqlite").close()  # the good job's store
    key = bad.split("=")[0]
    values = f"{bad.split('=', 1)[1]},{good.split('=', 1)[1]}"
    r = gkb("-m", f"task={task}", f"{key}={values}", "hydra.sweep.dir=sweep", cwd=tmp_path)
    line = failed_sweep_line(r)
    assert line.startswith("gkb: error: 1 job of the sweep failed") and "job 0 (" in line, line
    assert (tmp_path / "sweep" / "0" / "error.json").exists()
    assert not (tmp_path / "sweep" / "1" / "error.json").exists() and (tmp_path / "sweep" / "1").is_dir()


def test_a_validate_sweep_with_a_bad_job_reports_the_others_and_exits_2(tmp_path, two):
    """``task.objects=[box],[nosuch]``: the box jobs are compared, the others are named as
    failed in crossval.json with their error, and the sweep exits 2 (the bad job used to end
    the sweep before the report was written)."""
    r = gkb("-m", f"+sim={','.join(two)}", "task=validate", "task.per_object=2", "task.objects=[box],[nosuch]",
            "hydra.sweep.dir=sweep", cwd=tmp_path)
    line = failed_sweep_line(r)
    assert line.startswith("gkb: error: 2 jobs of the sweep failed") and "nosuch" in line, line
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    ok = [f"{b} (task.objects=[box])" for b in two]
    assert report["backends"] == ok and list(report["pairs"]) == ["-".join(ok)]
    bad = {f"{b} (task.objects=[nosuch])" for b in two}
    assert set(report["unavailable"]) == bad and all("nosuch" in v for v in report["unavailable"].values())
    assert len(report["grasp_sets"]) == 1 and report["grasp_sets"][0]["compared"]


def test_the_workers_started_at_the_sweeps_start_are_the_ones_its_jobs_run_in():
    """LauncherCallback starts joblib's workers while Hydra prepares the jobs; the launcher's
    own call (the same arguments) must reuse them, not start others."""
    import os

    from hydra_plugins.hydra_joblib_launcher.config import JobLibLauncherConf
    from joblib import Parallel, delayed
    from joblib.externals.loky import reusable_executor
    from omegaconf import OmegaConf

    import gkb.callbacks as cb

    conf = OmegaConf.create({"hydra": {"launcher": OmegaConf.structured(JobLibLauncherConf(n_jobs=2))},
                             "default_sim": "mujoco"})
    callback = cb.LauncherCallback()
    callback.on_multirun_start(conf)
    cb._warming.join(120)
    procs = dict(reusable_executor._executor._processes)
    pids = Parallel(**cb.LauncherCallback._joblib_args(conf))(delayed(os.getpid)() for _ in range(4))
    assert len(procs) == 2 and set(pids) <= set(procs)
    callback.on_multirun_end(conf)  # and the workers stop
    t = time.time()
    while any(p.is_alive() for p in procs.values()) and time.time() - t < 30:
        time.sleep(0.05)
    assert not any(p.is_alive() for p in procs.values())
