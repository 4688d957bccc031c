"""The crossval report of a validate sweep: one run a job, named by its backend and what
tells it from the other jobs of that backend, compared only with the jobs that ran the same
grasp set; its markdown tables well-formed; and the task config checked before anything runs."""

import json
import os
import re
import time

import numpy as np
import pytest
from omegaconf import OmegaConf

from gkb.callbacks import CrossvalCallback
from gkb.errors import ConfigError
from gkb.resources import conf_dir
from gkb.validation import (DEFAULT_OBJECTS, build_objects, compare, default_grasp_set, format_table,
                            grasp_set_fingerprint, run_labels)

from clihelp import gkb, one_line_error


def grasp_set(seed=0, fingerprint=None):
    return {"fingerprint": fingerprint or f"fp-seed-{seed}", "hand": "barrett", "objects": ["box"], "per_object": 2,
            "seed": seed, "clearance": 0.001, "set": {}, "grasps": 2}


def record(sim, held, *, job, overrides, seed=0, start=0.0, grasps=None):
    """A job's validate.json: its backend, job number, overrides, grasp set and grasps."""
    kinds = ["palm", "palm", "retreat", "retreat"]
    X = np.eye(4)
    X[0, 3] = start  # another set's grasp of the same id starts elsewhere
    gs = [{"id": f"box-{i}", "kind": k, "start": X.tolist(), "held": h, "joints": [0.0] * 8, "epsilon": 0.1,
           "displacement": 0.001, "centroids": {"palm": [0.0, 0.0, 0.0]}}
          for i, (k, h) in enumerate(zip(kinds, held))] if grasps is None else grasps
    return {"hand": "barrett", "job": job, "overrides": overrides, "grasp_set": grasp_set(seed),
            "sim": sim, "available": True, "reason": "", "grasps": gs, "time_s": 1.0 + job}


def sweep(tmp_path, runs, started=True):
    """The crossval callback at the end of a sweep whose jobs wrote ``runs``."""
    cb = CrossvalCallback()
    cfg = OmegaConf.create({"task": {"name": "validate"}, "hydra": {"sweep": {"dir": str(tmp_path)}}})
    if started:
        cb._started = time.time()
    for r in runs:
        d = tmp_path / str(r["job"])
        d.mkdir(parents=True, exist_ok=True)
        (d / "validate.json").write_text(json.dumps(r))
    cb.on_multirun_end(cfg)
    return json.loads((tmp_path / "crossval.json").read_text()), (tmp_path / "crossval.md").read_text()


def cells(line: str) -> int:
    return len(re.split(r"(?<!\\)\|", line.strip())) - 2


def assert_tables_well_formed(md: str) -> int:
    """Every markdown table: a header, a separator and rows of the same number of columns."""
    tables, block = [], []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            block.append(line)
        elif block:
            tables.append(block)
            block = []
    for t in tables:
        assert len(t) >= 2, t  # a header and its separator (then the rows)
        assert re.fullmatch(r"\|(---\|)+", t[1]), t
        n = cells(t[0])
        assert n >= 1 and all(cells(l) == n for l in t), t
        assert all(cells(l) == n for l in t) and t[1].count("---") == n, t
    return len(tables)


def test_jobs_of_one_backend_on_different_seeds_are_two_runs_and_not_compared(tmp_path):
    """``gkb -m task=validate task.seed=0,1``: both jobs on mujoco, different grasp sets."""
    base = ["task=validate"]
    report, md = sweep(tmp_path, [
        record("mujoco", [True, True, False, False], job=0, overrides=base + ["task.seed=0"], seed=0),
        record("mujoco", [True, False, True, False], job=1, overrides=base + ["task.seed=1"], seed=1, start=0.5),
    ])
    names = ["mujoco (task.seed=0)", "mujoco (task.seed=1)"]
    assert report["backends"] == names
    assert report["pairs"] == {}  # grasps of different sets share ids, not poses
    assert list(report["held"]) == names and [h["held"] for h in report["held"].values()] == [2, 2]
    assert report["time_s"] == {names[0]: 1.0, names[1]: 2.0}
    assert [s["backends"] for s in report["grasp_sets"]] == [[names[0]], [names[1]]]
    assert not any(s["compared"] for s in report["grasp_sets"])
    assert report["grasp_set_differences"] == {"task.seed": [0, 1]}
    assert "mujoco-mujoco" not in md
    assert "2 different grasp sets" in md and "task.seed (0 / 1)" in md
    assert md.count("not compared") == 2
    assert assert_tables_well_formed(md) == 4  # pairs, held, per grasp of each set


def test_runs_with_other_hold_settings_are_other_sets_and_not_paired(tmp_path):
    """``gkb -m +sim=pybullet,mujoco task=validate hold.max_displacement=0.0005,0.01``: the
    verdicts of one setting are compared with each other, not with the other setting's; the
    report says the sets differ in that setting."""
    def run(sim, job, limit, held):
        r = record(sim, held, job=job, overrides=[f"+sim={sim}", f"hold.max_displacement={limit}"])
        r["grasp_set"] = {**grasp_set(), "fingerprint": f"fp-{limit}", "hold": {"max_displacement": limit}}
        return r

    report, md = sweep(tmp_path, [run("pybullet", 0, 0.0005, [False] * 4), run("mujoco", 1, 0.0005, [False] * 4),
                                  run("pybullet", 2, 0.01, [True] * 4), run("mujoco", 3, 0.01, [True] * 4)])
    assert len(report["grasp_sets"]) == 2 and all(s["compared"] for s in report["grasp_sets"])
    assert all(len(s["pairs"]) == 1 for s in report["grasp_sets"])
    assert all(p["agreement"] == 1.0 for p in report["pairs"].values())
    assert report["grasp_set_differences"] == {"hold.max_displacement": [0.0005, 0.01]}


def test_two_jobs_of_one_backend_on_one_set_are_compared_by_job(tmp_path):
    """``gkb -m +sim=mujoco,mujoco task=validate``: the same overrides, the same set."""
    ov = ["+sim=mujoco", "task=validate"]
    report, md = sweep(tmp_path, [record("mujoco", [True, True, False, False], job=0, overrides=ov),
                                  record("mujoco", [True, True, True, False], job=1, overrides=ov)])
    names = ["mujoco (job 0)", "mujoco (job 1)"]
    assert report["backends"] == names and list(report["held"]) == names
    p = report["pairs"]["mujoco (job 0)-mujoco (job 1)"]
    assert p["grasps"] == 4 and p["agreement"] == 0.75 and p["disagreements"] == ["box-2"]
    assert p["backends"] == names
    assert "compared pair by pair" in md
    assert_tables_well_formed(md)


def test_a_backend_and_seed_sweep_compares_the_backends_within_each_seed(tmp_path):
    """``gkb -m +sim=pybullet,mujoco task=validate task.seed=0,1``: four jobs, two sets."""
    runs = [record(sim, [True, True, False, False], job=j, overrides=[f"+sim={sim}", "task=validate", f"task.seed={s}"],
                   seed=s, start=0.5 * s)
            for j, (sim, s) in enumerate([("pybullet", 0), ("pybullet", 1), ("mujoco", 0), ("mujoco", 1)])]
    runs[3]["grasps"][3]["held"] = True
    report, md = sweep(tmp_path, runs)
    assert sorted(report["pairs"]) == ["mujoco (task.seed=0)-pybullet (task.seed=0)",
                                       "mujoco (task.seed=1)-pybullet (task.seed=1)"]
    assert report["pairs"]["mujoco (task.seed=0)-pybullet (task.seed=0)"]["agreement"] == 1.0
    assert report["pairs"]["mujoco (task.seed=1)-pybullet (task.seed=1)"]["agreement"] == 0.75
    assert [s["compared"] for s in report["grasp_sets"]] == [True, True]
    assert len(report["held"]) == 4
    assert_tables_well_formed(md)


def test_the_plain_backend_sweep_keeps_its_report(tmp_path):
    """``gkb -m +sim=pybullet,dart,mujoco task=validate``: backends by name, one pair each."""
    runs = [record(sim, held, job=j, overrides=[f"+sim={sim}", "task=validate"])
            for j, (sim, held) in enumerate([("pybullet", [True, True, False, False]),
                                             ("dart", [True, True, True, False]),
                                             ("mujoco", [True, True, False, False])])]
    report, md = sweep(tmp_path, runs)
    assert report["backends"] == ["pybullet", "dart", "mujoco"]
    assert list(report["pairs"]) == ["dart-mujoco", "dart-pybullet", "mujoco-pybullet"]
    assert report["pairs"]["dart-mujoco"]["agreement"] == 0.75
    assert report["pairs"]["mujoco-pybullet"]["agreement"] == 1.0
    assert report["pairs"]["dart-pybullet"]["agreement_by_kind"] == {"palm": 1.0, "retreat": 0.5}
    assert set(report["held"]) == {"pybullet", "dart", "mujoco"} and report["held"]["dart"]["fraction"] == 0.75
    assert set(report["grasps"]["box-2"]) == {"pybullet", "dart", "mujoco"}
    assert md.startswith("# Cross-simulator validation") and "| dart-mujoco | 4 | 75 % |" in md
    assert "grasp set" not in md.split("## Per grasp")[0].split("\n\n", 2)[2]  # no set column for one set
    assert_tables_well_formed(md)


def test_an_earlier_sweeps_job_in_the_sweep_dir_is_left_out(tmp_path):
    old = tmp_path / "2"
    old.mkdir()
    (old / "validate.json").write_text(json.dumps(record("mujoco", [False] * 4, job=2, overrides=["+sim=mujoco"])))
    os.utime(old / "validate.json", (time.time() - 3600, time.time() - 3600))
    report, _ = sweep(tmp_path, [record("pybullet", [True] * 4, job=0, overrides=["+sim=pybullet"]),
                                 record("mujoco", [True] * 4, job=1, overrides=["+sim=mujoco"])])
    assert report["backends"] == ["pybullet", "mujoco"] and list(report["pairs"]) == ["mujoco-pybullet"]


def test_a_sweep_run_again_at_once_into_its_directory_leaves_the_earlier_jobs_out(tmp_path):
    """An earlier sweep's job files written a moment before this sweep started (a script
    running two sweeps back to back: within any margin of file times) are left out, its
    error.json too: what the sweep found at its start is not its own."""
    cb = CrossvalCallback()
    cfg = OmegaConf.create({"task": {"name": "validate"}, "hydra": {"sweep": {"dir": str(tmp_path)}}})
    (tmp_path / "multirun.yaml").write_text("{}")
    for job, sim in ((0, "pybullet"), (1, "mujoco"), (2, "dart")):  # the earlier sweep's three jobs
        (tmp_path / str(job)).mkdir()
        (tmp_path / str(job) / "validate.json").write_text(json.dumps(record(sim, [False] * 4, job=job,
                                                                             overrides=[f"+sim={sim}"])))
    (tmp_path / "2" / "error.json").write_text(json.dumps({"job": 2, "overrides": ["+sim=dart"], "error": "old",
                                                           "exit_code": 2}))
    cb.on_multirun_start(OmegaConf.create({"task": {"name": "other"}, "hydra": {"sweep": {"dir": str(tmp_path)}}}))
    for job, sim in ((0, "dart"), (1, "pybullet")):  # this sweep's two jobs, in the same job folders
        (tmp_path / str(job) / "validate.json").write_text(json.dumps(record(sim, [True] * 4, job=job,
                                                                             overrides=[f"+sim={sim}"])))
    cb.on_multirun_end(cfg)  # no SystemExit: the earlier sweep's error is not this one's
    report = json.loads((tmp_path / "crossval.json").read_text())
    assert sorted(report["backends"]) == ["dart", "pybullet"] and list(report["pairs"]) == ["dart-pybullet"]


def test_a_sweep_that_starts_removes_the_earlier_sweeps_report(tmp_path):
    """Interrupted, a sweep run again into its directory would leave the earlier sweep's
    crossval.md beside its own jobs; a sweep whose config is refused keeps it."""
    from hydra import compose, initialize_config_dir

    from gkb.config import register_schema
    from gkb.resources import conf_dir

    register_schema()
    for name in ("crossval.md", "crossval.json"):
        (tmp_path / name).write_text("the earlier sweep's")
    with initialize_config_dir(config_dir=str(conf_dir()), version_base=None):
        bad = compose("config", overrides=["task=validate", "task.per_object=0", f"hydra.sweep.dir={tmp_path}"],
                      return_hydra_config=True)
        good = compose("config", overrides=["task=validate", "task.objects=[box]", f"hydra.sweep.dir={tmp_path}"],
                       return_hydra_config=True)
    with pytest.raises(SystemExit):
        CrossvalCallback().on_multirun_start(bad)
    assert (tmp_path / "crossval.md").exists() and (tmp_path / "crossval.json").exists()
    CrossvalCallback().on_multirun_start(good)
    assert not (tmp_path / "crossval.md").exists() and not (tmp_path / "crossval.json").exists()


def test_the_tables_are_well_formed_without_grasps_or_runs(tmp_path):
    """No grasps (no kinds of grasp), a backend that did not run: still one column count."""
    empty = record("mujoco", [], job=0, overrides=["+sim=mujoco"], grasps=[])
    gone = {**record("pybullet", [], job=1, overrides=["+sim=pybullet"]), "available": False,
            "reason": "not installed", "grasps": []}
    report, md = sweep(tmp_path, [empty, gone])
    assert report["unavailable"] == {"pybullet": "not installed"}
    assert "| backend | held | time (s) |" in md
    assert assert_tables_well_formed(md) == 3
    assert_tables_well_formed(format_table(compare([gone])))


def test_labels_tell_the_jobs_of_one_backend_apart():
    def r(sim, job, *ov):
        return {"sim": sim, "job": job, "overrides": list(ov)}

    assert run_labels([r("mujoco", 0, "+sim=mujoco", "sim.multiccd=false"), r("mujoco", 1, "+sim=mujoco",
                                                                              "sim.multiccd=true"),
                       r("dart", 2, "+sim=dart")]) == \
        ["mujoco (sim.multiccd=false)", "mujoco (sim.multiccd=true)", "dart"]
    assert run_labels([r("mujoco", 0, "a=1"), r("mujoco", 1, "a=1"), r("mujoco", 2, "a=2")]) == \
        ["mujoco (a=1, job 0)", "mujoco (a=1, job 1)", "mujoco (a=2)"]
    assert run_labels([{"sim": "a"}, {"sim": "a"}]) == ["a (run 1)", "a (run 2)"]


def test_the_fingerprint_is_the_set(hand):
    objects = build_objects(DEFAULT_OBJECTS[:1], hand)
    a = grasp_set_fingerprint(objects, default_grasp_set(objects, 2, seed=0, hand=hand), hand)
    assert a == grasp_set_fingerprint(objects, default_grasp_set(objects, 2, seed=0, hand=hand), hand)
    assert a != grasp_set_fingerprint(objects, default_grasp_set(objects, 2, seed=1, hand=hand), hand)
    assert a != grasp_set_fingerprint(objects, default_grasp_set(objects, 3, seed=0, hand=hand), hand)
    held_so = grasp_set_fingerprint(objects, default_grasp_set(objects, 2, seed=0, hand=hand), hand,
                                    {"max_displacement": 0.01})
    assert held_so != a and held_so != grasp_set_fingerprint(
        objects, default_grasp_set(objects, 2, seed=0, hand=hand), hand, {"max_displacement": 0.0005})


# ----------------------------------------------------------------------------------------
# The task config


def task_cfg(name="validate", **task):
    base = OmegaConf.load(conf_dir() / "task" / f"{name}.yaml")
    for k, v in task.items():
        OmegaConf.update(base, k, v, force_add=True)
    return OmegaConf.create({"task": base, "hand": {"name": "barrett"}, "cache_dir": None})


@pytest.mark.parametrize("key, value, needle", [
    ("per_object", 0, "task.per_object"),
    ("per_object", -3, "task.per_object"),
    ("per_object", 2.5, "task.per_object"),
    ("seed", -1, "task.seed"),
    ("seed", "one", "task.seed"),
    ("clearance", float("nan"), "task.clearance"),
    ("objects", [], "task.objects"),
    ("objects", ["box", "box"], "task.objects lists box"),
    ("objects", ["no_such_object"], "no_such_object"),
    ("set.retreat_step", float("nan"), "task.set.retreat_step"),
    ("set.rolls_deg", 45.0, "task.set.rolls_deg"),
    ("set.spreads_deg", [0.0, 200.0], "task.set.spreads_deg"),
    ("set.force_range", [5.0], "task.set.force_range"),
    ("set.max_steps", 0, "task.set.max_steps"),
    ("set.edges", "yes", "task.set.edges"),
    ("set.no_such_key", 1, "no_such_key"),
])
def test_impossible_task_values_are_config_errors(key, value, needle):
    from gkb.tasks.validate import check_task

    for name in ("validate", "crossval"):
        with pytest.raises(ConfigError, match=re.escape(needle)):
            check_task(task_cfg(name, **{key: value}))


def test_the_default_task_configs_pass_and_crossval_sims_are_checked():
    from gkb.tasks.validate import check_task

    check_task(task_cfg("validate"))
    check_task(task_cfg("crossval"))
    check_task(task_cfg("crossval", sims=["mujoco"], **{"set.min_support": float("-inf")}))
    for sims, needle in (([], "task.sims"), (["mujoco", "mujoco"], "task.sims lists mujoco")):
        with pytest.raises(ConfigError, match=re.escape(needle)):
            check_task(task_cfg("crossval", sims=sims))


def test_grasps_a_backend_could_not_simulate_are_named_with_their_reason_not_dropped(tmp_path):
    ok = record("pybullet", [True, False, True, False], job=0, overrides=["+sim=pybullet"])
    bad = record("mujoco", [False] * 4, job=1, overrides=["+sim=mujoco"])
    for g in bad["grasps"]:
        g.update(failed=True, failed_phase="load", start=None, epsilon=0.0, centroids={},
                 reason="cannot load the object: mujoco: cannot compile the model of object 'box'")
    report, md = sweep(tmp_path, [ok, bad])
    assert report["held"]["mujoco"]["not_simulated"] == 4
    p = report["pairs"]["mujoco-pybullet"]
    assert p["grasps"] == 0 and p["not_simulated"] == 4 and p["agreement"] is None
    g = report["grasps"]["box-0"]["mujoco"]
    assert g["failed"] and g["failed_phase"] == "load" and "cannot compile" in g["reason"]
    assert md.count("WARNING: mujoco could not simulate 4 of its 4 grasps") == 1
    rows = [line.strip("|").split(" | ") for line in md.splitlines() if line.startswith("| box-")]
    assert len(rows) == 4 and all(r[-1].strip().startswith("failed: cannot load the object") for r in rows), rows
    assert_tables_well_formed(md)


def test_grasps_touching_nothing_in_both_backends_are_pointed_out(tmp_path):
    a = record("pybullet", [False] * 4, job=0, overrides=["+sim=pybullet"])
    b = record("mujoco", [False] * 4, job=1, overrides=["+sim=mujoco"])
    for g in a["grasps"][:3] + b["grasps"][:3]:
        g["centroids"] = {}
    report, md = sweep(tmp_path, [a, b])
    assert report["pairs"]["mujoco-pybullet"]["touching_nothing"] == 3
    assert report["pairs"]["mujoco-pybullet"]["agreement_touching"] == 1.0
    assert "in 3 of the 4 grasps compared the hand touched nothing in both backends" in md
    assert "the others agree on 100 %" in md


def test_task_objects_take_a_mesh_path_a_mapping_or_a_config_on_the_search_path(tmp_path):
    import trimesh

    from gkb.tasks.validate import check_task

    mesh = tmp_path / "pebble.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=30.0).export(mesh)  # millimetres
    (tmp_path / "object").mkdir()
    (tmp_path / "object" / "stone.yaml").write_text(f"name: stone\nshape: mesh\nmesh: {mesh}\nscale: 0.001\n"
                                                    "material: stone\nweight: null\n")
    cfg = task_cfg("crossval", objects=["box", str(mesh), {"mesh": str(mesh), "scale": 0.001, "name": "p2"}])
    with pytest.raises(ConfigError, match="task.objects: two objects are named pebble"):  # both after the file
        check_task(task_cfg("crossval", objects=[str(mesh), {"mesh": str(mesh)}]))
    specs = check_task(cfg)
    assert specs[0].name == "box" and specs[1].mesh == str(mesh) and specs[1].material == "plastic"
    assert (specs[2].name, specs[2].scale) == ("p2", 0.001)
    with pytest.raises(ConfigError, match="'stone' is no object config"):
        check_task(task_cfg("crossval", objects=["stone"]))


def test_validation_runs_the_command_lines_mesh_and_configs_on_the_search_path(tmp_path):
    import trimesh

    mesh = tmp_path / "pebble.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=0.03).export(mesh)
    (tmp_path / "mine" / "object").mkdir(parents=True)
    (tmp_path / "mine" / "object" / "stone.yaml").write_text("name: stone\nshape: mesh\nmesh: ../../pebble.stl\n"
                                                             "material: wood\nweight: 0.1\n")  # from its folder
    r = gkb("task=crossval", "task.sims=[mujoco]", f"object.mesh={mesh}", "task.per_object=2",
            "hydra.run.dir=run1", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads((tmp_path / "run1" / "crossval.json").read_text())
    assert {g.rsplit("-", 1)[0] for g in report["grasps"]} == {"pebble"}, "the command line's mesh alone"
    r = gkb("task=crossval", "task.sims=[mujoco]", "task.objects=[stone,box]", "task.per_object=2",
            f"hydra.searchpath=[file://{tmp_path / 'mine'}]", "hydra.run.dir=run2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    report = json.loads((tmp_path / "run2" / "crossval.json").read_text())
    assert {g.rsplit("-", 1)[0] for g in report["grasps"]} == {"stone", "box"}
    # selected as the run's object (object=stone), its mesh is still taken from its folder
    r = gkb("task=execute", "object=stone", f"hydra.searchpath=[file://{tmp_path / 'mine'}]", "hydra.run.dir=run3",
            cwd=tmp_path / "mine")
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "mine" / "run3" / "result.json").read_text())["object"]["name"] == "stone"


@pytest.mark.parametrize("args", [["-m", "+sim=pybullet,mujoco", "task=validate", "hydra.sweep.dir=sweep"],
                                  ["-m", "task=validate", "task.seed=0,1", "hydra.sweep.dir=sweep"],
                                  ["task=crossval", "task.sims=[mujoco]", "hydra.run.dir=sweep"]])
def test_no_grasps_an_object_is_a_one_line_error_before_anything_runs(tmp_path, args):
    r = gkb(*args, "task.per_object=0", cwd=tmp_path)
    one_line_error(r, "task.per_object must be an integer >= 1")
    assert not list(tmp_path.glob("**/validate.json")) and not list(tmp_path.glob("**/crossval.*"))


# ----------------------------------------------------------------------------------------
# End to end, on the default backend (a tiny set)


def test_a_seed_sweep_on_one_backend_reports_each_job(tmp_path):
    r = gkb("-m", "task=validate", "task.seed=0,1", "task.objects=[box]", "task.per_object=2",
            "hydra.sweep.dir=sweep", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = [json.loads((tmp_path / "sweep" / str(i) / "validate.json").read_text()) for i in range(2)]
    assert [j["job"] for j in jobs] == [0, 1] and "task.seed=1" in jobs[1]["overrides"]
    assert [j["grasp_set"]["seed"] for j in jobs] == [0, 1]
    assert jobs[0]["grasp_set"]["fingerprint"] != jobs[1]["grasp_set"]["fingerprint"]
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    sim = jobs[0]["sim"]
    assert report["backends"] == [f"{sim} (task.seed=0)", f"{sim} (task.seed=1)"]
    assert report["pairs"] == {} and len(report["held"]) == 2
    md = (tmp_path / "sweep" / "crossval.md").read_text()
    assert "not compared" in md and "task.seed (0 / 1)" in md
    assert_tables_well_formed(md)
    # each job's line names what the sweep sweeps, not the overrides the jobs share
    lines = [l for l in r.stdout.splitlines() if l.startswith("gkb validate: ")]
    assert [l.split(":")[1] for l in lines] == [f" {sim} (task.seed=0)", f" {sim} (task.seed=1)"], lines


def test_two_jobs_of_one_backend_on_one_set_agree(tmp_path):
    r = gkb("-m", "+sim=mujoco,mujoco", "task=validate", "task.objects=[box]", "task.per_object=2",
            "hydra.sweep.dir=sweep", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = [json.loads((tmp_path / "sweep" / str(i) / "validate.json").read_text()) for i in range(2)]
    assert jobs[0]["grasp_set"]["fingerprint"] == jobs[1]["grasp_set"]["fingerprint"]
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    assert report["backends"] == ["mujoco (job 0)", "mujoco (job 1)"] and len(report["held"]) == 2
    p = report["pairs"]["mujoco (job 0)-mujoco (job 1)"]
    assert p["grasps"] == 2 and p["different_start"] == 0 and p["agreement"] == 1.0  # one engine, one result
    assert_tables_well_formed((tmp_path / "sweep" / "crossval.md").read_text())


def test_a_sweep_finds_object_configs_on_the_search_path(tmp_path):
    """The sweep's check before any job runs looks where the jobs do: hydra.searchpath too."""
    (tmp_path / "myconf" / "object").mkdir(parents=True)
    (tmp_path / "myconf" / "object" / "my_part.yaml").write_text(
        "name: my_part\nshape: box\nextents: [0.05, 0.05, 0.12]\nweight: 0.2\nmaterial: wood\n")
    r = gkb("-m", "+sim=mujoco", "task=validate", "task.objects=[my_part]", "task.per_object=1",
            f"hydra.searchpath=[file://{tmp_path / 'myconf'}]", "hydra.sweep.dir=sweep", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    job = json.loads((tmp_path / "sweep" / "0" / "validate.json").read_text())
    assert job["grasp_set"]["objects"] == ["my_part"] and job["available"]


def test_a_sweep_over_a_backend_option_records_each_jobs_options(tmp_path):
    r = gkb("-m", "+sim=mujoco", "sim.damping=0.04,0.06", "task=validate", "task.objects=[box]",
            "task.per_object=1", "hydra.sweep.dir=sweep", cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = [json.loads((tmp_path / "sweep" / str(i) / "validate.json").read_text()) for i in range(2)]
    assert [j["sim_options"]["damping"] for j in jobs] == [0.04, 0.06]
    assert all("name" not in j["sim_options"] and j["sim_options"]["kp"] > 0 for j in jobs)
    report = json.loads((tmp_path / "sweep" / "crossval.json").read_text())
    assert report["backends"] == ["mujoco (sim.damping=0.04)", "mujoco (sim.damping=0.06)"]


def test_the_sweeps_start_is_read_on_the_file_systems_clock(tmp_path):
    """A file server's clock behind this machine's: the sweep's jobs wrote validate.json
    'before' the callback's own start time, but after Hydra's multirun.yaml of this sweep,
    which is what tells this sweep's jobs from an earlier one's."""
    back = time.time() - 600  # the server's clock, ten minutes behind
    (tmp_path / "multirun.yaml").write_text("hydra: {}\n")
    os.utime(tmp_path / "multirun.yaml", (back, back))
    cb = CrossvalCallback()
    cb._started = time.time()
    cfg = OmegaConf.create({"task": {"name": "validate"}, "hydra": {"sweep": {"dir": str(tmp_path)}}})
    for r in (record("pybullet", [True] * 4, job=0, overrides=["+sim=pybullet"]),
              record("mujoco", [True] * 4, job=1, overrides=["+sim=mujoco"])):
        d = tmp_path / str(r["job"])
        d.mkdir()
        (d / "validate.json").write_text(json.dumps(r))
        os.utime(d / "validate.json", (back + 5, back + 5))
    cb.on_multirun_end(cfg)
    report = json.loads((tmp_path / "crossval.json").read_text())
    assert report["backends"] == ["pybullet", "mujoco"] and list(report["pairs"]) == ["mujoco-pybullet"]


def test_a_job_that_failed_is_named_in_the_report_and_fails_the_sweep(tmp_path):
    """A job that failed before its grasp set (its error.json, no validate.json) is a run not
    run, with its error, in no grasp set; the others are compared; the sweep exits 2."""
    (tmp_path / "2").mkdir()
    (tmp_path / "2" / "error.json").write_text(json.dumps({
        "job": 2, "overrides": ["+sim=dart", "task=validate"], "error": "task.objects: no object config 'x'",
        "exit_code": 2}))
    with pytest.raises(SystemExit) as exc:
        sweep(tmp_path, [record("mujoco", [True, True, False, False], job=0, overrides=["+sim=mujoco"]),
                         record("pybullet", [True, False, False, False], job=1, overrides=["+sim=pybullet"])])
    assert exc.value.code == 2
    report = json.loads((tmp_path / "crossval.json").read_text())
    assert report["backends"] == ["mujoco", "pybullet"] and list(report["pairs"]) == ["mujoco-pybullet"]
    assert report["unavailable"] == {"dart": "failed: task.objects: no object config 'x'"}
    assert len(report["grasp_sets"]) == 1 and report["grasp_sets"][0]["compared"]
    md = (tmp_path / "crossval.md").read_text()
    assert "not run: dart: failed: task.objects" in md
    assert_tables_well_formed(md)


def test_crossval_runs_the_chosen_backend_with_its_options(tmp_path):
    """task=crossval with +sim=NAME sim.KEY=VALUE: that backend runs with its options (a bad one
    is refused as in task=validate), the other backends with their defaults."""
    r = gkb("+sim=mujoco", "sim.iterations=-5", "task=crossval", "task.sims=[mujoco]", "task.per_object=1",
            "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "sim.iterations must be an integer >= 1")


def test_grasps_that_started_elsewhere_in_one_backend_are_named_not_dropped_silently(tmp_path):
    """A grasp whose free start differs between two backends is left out of their pair, and
    the report's notes say how many (the table's grasp count alone would not tell why)."""
    moved = record("mujoco", [True] * 4, job=1, overrides=["+sim=mujoco"])
    moved["grasps"][0]["start"] = np.eye(4).tolist()
    moved["grasps"][0]["start"][0][3] = 0.01  # 10 mm further back
    report, md = sweep(tmp_path, [record("pybullet", [True] * 4, job=0, overrides=["+sim=pybullet"]), moved])
    assert report["pairs"]["mujoco-pybullet"]["different_start"] == 1
    assert "note: mujoco-pybullet: 1 grasps started from another free start" in md


def test_a_misspelt_backend_in_task_sims_is_a_one_line_error(tmp_path):
    """task.sims=[mujoco,mujuco]: a name no plugin registers (and none of gkb's own backends,
    which the report names as not installed where they are not) ends the run before it runs."""
    r = gkb("task=crossval", "task.sims=[mujoco,mujuco]", "task.per_object=1", "hydra.run.dir=run", cwd=tmp_path)
    one_line_error(r, "task.sims: unknown backend 'mujuco'")
    assert not (tmp_path / "run" / "crossval.json").exists()
