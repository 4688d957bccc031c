"""Closing the hand kinematically, as GraspIt!'s autoGrasp does, over a backend's distances.

The joints are set directly (no dynamics): every finger advances by conservative
advancement, i.e. by its links' signed distance to the scene divided by the fastest speed
any point of its moving links has per radian of joint motion, so a link can never jump
through the object. A finger whose distal link comes within ``tolerance`` stops and holds
(the worm drive is not back-drivable); when its proximal link stops first, the distal joint
breaks away and keeps closing alone (the Barrett TorqueSwitch). Joint limits stop a joint
too. The spread does not move while closing.

Against a dynamic close with the object held fixed this gives the same grasp (proximal
angles within 0.5 deg, the same links touching) in well under a millisecond a grasp in the
fast engines, and it is the same algorithm on every backend.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from gkb.grasp import GraspOutcome
from gkb.sim import CloseSettings, Simulator
from gkb.transforms import check_pose

_COUPLED, _DISTAL, _STOPPED = 0, 1, 2
_DISTMAX = 0.05  # distances beyond 5 cm are not needed exactly


@dataclass(frozen=True)
class _FingerBounds:
    """What the close needs of one finger, computed once per hand."""

    finger: object
    ip: int
    id: int
    prox_links: tuple[str, ...]
    dist_links: tuple[str, ...]
    v_prox: float  # m/rad of the proximal joint, bounding every point of the proximal links
    v_coupled: float  # ... of the distal links while both joints move (coupled)
    v_distal: float  # ... of the distal links when the distal joint moves alone
    hi_p: float
    hi_d: float


@functools.lru_cache(maxsize=8)
def _bounds(hand) -> tuple[_FingerBounds, ...]:
    out = []
    for f in hand.fingers:
        dj = hand.joint(f.distal_joint)
        r_p = max(hand.origin_reach(l) for l in f.proximal_links)
        r_d = max(hand.origin_reach(l) for l in f.distal_links)
        l_pd = float(np.linalg.norm(dj.X_PJ[:3, 3]))
        out.append(_FingerBounds(f, hand.joint_index(f.proximal_joint), hand.joint_index(f.distal_joint),
                                 tuple(f.proximal_links), tuple(f.distal_links), r_p, l_pd + r_d + f.coupling * r_d,
                                 r_d, hand.joint(f.proximal_joint).upper, dj.upper))
    return tuple(out)


class _FingerState:
    __slots__ = ("b", "mode", "q0_d")

    def __init__(self, bounds: _FingerBounds, q0_d: float):
        self.b = bounds
        self.mode = _COUPLED
        self.q0_d = q0_d


def close_hand(sim: Simulator, X_WH: np.ndarray, spread: float, forces, settings: CloseSettings | None = None
               ) -> GraspOutcome:
    """Close the open hand at ``X_WH`` and ``spread`` until every finger stalls."""
    s = settings or CloseSettings()
    hand = sim.hand
    X_WH = check_pose(X_WH, "X_WH (the hand pose)")
    spread = hand.check_spread(spread)
    forces = hand.finger_forces(forces)
    q = hand.open_configuration(spread)
    sim.set_hand(X_WH, q)
    d_all = sim.link_distances(hand.link_names, distmax=s.start_penetration)
    if np.min(d_all) < -s.start_penetration:
        worst = hand.link_names[int(np.argmin(d_all))]
        return GraspOutcome(X_WH, spread, q, failed=True,
                            reason=f"hand starts in penetration ({-np.min(d_all) * 1e3:.1f} mm at {worst})")
    fingers = [_FingerState(b, q[b.id]) for b in _bounds(hand)]
    stopped: list[str] = []
    it = 0
    while it < s.max_iterations:
        active = [f for f in fingers if f.mode != _STOPPED]
        if not active:
            break
        it += 1
        query: list[str] = []
        for f in active:
            query += f.b.dist_links if f.mode == _DISTAL else f.b.prox_links + f.b.dist_links
        d = dict(zip(query, sim.link_distances(query, distmax=_DISTMAX)))
        for f in active:
            b = f.b
            dd = min(d[l] for l in b.dist_links)
            if dd < s.tolerance or (f.mode == _DISTAL and q[b.id] >= b.hi_d - 1e-9):
                f.mode = _STOPPED
                stopped += b.dist_links
                continue
            if f.mode == _COUPLED:
                dp = min(d[l] for l in b.prox_links)
                if dp < s.tolerance or q[b.ip] >= b.hi_p - 1e-9:
                    f.mode = _DISTAL  # breakaway: the distal joint keeps closing alone
                    stopped += b.prox_links
            if f.mode == _COUPLED:
                step = min(min(dp, _DISTMAX) / b.v_prox, min(dd, _DISTMAX) / b.v_coupled)
                step = min(step, b.hi_p - q[b.ip])
                q[b.ip] += step
                q[b.id] = min(f.q0_d + b.finger.coupling * q[b.ip], b.hi_d)
            else:
                step = min(min(dd, _DISTMAX) / b.v_distal, b.hi_d - q[b.id])
                q[b.id] += step
        sim.set_hand(X_WH, q)
    return finish_grasp(sim, X_WH, spread, q, forces, s, iterations=it, stopped=stopped)


def finish_grasp(sim: Simulator, X_WH, spread, q, forces, settings: CloseSettings, iterations=0, stopped=()
                 ) -> GraspOutcome:
    """Read the contacts at the closed hand and score them (shared by every way of closing)."""
    from gkb.quality import ferrari_canny

    hand = sim.hand
    contacts = sim.contacts(settings.contact_margin)
    finger_of = {}
    for k, f in enumerate(hand.fingers):
        for l in f.proximal_links + f.distal_links:
            finger_of[l] = k
    counts = np.zeros(len(hand.fingers))
    for c in contacts:
        if c.link in finger_of:
            counts[finger_of[c.link]] += 1
    for c in contacts:
        k = finger_of.get(c.link)
        c.force = float(forces[k] / counts[k]) if k is not None else 0.0
    out = GraspOutcome(np.array(X_WH, dtype=float), float(spread), q.copy(), contacts, iterations=iterations,
                       stopped_links=list(stopped))
    if contacts and sim.obj is not None:
        out.epsilon = float(ferrari_canny(*wrench_inputs(sim, contacts)))
    return out


def wrench_inputs(sim: Simulator, contacts) -> tuple:
    """(points, normals, mu, centre of mass, max radius) of contacts in W, for gkb.quality."""
    obj = sim.obj
    pts = np.array([c.point for c in contacts])
    nrm = np.array([c.normal for c in contacts])
    mu = np.array([c.mu for c in contacts])
    com_W = sim.X_WO[:3, :3] @ np.asarray(obj.com) + sim.X_WO[:3, 3]
    return pts, nrm, mu, com_W, obj.max_radius


def grasp_volume(sim: Simulator, outcome: GraspOutcome) -> float:
    """The GWS volume of an executed grasp (a full 6-D hull: computed only where it is kept)."""
    from gkb.quality import gws_volume

    if not outcome.contacts or outcome.epsilon <= 0.0 or sim.obj is None:
        return 0.0
    return float(gws_volume(*wrench_inputs(sim, outcome.contacts)))
