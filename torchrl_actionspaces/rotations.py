"""Batched rotation helpers on numpy arrays (leading batch dimensions, float64).

Rotation vectors (axis * angle, rad) have angles in [0, pi]; quaternions are (w, x, y, z)
as in MuJoCo.
"""

from __future__ import annotations

import mujoco
import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) with skew(v) @ u = v x u."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def rotvec_to_mat(r: np.ndarray) -> np.ndarray:
    """Exp: rotation vector (..., 3) -> rotation matrix (..., 3, 3) (Rodrigues)."""
    angle = np.linalg.norm(r, axis=-1)[..., None, None]
    k = skew(r)
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) -> unit quaternion (..., 4) (MuJoCo's mju_mat2Quat)."""
    flat = np.ascontiguousarray(m, dtype=np.float64).reshape(-1, 9)
    q = np.empty((flat.shape[0], 4))
    for i in range(flat.shape[0]):
        mujoco.mju_mat2Quat(q[i], flat[i])
    return q.reshape(m.shape[:-2] + (4,))


def mat_to_rotvec(m: np.ndarray) -> np.ndarray:
    """Log: rotation matrix (..., 3, 3) -> rotation vector (..., 3), angle in [0, pi]."""
    return quat_to_rotvec(mat_to_quat(m))


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) -> rotation vector (..., 3), the shorter way round."""
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2 * np.arctan2(s, q[..., :1])
    scale = np.where(s < 1e-12, 2.0, angle / np.maximum(s, 1e-300))
    return v * scale


def rotvec_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation vector turning unit vectors a onto b (both (..., 3))."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    c = np.sum(a * b, axis=-1, keepdims=True)
    angle = np.arctan2(s, c)
    fallback = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0, 0], [0, 1.0, 0]))
    fallback /= np.linalg.norm(fallback, axis=-1, keepdims=True)
    unit = np.where(s > 1e-12, axis / np.maximum(s, 1e-300), fallback)
    return unit * np.where(s > 1e-12, angle, np.where(c > 0, 0.0, np.pi))
