"""The crossval report's markdown tables are well-formed, and the validate and crossval task
configs are checked before anything runs."""

import json
import re

import numpy as np
import pytest
from omegaconf import OmegaConf

from gkb.errors import ConfigError
from gkb.resources import conf_dir
from gkb.validation import compare, format_table, write_report

from clihelp import gkb, one_line_error


def record(sim, held, grasps=None):
    kinds = ["palm", "palm", "retreat", "retreat"]
    gs = [{"id": f"box-{i}", "kind": k, "start": np.eye(4).tolist(), "held": h, "joints": [0.0] * 8, "epsilon": 0.1,
           "displacement": 0.001, "centroids": {"palm": [0.0, 0.0, 0.0]}}
          for i, (k, h) in enumerate(zip(kinds, held))] if grasps is None else grasps
    return {"hand": "barrett", "sim": sim, "available": True, "reason": "", "grasps": gs, "time_s": 1.0}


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


def test_the_tables_are_well_formed_without_grasps_or_runs(tmp_path, hand):
    """No grasps (no kinds of grasp), a backend that did not run: still one column count."""
    empty = record("mujoco", [], grasps=[])
    gone = {**record("pybullet", []), "available": False, "reason": "not installed", "grasps": []}
    report = compare([empty, gone], hand)
    _, md = write_report(report, tmp_path)
    md = md.read_text()
    assert json.loads((tmp_path / "crossval.json").read_text())["unavailable"] == {"pybullet": "not installed"}
    assert "| backend | held | time (s) |" in md
    assert assert_tables_well_formed(md) == 3
    assert_tables_well_formed(format_table(compare([gone], hand)))
    _, md = write_report(compare([record("dart", [True, False, True, False]), record("mujoco", [True] * 4)], hand),
                         tmp_path)
    assert assert_tables_well_formed(md.read_text()) == 3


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


@pytest.mark.parametrize("args", [["-m", "+sim=pybullet,mujoco", "task=validate", "hydra.sweep.dir=sweep"],
                                  ["-m", "task=validate", "task.seed=0,1", "hydra.sweep.dir=sweep"],
                                  ["task=crossval", "task.sims=[mujoco]", "hydra.run.dir=sweep"]])
def test_no_grasps_an_object_is_a_one_line_error_before_anything_runs(tmp_path, args):
    r = gkb(*args, "task.per_object=0", cwd=tmp_path)
    one_line_error(r, "task.per_object must be an integer >= 1")
    assert not list(tmp_path.glob("**/validate.json")) and not list(tmp_path.glob("**/crossval.*"))
