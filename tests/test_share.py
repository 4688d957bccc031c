"""Sharing grasp searches between training processes (gkb.share): the board's bookkeeping,
and a real MuJoCo search shared with a helper process giving the very result of the search
run alone."""

from __future__ import annotations

import json
import multiprocessing as mp
import subprocess
import sys
import time
import types

import pytest

from gkb.catalog import ObjectSpec
from gkb.hold import HoldConfig
from gkb.search import SearchConfig, search, search_units
from gkb.share import TAKEN, TODO, Board, board_path, fingerprint, help_searches, search_spec, share_key, \
    shared_runner
from gkb.train import build_training_objects

CUBE = ObjectSpec(name="cube", shape="box", extents=[0.05, 0.05, 0.05], material="wood", weight=0.3)


def quick() -> SearchConfig:
    return SearchConfig(retreat_step=0.01, max_steps=13, spread_step_deg=30.0)


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _states(board: Board, sid: int) -> dict[int, int]:
    return dict(board.con.execute("SELECT idx, state FROM units WHERE search = ?", (sid,)).fetchall())


def test_the_owner_takes_units_in_order_and_helpers_from_the_end(tmp_path):
    with Board(board_path(tmp_path / "kb.sqlite")) as owner, Board(board_path(tmp_path / "kb.sqlite")) as helper:
        assert owner.path.name == "kb.sqlite.search-board"
        sid = owner.publish("k", {"name": "x"}, 4)
        assert owner.claim(sid) == 0
        helper.pid = 999999  # another process
        assert helper.claim(sid, last=True) == 3
        assert owner.claim(sid) == 1
        assert _states(owner, sid) == {0: TAKEN, 1: TAKEN, 2: TODO, 3: TAKEN}
        helper.post(sid, 3, {"r": 3})
        assert owner.results(sid) == {3: {"r": 3}}
        assert owner.results(sid, skip={3}) == {}
        helper.release(sid, 2)  # not taken: nothing changes
        assert _states(owner, sid)[2] == TODO
        owner.retract(sid)
        assert owner.con.execute("SELECT COUNT(*) FROM units").fetchone()[0] == 0
        helper.post(sid, 2, {"late": True})  # after the owner retracted: nothing is written
        assert owner.con.execute("SELECT COUNT(*) FROM units").fetchone()[0] == 0


def test_a_unit_of_a_dead_or_stalled_helper_is_taken_over(tmp_path):
    with Board(tmp_path / "b") as owner:
        sid = owner.publish("k", {}, 3)
        dead, here = _dead_pid(), owner.host
        now = time.time()
        owner.con.execute("UPDATE units SET state = ?, pid = ?, host = ?, taken = ? WHERE search = ? AND idx = 0",
                          (TAKEN, dead, here, now, sid))
        owner.con.execute("UPDATE units SET state = ?, pid = ?, host = ?, taken = ? WHERE search = ? AND idx = 1",
                          (TAKEN, 1, here, now, sid))  # pid 1 lives: a live helper, not stale yet
        owner.con.execute("UPDATE units SET state = ?, pid = ?, host = ?, taken = ? WHERE search = ? AND idx = 2",
                          (TAKEN, 1, "another-host", now - 100, sid))  # elsewhere, too long ago
        assert owner.take_over(sid, stale_s=30.0) == [0, 2]
        assert owner.take_over(sid, stale_s=30.0) == []  # now the owner's own
        assert owner.take_over(sid, stale_s=0.0) == [1]


def test_helpers_see_only_other_live_owners_searches_of_their_key(tmp_path):
    with Board(tmp_path / "b") as a, Board(tmp_path / "b") as b:
        mine = a.publish("k", {"name": "mine"}, 2)
        assert a.open_searches("k") == []  # not its own
        assert b.open_searches("other key") == []
        b.pid = 999999  # another process
        assert [s for s, _, _ in b.open_searches("k")] == [mine]
        a.con.execute("UPDATE searches SET owner_pid = ? WHERE id = ?", (_dead_pid(), mine))
        assert b.open_searches("k") == []  # its owner died: forgotten
        assert a.con.execute("SELECT COUNT(*) FROM units").fetchone()[0] == 0


def test_a_helper_that_stalled_past_its_search_cannot_write_into_a_later_one(tmp_path):
    with Board(tmp_path / "b") as owner, Board(tmp_path / "b") as helper:
        helper.pid = 999999
        first = owner.publish("k", {"name": "a"}, 2)
        (sid, token, _), = helper.open_searches("k")
        assert helper.claim(sid, last=True, token=token) == 1
        assert owner.take_over(first, stale_s=0.0) == [1]  # the helper overran: the owner runs it
        assert not helper.post(sid, 1, {"late": True}, token=token)
        owner.retract(first)
        second = owner.publish("k", {"name": "b"}, 2)
        assert second != first  # ids are never reused
        assert helper.claim(sid, last=True, token=token) is None
        assert not helper.post(second, 1, {"late": True}, token=token)
        assert set(_states(owner, second).values()) == {TODO} and owner.results(second) == {}


def test_a_board_of_another_version_is_refused_and_the_file_left_alone(tmp_path):
    import sqlite3

    path = tmp_path / "kb.sqlite.search-board"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE searches (id INTEGER PRIMARY KEY, key TEXT)")
    con.commit()
    con.close()
    before = path.read_bytes()
    with pytest.raises(sqlite3.DatabaseError, match="not a search board of this gkb.*delete it when no gkb runs"):
        Board(path)
    assert path.read_bytes() == before


def test_a_helper_leaves_a_search_it_cannot_read(tmp_path, hand):
    obj = build_training_objects([CUBE], hand)[0]
    spec = search_spec(obj, quick(), HoldConfig(), volumes=False)
    spec["search"]["an_option_of_a_newer_gkb"] = 1
    key = share_key("mujoco", None, hand)
    with Board(tmp_path / "b") as owner, Board(tmp_path / "b") as helper:
        sid = owner.publish(key, spec, 3)
        helper.pid = 999999
        assert help_searches(helper, key, types.SimpleNamespace(hand=hand)) == {}
        assert set(_states(owner, sid).values()) == {TODO}


def test_a_helper_leaves_a_search_whose_object_does_not_match_its_fingerprint(tmp_path, hand):
    obj = build_training_objects([CUBE], hand)[0]
    spec = search_spec(obj, quick(), HoldConfig(), volumes=False)
    spec["fingerprint"] = "0" * 64
    key = share_key("mujoco", None, hand)
    with Board(tmp_path / "b") as owner, Board(tmp_path / "b") as helper:
        sid = owner.publish(key, spec, len(search_units(obj, quick())))
        helper.pid = 999999
        assert help_searches(helper, key, types.SimpleNamespace(hand=hand)) == {}
        assert set(_states(owner, sid).values()) == {TODO}
    assert fingerprint(obj) == fingerprint(build_training_objects([CUBE], hand)[0])


def test_the_object_on_the_board_is_the_owners_exactly(hand):
    """A mesh object with CoACD pieces (pybullet_data's mug): a helper searches the copy,
    never decomposing the mesh again."""
    from gkb.catalog import build_object
    from gkb.share import object_from_dict, object_to_dict

    mug = build_object(ObjectSpec(name="mug", shape="mug", material="glass", weight=0.25), hand)
    copy = object_from_dict(json.loads(json.dumps(object_to_dict(mug))))
    assert len(copy.pieces) == len(mug.pieces) > 1 and fingerprint(copy) == fingerprint(mug)
    for a, b in [(mug.mesh, copy.mesh)] + list(zip(mug.pieces, copy.pieces)):
        assert (a.vertices == b.vertices).all() and (a.faces == b.faces).all()
    assert (copy.obb.X_OB == mug.obb.X_OB).all() and (copy.com == mug.com).all() and copy.material == mug.material
    assert (copy.size, copy.max_radius, copy.weight, copy.name) == (mug.size, mug.max_radius, mug.weight, mug.name)
    from dataclasses import fields

    from gkb.objects import GraspObject

    assert set(object_to_dict(mug)) == {f.name for f in fields(GraspObject)}  # nothing of the object left out


def _helper(path: str, ready, q, deadline_s: float) -> None:
    """A second training process: waits for a published search and helps until it is done."""
    from gkb.hands import get_hand
    from gkb.plugins import create_simulator

    hand = get_hand("barrett")
    total = 0
    with Board(path) as board, create_simulator("mujoco", hand) as sim:
        key = share_key("mujoco", None, hand)
        ready.set()
        t = time.time()
        while time.time() - t < deadline_s:
            total += sum(k for k, _ in help_searches(board, key, sim).values())
            if total:
                break
            time.sleep(0.002)
    q.put(total)


def test_a_search_shared_with_a_helper_process_gives_the_result_of_the_search_alone(tmp_path, hand):
    from gkb.plugins import create_simulator

    ctx = mp.get_context("fork")
    ready, q = ctx.Event(), ctx.Queue()
    path = str(board_path(tmp_path / "kb.sqlite"))
    p = ctx.Process(target=_helper, args=(path, ready, q, 120.0))
    p.start()
    try:
        assert ready.wait(120)
        obj = build_training_objects([CUBE], hand)[0]
        cfg, hold = quick(), HoldConfig()
        with create_simulator("mujoco", hand) as sim, Board(path) as board:
            sim.load_object(obj)
            runner = shared_runner(board, share_key("mujoco", None, hand),
                                   search_spec(obj, cfg, hold, volumes=False), name="cube")

            def waiting(units, run, tick):  # the owner's first unit waits for the helper's first claim
                def run_after_helper(unit):
                    t = time.time()
                    while time.time() - t < 60 and not board.con.execute(
                            "SELECT COUNT(*) FROM units WHERE pid != ?", (board.pid,)).fetchone()[0]:
                        time.sleep(0.002)
                    return run(unit)
                return runner(units, run_after_helper, tick)

            ticks = []
            shared = search(sim, obj, cfg, hold, volumes=False, runner=waiting, progress=lambda d, n: ticks.append(d))
            alone = search(sim, obj, cfg, hold, volumes=False)
            assert board.con.execute("SELECT COUNT(*) FROM searches").fetchone()[0] == 0  # retracted
        helped = q.get(timeout=60)
    finally:
        p.join(60)
    assert helped >= 1 and runner.remote == helped
    assert ticks == list(range(1, len(search_units(obj, cfg)) + 1))
    assert len(alone.grasps) > 10
    assert json.dumps([g.to_dict() for g in shared.grasps]) == json.dumps([g.to_dict() for g in alone.grasps])
    assert (shared.executed, shared.hold_tests, shared.epsilons, shared.evaluations_to_first_good) == \
        (alone.executed, alone.hold_tests, alone.epsilons, alone.evaluations_to_first_good)


def test_a_search_whose_board_fails_goes_on_alone_to_the_same_result(tmp_path, hand):
    """The board is scratch: locked by another process past its timeout, the owner's search
    runs alone and gives what it gives without the board."""
    import sqlite3

    from gkb.plugins import create_simulator

    obj = build_training_objects([CUBE], hand)[0]
    cfg, hold = SearchConfig(face_positions=1, edges=False, retreat_step=0.01, max_steps=13,
                             spread_step_deg=30.0), HoldConfig()
    path = tmp_path / "b"
    with create_simulator("mujoco", hand) as sim, Board(path, timeout=0.2) as board:
        sim.load_object(obj)
        alone = search(sim, obj, cfg, hold, volumes=False)
        locker = sqlite3.connect(path, timeout=5, isolation_level=None)
        locker.execute("BEGIN IMMEDIATE")  # someone holds the board's write lock
        try:
            runner = shared_runner(board, share_key("mujoco", None, hand), search_spec(obj, cfg, hold, False))
            shared = search(sim, obj, cfg, hold, volumes=False, runner=runner)
        finally:
            locker.execute("ROLLBACK")
            locker.close()
    assert json.dumps([g.to_dict() for g in shared.grasps]) == json.dumps([g.to_dict() for g in alone.grasps])
    assert shared.executed == alone.executed > 0


@pytest.mark.parametrize("value", ["sometimes", 2, 1, 0])
def test_a_bad_train_share_is_an_error(value):
    from gkb.errors import ConfigError
    from gkb.train import TrainConfig

    with pytest.raises(ConfigError, match="train.share must be auto, true or false"):
        TrainConfig(share=value).validate()

