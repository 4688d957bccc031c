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
