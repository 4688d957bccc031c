"""Values of the grasp and training settings that no run could use are one-line errors."""

from __future__ import annotations

import pytest

from gkb.errors import ConfigError
from gkb.novel import GraspSettings
from gkb.train import check_seeding


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf"), "high"])
def test_a_negative_or_non_finite_epsilon_threshold_is_refused(value):
    with pytest.raises(ConfigError, match="grasp.epsilon_threshold must be a number >= 0 or null"):
        GraspSettings(epsilon_threshold=value).validate()
    GraspSettings(epsilon_threshold=None).validate()
    GraspSettings(epsilon_threshold=0.0).validate()


def test_a_bad_join_threshold_is_named_as_a_threshold():
    with pytest.raises(ConfigError) as err:
        check_seeding(None, {"length": -1})
    assert str(err.value) == "train.thresholds.length: must be a finite number >= 0, not -1"
    with pytest.raises(ConfigError, match="train.ranges.length: range 'length'"):
        check_seeding({"length": -1}, None)


def test_two_runs_started_together_get_their_own_directories(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "gkb", "task=info"]
    runs = [subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(2)]
    assert [p.wait(timeout=120) for p in runs] == [0, 0]
    assert len([d for d in (tmp_path / "outputs").glob("*/*") if (d / "info.json").is_file()]) == 2


def test_an_obstacle_mesh_in_millimetres_names_the_obstacles_scale(tmp_path):
    import trimesh

    from gkb.catalog import ObjectSpec, build_object
    from gkb.errors import MeshError
    from gkb.hands import get_hand
    from gkb.tasks.grasp import build_scene

    hand = get_hand("barrett")
    obj = build_object(ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], material="wood", weight=0.3),
                       hand)
    trimesh.creation.box(extents=[60.0, 60.0, 60.0]).export(tmp_path / "crate_mm.stl")
    with pytest.raises(MeshError) as err:
        build_scene(obj, None, [{"name": "crate", "mesh": str(tmp_path / "crate_mm.stl"), "pose": {"xyz": [0, 0.2, 0]}}],
                    support=False, support_extents=None, hand=hand)
    msg = str(err.value)
    assert msg.startswith("task.obstacles[0] (crate): mesh 'crate_mm.stl' is "), msg
    assert "scale: 0.001" in msg and "object.scale" not in msg, msg


def test_an_omegaconf_error_inside_a_task_is_a_bug_with_its_traceback(tmp_path, monkeypatch):
    """Only the command line's config gets the one-line treatment: the same kind of error
    raised by a task's own code is gkb's bug and keeps its traceback."""
    import sys

    from omegaconf.errors import ConfigKeyError

    import gkb.app
    import gkb.tasks

    def broken(cfg):
        raise ConfigKeyError("Key 'nosuch' is not in struct")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(gkb.tasks, "run_task", broken)
    monkeypatch.setattr(sys, "argv", ["gkb", "task=info"])
    with pytest.raises(ConfigKeyError):
        gkb.app.main()
    monkeypatch.setattr(sys, "argv", ["gkb", "task=info", "nosuch=1"])
    with pytest.raises(SystemExit) as end:  # the command line's: one line, exit 2
        gkb.app.main()
    assert end.value.code == 2


def test_the_grasp_tasks_base_is_opened_read_only_unless_it_learns(tmp_path):
    """Grasping without learning reads the store read-only (nothing can be written through
    it); learning opens it for writing, and checks first that the writes would succeed."""
    from gkb.store import GraspStore, StoreError
    from gkb.tasks.grasp import open_base
    from test_store_input import make_type

    path = tmp_path / "kb.sqlite"
    with GraspStore(path) as s:
        s.add_type(make_type(0))
    with open_base(path) as store:
        assert store.readonly
        with pytest.raises(StoreError, match="read-only"):
            store.add_type(make_type(1))
    with open_base(path, write=True) as store:
        assert not store.readonly and store.add_type(make_type(1)) == 2


# Each had been a traceback, silently taken (grasp.learn=abc learned into the store), or an
# error that named no key; each is now one line naming the key, exit 2, before anything runs.
CLI_VALUES = [
    (["+typo=1"], "unknown config key typo (+typo=... adds it"),
    (["+search.typo=1"], "unknown config key search.typo"),
    (["+hold.typo=1"], "unknown config key hold.typo"),
    (["+train.cluster.typo=1"], "unknown config key train.cluster.typo"),
    (["+task.typo=1"], "unknown config key task.typo"),
    (["+store.typo=1"], "unknown config key store.typo"),
    (["task.hold=abc"], "task.hold must be true or false"),
    (["train.only=1"], "train.only must be a name or a list of names"),
    (["train.seed=-1"], "train.seed must be a whole number >= 0"),
    (["train.log_every_s=inf"], "train.log_every_s must be a finite number > 0 s"),
    (["train.force_edges=[[1],[2]]"], "train.force_edges must be a list of weights"),
    (["train.cluster.ks=[[1],[2]]"], "train.cluster.ks must be a list of whole numbers K >= 2"),
    (["train.cluster.target=[[1],[2]]"], "train.cluster.target must be [lo, hi]"),
    (["train.cluster.weights={a:1}"], "cannot set train.cluster.weights to the value given"),
    (["grasp.learn=abc"], "grasp.learn must be true or false"),
    (["grasp.symmetric=[1]"], "grasp.symmetric must be true or false"),
    (["grasp.obstacle_margin=abc"], "grasp.obstacle_margin must be a finite number >= 0"),
    (["grasp.shape_margin=nan"], "grasp.shape_margin must be a finite number >= 0"),
    (["grasp.snap_travel=-1"], "grasp.snap_travel must be a finite number >= 0"),
    (["grasp.repair_shifts=abc"], "grasp.repair_shifts must be a list of distances > 0 m"),
    (["grasp.thresholds=abc"], "grasp.thresholds must be a mapping"),
    (["grasp.thresholds={lenght: 0.1}"], "grasp.thresholds: unknown feature 'lenght'"),
    (["grasp.probe=-1"], "grasp.probe must be >= 1"),
    (["object=cylinder", "object.radius=1e12"], "object 'cylinder': its radius and height make it 2e+12 m long"),
    (["object.extents=[1e12,1e12,1e12]"], "object 'box': its extents make it 1e+12 m long"),
    (["search.retreat_step=1e12"], "search.retreat_step must be at most 1 m"),
    (["task.clearance=1e12"], "task.clearance must be a number from 0 to 1 m"),
    (["+sim=dart", "sim.max_hull_vertices=abc"], "sim.max_hull_vertices must be a whole number from 4 to 10000"),
    (["+sim=dart", "sim.hull_tolerance=nan"], "sim.hull_tolerance must be a finite number >= 0"),
    (["+sim=dart", "sim.hand_friction=-1"], "sim.hand_friction must be a finite number >= 0 or null"),
    (["+sim=dart", "sim.max_joint_velocity=abc"], "sim.max_joint_velocity must be a finite number > 0 or null"),
]


@pytest.mark.parametrize("args, needle", CLI_VALUES, ids=[" ".join(a) for a, _ in CLI_VALUES])
def test_a_value_no_run_can_use_is_one_line_naming_its_key(tmp_path, args, needle):
    from clihelp import gkb, one_line_error

    if "+sim=dart" in args:
        from gkb.plugins import available_backends

        if "dart" not in available_backends():
            pytest.skip("needs the DART backend")
    one_line_error(gkb("task=execute", *args, "hydra.run.dir=run", cwd=tmp_path), needle)
    assert not (tmp_path / "run" / "result.json").exists()
