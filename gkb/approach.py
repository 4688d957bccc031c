"""Hand poses along approach directions, relative to an object (frame O)."""

from __future__ import annotations

import numpy as np

from gkb.errors import ConfigError
from gkb.transforms import axis_angle, look_at, make_pose


def standoff_pose(vertices_O: np.ndarray, approach_O, clearance: float, roll: float = 0.0,
                  through_O=None) -> np.ndarray:
    """``X_OH``: the palm facing along ``approach_O``, on the line through ``through_O`` (default:
    the vertices' bounding-box centre) along the approach, ``clearance`` before the object's
    first point along it; ``roll`` turns the hand about the approach."""
    a = np.asarray(approach_O, dtype=float).reshape(3)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 1e-9:
        raise ConfigError(f"approach must be a non-zero direction, got {a.tolist()}")
    a = a / n
    v = np.asarray(vertices_O, dtype=float)
    c = 0.5 * (v.min(axis=0) + v.max(axis=0)) if through_O is None else np.asarray(through_O, float)
    # the object's extent towards the hand, measured from c against the approach
    reach = float(np.max((v - c) @ (-a)))
    R = look_at(a) @ axis_angle([0.0, 0.0, 1.0], roll)
    return make_pose(R, c - a * (reach + clearance))


def back_off(sim, X_WH: np.ndarray, spread: float, step: float = 0.005, max_distance: float = 0.25) -> np.ndarray:
    """Move the open hand back along its approach (-z of H) until it touches neither the object
    nor an obstacle: the open Barrett's fingertips curl inwards, so a pose whose palm clears the
    object may still put the fingertips inside it. Returns the first free pose; raises
    :class:`~gkb.errors.ConfigError` when none is found within ``max_distance``."""
    q = sim.hand.open_configuration(spread)
    X = np.array(X_WH, dtype=float)
    a = X[:3, 2].copy()
    moved = 0.0
    while sim.hand_in_collision(X, q):
        moved += step
        if moved > max_distance:
            raise ConfigError(f"no collision-free start within {max_distance} m along the approach {a.round(3).tolist()}")
        X[:3, 3] -= a * step
    return X
