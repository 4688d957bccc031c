"""Cross-simulator validation: the same grasps in every backend, compared pair by pair.

A grasp set is a fixed, seeded list of grasps (object, hand pose ``X_OH``, spread, force).
:func:`default_grasp_set` takes them as the search's Algorithm 1 does, from the object's
geometry alone (numpy, no backend), so every backend runs the same grasps.
:func:`run_grasp_set` executes and hold-tests each one on a backend and returns plain
records; :func:`compare` takes the records of several backends and reports, per grasp and
per pair of backends, whether the hold verdicts agree, the final joint angle difference,
the object displacement difference, the contact-centroid distance per link and the epsilon
of each, and per backend the fraction held and the run time; :func:`write_report` writes
``crossval.json`` and ``crossval.md``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gkb.approach import back_off, standoff_pose
from gkb.catalog import ObjectSpec, build_object
from gkb.errors import BackendError, ConfigError
from gkb.hand import HandModel
from gkb.hold import G, HoldConfig

log = logging.getLogger(__name__)

DEFAULT_OBJECTS = [
    ObjectSpec(name="box", shape="box", extents=[0.06, 0.06, 0.15], material="wood", weight=0.3),
    ObjectSpec(name="cylinder", shape="cylinder", radius=0.03, height=0.15, material="metal", weight=0.15),
    ObjectSpec(name="mug", shape="mug", material="glass", weight=0.25),
]

@dataclass
class GraspCase:
    """One grasp of a set: the open hand's start ``X_OH``, its spread and finger force.

    ``kind`` says how the start was found: ``"palm"`` when the palm touches the object there
    (Algorithm 1's nearest pose on the approach: power grasps, expected to hold);
    ``"retreat"`` when the open fingers meet the object at that pose, so the hand starts
    ``retreat`` m farther back along the approach (fingertip grasps, mostly expected to
    fail). ``line`` names the approach line and roll the grasp was taken from."""

    id: str
    object: str
    X_OH: np.ndarray
    spread: float
    force: float
    kind: str = ""
    line: str = ""
    retreat: float = 0.0


@dataclass(frozen=True)
class GraspSetConfig:
    """How :func:`default_grasp_set` builds a set. The lines, steps and forces are the
    search's (:class:`gkb.search.SearchConfig`); the rest are the set's own criteria."""

    face_positions: int = 5  # approach lines through each OBB face, as SearchConfig.face_positions
    edges: bool = True  # and through the middle of each OBB edge
    rolls_deg: tuple[float, ...] = (0.0, 45.0, 90.0)
    spreads_deg: tuple[float, ...] = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
    retreat_step: float = 0.005  # m between starts along an approach (SearchConfig.retreat_step)
    max_steps: int = 25  # starts along an approach (SearchConfig.max_steps)
    palm_fraction: float = 0.5  # of each object's grasps, those whose palm touches at the start
    force_range: tuple[float, float] = (1.0, 20.0)  # N per finger, drawn uniformly...
    min_force_weights: float = 2.0  # ...from at least this many times the object's weight
    min_support: float = 0.0  # m the centre of mass lies inside the palm's support, for a palm grasp
    support_depth: float = 0.001  # m: the object's part this near the palm is what the palm supports

    def validate(self, hand: HandModel | None = None) -> None:
        """A one-line :class:`ConfigError` for the first value no set can be built with
        (``hand``: the spreads must be within its spread range)."""

        def number(x, *, finite=True) -> bool:
            return (isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x)
                    and (math.isfinite(x) or not finite))

        def numbers(name, xs) -> None:
            if not isinstance(xs, (tuple, list)) or not xs or not all(number(x) for x in xs):
                raise ConfigError(f"grasp set: {name} must be a non-empty list of numbers, got {xs!r}")

        if isinstance(self.face_positions, bool) or self.face_positions not in (1, 5, 9):
            raise ConfigError(f"grasp set: face_positions must be 1, 5 or 9, got {self.face_positions!r}")
        if not isinstance(self.edges, bool):
            raise ConfigError(f"grasp set: edges must be true or false, got {self.edges!r}")
        numbers("rolls_deg", self.rolls_deg)
        numbers("spreads_deg", self.spreads_deg)
        if hand is not None:
            lo, hi = (float(np.rad2deg(x)) for x in hand.spread_limits)
            bad = [s for s in self.spreads_deg if not lo - 1e-6 <= s <= hi + 1e-6]
            if bad:
                raise ConfigError(f"grasp set: spreads_deg {bad} outside the {hand.name} hand's spread range "
                                  f"[{lo:g}, {hi:g}] deg")
        if not (number(self.palm_fraction) and 0.0 <= self.palm_fraction <= 1.0):
            raise ConfigError(f"grasp set: palm_fraction must be in [0, 1], got {self.palm_fraction!r}")
        fr = self.force_range
        if not (isinstance(fr, (tuple, list)) and len(fr) == 2 and all(number(x) for x in fr) and 0.0 < fr[0] <= fr[1]):
            raise ConfigError(f"grasp set: force_range must be two numbers 0 < low <= high (N), got {fr!r}")
        if not (number(self.retreat_step) and self.retreat_step > 0):
            raise ConfigError(f"grasp set: retreat_step must be a number > 0 m, got {self.retreat_step!r}")
        if not (isinstance(self.max_steps, int) and not isinstance(self.max_steps, bool) and self.max_steps >= 1):
            raise ConfigError(f"grasp set: max_steps must be an integer >= 1, got {self.max_steps!r}")
        if not (number(self.support_depth) and self.support_depth > 0):
            raise ConfigError(f"grasp set: support_depth must be a number > 0 m, got {self.support_depth!r}")
        if not (number(self.min_force_weights) and self.min_force_weights >= 0):
            raise ConfigError(f"grasp set: min_force_weights must be a number >= 0, got {self.min_force_weights!r}")
        if not number(self.min_support, finite=False):
            raise ConfigError(f"grasp set: min_support must be a number (m, -inf for none), got {self.min_support!r}")


def check_set_size(per_object, seed, clearance) -> None:
    """A one-line :class:`ConfigError` unless ``per_object`` is an integer >= 1, ``seed`` an
    integer >= 0 and ``clearance`` a number >= 0 (m)."""

    def integer(x) -> bool:
        return isinstance(x, (int, np.integer)) and not isinstance(x, bool)

    if not (integer(per_object) and per_object >= 1):
        raise ConfigError(f"grasp set: per_object must be an integer >= 1 (grasps an object), got {per_object!r}")
    if not (integer(seed) and seed >= 0):
        raise ConfigError(f"grasp set: seed must be an integer >= 0, got {seed!r}")
    if not (isinstance(clearance, (int, float)) and not isinstance(clearance, bool) and math.isfinite(clearance)
            and clearance >= 0):
        raise ConfigError(f"grasp set: clearance must be a number >= 0 m, got {clearance!r}")


# ----------------------------------------------------------------------------------------
# The object's geometry, in numpy: the same for every backend


class ObjectGeometry:
    """An object's collision geometry as every backend loads it: its convex pieces (else its
    mesh's hull), in O. Per piece the vertices, the distinct face normals and edge
    directions (the separating-axis candidates) and a bounding sphere; for all pieces at
    once the vertices, edges and triangles."""

    def __init__(self, obj):
        self.pieces = []
        for p in list(obj.pieces) or [obj.mesh.convex_hull]:
            V = np.asarray(p.vertices, dtype=float)
            F = np.asarray(p.faces)
            E = np.asarray(p.edges_unique)
            n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
            d = V[E[:, 1]] - V[E[:, 0]]
            c = 0.5 * (V.min(axis=0) + V.max(axis=0))
            self.pieces.append({"V": V, "N": _lines(n[np.linalg.norm(n, axis=1) > 1e-15]),
                                "D": _lines(d[np.linalg.norm(d, axis=1) > 1e-12]), "E": V[E], "T": V[F],
                                "c": c, "r": float(np.linalg.norm(V - c, axis=1).max())})
        self.V = np.concatenate([p["V"] for p in self.pieces])
        self.E = np.concatenate([p["E"] for p in self.pieces])
        self.T = np.concatenate([p["T"] for p in self.pieces])
        self.centres = np.array([p["c"] for p in self.pieces])
        self.radii = np.array([p["r"] for p in self.pieces])

    def section(self, X_OH: np.ndarray, lo, hi) -> np.ndarray:
        """The vertices, in H, of the object inside the axis-aligned box [lo, hi] of H (bounds
        may be infinite): the pieces' vertices inside it, their edges through its faces and
        its edges through their faces. Projected on a plane, their hull is the projection of
        the object's part inside the box."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        R, p = X_OH[:3, :3], X_OH[:3, 3]

        def inside(q):
            return q[np.all((q >= lo - 1e-12) & (q <= hi + 1e-12), axis=1)]

        out = [inside((self.V - p) @ R)]
        e = (self.E.reshape(-1, 3) - p) @ R
        a, d = e[0::2], e[1::2] - e[0::2]
        for k in range(3):  # the pieces' edges through the box's faces
            for w in (lo[k], hi[k]):
                if np.isfinite(w):
                    with np.errstate(divide="ignore", invalid="ignore"):
                        t = (w - a[:, k]) / d[:, k]
                    ok = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
                    out.append(inside(a[ok] + t[ok, None] * d[ok]))
        tri = (self.T.reshape(-1, 3) - p) @ R
        A, B, C = tri[0::3], tri[1::3], tri[2::3]
        for k in range(3):  # the box's edges along axis k through the pieces' faces
            i, j = [m for m in range(3) if m != k]
            e0, e1 = B[:, [i, j]] - A[:, [i, j]], C[:, [i, j]] - A[:, [i, j]]
            den = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
            good = np.abs(den) > 1e-18  # a face parallel to the edge meets it only at its own edges
            Ag, Bg, Cg, e0, e1, den = A[good], B[good], C[good], e0[good], e1[good], den[good]
            for ci in (lo[i], hi[i]):
                for cj in (lo[j], hi[j]):
                    if np.isfinite(ci) and np.isfinite(cj):
                        w0, w1 = ci - Ag[:, i], cj - Ag[:, j]
                        u = (w0 * e1[:, 1] - w1 * e1[:, 0]) / den
                        t = (e0[:, 0] * w1 - e0[:, 1] * w0) / den
                        ok = (u >= -1e-12) & (t >= -1e-12) & (u + t <= 1.0 + 1e-12)
                        out.append(inside(Ag[ok] + u[ok, None] * (Bg[ok] - Ag[ok]) + t[ok, None] * (Cg[ok] - Ag[ok])))
        return np.concatenate(out)


def _lines(u: np.ndarray) -> np.ndarray:
    """The distinct lines of the directions ``u`` as unit vectors (u and -u are one line)."""
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    u = u * np.sign(u[np.arange(len(u)), np.argmax(np.abs(u), axis=1)])[:, None]
    _, idx = np.unique(np.round(u, 9), axis=0, return_index=True)
    return u[np.sort(idx)]


def _palm_rectangles(hand: HandModel) -> list[tuple[float, float, float, float, float]]:
    """The palm's footprint in H: (x_min, x_max, y_min, y_max, z_top) of the top face (the
    side towards the object) of each box of the hand's base link."""
    out = []
    for b in hand.links[hand.base_link].boxes:
        c = b.corners_L()
        top = c[c[:, 2] > c[:, 2].max() - 1e-9]
        out.append((top[:, 0].min(), top[:, 0].max(), top[:, 1].min(), top[:, 1].max(), float(c[:, 2].max())))
    return out


def _over_palm(geom: ObjectGeometry, hand: HandModel, X_OH: np.ndarray, depth: float = np.inf):
    """The object's part over the palm's footprint (points in H) and how far its nearest
    point lies from the palm's plane along the approach (None: nothing over the palm).
    With a finite ``depth``, only the part within ``depth`` of that nearest point."""
    rects = _palm_rectangles(hand)
    secs = [geom.section(X_OH, (x0, y0, -np.inf), (x1, y1, np.inf)) for x0, x1, y0, y1, _ in rects]
    gaps = [q[:, 2].min() - r[4] for q, r in zip(secs, rects) if len(q)]
    if not gaps:
        return np.zeros((0, 3)), None
    near = min(gaps)
    if np.isfinite(depth):
        secs = [geom.section(X_OH, (x0, y0, -np.inf), (x1, y1, top + near + depth)) for x0, x1, y0, y1, top in rects]
    return np.concatenate(secs), float(near)


def palm_touching_pose(geom: ObjectGeometry, hand: HandModel, X_OH: np.ndarray, gap: float) -> np.ndarray | None:
    """``X_OH`` moved along its approach (+z of H) until the palm's plane lies ``gap`` from
    the object's nearest point over the palm: the pose :func:`gkb.search.palm_contact_pose`
    finds with a backend's distances, here from the object's convex pieces, exactly. None when
    nothing lies over the palm."""
    _, near = _over_palm(geom, hand, X_OH)
    if near is None:
        return None
    X = np.array(X_OH, dtype=float)
    X[:3, 3] += X[:3, 2] * (near - gap)
    return X


def _hull_2d(P: np.ndarray) -> np.ndarray:
    """The convex hull of 2-D points, counter-clockwise (Andrew's monotone chain)."""
    P = np.unique(np.round(P, 12), axis=0)
    if len(P) < 3:
        return P

    def chain(points):
        h: list = []
        for q in points:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (q[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (q[0] - h[-2][0])) <= 0.0:
                h.pop()
            h.append(q)
        return h

    return np.array(chain(P)[:-1] + chain(P[::-1])[:-1])


def _inside_distance(poly: np.ndarray, q: np.ndarray) -> float:
    """Signed distance from ``q`` to a convex polygon's boundary (counter-clockwise vertices):
    positive inside, negative outside. Fewer than 3 vertices (a point, a segment) have no
    inside."""
    if len(poly) == 0:
        return -np.inf
    if len(poly) == 1:
        return -float(np.linalg.norm(q - poly[0]))
    a, d = poly, np.roll(poly, -1, axis=0) - poly
    t = np.clip(np.einsum("ij,ij->i", q - a, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
    dist = float(np.min(np.linalg.norm(a + t[:, None] * d - q, axis=1)))
    inside = len(poly) >= 3 and bool(np.all(d[:, 0] * (q[1] - a[:, 1]) - d[:, 1] * (q[0] - a[:, 0]) >= 0.0))
    return dist if inside else -dist


def palm_support_margin(geom: ObjectGeometry, hand: HandModel, X_OH: np.ndarray, com_O,
                        depth: float = 0.001) -> float:
    """How far (m) inside the palm's support the object's centre of mass lies, seen along the
    approach; negative: outside it by that much, -inf when nothing lies over the palm. The
    support is the hull, on the palm's plane, of the object's part over the palm within
    ``depth`` of its nearest point: the palm carries the object as a table carries what
    stands on it."""
    pts, near = _over_palm(geom, hand, X_OH, depth)
    if near is None:
        return -np.inf
    c_H = (np.asarray(com_O, dtype=float) - X_OH[:3, 3]) @ X_OH[:3, :3]
    return _inside_distance(_hull_2d(pts[:, :2]), c_H[:2])


#: At most this many of a piece's face normals, and of its edge directions, are tried as
#: separating axes against one box (a piece of thousands of vertices would otherwise cost
#: seconds a test and gigabytes); any subset still gives a lower bound on the distance.
MAX_AXES = 64


def _most(A: np.ndarray, score: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` rows of ``A`` with the largest ``score`` (all of them when there are few)."""
    if len(A) <= k:
        return A
    return A[np.argpartition(-score, k - 1)[:k]]


def _box_piece_gap(c, R, h, piece, enough: float = np.inf) -> float:
    """A lower bound on the distance between a box (centre c, axes the columns of R, half
    extents h) and a convex piece: the largest gap along the separating-axis candidates (the
    box's and the piece's face normals, then the edge-edge cross products unless the face
    normals already give ``enough``); negative when they overlap (minus the penetration).
    On a piece with more than :data:`MAX_AXES` face normals or edge directions, those most
    likely to separate are tried: the normals nearest the line between the two centres and
    the edges most across it, with that line itself."""

    def gap(A):
        pv = piece["V"] @ A.T
        pc = A @ c
        pr = np.abs(A @ R) @ h
        return float(np.max(np.maximum(pv.min(axis=0) - (pc + pr), (pc - pr) - pv.max(axis=0))))

    N, D = piece["N"], piece["D"]
    extra = []
    if len(N) > MAX_AXES or len(D) > MAX_AXES:
        u = np.asarray(c, dtype=float) - piece["c"]
        nu = float(np.linalg.norm(u))
        if nu > 1e-12:
            u = u / nu
            extra = [u[None]]
            N = _most(N, np.abs(N @ u), MAX_AXES)
            D = _most(D, -np.abs(D @ u), MAX_AXES)
        else:
            N, D = N[:MAX_AXES], D[:MAX_AXES]
    best = gap(np.concatenate([R.T, N, *extra]))
    if best >= enough:
        return best
    cr = np.concatenate([np.stack([r[1] * D[:, 2] - r[2] * D[:, 1], r[2] * D[:, 0] - r[0] * D[:, 2],
                                   r[0] * D[:, 1] - r[1] * D[:, 0]], axis=1) for r in R.T])
    nr = np.linalg.norm(cr, axis=1)
    ok = nr > 1e-9
    return max(best, gap(cr[ok] / nr[ok, None])) if ok.any() else best


class OpenHand:
    """The boxes of the open hand at one spread, but those of the links in ``skip``, against
    an object's geometry."""

    def __init__(self, hand: HandModel, spread: float, geom: ObjectGeometry, skip=()):
        poses = hand.fk(hand.open_configuration(spread))
        boxes = [(X_HL @ b.X_LG, b.size) for name, X_HL in poses.items() if name not in skip
                 for b in hand.links[name].boxes]
        self.X_HG = np.array([X for X, _ in boxes])
        self.h = np.array([0.5 * np.asarray(size, dtype=float) for _, size in boxes])
        self.rb = np.linalg.norm(self.h, axis=1)
        self.geom = geom

    def clear(self, X_OH: np.ndarray, clearance: float) -> bool:
        """Whether every box is at least ``clearance`` from the object at ``X_OH``, judged
        conservatively (along separating axes: the true distance is never smaller)."""
        X = X_OH @ self.X_HG
        c = X[:, :3, 3]
        g = self.geom
        near = np.linalg.norm(c[:, None, :] - g.centres[None], axis=2) - g.radii[None] - self.rb[:, None] < clearance
        for b, j in zip(*np.nonzero(near)):
            if _box_piece_gap(c[b], X[b, :3, :3], self.h[b], g.pieces[j], clearance) < clearance:
                return False
        return True


# ----------------------------------------------------------------------------------------
# The grasp set


def default_grasp_set(objects, per_object: int = 24, seed: int = 0, clearance: float = 0.001,
                      hand: HandModel | None = None, config: GraspSetConfig | None = None) -> list[GraspCase]:
    """A seeded set of grasps taken as Algorithm 1 takes them, from the objects' geometry
    alone (no backend: every backend runs the same grasps).

    The candidates are the search's approach lines (:func:`gkb.search.approach_lines`:
    through points on each face of the object's OBB and the middle of each edge) times the
    rolls and spreads of ``config``. On each line the palm starts where its plane touches the
    object, as :func:`gkb.search.palm_contact_pose` finds it with a backend's distances, here
    exactly from the convex pieces in numpy, half the close's stop tolerance away (so every
    engine counts the palm as a contact). Where the other links of the open hand (whose
    fingertips curl inwards) come within ``clearance`` of the object there, the hand steps
    back along the approach by the search's retreat step until they clear it; the clearance
    keeps the start clear of the engines' small differences in collision geometry, so none
    of them backs it off further (:func:`run_grasp_set`).

    In a seeded random order, ``palm_fraction`` of each object's ``per_object`` grasps are
    taken among the candidates whose palm touches (power grasps, expected to hold) and the
    rest among those that start backed off (fingertip grasps, mostly expected to fail),
    cycling through the spreads in each group. Two margins keep the set off the edge of
    holding, where the engines' contact models rather than the grasp decide the verdict: a
    palm grasp must have the object's centre of mass over the palm's support
    (:func:`palm_support_margin` >= ``min_support``: an object touching the palm along an edge
    or at a point beside its centre of mass pivots about it and is held, if at all, by
    friction at the fingertips; such candidates are left out), and the finger force, drawn
    uniformly from ``force_range``, is at least ``min_force_weights`` times the object's
    weight (the hold test loads it with its weight plus a disturbance of one weight).

    The same seed gives the same set, and an object the same grasps whatever other objects
    the set has. ``hand`` defaults to gkb's Barrett hand."""
    from gkb.search import SearchConfig, approach_lines
    from gkb.sim import CloseSettings

    if hand is None:
        from gkb.hands import get_hand

        hand = get_hand("barrett")
    cfg = config or GraspSetConfig()
    cfg.validate(hand)
    check_set_size(per_object, seed, clearance)
    gap = 0.5 * CloseSettings().tolerance
    spreads = [float(np.deg2rad(s)) for s in cfg.spreads_deg]
    rolls = [float(np.deg2rad(r)) for r in cfg.rolls_deg]
    cases = []
    for obj in objects:
        # one stream an object: its grasps do not depend on the other objects of the set
        rng = np.random.default_rng([int(seed), zlib.crc32(str(obj.name).encode())])
        geom = ObjectGeometry(obj)
        hands = [OpenHand(hand, s, geom, skip=(hand.base_link,)) for s in spreads]
        lines = approach_lines(obj, SearchConfig(face_positions=cfg.face_positions, edges=cfg.edges))
        pool = [(i, r, s) for i in range(len(lines)) for r in range(len(rolls)) for s in range(len(spreads))]
        order = [pool[k] for k in rng.permutation(len(pool))]
        touching: dict[tuple[int, int], np.ndarray] = {}
        support: dict[tuple[int, int], float] = {}

        def touch(i, r):
            if (i, r) not in touching:
                direction, through, _ = lines[i]
                X0 = standoff_pose(obj.mesh.vertices, direction, 0.0, rolls[r], through_O=through)
                X = palm_touching_pose(geom, hand, X0, gap)
                touching[(i, r)] = X0 if X is None else X  # nothing over the palm: the vertices' estimate
            return touching[(i, r)]

        def kind_of(cand) -> str:
            i, r, s = cand
            if not hands[s].clear(touch(i, r), clearance):
                return "retreat"
            if (i, r) not in support:
                support[(i, r)] = palm_support_margin(geom, hand, touch(i, r), obj.com, cfg.support_depth)
            return "palm" if support[(i, r)] >= cfg.min_support else "unsupported"

        def retreat(cand):
            """The nearest start back along the approach, on the retreat grid, where the open
            hand clears the object, and how far back it is; None within max_steps."""
            i, r, s = cand
            X = touch(i, r)
            for k in range(1, cfg.max_steps):
                Xk = X.copy()
                Xk[:3, 3] -= X[:3, 2] * (k * cfg.retreat_step)
                if hands[s].clear(Xk, clearance):
                    return Xk, k * cfg.retreat_step
            return None

        classified: dict[tuple[str, int], list] = {}  # (kind, spread) -> candidates in order, not yet taken
        done = 0  # candidates of ``order`` classified so far

        def take(kind, s):
            """The next candidate of ``kind`` at spread ``s`` in the seeded order, with its start."""
            nonlocal done
            while True:
                while not classified.get((kind, s)) and done < len(order):
                    cand = order[done]
                    classified.setdefault((kind_of(cand), cand[2]), []).append(cand)
                    done += 1
                if not classified.get((kind, s)):
                    return None
                cand = classified[(kind, s)].pop(0)
                if kind == "palm":
                    return cand, touch(cand[0], cand[1]), 0.0
                got = retreat(cand)
                if got is not None:
                    return (cand, *got)

        n_palm = int(round(per_object * cfg.palm_fraction))
        picked = []
        for kind, want in (("palm", n_palm), ("retreat", per_object - n_palm)):
            first, j, misses, got = int(rng.integers(len(spreads))), 0, 0, 0
            while got < want and misses < len(spreads):  # cycle through the spreads that have candidates
                c = take(kind, (first + j) % len(spreads))
                j += 1
                misses = misses + 1 if c is None else 0
                if c is not None:
                    picked.append((kind, c))
                    got += 1
        if len(picked) < per_object:
            log.warning("grasp set: %s has %d candidates of the %d grasps asked for", obj.name, len(picked), per_object)
        lo, hi = cfg.force_range
        want = cfg.min_force_weights * obj.weight * G
        if want > hi and picked:
            log.warning("grasp set: %s (%.3g kg) would need %.3g N a finger (%g x its weight), more than "
                        "force_range's %.3g N: its grasps get %.3g N", obj.name, obj.weight, want,
                        cfg.min_force_weights, hi, hi)
        lo = min(max(lo, want), hi)
        for k, (kind, ((i, r, s), X_OH, back)) in enumerate(picked):
            cases.append(GraspCase(f"{obj.name}-{k}", obj.name, X_OH, spreads[s], float(rng.uniform(lo, hi)), kind,
                                   f"{lines[i][2]} roll {cfg.rolls_deg[r]:g}", float(back)))
    return cases


def _centroids(contacts) -> dict[str, list[float]]:
    by: dict[str, list] = {}
    for c in contacts:
        by.setdefault(c.link, []).append(c.point)
    return {l: np.mean(p, axis=0).tolist() for l, p in by.items()}


def run_grasp_set(sim_name: str, hand: HandModel, objects, cases: list[GraspCase], hold: HoldConfig,
                  options=None) -> dict:
    """Execute and hold-test every case on ``sim_name``. An unavailable backend gives a
    record saying so (with the reason) instead of raising."""
    from gkb.plugins import create_simulator

    try:
        sim = create_simulator(sim_name, hand, options)
    except BackendError as exc:
        return {"sim": sim_name, "available": False, "reason": str(exc), "grasps": []}
    records = []
    t0 = time.perf_counter()
    by_name = {o.name: o for o in objects}
    def failed(c, reason, phase):
        return {"id": c.id, "object": c.object, "kind": c.kind, "failed": True, "reason": reason, "start": None,
                "held": False, "joints": None, "epsilon": 0.0, "displacement": None, "rotation": None,
                "failed_phase": phase, "centroids": {}}

    with sim:
        for name in dict.fromkeys(c.object for c in cases):
            group = [c for c in cases if c.object == name]
            try:
                sim.load_object(by_name[name])
            except Exception as exc:  # an object the engine cannot load fails its grasps, not the sweep
                log.warning("%s cannot load %s: %s", sim_name, name, exc)
                records += [failed(c, f"cannot load the object: {exc}", "load") for c in group]
                continue
            for c in group:
                forces = np.full(len(hand.fingers), c.force)
                try:  # the nearest start on a 5 mm grid where the open hand touches nothing
                    X_WH = back_off(sim, sim.X_WO @ c.X_OH, c.spread, step=0.005)
                except ConfigError as exc:
                    records.append(failed(c, str(exc), "start"))
                    continue
                try:
                    out = sim.execute(X_WH, c.spread, forces)
                    res = sim.hold(out, forces, hold)
                except Exception as exc:  # an engine error is this grasp's failure, never held
                    log.warning("%s failed on grasp %s: %s", sim_name, c.id, exc)
                    records.append(failed(c, f"{type(exc).__name__}: {exc}", "simulate"))
                    sim.reset()
                    continue
                records.append({
                    "id": c.id, "object": c.object, "kind": c.kind, "start": (np.linalg.inv(sim.X_WO) @ X_WH).tolist(),
                    "failed": out.failed, "reason": out.reason or res.reason,
                    # the hand's joints at the end of the hold test (the closed ones where it
                    # ran none): what the engines' fingers did, not the shared kinematic close
                    "joints": res.joints if res.joints is not None else out.joints.tolist(),
                    "closed_joints": out.joints.tolist(), "epsilon": out.epsilon, "held": res.held,
                    "settle_displacement": None if not np.isfinite(res.settle_displacement)
                    else res.settle_displacement,
                    "displacement": None if not np.isfinite(res.displacement) else res.displacement,
                    "rotation": None if not np.isfinite(res.rotation) else res.rotation,
                    "failed_phase": res.failed_phase, "centroids": _centroids(out.contacts),
                })
                sim.reset()
    return {"sim": sim_name, "available": True, "reason": "", "grasps": records,
            "time_s": time.perf_counter() - t0}


def grasp_set_fingerprint(objects, cases: list[GraspCase], hand: HandModel, hold: dict | None = None) -> str:
    """A digest of a grasp set as the backends run it: the hand, each object's geometry,
    weight, centre of mass and material, each grasp's id, object, kind, start, spread and
    force, and the hold test's settings when given (``hold``: a verdict means what they
    make it mean). Two runs with the same fingerprint ran the same grasps the same way."""
    h = hashlib.sha256()

    def put(*xs):
        for x in xs:
            if isinstance(x, str):
                h.update(x.encode() + b"\0")
            else:  # numbers to 1e-10, -0.0 as 0.0
                h.update((np.round(np.asarray(x, dtype=float), 10) + 0.0).tobytes())

    put(hand.name)
    for o in objects:
        put(str(o.name), getattr(o.material, "name", str(o.material)), o.weight, o.com,
            np.asarray(o.mesh.vertices), np.asarray(o.mesh.faces, dtype=float))
        for piece in o.pieces:
            put(np.asarray(piece.vertices))
    for c in cases:
        put(c.id, c.object, c.kind, c.X_OH, c.spread, c.force)
    if hold:
        put(json.dumps(hold, sort_keys=True, default=str))
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------------------
# The report: runs compared pair by pair, on the same grasp set only

_SET_KEYS = {"hand": "hand", "objects": "task.objects", "per_object": "task.per_object", "seed": "task.seed",
             "clearance": "task.clearance"}


def _picks_backend(override: str) -> bool:
    """Whether a command-line override chooses the backend (the label names it already)."""
    key = override.split("=", 1)[0].lstrip("+~")
    return key in ("sim", "default_sim")


def run_labels(runs: list[dict]) -> list[str]:
    """A unique name for each run: its backend, and where several runs ran one backend, what
    distinguishes them: the overrides of its job that the others do not share, e.g.
    ``mujoco (task.seed=1)``, else its job number, ``mujoco (job 1)``."""
    labels = [str(r["sim"]) for r in runs]
    by_sim: dict[str, list[int]] = {}
    for i, r in enumerate(runs):
        by_sim.setdefault(str(r["sim"]), []).append(i)
    for sim, idx in by_sim.items():
        if len(idx) < 2:
            continue
        own = [[o for o in (runs[i].get("overrides") or []) if not _picks_backend(o)] for i in idx]
        shared = set(own[0]).intersection(*own[1:])
        parts = [[o for o in ov if o not in shared] for ov in own]
        counts: dict[tuple, int] = {}
        for p in parts:
            counts[tuple(p)] = counts.get(tuple(p), 0) + 1
        for k, (i, p) in enumerate(zip(idx, parts)):
            if not p or counts[tuple(p)] > 1:
                job = runs[i].get("job")
                p = p + [f"job {job}" if job is not None else f"run {k + 1}"]
            labels[i] = f"{sim} ({', '.join(p)})"
    seen: dict[str, int] = {}
    for i, l in enumerate(labels):  # still the same (hand-made records): numbered
        if labels.count(l) > 1:
            seen[l] = seen.get(l, 0) + 1
            labels[i] = f"{l} #{seen[l]}"
    return labels


def _set_of(run: dict) -> dict | None:
    gs = run.get("grasp_set")
    return gs if isinstance(gs, dict) and gs.get("fingerprint") else None


def _fingerprint(run: dict) -> str | None:
    return (_set_of(run) or {}).get("fingerprint")


def _set_settings(gs: dict | None) -> dict:
    """A grasp set's settings as the config keys that give them (``task.seed``: 0, ...)."""
    if gs is None:
        return {}
    out = {_SET_KEYS[k]: gs[k] for k in _SET_KEYS if k in gs}
    out.update({f"task.set.{k}": v for k, v in (gs.get("set") or {}).items()})
    out.update({f"hold.{k}": v for k, v in (gs.get("hold") or {}).items()})
    return out


def _describe_set(gs: dict | None) -> str:
    if gs is None:
        return "not recorded"
    objs = gs.get("objects")
    asked, made = gs.get("per_object"), gs.get("grasps")
    short = (asked is not None and made is not None and objs and made < asked * len(objs))
    bits = [", ".join(map(str, objs)) if objs else None,
            f"{asked} grasp{'' if asked == 1 else 's'} an object" if asked is not None else None,
            (f"{made} grasp{'' if made == 1 else 's'} in all (an object had fewer candidates)" if short else None),
            f"seed {gs['seed']}" if gs.get("seed") is not None else None]
    return "; ".join(b for b in bits if b) or "no settings recorded"


def _set_differences(sets: list[dict | None]) -> dict[str, list]:
    """The settings in which the grasp sets differ: key -> each set's value."""
    settings = [_set_settings(gs) for gs in sets]
    keys = list(dict.fromkeys(k for st in settings for k in st))
    return {k: [st.get(k) for st in settings] for k in keys
            if len({repr(st.get(k)) for st in settings}) > 1}


def compare(runs: list[dict], hand: HandModel | None = None) -> dict:
    """Pairwise comparison of runs (of one backend each), and per run the grasps held (in
    all, per kind of grasp) and the run time.

    Each run is named by :func:`run_labels` (its backend, when no other run ran it). Runs are
    grouped by the fingerprint of their grasp set (``grasp_set`` of ``validate.json``, see
    :func:`grasp_set_fingerprint`) and only the runs of one set are compared: grasps of
    different sets share ids, not poses. ``grasp_sets`` lists the groups, which were
    compared and why the others were not. Runs that record no grasp set are taken as one
    set. ``hand`` defaults to the runs' own (``hand`` of ``validate.json``), else Barrett."""
    from functools import lru_cache

    from gkb.hands import get_hand

    get_hand = lru_cache(maxsize=None)(get_hand)
    labels = run_labels(runs)
    ok = [(l, r) for l, r in zip(labels, runs) if r["available"]]
    report = {
        "backends": [l for l, _ in ok],
        "unavailable": {l: r["reason"] for l, r in zip(labels, runs) if not r["available"]},
        "runs": {l: {"sim": r["sim"], "available": bool(r["available"]), "job": r.get("job"),
                     "overrides": r.get("overrides"), "path": r.get("path"),
                     "grasp_set": _fingerprint(r)} for l, r in zip(labels, runs)},
        "grasp_sets": [],
        "pairs": {},
        "grasps": {},
        "held": {},
        "time_s": {l: r.get("time_s") for l, r in ok},
    }
    for l, r in ok:
        gs = r["grasps"]
        errors = [g for g in gs if _not_simulated(g)]
        ran = [g for g in gs if not _not_simulated(g)]  # the fraction held is of the grasps simulated
        unstable = [g for g in ran if "unstable" in (g.get("reason") or "")]
        report["held"][l] = {
            "held": sum(g["held"] for g in gs), "grasps": len(gs), "simulated": len(ran),
            "fraction": float(np.mean([g["held"] for g in ran])) if ran else None,
            "by_kind": {k: [sum(g["held"] for g in ran if (g.get("kind") or "") == k),
                            sum((g.get("kind") or "") == k for g in ran)]
                        for k in dict.fromkeys(g.get("kind") or "" for g in gs)},
            "sim": r["sim"], "grasp_set": _fingerprint(r),
            "not_simulated": len(errors),
            "not_simulated_reasons": dict(Counter(_reason_head(g) for g in errors)),
            "unstable": len(unstable),
        }
        for g in gs:
            report["grasps"].setdefault(g["id"], {})[l] = {"held": g["held"], "epsilon": g["epsilon"],
                                                           "displacement": g["displacement"],
                                                           "kind": g.get("kind", ""),
                                                           "failed": bool(g.get("failed")),
                                                           "failed_phase": g.get("failed_phase") or "",
                                                           "settle_displacement": g.get("settle_displacement"),
                                                           "reason": g.get("reason") or ""}
    groups: dict = {}  # fingerprint -> the runs (labels) of that set, in the runs' order
    for l, r in zip(labels, runs):
        if r.get("failed"):  # a job that failed before its grasp set was built: in no set (unavailable)
            continue
        groups.setdefault(_fingerprint(r), []).append((l, r))
    several = len(groups) > 1
    differ = _set_differences([_set_of(g[0][1]) for g in groups.values()]) if several else {}
    for fp, members in groups.items():
        ran = [(l, r) for l, r in members if r["available"]]
        entry = {"fingerprint": fp, "settings": _set_of(members[0][1]), "backends": [l for l, _ in ran],
                 "unavailable": [l for l, r in members if not r["available"]], "compared": len(ran) >= 2,
                 "pairs": [], "why": ""}
        if len(ran) < 2:
            entry["why"] = ("no other run completed this grasp set" if several or len(members) > 1 else
                            "only one run")
        for (la, a), (lb, b) in itertools.combinations(sorted(ran, key=lambda m: m[0]), 2):
            key = f"{la}-{lb}"
            report["pairs"][key] = _compare_pair(a, b, _finger_idx(hand, a, get_hand))
            report["pairs"][key].update(backends=[la, lb], grasp_set=fp)
            entry["pairs"].append(key)
        report["grasp_sets"].append(entry)
    report["grasp_set_differences"] = differ
    return report


#: The phases of a grasp record that mean the backend could not simulate the grasp at all
#: (the object did not load, no free start, the engine raised): not a verdict on the grasp.
NOT_SIMULATED = ("load", "start", "simulate")


def _not_simulated(g: dict) -> bool:
    return bool(g.get("failed")) and (g.get("failed_phase") or "") in NOT_SIMULATED


def _reason_head(g: dict, width: int = 100) -> str:
    r = " ".join(str(g.get("reason") or g.get("failed_phase") or "unknown").split())
    return r if len(r) <= width else r[:width - 3] + "..."


def _finger_idx(hand, run, get_hand) -> list[int]:
    """The finger joints (not the spread) of the run's hand: ``hand`` unless the run names another."""
    if hand is None or (run.get("hand") and run["hand"] != hand.name):
        hand = get_hand(run.get("hand") or "barrett")
    return [i for i, n in enumerate(hand.joint_names) if n not in hand.spread_joints]


def _compare_pair(a: dict, b: dict, finger_idx: list[int]) -> dict:
    ga = {g["id"]: g for g in a["grasps"]}
    gb = {g["id"]: g for g in b["grasps"]}
    both = [i for i in ga if i in gb and ga[i]["start"] is not None and gb[i]["start"] is not None]
    not_simulated = sum(1 for i in set(ga) | set(gb)
                        if (i in ga and _not_simulated(ga[i])) or (i in gb and _not_simulated(gb[i])))
    # engines measure distances slightly differently: a grasp whose free start differs
    # between the two is not the same grasp, and is counted apart
    ids = [i for i in both if np.allclose(ga[i]["start"], gb[i]["start"], atol=1e-9)]
    rows = []
    for i in ids:
        x, y = ga[i], gb[i]
        dq = np.rad2deg(np.abs(np.subtract(x["joints"], y["joints"])[finger_idx]))
        links = sorted(set(x["centroids"]) & set(y["centroids"]))
        dc = {l: float(np.linalg.norm(np.subtract(x["centroids"][l], y["centroids"][l]))) for l in links}
        dd = (abs(x["displacement"] - y["displacement"])
              if x["displacement"] is not None and y["displacement"] is not None else None)
        rows.append({"id": i, "kind": x.get("kind", ""), "agree": x["held"] == y["held"],
                     "held": [x["held"], y["held"]],
                     "joint_diff_deg": float(dq.max()), "joint_diff_median_deg": float(np.median(dq)),
                     "displacement_diff": dd, "centroid_distance": dc,
                     "epsilon": [x["epsilon"], y["epsilon"]]})
    untouched = {i for i in ids if not ga[i]["centroids"] and not gb[i]["centroids"]}
    return {
        "agreement": float(np.mean([r["agree"] for r in rows])) if rows else None,
        "grasps": len(rows),
        "different_start": len(both) - len(ids),
        "not_simulated": not_simulated,
        "touching_nothing": len(untouched),
        "agreement_touching": (float(np.mean([r["agree"] for r in rows if r["id"] not in untouched]))
                               if len(rows) > len(untouched) else None),
        "agreement_by_kind": {k: float(np.mean([r["agree"] for r in rows if r["kind"] == k]))
                              for k in dict.fromkeys(r["kind"] for r in rows)},
        "disagreements": [r["id"] for r in rows if not r["agree"]],
        "joint_diff_median_deg": float(np.median([r["joint_diff_median_deg"] for r in rows])) if rows else None,
        "joint_diff_max_deg": float(np.max([r["joint_diff_deg"] for r in rows])) if rows else None,
        "displacement_diff_median": _median([r["displacement_diff"] for r in rows]),
        "centroid_distance_median": _median([d for r in rows for d in r["centroid_distance"].values()]),
        "rows": rows,
    }


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def _cell(x) -> str:
    return " ".join(str(x).split()).replace("|", "\\|")


def md_table(header: list, rows: list[list]) -> list[str]:
    """A markdown table: the header, its separator and the rows, each of the header's
    number of columns (a row of another length is an error)."""
    for r in rows:
        if len(r) != len(header):
            raise ValueError(f"a table row of {len(r)} cells under {len(header)} columns: {r}")
    return ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)] + \
        ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]


def _short(fp) -> str:
    return f"`{fp[:8]}`" if fp else "(not recorded)"


def _warnings(report: dict) -> list[str]:
    """What makes the figures below mean less than they seem: grasps a backend could not
    simulate, grasp sets without grasps, grasps left out of a pair for a different start,
    grasps on which the hand touched nothing."""
    out = []
    for name, h in (report.get("held") or {}).items():
        if h.get("not_simulated"):
            why = "; ".join(f"{r} ({n})" if n > 1 else r for r, n in h["not_simulated_reasons"].items())
            out.append(f"WARNING: {name} could not simulate {h['not_simulated']} of its {h['grasps']} grasps "
                       f"(left out of every comparison): {why}")
        if h.get("unstable"):
            out.append(f"WARNING: {name}: the simulation went unstable (non-finite or thrown object) in "
                       f"{h['unstable']} of its {h.get('simulated', h['grasps'])} hold tests: those verdicts are "
                       "the engine's failure, not the grasps'")
        if h.get("grasps") == 0:
            out.append(f"WARNING: {name} ran a grasp set of no grasps: nothing was tested (are the objects "
                       "within the hand's reach, task.clearance small enough?)")
    for key, p in (report.get("pairs") or {}).items():
        if p.get("different_start"):
            out.append(f"note: {key}: {p['different_start']} grasps started from another free start in one backend "
                       "than in the other (the open hand's clearance differed): left out of the pair")
        if p.get("touching_nothing"):
            rest = p.get("agreement_touching")
            out.append(f"note: {key}: in {p['touching_nothing']} of the {p['grasps']} grasps compared the hand "
                       "touched nothing in both backends (they agree trivially: the object falls)"
                       + (f"; the others agree on {100 * rest:.0f} %" if rest is not None else ""))
    return out


def _summary(report: dict) -> list[str]:
    """Which runs ran which grasp set, which were compared and why the others were not."""
    sets = report.get("grasp_sets") or []
    if not sets:
        return []
    if len(sets) == 1:
        s = sets[0]
        n = len(s["backends"])
        what = f"grasp set {_short(s['fingerprint'])} ({_describe_set(s['settings'])})"
        if s["compared"]:
            return [f"The {n} runs ran one {what} and are compared pair by pair."]
        return [f"{'One run' if n == 1 else 'No run'} completed the {what}: nothing to compare."]
    differ = report.get("grasp_set_differences") or {}
    if differ:
        why = "they differ in " + "; ".join(f"{k} ({' / '.join(_cell(v) for v in vs)})" for k, vs in differ.items())
    else:
        why = ("their settings are the same but their grasps are not: the objects' geometry or gkb "
               "differs between the runs")
    out = [f"The runs ran {len(sets)} different grasp sets ({why}); only runs of the same grasp set are "
           "compared, grasps of different sets share ids, not poses.", ""]
    for s in sets:
        names = ", ".join(s["backends"]) or "no run completed"
        state = (f"compared ({len(s['pairs'])} pair{'s' if len(s['pairs']) != 1 else ''})" if s["compared"]
                 else f"not compared: {s['why']}")
        line = f"- grasp set {_short(s['fingerprint'])} ({_describe_set(s['settings'])}): {names}: {state}"
        if s["unavailable"]:
            line += f" (not run: {', '.join(s['unavailable'])})"
        out.append(line)
    return out


def format_table(report: dict) -> str:
    def f(x, scale=1.0, fmt="{:.1f}"):
        return "n/a" if x is None else fmt.format(x * scale)

    several = len(report.get("grasp_sets") or []) > 1
    lines = _warnings(report)
    lines += ([""] if lines else []) + _summary(report)
    if lines:
        lines.append("")
    header = ["backends", "grasps", "hold verdicts agree", "joint diff median (deg)", "joint diff max (deg)",
              "displacement diff median (mm)", "contact centroid distance median (mm)"]
    rows = [[key, p["grasps"], f(p["agreement"], 100, "{:.0f} %"), f(p["joint_diff_median_deg"]),
             f(p["joint_diff_max_deg"]), f(p["displacement_diff_median"], 1e3), f(p["centroid_distance_median"], 1e3)]
            + ([_short(p.get("grasp_set"))] if several else [])
            for key, p in report["pairs"].items()]
    header += ["grasp set"] if several else []
    if not rows:
        rows = [["(no two runs of one grasp set)" if several else "(fewer than two backends ran)"]
                + [""] * (len(header) - 1)]
    lines += md_table(header, rows)
    held = report.get("held") or {}
    if held:
        kinds = list(dict.fromkeys(k for h in held.values() for k in h["by_kind"]))
        header = (["backend"] + (["grasp set"] if several else []) + ["held"]
                  + [f"held, {k or 'other'} grasps" for k in kinds] + ["time (s)"])
        rows = [[name] + ([_short(h.get("grasp_set"))] if several else [])
                + [f"{h['held']}/{h.get('simulated', h['grasps'])} ({f(h['fraction'], 100, '{:.0f} %')})"
                   + (f", {h['not_simulated']} not simulated" if h.get("not_simulated") else "")]
                + ["{}/{}".format(*h["by_kind"][k]) if k in h["by_kind"] else "-" for k in kinds]
                + [f((report.get("time_s") or {}).get(name))]
                for name, h in held.items()]
        lines += [""] + md_table(header, rows)
    for name, why in report["unavailable"].items():
        lines.append(f"\nnot run: {name}: {why}")
    return "\n".join(lines)


def write_report(report: dict, out_dir: Path) -> tuple[Path, Path]:
    from gkb.tasks.common import write_json

    out_dir = Path(out_dir)
    js = write_json(out_dir / "crossval.json", report)
    md = out_dir / "crossval.md"
    sets = [s for s in report.get("grasp_sets") or [{"fingerprint": None, "backends": report["backends"]}]
            if s["backends"]]
    per_grasp = []
    for s in sets:
        cols = s["backends"]
        rows = []
        for gid, by in report["grasps"].items():
            if not any(c in by for c in cols):
                continue
            cells = []
            for c in cols:
                v = by.get(c)
                eps = "n/a" if v is None or v.get("epsilon") is None else f"{v['epsilon']:.3f}"
                if v is None:
                    cells.append("-")
                elif v.get("failed"):
                    cells.append(f"failed: {_reason_head(v, 60)}")
                else:
                    cells.append(f"{'held' if v['held'] else 'dropped'} (eps {eps})")
            kind = next((by[c].get("kind", "") for c in cols if c in by), "")
            rows.append([gid, kind] + cells)
        if len(sets) > 1:
            per_grasp += ["", f"### Grasp set {_short(s['fingerprint'])}"]
        per_grasp += [""] + md_table(["grasp", "kind"] + cols, rows)
    from gkb.fileio import atomic_write

    with atomic_write(md) as f:  # a reader (or a run stopped midway) never sees half of it
        f.write("# Cross-simulator validation\n\n" + format_table(report) + "\n\n## Per grasp\n"
                + "\n".join(per_grasp) + "\n")
    return js, md


def build_objects(specs, hand, cache_dir=None):
    return [build_object(s, hand, cache_dir=cache_dir) for s in specs]
