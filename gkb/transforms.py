"""Rigid transforms as 4x4 homogeneous matrices.

Poses are named after Drake's monogram notation: ``X_AB`` is the pose of frame B in frame A,
so ``X_AC = X_AB @ X_BC``; ``p_AQ`` is the position of point Q in frame A. Quaternions are
spelled with their order: ``quat_wxyz`` (MuJoCo) or ``quat_xyzw`` (pybullet).
"""

from __future__ import annotations

import math

import numpy as np


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(rpy) -> np.ndarray:
    """Rotation of URDF roll-pitch-yaw (fixed axes x, then y, then z)."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw of a rotation matrix (inverse of :func:`rpy_matrix`)."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if abs(np.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def make_pose(R=None, p=None) -> np.ndarray:
    X = np.eye(4)
    if R is not None:
        X[:3, :3] = R
    if p is not None:
        X[:3, 3] = p
    return X


def is_rigid(X, tol: float = 1e-6) -> bool:
    """Whether ``X`` is a finite rigid transform: a 4x4 matrix whose last row is (0, 0, 0, 1)
    (within 1e-9) and whose rotation is orthonormal (R^T R within ``tol`` of the identity,
    entry by entry) with determinant +1: no scale, shear or mirror. (Plain floats: every
    hold test and close checks its pose, and numpy's ``allclose`` on 3x3 costs ~50 us.)"""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    if X.shape != (4, 4):
        return False
    rows = X.tolist()
    if not all(math.isfinite(v) for row in rows for v in row):
        return False
    (a, b, c, _), (d, e, f, _), (g, h, i, _), last = rows
    if abs(last[0]) > 1e-9 or abs(last[1]) > 1e-9 or abs(last[2]) > 1e-9 or abs(last[3] - 1.0) > 1e-9:
        return False
    # R^T R: the columns' dot products
    gram = (a * a + d * d + g * g - 1.0, b * b + e * e + h * h - 1.0, c * c + f * f + i * i - 1.0,
            a * b + d * e + g * h, a * c + d * f + g * i, b * c + e * f + h * i)
    if any(abs(x) > tol for x in gram):
        return False
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) > 0.0


MAX_DISTANCE = 1.0e4  # m: how far from the world origin a pose may be (a grasp scene is metres across)


def check_pose(X, what: str) -> np.ndarray:
    """``X`` as a float 4x4 array when it is a rigid transform (:func:`is_rigid`, within 1e-5,
    so poses read from text with a few digits pass) at most :data:`MAX_DISTANCE` from the
    world origin; else a ConfigError naming ``what``. (Farther, the engines' arithmetic breaks
    down: ODE, DART's contact detector, aborts the process at 1e9 m.)"""
    from gkb.errors import ConfigError

    if not is_rigid(X, tol=1e-5):
        try:
            a = np.asarray(X, dtype=np.float64)
            got = f"shape {a.shape}" if a.shape != (4, 4) else ("non-finite values" if not np.all(np.isfinite(a))
                                                               else "a scale, shear or mirror")
        except (TypeError, ValueError):
            got = f"{type(X).__name__}"
        raise ConfigError(f"{what} must be a finite rigid 4x4 transform (a rotation and a translation), "
                          f"got {got}")
    X = np.array(X, dtype=np.float64)
    far = float(np.linalg.norm(X[:3, 3]))
    if far > MAX_DISTANCE:
        raise ConfigError(f"{what} is {far:.3g} m from the world origin: gkb simulates within {MAX_DISTANCE:g} m "
                          "(are its units metres?)")
    return X


def inv(X: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    R, p = X[:3, :3], X[:3, 3]
    Xi = np.eye(4)
    Xi[:3, :3] = R.T
    Xi[:3, 3] = -R.T @ p
    return Xi


def axis_angle(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    m = R
    t = np.trace(m)
    if t > 0.0:
        s = np.sqrt(t + 1.0) * 2.0
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def quat_wxyz_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def wxyz_to_xyzw(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.array([q[1], q[2], q[3], q[0]])


def xyzw_to_wxyz(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.array([q[3], q[0], q[1], q[2]])


def rotation_angle(R: np.ndarray) -> float:
    """Angle in radians of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def look_at(approach, up_hint=None) -> np.ndarray:
    """A rotation whose z axis is ``approach`` and whose x axis is as close to ``up_hint`` as possible."""
    z = np.asarray(approach, dtype=float)
    z = z / np.linalg.norm(z)
    hint = np.array([1.0, 0.0, 0.0]) if up_hint is None else np.asarray(up_hint, dtype=float)
    if abs(np.dot(hint, z)) > 0.99:
        hint = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = hint - np.dot(hint, z) * z
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
