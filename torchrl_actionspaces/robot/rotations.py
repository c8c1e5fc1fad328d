"""Batched rotation helpers on numpy arrays (leading batch dimensions, float64).

Rotation vectors (axis * angle, rad) have angles in [0, pi]; quaternions are (w, x, y, z)
as in MuJoCo. The rotation log is a compiled (numba) kernel that the impedance
controller's kernel also calls.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

LOG_NEAR_PI_RAD = 3.0


@numba.njit(cache=True)
def _exp_rows(r: np.ndarray, out: np.ndarray) -> None:
    for n in range(r.shape[0]):
        x, y, z = r[n, 0], r[n, 1], r[n, 2]
        angle = np.sqrt(x * x + y * y + z * z)
        if angle < 1e-8:
            a, b = 1.0, 0.5
        else:
            a, b = np.sin(angle) / angle, (1.0 - np.cos(angle)) / angle**2
        # I + a K + b K^2 with K = skew(r), K^2 = r r^T - |r|^2 I
        out[n, 0, 0] = 1.0 + b * (x * x - angle * angle)
        out[n, 1, 1] = 1.0 + b * (y * y - angle * angle)
        out[n, 2, 2] = 1.0 + b * (z * z - angle * angle)
        out[n, 0, 1], out[n, 1, 0] = b * x * y - a * z, b * x * y + a * z
        out[n, 0, 2], out[n, 2, 0] = b * x * z + a * y, b * x * z - a * y
        out[n, 1, 2], out[n, 2, 1] = b * y * z - a * x, b * y * z + a * x


def rotvec_to_mat(r: np.ndarray) -> np.ndarray:
    """Exp: rotation vector (..., 3) -> rotation matrix (..., 3, 3), Rodrigues:
    I + sin(t)/t K + (1 - cos(t))/t^2 K^2 with K = skew(r), t = |r|."""
    rows = np.ascontiguousarray(r, dtype=np.float64).reshape(-1, 3)
    out = np.empty((rows.shape[0], 3, 3))
    _exp_rows(rows, out)
    return out.reshape(*np.shape(r)[:-1], 3, 3)


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) -> unit quaternion (..., 4) (MuJoCo's mju_mat2Quat)."""
    flat = np.ascontiguousarray(m, dtype=np.float64).reshape(-1, 9)
    q = np.empty((flat.shape[0], 4))
    for i in range(flat.shape[0]):
        mujoco.mju_mat2Quat(q[i], flat[i])
    return q.reshape(m.shape[:-2] + (4,))


@numba.njit(cache=True)
def log_so3(m: np.ndarray, out: np.ndarray) -> None:
    """Log of one rotation matrix m (3, 3) into out (3,): rotation vector, angle in [0, pi].

    The skew part v = (m21 - m12, m02 - m20, m10 - m01) is 2 sin(angle) axis and
    cos(angle) = (trace - 1) / 2, so rotvec = v angle / |v|. Past 3 rad, where v loses
    the axis, the axis comes from the symmetric part instead:
    (m + m^T) / 2 = cos(angle) I + (1 - cos(angle)) axis axis^T, signed along v.
    """
    v0, v1, v2 = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]
    norm = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    cos = 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)
    angle = np.arctan2(0.5 * norm, cos)
    if angle <= LOG_NEAR_PI_RAD:
        scale = 0.5 if norm < 1e-12 else angle / norm
        out[0], out[1], out[2] = v0 * scale, v1 * scale, v2 * scale
        return
    k = 0
    for i in range(1, 3):
        if m[i, i] > m[k, k]:
            k = i
    axis = np.empty(3)
    for i in range(3):
        axis[i] = 0.5 * (m[i, k] + m[k, i]) - (cos if i == k else 0.0)
    length = np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    sign = -1.0 if axis[0] * v0 + axis[1] * v1 + axis[2] * v2 < 0 else 1.0
    for i in range(3):
        out[i] = sign * angle * axis[i] / length


@numba.njit(cache=True)
def _log_rows(m: np.ndarray, out: np.ndarray) -> None:
    for i in range(m.shape[0]):
        log_so3(m[i], out[i])


def mat_to_rotvec(m: np.ndarray) -> np.ndarray:
    """Log: rotation matrix (..., 3, 3) -> rotation vector (..., 3), angle in [0, pi]."""
    rows = np.ascontiguousarray(m, dtype=np.float64).reshape(-1, 3, 3)
    out = np.empty((rows.shape[0], 3))
    _log_rows(rows, out)
    return out.reshape(*np.shape(m)[:-2], 3)


@numba.njit(cache=True)
def log_relative(a: np.ndarray, b: np.ndarray, out: np.ndarray, product: np.ndarray) -> None:
    """rotvec(a b^T) of two rotation matrices (3, 3) into out (3,): the rotation from
    orientation b to orientation a, world frame (`product`, (3, 3): scratch for a b^T)."""
    for r in range(3):
        for c in range(3):
            product[r, c] = a[r, 0] * b[c, 0] + a[r, 1] * b[c, 1] + a[r, 2] * b[c, 2]
    log_so3(product, out)


@numba.njit(cache=True)
def _relative_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    product = np.empty((3, 3))
    for n in range(out.shape[0]):
        log_relative(a[n], b[n], out[n], product)


def relative_rotvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """rotvec(a b^T) for rotation matrices (N, 3, 3) (either may be one (3, 3)), (N, 3)."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    out = np.empty((a.shape[0], 3))
    _relative_rows(np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out


@numba.njit(cache=True)
def _aligning_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for n in range(a.shape[0]):
        a0, a1, a2 = a[n, 0], a[n, 1], a[n, 2]
        b0, b1, b2 = b[n, 0], b[n, 1], b[n, 2]
        c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        s = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        c = a0 * b0 + a1 * b1 + a2 * b2
        if s > 1e-12:
            scale = np.arctan2(s, c) / s
            out[n, 0], out[n, 1], out[n, 2] = c0 * scale, c1 * scale, c2 * scale
        elif c > 0:
            out[n, 0], out[n, 1], out[n, 2] = 0.0, 0.0, 0.0
        else:  # opposite: pi about any axis normal to a
            if abs(a0) < 0.9:  # a x (1, 0, 0)
                c0, c1, c2 = 0.0, a2, -a1
            else:  # a x (0, 1, 0)
                c0, c1, c2 = -a2, 0.0, a0
            scale = np.pi / np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            out[n, 0], out[n, 1], out[n, 2] = c0 * scale, c1 * scale, c2 * scale


def rotvec_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation vector turning unit vectors a onto b (both (..., 3)): axis
    a x b / |a x b|, angle atan2(|a x b|, a . b); pi about a normal of a if opposite."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    rows_a, rows_b = np.ascontiguousarray(a).reshape(-1, 3), np.ascontiguousarray(b).reshape(-1, 3)
    out = np.empty_like(rows_a)
    _aligning_rows(rows_a, rows_b, out)
    return out.reshape(a.shape)


@numba.njit(cache=True)
def _cross_rows(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for n in range(a.shape[0]):
        out[n, 0] = a[n, 1] * b[n, 2] - a[n, 2] * b[n, 1]
        out[n, 1] = a[n, 2] * b[n, 0] - a[n, 0] * b[n, 2]
        out[n, 2] = a[n, 0] * b[n, 1] - a[n, 1] * b[n, 0]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for (N, 3) arrays (np.cross costs about 10 us a call)."""
    out = np.empty((a.shape[0], 3))
    _cross_rows(np.ascontiguousarray(a), np.ascontiguousarray(b), out)
    return out
