"""``gkb task=grasp``: grasp a novel object with the knowledge base (and learn from it).

The object is ``object`` (``object.mesh=PATH`` for a mesh file: a spec with a mesh is a mesh
object, gkb.catalog), placed at ``task.pose`` with ``task.obstacles`` around it and, with
``task.support=true``, a table under it. The base is the store at ``store.path`` (or, when that file does not exist, the main
job's base for the backend: ``gkb.mujoco.sqlite`` beside it), opened read-only unless
``grasp.learn=true``: a store that is missing, empty or without types is refused and left as
it was. The run prints a summary and writes ``result.json`` and ``grasp.png`` into its
directory (when no good grasp is found within ``grasp.budget``, they say so and show the best
grasp executed, which was not hold-tested: ``held`` is null); with ``grasp.learn=true`` the
object then updates the store (one transaction), and the types are read, grasped with and
learned into by one process at a time (:func:`learning_lock`): the jobs of a sweep learning
into one store learn as they would one after the other.
"""

from __future__ import annotations

import logging
import math
import os
import time
import zlib
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from gkb.errors import ConfigError, GkbError
from gkb.tasks.common import launch_dir
from gkb.tasks.common import object_spec  # noqa: F401  (the object of the run; here for callers of gkb.tasks.grasp)

log = logging.getLogger(__name__)


def grasp_settings(cfg: DictConfig):
    from gkb.novel import GraspSettings

    d = OmegaConf.to_container(cfg.grasp, resolve=True) if cfg.get("grasp") is not None else {}
    known = set(GraspSettings.__dataclass_fields__)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ConfigError(f"grasp: unknown keys {unknown}; known: {', '.join(sorted(known))}")
    s = GraspSettings(**d)
    if s.thresholds is None and cfg.get("train") is not None and cfg.train.get("thresholds") is not None:
        s.thresholds = OmegaConf.to_container(cfg.train.thresholds, resolve=True)
    s.validate()
    return s


def build_scene(obj, pose, obstacles, *, support: bool, support_extents, hand, cache_dir=None, what: str = "task"):
    """The :class:`gkb.scene.Scene` of a config: the object's pose, its obstacles (boxes, or
    meshes decomposed into convex pieces) and the optional support."""
    from gkb.decompose import decompose
    from gkb.objects import load_mesh
    from gkb.resources import resolve_path
    from gkb.scene import Scene, pose_from, support_for
    from gkb.sim import Obstacle

    pose = dict(pose or {})
    X_WO = pose_from(pose.get("xyz", (0, 0, 0)), pose.get("rpy_deg", (0, 0, 0)), f"{what}.pose")
    obs = []
    for i, o in enumerate(obstacles or []):
        o = dict(o)
        name = str(o.get("name") or f"obstacle{i}")
        label = f"{what}.obstacles[{i}] ({name})"
        unknown = sorted(set(o) - {"name", "extents", "mesh", "scale", "pose"})
        if unknown:
            raise ConfigError(f"{label}: unknown keys {unknown}; known: name, extents, mesh, scale, pose")
        p = dict(o.get("pose") or {})
        X = pose_from(p.get("xyz", (0, 0, 0)), p.get("rpy_deg", (0, 0, 0)), f"{label}.pose")
        if o.get("extents") is not None:
            try:
                e = tuple(float(v) for v in o["extents"])
            except (TypeError, ValueError):
                raise ConfigError(f"{label}: extents must be three lengths in m, got {o['extents']!r}") from None
            if len(e) != 3 or not all(math.isfinite(v) and v > 0 for v in e):
                raise ConfigError(f"{label}: extents must be three lengths > 0 m, got {list(e)}")
            obs.append(Obstacle(name, X, extents=e))
        elif o.get("mesh"):
            try:
                path = Path(resolve_path(str(o["mesh"])))  # relative: from where gkb started
                mesh = load_mesh(str(path if path.is_absolute() else launch_dir() / path),
                                 scale=float(o.get("scale", 1.0)))
            except GkbError as exc:  # the obstacle's own key, not the object's
                raise type(exc)(f"{label}: {str(exc).replace('object.scale=', 'scale: ')}") from None
            obs.append(Obstacle(name, X, pieces=decompose(mesh, cache_dir=cache_dir, name=name)))
        else:
            raise ConfigError(f"{label}: give extents (a box) or mesh (a file)")
    if support:
        v = np.asarray(obj.mesh.vertices) @ X_WO[:3, :3].T + X_WO[:3, 3]
        obs.append(support_for(v, support_extents))
    scene = Scene(X_WO, obs)
    scene.check_object(obj)
    return scene


def open_base(path: Path, timeout: float = 60.0, *, write: bool = False, backend: str | None = None):
    """The store at ``path``, which must exist and hold at least one type.

    A store that is only read (``write=False``: grasping without learning) is opened
    read-only, so nothing is created or written, not even the tables of an empty file; with
    ``write`` (learning) it is opened for writing, never created, and a store whose writes
    would fail is refused here, before the grasp. A missing, empty (0 bytes) or typeless
    store is refused before it is opened for writing, and left as it was."""
    from gkb.store import GraspStore

    path = Path(path)
    train = f"train first: gkb{f' +sim={backend}' if backend else ''} task=train store.path={path}"
    if not path.exists():
        from gkb.tasks.train import stores_beside

        # the main job's bases of other backends beside it (gkb.mujoco.sqlite) may be what was meant
        others = stores_beside(path)
        beside = f" (beside it: {', '.join(others)}; store.path=PATH uses one)" if others else ""
        raise ConfigError(f"store '{path}' does not exist{beside}: {train}")
    if path.is_file() and path.stat().st_size == 0:
        raise ConfigError(f"store '{path}' is an empty file (no object types): {train}")
    store = GraspStore(path, create=False, readonly=True, timeout=timeout)  # checked without writing
    try:
        if store.count_types() == 0:
            raise ConfigError(f"store '{path}' has no object types: {train}")
        if write:
            store.close()
            store = GraspStore(path, create=False, timeout=timeout)
            store.check_writable()
    except BaseException:
        store.close()
        raise
    return store


def learning_lock_path(store: Path) -> Path:
    """The file :func:`learning_lock` locks for the store at ``store`` (beside it, as
    SQLite's own ``-wal`` and ``-shm`` files are)."""
    store = Path(store)
    return store.with_name(store.name + ".learn-lock")


def _learning_rng(seed, types, obj) -> np.random.Generator:
    """The random draws of a type this run may found: its search's and its distributions'
    seed samples (the paper's ten). Seeded by the run's seed, the number of types in the base
    and the object's name, so two types founded one after the other draw differently (one
    seed for all would give every such type the same deviations relative to its means), and a
    run repeated on the same base draws the same."""
    return np.random.default_rng([int(seed), 2000 + len(types), zlib.crc32(str(obj.name).encode())])


@contextmanager
def learning_lock(store: Path, create: bool = True) -> Iterator[None]:
    """One process at a time learns into the store at ``store``: it reads the types, grasps
    with them and writes what it learned before the next one reads them.

    Each write is its own transaction, but what is written depends on the types read before
    the grasp: two jobs of a sweep grasping like objects side by side each saw a base without
    the other's object and each founded a type of its own (two types of one kind of object,
    where one after the other the second joins the first's). The lock is an ``flock`` of a
    file beside the store (not the store itself: SQLite's POSIX locks on it must stay its
    own); the system releases it when the holder ends, however it ends. ``create`` False: no
    lock file, no learner has run here, and none is taken (a writer that only keeps learners
    out, such as an import, leaves no file behind)."""
    import fcntl

    path = learning_lock_path(store)
    try:
        fd = os.open(path, os.O_RDWR | (os.O_CREAT if create else 0), 0o666)
    except FileNotFoundError:
        if create:
            raise
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for another process learning into %s", store)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def picture(path: Path, sim, outcome, obj, scene, title: str) -> Path | None:
    """Render an executed grasp (hand, object, obstacles, support) to ``path``; None when
    there is no grasp."""
    from gkb.render import render_grasp

    if outcome is None:
        return None
    support = next((o for o in scene.obstacles if o.name == "support"), None)
    others = [o for o in scene.obstacles if o.name != "support"]
    return render_grasp(path, sim.hand, outcome.X_WH, outcome.joints, obj, scene.X_WO,
                        obstacles=others, support=support, title=title)


def picture_title(name: str, backend: str, res) -> str:
    """The title of a grasp's picture, saying what the grasp is: a good grasp (its epsilon,
    held), or, when none was found, the best grasp executed (no hold test of it ran)."""
    if res.good:
        return f"{name} {backend} eps {res.epsilon:.3f} held"
    return f"{name} {backend} NO GOOD GRASP; best executed: eps {res.epsilon:.3f}, not hold-tested"


def honest_result(out: dict) -> dict:
    """``held`` is None (not False) when no hold test of the reported grasp ran: a result
    without a good grasp reports the best grasp executed, whose hold was not tested."""
    if out.get("hold") is None:
        out["held"] = None
    return out


def summary_lines(r: dict) -> list[str]:
    o = r["object"]
    t = r["type"] or {}
    lines = [f"gkb grasp: {o['name']} ({o['material']}, {o['weight']:.3f} kg, size {o['size']:.2f}) on {r['sim']}",
             f"  type: {t.get('name')} (id {t.get('id')}; shape distance {t.get('shape_distance', math.nan):.2f}, "
             f"size distance {t.get('size_distance', math.nan):.2f})",
             f"  pregrasps: {r['candidates']} carried over, {r['blocked']} blocked by obstacles or the support"]
    counts = f"{r['adjustment_steps']} adjustment steps, {r['evaluations']} evaluations, {r['hold_tests']} hold tests"
    decomposition = f"not counting {1e3 * r['decompose_s']:.0f} ms of decomposition"
    if r["good"]:
        lines += [f"  GOOD: epsilon {r['epsilon']:.3f}, held, {counts}",
                  f"  time to the first good grasp: {1e3 * r['time_s']:.1f} ms ({decomposition}); "
                  f"force {r['force_source']}"]
        if r.get("grasp"):
            lines.append(f"  forces: {', '.join(f'{f:.1f}' for f in r['grasp']['forces'])} N; spread "
                         f"{math.degrees(r['grasp']['spread']):.0f} deg")
    else:
        lines.append(f"  NO GOOD GRASP: {r['message']}")
        if r.get("grasp"):
            lines.append(f"  the best grasp executed (reported and pictured): epsilon {r['epsilon']:.3f}, spread "
                         f"{math.degrees(r['grasp']['spread']):.0f} deg, no hold test of it")
        lines.append(f"  {counts}")
        lines.append(f"  time spent without finding a good grasp: {1e3 * r['time_s']:.1f} ms ({decomposition})")
    if r.get("learned"):
        L = r["learned"]
        into = f" into {r['store']}" if r.get("store") and L["action"] not in ("none", "skipped") else ""
        named = f" ({L['type']})" if L.get("type") else ""
        why = "; ".join(str(x) for x in (L.get("reason"), L.get("warning")) if x)
        lines.append(f"  learned: {L['action']}{named}{into}" + (f": {why}" if why else ""))
    return lines


def run_grasp(cfg: DictConfig) -> dict:
    from gkb.catalog import build_object
    from gkb.decompose import decompose
    from gkb.hands import get_hand
    from gkb.hold import HoldConfig
    from gkb.novel import check_graspable, grasp_novel, learn
    from gkb.plugins import create_simulator
    from gkb.quality import warm_up
    from gkb.search import SearchConfig
    from gkb.tasks.common import output_dir, run_config, sim_choice, write_json
    from gkb.tasks.train import readable_store
    from gkb.train import ClusterConfig

    task = cfg.task
    hand = get_hand(cfg.hand.name)
    name, options = sim_choice(cfg)
    settings = grasp_settings(cfg)
    search_cfg = SearchConfig(**OmegaConf.to_container(cfg.search, resolve=True))
    hold_cfg = HoldConfig(**OmegaConf.to_container(cfg.hold, resolve=True))
    spec = object_spec(cfg)
    path = readable_store(cfg)  # store.path, else the main job's base for this backend (gkb.mujoco.sqlite)
    with open_base(path, float(cfg.store.timeout), write=settings.learn, backend=name) as store, \
            ExitStack() as learning:
        store.check_hand(hand)  # grasps of another hand: refused before anything is built
        # its size first: an object the hand cannot grasp is refused before CoACD runs on it
        obj = build_object(spec, hand, decompose=False)
        check_graspable(obj, hand, settings.min_length)
        t0 = time.perf_counter()
        obj.pieces = decompose(obj.mesh, cache_dir=cfg.cache_dir, name=obj.name)
        t_dec = time.perf_counter() - t0
        scene = build_scene(obj, OmegaConf.to_container(task.pose, resolve=True),
                            OmegaConf.to_container(task.obstacles, resolve=True), support=bool(task.support),
                            support_extents=list(task.support_extents), hand=hand, cache_dir=cfg.cache_dir)
        warm_up()
        if settings.learn:  # the types read, grasped with and learned into by this process alone
            learning.enter_context(learning_lock(path))
        types, table = store.types(), store.force_table()
        with create_simulator(name, hand, options) as sim:
            sim.load_object(obj, scene.X_WO)
            for o in scene.obstacles:
                sim.add_obstacle(o)
            res = grasp_novel(sim, obj, types, scene, settings=settings, hold=hold_cfg,
                              epsilon_threshold=search_cfg.epsilon_threshold, force_table=table,
                              weight_known=bool(task.weight_known), material_known=bool(task.material_known))
            png = None
            if task.picture:
                png = picture(output_dir() / "grasp.png", sim, res.outcome, obj, scene, picture_title(obj.name, name, res))
        if settings.learn:
            train_cfg = OmegaConf.to_object(cfg.train)
            res.learned = learn(store, res, obj, types, hand=hand, train_sim=lambda: create_simulator(name, hand, options),
                                settings=settings, weight_known=bool(task.weight_known),
                                material_known=bool(task.material_known), search_cfg=search_cfg, hold_cfg=hold_cfg,
                                cluster=getattr(train_cfg, "cluster", None) or ClusterConfig(),
                                ranges=getattr(train_cfg, "ranges", None), rng=_learning_rng(cfg.seed, types, obj),
                                run={"task": "grasp", "backend": name, "hand": hand.name,
                                     "config": run_config(cfg, name, options, "grasp")})
        n_types = store.count_types()
    out = honest_result(res.to_dict())
    out.update({"task": "grasp", "sim": name, "hand": hand.name, "store": str(path), "decompose_s": t_dec,
                "types_in_store": n_types, "picture": None if png is None else str(png)})
    result_path = write_json(output_dir() / "result.json", out)
    print("\n".join(summary_lines(out) + [f"  result: {result_path}"] + ([f"  picture: {png}"] if png else [])))
    return out
