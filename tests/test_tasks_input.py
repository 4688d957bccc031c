"""What the tasks make of their input: an object spec with a mesh is a mesh object everywhere
(execute, grasp, the main job's novel set), a novel set is read relative to its file and
checked whole before anything runs, a store that is only read is never created or written,
and a grasp that found nothing good says so."""

from __future__ import annotations

import json
import logging

import pytest
import trimesh
import yaml

from gkb.catalog import ObjectSpec, build_object, spec_from_mapping
from gkb.hands import get_hand
from gkb.plugins import available_backends
from gkb.store import GraspStore

from clihelp import gkb, one_line_error

HAND = get_hand("barrett")
needs_mujoco = pytest.mark.skipif("mujoco" not in available_backends(), reason="needs the MuJoCo backend")
QUICK = ["search.retreat_step=0.01", "search.max_steps=13", "search.spread_step_deg=30"]


def _can(path):
    """A can 1.2 units across and 2 long: at scale 0.05, 60 x 60 x 100 mm."""
    trimesh.creation.cylinder(radius=0.6, height=2.0, sections=32).export(path)
    return path


def _block(path, extents=(75.0, 68.0, 66.0)):
    """A box mesh in millimetres."""
    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=list(extents)).export(path)
    return path


# ----------------------------------------------------------------------------------------
# The rule: a spec with a mesh path is a mesh object


def test_a_spec_with_a_mesh_is_a_mesh_object(tmp_path, caplog):
    can = _can(tmp_path / "can.stl")
    spec = spec_from_mapping({"mesh": str(can), "scale": 0.05, "weight": 0.1, "material": "plastic"})
    assert spec.shape == "mesh" and spec.name is None  # not the default box, nor its name
    obj = build_object(spec, HAND, decompose=False)
    assert obj.name == "can" and obj.source == str(can)
    assert sorted(obj.obb.extents) == pytest.approx([0.06, 0.06, 0.1], abs=2e-3)
    # the default shape (box) gives way to the mesh, in a mapping and in an ObjectSpec
    assert spec_from_mapping({"shape": "box", "mesh": str(can)}).shape == "mesh"
    obj = build_object(ObjectSpec(name="m", mesh=str(can), scale=0.05, weight=0.1), HAND, decompose=False)
    assert obj.source == str(can) and max(obj.obb.extents) == pytest.approx(0.1, abs=2e-3)
    # an explicit other primitive too, with a warning
    with caplog.at_level(logging.WARNING, logger="gkb.catalog"):
        assert spec_from_mapping({"name": "c", "shape": "cylinder", "mesh": str(can)}).shape == "mesh"
    assert "shape 'cylinder' ignored" in caplog.text
    # no mesh: the shape as given
    assert spec_from_mapping({"shape": "cylinder"}).shape == "cylinder" and spec_from_mapping({}).shape == "box"
    # relative to a file's folder when asked; assets:// paths as they are
    assert spec_from_mapping({"mesh": "m/can.stl"}, base_dir=tmp_path).mesh == str(tmp_path / "m" / "can.stl")
    assert spec_from_mapping({"mesh": "assets://x.obj"}, base_dir=tmp_path).mesh == "assets://x.obj"


def test_an_explicit_box_group_with_a_mesh_says_its_shape_is_ignored(tmp_path, caplog):
    """object=box object.mesh=PATH grasps the mesh with the box group's name, weight and
    material: said, as object=cylinder object.mesh=PATH is."""
    from omegaconf import OmegaConf

    from gkb.tasks.common import object_spec

    can = _can(tmp_path / "can.stl")
    cfg = OmegaConf.create({"object": {"name": "box", "shape": "box", "extents": [0.06, 0.06, 0.15],
                                       "material": "wood", "weight": 0.3, "mesh": str(can)}})
    with caplog.at_level(logging.WARNING, logger="gkb.catalog"):
        spec = object_spec(cfg, overrides=["object=box", f"object.mesh={can}"])
    assert spec.shape == "mesh" and spec.name == "box" and spec.weight == 0.3
    assert "object 'box': shape 'box' ignored" in caplog.text and "the group's name, weight and material" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="gkb.catalog"):  # object.mesh alone: the mesh group, nothing to say
        assert object_spec(cfg, overrides=[f"object.mesh={can}"]).name is None
    assert "ignored" not in caplog.text


def test_a_missing_mesh_names_the_full_path(tmp_path):
    from gkb.errors import MeshError

    (tmp_path / "sub").mkdir()
    with pytest.raises(MeshError, match=f"mesh file '{tmp_path / 'sub' / 'nosuch.stl'}' does not exist"):
        build_object(spec_from_mapping({"mesh": "nosuch.stl"}, base_dir=tmp_path / "sub"), HAND, decompose=False)
    one_line_error(gkb("task=execute", "object.mesh=nosuch.stl", cwd=tmp_path),
                   f"mesh file '{tmp_path / 'nosuch.stl'}' does not exist")


@needs_mujoco
def test_execute_takes_object_mesh_alone_as_the_mesh(tmp_path):
    _can(tmp_path / "can.stl")
    r = gkb("+sim=mujoco", "task=execute", "object.mesh=can.stl", "object.scale=0.05", "object.weight=0.1",
            "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    o = json.loads((tmp_path / "run" / "result.json").read_text())["object"]
    # the mesh group with the values given: not the default box (its name, material, extents)
    assert o["name"] == "can" and o["material"] == "plastic" and o["weight"] == 0.1
    assert o["source"] == str(tmp_path / "can.stl")  # the command line's path, from where gkb started
    assert sorted(o["obb_extents"]) == pytest.approx([0.06, 0.06, 0.1], abs=2e-3)
    assert "gkb execute: can (plastic" in r.stdout
    # with a group chosen, its values stay and the mesh wins over its shape
    r = gkb("+sim=mujoco", "task=execute", "object=cylinder", "object.mesh=can.stl", "object.scale=0.05",
            "hydra.run.dir=run2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    o = json.loads((tmp_path / "run2" / "result.json").read_text())["object"]
    assert o["source"] == str(tmp_path / "can.stl") and o["material"] == "metal"
    assert max(o["obb_extents"]) == pytest.approx(0.1, abs=2e-3)


# ----------------------------------------------------------------------------------------
# A trained base (fig3_wood_cube, a quick search) for the main job and task=grasp


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    if "mujoco" not in available_backends():
        pytest.skip("needs the MuJoCo backend")
    d = tmp_path_factory.mktemp("trained")
    r = gkb("+sim=mujoco", "task=train", "train.only=[fig3_wood_cube]", *QUICK, "store.path=gkb.mujoco.sqlite",
            "train.progress=none", "hydra.run.dir=run", cwd=d)
    assert r.returncode == 0, r.stderr[-2000:]
    return d / "gkb.mujoco.sqlite"


@pytest.fixture
def store(trained, tmp_path):
    """A copy of the trained base, as the main job's base in ``tmp_path`` (gkb.mujoco.sqlite)."""
    path = tmp_path / "gkb.mujoco.sqlite"
    path.write_bytes(trained.read_bytes())
    return path


def _main(tmp_path, novel: str, *extra, timeout=600):
    return gkb("train.only=[fig3_wood_cube]", *QUICK, f"task.novel={novel}", "task.pictures=false",
               "train.progress=none", "hydra.run.dir=run", *extra, cwd=tmp_path, timeout=timeout)


def _novel_set(tmp_path, objects, scenes=()):
    d = tmp_path / "sets"
    d.mkdir(exist_ok=True)
    (d / "novel.yaml").write_text(yaml.safe_dump({"objects": list(objects), "scenes": list(scenes)}))
    return "sets/novel.yaml"


# ----------------------------------------------------------------------------------------
# The main job's novel set


@needs_mujoco
def test_novel_mesh_entries_are_meshes_relative_to_the_set_file(tmp_path, store):
    """``mesh:`` without ``shape: mesh``, its path relative to the set's file (gkb started
    elsewhere): the mesh, not the default 150 x 60 x 60 mm box."""
    mesh = _block(tmp_path / "sets" / "meshes" / "block.stl")
    novel = _novel_set(tmp_path, [{"mesh": "meshes/block.stl", "scale": 0.001, "weight": 0.32, "material": "wood"}])
    r = _main(tmp_path, novel, "task.from_scratch=false")
    assert r.returncode == 0, r.stderr[-2000:]
    n = json.loads((tmp_path / "run" / "report.json").read_text())["novel"][0]
    assert n["object"]["name"] == "block" and n["object"]["source"] == str(mesh)
    assert sorted(n["object"]["obb_extents"]) == pytest.approx([0.066, 0.068, 0.075], abs=1e-3)
    assert n["type"]["name"] == "fig3_wood_cube"
    assert "trained with other settings" not in r.stdout  # the base's settings, the backend's defaults


@needs_mujoco
def test_relative_mesh_paths_are_the_launch_directorys_when_jobs_run_in_their_own(tmp_path):
    """hydra.job.chdir=true runs a job in its output directory; the command line's relative
    paths (object.mesh, task.objects) still mean what they meant where gkb started, as
    store.path does."""
    (tmp_path / "my meshes").mkdir()
    _can(tmp_path / "my meshes" / "can.stl")
    r = gkb("task=execute", "object.mesh='my meshes/can.stl'", "object.scale=0.05", "object.weight=0.2",
            "hydra.job.chdir=true", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    r = gkb("-m", "+sim=mujoco", "task=validate", "task.objects=[{mesh: 'my meshes/can.stl', scale: 0.05}]",
            "task.per_object=1", "hydra.job.chdir=true", "hydra.sweep.dir=sweep", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    job = json.loads((tmp_path / "sweep" / "0" / "validate.json").read_text())
    assert job["grasp_set"]["objects"] == ["can"] and job["available"]


@needs_mujoco
def test_a_base_trained_with_other_settings_is_used_and_said_so(tmp_path, store):
    novel = _novel_set(tmp_path, [{"name": "brick", "shape": "box", "extents": [0.07, 0.065, 0.06], "weight": 0.3,
                                   "material": "wood"}])
    r = _main(tmp_path, novel, "+sim=mujoco", "sim.kp=25", "hold.max_rotation_deg=12", "task.from_scratch=false")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (f"the base {store} was trained with other settings (sim.kp, hold.max_rotation_deg); its types are "
            "used as they are") in r.stdout
    assert "object type(s) into" not in r.stdout  # used, not trained again


BAD_SETS = {
    # an object the hand cannot hold, third in the list, after two good ones
    "tiny cube": ([{"name": "block", "shape": "box", "extents": [0.075, 0.068, 0.066], "weight": 0.32,
                    "material": "wood"},
                   {"name": "brick", "shape": "box", "extents": [0.07, 0.065, 0.06], "weight": 0.3,
                    "material": "wood"},
                   {"name": "tiny", "shape": "box", "extents": [0.01, 0.01, 0.01], "weight": 0.01,
                    "material": "wood"}], [],
                  "novel object 'tiny' (entry 3 of {set}): its longest side is 10.0 mm, shorter than"),
    "missing mesh": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "weight": 0.32, "material": "wood"},
                      {"mesh": "meshes/nosuch.obj", "weight": 0.2, "material": "wood"}], [],
                     "novel object 'nosuch' (entry 2 of {set}): mesh file '{dir}/meshes/nosuch.obj' does not exist"),
    "no weight": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "material": "wood"}], [],
                  "novel object 'block' (entry 1 of {set}): needs a weight in kg"),
    "no mesh nor shape": ([{"name": "thing", "weight": 0.2, "material": "wood"}], [],
                          "novel object 'thing' (entry 1 of {set}): needs a mesh (mesh: PATH) or a shape"),
    "unknown material": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "weight": 0.3,
                           "material": "cheese"}], [], "novel object 'block' (entry 1 of {set}): unknown material"),
    "same name twice": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "weight": 0.32, "material": "wood"},
                         {"mesh": "block.stl", "scale": 0.001, "weight": 0.3, "material": "wood"}], [],
                        "novel object 'block' (entry 2 of {set}): the name is used by entry 1 too"),
    "scene of no object": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "weight": 0.32,
                             "material": "wood"}],
                           [{"name": "s", "object": "mug", "obstacles": []}],
                           "scene 's' names object 'mug', not in objects (block)"),
    "object in an obstacle": ([{"name": "block", "mesh": "block.stl", "scale": 0.001, "weight": 0.32,
                                "material": "wood"}],
                              [{"name": "s", "object": "block",
                                "obstacles": [{"name": "cube", "extents": [0.05, 0.05, 0.05]}]}],
                              "obstacle 'cube'"),
}


@needs_mujoco
@pytest.mark.parametrize("case", list(BAD_SETS))
def test_a_bad_novel_set_is_refused_before_anything_changes(tmp_path, store, case):
    """Checked whole before the first grasp (and before training): one line, exit 2, the
    store as it was even with task.learn_into=store, no report."""
    objects, scenes, needle = BAD_SETS[case]
    _block(tmp_path / "sets" / "block.stl")
    novel = _novel_set(tmp_path, objects, scenes)
    before = store.read_bytes()
    r = _main(tmp_path, novel, "task.learn_into=store")
    with GraspStore(store, readonly=True) as st:
        assert [t.n_objects for t in st.types()] == [1], "an object was learned before the set was refused"
    assert store.read_bytes() == before
    assert not (tmp_path / "run" / "report.md").exists() and not (tmp_path / "run" / "report.json").exists()
    one_line_error(r, needle.format(set=tmp_path / novel, dir=tmp_path / "sets"))


# ----------------------------------------------------------------------------------------
# task=grasp: the store, and a grasp that found nothing good


@needs_mujoco
@pytest.mark.parametrize("learn", [False, True])
def test_grasp_never_creates_or_writes_a_store_it_cannot_use(tmp_path, learn):
    _can(tmp_path / "can.stl")
    obj = ["task=grasp", "object.mesh=can.stl", "object.scale=0.05", "object.weight=0.1", f"grasp.learn={learn}"]
    empty = tmp_path / "e.sqlite"
    empty.touch()
    r = gkb(*obj, "store.path=e.sqlite", cwd=tmp_path)
    assert empty.stat().st_size == 0, "a schema was written into the empty file"
    one_line_error(r, "is an empty file (no object types): train first")
    r = gkb(*obj, "store.path=none.sqlite", cwd=tmp_path)
    assert not (tmp_path / "none.sqlite").exists() and not (tmp_path / "none.mujoco.sqlite").exists()
    one_line_error(r, "does not exist: train first: gkb +sim=mujoco task=train")
    # another backend's base beside it is named (the main job's gkb.pybullet.sqlite, say)
    (tmp_path / "none.pybullet.sqlite").write_bytes(b"")
    r = gkb(*obj, "store.path=none.sqlite", cwd=tmp_path)
    one_line_error(r, "does not exist (beside it: none.pybullet.sqlite; store.path=PATH uses one)")
    (tmp_path / "none.pybullet.sqlite").unlink()
    GraspStore(tmp_path / "typeless.sqlite").close()
    before = (tmp_path / "typeless.sqlite").read_bytes()
    r = gkb(*obj, "store.path=typeless.sqlite", cwd=tmp_path)
    assert (tmp_path / "typeless.sqlite").read_bytes() == before
    one_line_error(r, "has no object types: train first")


@needs_mujoco
def test_grasp_reads_its_store_read_only_and_words_its_times(tmp_path, store):
    _can(tmp_path / "can.stl")
    before = store.read_bytes()
    r = gkb("task=grasp", f"store.path={store}", "object.mesh=can.stl", "object.scale=0.05", "object.weight=0.1",
            "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "run" / "result.json").read_text())
    assert doc["good"] and doc["held"] is True and doc["hold"] is not None
    assert store.read_bytes() == before
    line = next(l for l in r.stdout.splitlines() if "time to the first good grasp" in l)
    assert f"(not counting {1e3 * doc['decompose_s']:.0f} ms of decomposition)" in line, line
    assert "apart" not in r.stdout


@needs_mujoco
@pytest.mark.parametrize("learn", [False, True])
@pytest.mark.parametrize("change, needle", [
    ("UPDATE pregrasps SET joints = '[0, 0, 0]'", "does not fit hand 'barrett': pregrasp 0 has 3 joint values; the "
                                                  "barrett hand has 8 joints"),
    ("UPDATE pregrasps SET forces = '[1, 1, 1, 1]'", "does not fit hand 'barrett': pregrasp 0 has 4 finger forces"),
    ("UPDATE runs SET hand = 'shadow'", "its types were trained with hand 'shadow', not this run's 'barrett'"),
])
def test_a_store_of_another_hand_is_refused_before_it_is_used(tmp_path, store, change, needle, learn):
    """Grasps of another hand had been tried (and learning into them raised a traceback)."""
    import sqlite3

    con = sqlite3.connect(store)
    con.execute(change)
    con.commit()
    con.close()
    before = store.read_bytes()
    r = gkb("task=grasp", f"store.path={store}", "object=box", f"grasp.learn={learn}", "hydra.run.dir=run",
            cwd=tmp_path)
    one_line_error(r, needle)
    assert store.read_bytes() == before


@needs_mujoco
def test_no_good_grasp_within_the_budget_is_said_so(tmp_path, store):
    _can(tmp_path / "can.stl")
    r = gkb("task=grasp", f"store.path={store}", "object.mesh=can.stl", "object.scale=0.05", "object.weight=0.1",
            "grasp.budget=3", "grasp.epsilon_threshold=10", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "run" / "result.json").read_text())
    assert doc["good"] is False and doc["held"] is None and doc["hold"] is None  # no hold test: no verdict
    assert doc["evaluations"] == 3
    assert "time to the first good grasp" not in r.stdout
    assert "NO GOOD GRASP: no good grasp within the budget of 3 executions" in r.stdout
    assert f"time spent without finding a good grasp: {1e3 * doc['time_s']:.1f} ms (not counting" in r.stdout
    assert "no hold test of it" in r.stdout
    assert (tmp_path / "run" / "grasp.png").exists()


def test_picture_titles_and_summaries_say_what_the_grasp_is():
    from types import SimpleNamespace

    from gkb.tasks.grasp import honest_result, picture_title, summary_lines

    none = SimpleNamespace(good=False, epsilon=0.012, held=False, hold=None)
    title = picture_title("mug", "mujoco", none)
    assert "NO GOOD GRASP" in title and "not hold-tested" in title and "not held" not in title.lower()
    assert picture_title("mug", "mujoco", SimpleNamespace(good=True, epsilon=0.2, held=True)) == "mug mujoco eps 0.200 held"
    r = honest_result({"object": {"name": "mug", "material": "glass", "weight": 0.2, "size": 0.5}, "sim": "mujoco",
                       "type": {"name": "t", "id": 1, "shape_distance": 1.0, "size_distance": 0.1}, "candidates": 10,
                       "blocked": 0, "good": False, "epsilon": 0.012, "held": False, "hold": None,
                       "adjustment_steps": 299, "evaluations": 300, "hold_tests": 0, "time_s": 41.8136,
                       "decompose_s": 0.023, "force_source": "weight and material",
                       "message": "no good grasp within the budget of 300 executions (best epsilon 0.012, threshold 0.03)",
                       "grasp": {"spread": 0.0, "forces": [1.0, 1.0, 1.0]}})
    assert r["held"] is None
    text = "\n".join(summary_lines(r))
    assert "time to the first good grasp" not in text and "held" not in text
    assert "time spent without finding a good grasp: 41813.6 ms (not counting 23 ms of decomposition)" in text


def test_execute_notes_an_object_out_of_the_hands_range_and_not_a_long_bottle(tmp_path):
    trimesh.creation.box(extents=[0.001] * 3).export(tmp_path / "bead.stl")
    r = gkb("task=execute", "object.mesh=bead.stl", "hydra.run.dir=run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "note: object 'bead': its longest side is 1.0 mm, shorter than the 15 mm" in r.stdout, r.stdout
    assert json.loads((tmp_path / "run" / "result.json").read_text())["note"].startswith("object 'bead'")
    r = gkb("task=execute", "object=cylinder", "object.radius=0.04", "object.height=0.3", "hydra.run.dir=run2",
            cwd=tmp_path)
    assert r.returncode == 0 and "note:" not in r.stdout and "size 1." in r.stdout, r.stdout


# ----------------------------------------------------------------------------------------
# The main job's report


def _novel_row(name, learned):
    return {"object": {"name": name, "size": 0.3, "weight": 0.2, "material": "wood"}, "type": {"name": "cube"},
            "grasp_source": "knowledge base", "learned": learned, "time_s": 0.01, "adjustment_steps": 2,
            "evaluations": 3, "scratch_evaluations": 30, "epsilon": 0.05, "held": True, "good": True}


def test_the_main_report_names_this_runs_new_types_and_a_scene_of_its_own_type():
    """Table V lists the types this run founded, not those a base learned into before holds;
    a scene grasped with the type founded from its object says so; the base's other settings
    are in the summary."""
    from test_store import make_type

    from gkb.tasks.main import _report, format_report

    old, new = make_type(0), make_type(1)
    for t, tid, name in ((old, 9, "earlier"), (new, 10, "phone")):
        t.id, t.name = tid, name
        t.stats = {"created_from": "novel object", "reason": f"why {name}"}
    novel = [_novel_row("phone", {"action": "new type", "type": "phone", "new_type": "phone"}),
             _novel_row("block", {"action": "joined", "type": "cube", "new_type": None})]
    scene = {"scene": "phone_cube", "object": {"name": "phone"}, "type": {"name": "phone"}, "time_s": 0.01,
             "adjustment_steps": 0, "evaluations": 1, "blocked": 2, "candidates": 8, "epsilon": 0.1, "held": True,
             "good": True}
    rep = _report("mujoco", HAND, "base.sqlite", "kb.sqlite", [], novel, [scene], [old, new], {1, 9},
                  ["sim.kp"], 12.0)
    assert [t["name"] for t in rep["new_types"]] == ["phone"]
    assert rep["summary"]["types_before"] == 2 and rep["summary"]["types_after"] == 2
    md = format_report(rep)
    table_v = md.split("## New object types (Table V)")[1].split("##")[0]
    assert "| 10 | phone |" in table_v and "earlier" not in table_v
    assert "| phone_cube | phone | phone (founded from it in this run) |" in md
    assert "the objects' ratios of the two, median 10.0x" in md and "| scratch evaluations |" in md
    assert "- the base was trained with other settings than this run's: sim.kp" in md
