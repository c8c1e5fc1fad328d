"""Compiled pieces the control laws share, each formula written once: the inverse of
MuJoCo's Euler step (its joint damping cancelled or left to act), the task-space error
and acceleration, and small Cholesky solves.

Every law calls these from its own kernel, and the kernel serves both of a controller's
paths: `control` (on the controller's own model, or unfused) and the fused substep
(`fused_torque`), so the two compute the same numbers by construction.
"""

from __future__ import annotations

import numba
import numpy as np

from torchrl_actionspaces.robot.rotations import log_relative


@numba.njit(cache=True)
def discrete_inertia_entry(H: np.ndarray, dt_damping: np.ndarray, n: int, i: int, j: int) -> float:
    """(H + dt D)[i, j] of env n (kg m^2): the inertia an Euler step sees, its joint
    damping D implicit; dt_damping is the diagonal of dt D (zeros: H itself)."""
    return H[n, i, j] + dt_damping[i] if i == j else H[n, i, j] + 0.0


@numba.njit(cache=True)
def discrete_inertia(H: np.ndarray, dt_damping: np.ndarray, Hd: np.ndarray) -> None:
    """Hd = H + dt D (kg m^2) of every env (`discrete_inertia_entry`)."""
    for n in range(H.shape[0]):
        for i in range(H.shape[1]):
            for j in range(H.shape[2]):
                Hd[n, i, j] = discrete_inertia_entry(H, dt_damping, n, i, j)


@numba.njit(cache=True)
def add_bias_and_damping(
    u: np.ndarray, bias: np.ndarray, cancelled_damping: np.ndarray, qdot: np.ndarray
) -> None:
    """u <- u + (C + G) + D_c qdot (N m), in place, per env; D_c the diagonal joint
    damping the law cancels (N m s/rad: the model's D, or zeros where it is left to
    act)."""
    for n in range(u.shape[0]):
        for i in range(u.shape[1]):
            u[n, i] = u[n, i] + bias[n, i] + cancelled_damping[i] * qdot[n, i]


@numba.njit(cache=True)
def inverse_dynamics_torque(
    H: np.ndarray,
    dt_damping: np.ndarray,
    qdd: np.ndarray,
    bias: np.ndarray,
    cancelled_damping: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
) -> None:
    """u = ID(qdd) = (H + dt D) qdd + (C + G) + D_c qdot (N m) per env: with D_c = D the
    torque that produces joint acceleration qdd (rad/s^2) over the next Euler step; with
    D_c = 0 the damping left to act, qdd - (H + dt D)^-1 D qdot (dt_damping zeros: H in
    place of H + dt D, the continuous-time inverse)."""
    for n in range(H.shape[0]):
        for i in range(H.shape[1]):
            total = 0.0
            for j in range(H.shape[2]):
                total += discrete_inertia_entry(H, dt_damping, n, i, j) * qdd[n, j]
            u[n, i] = total
    add_bias_and_damping(u, bias, cancelled_damping, qdot)


@numba.njit(cache=True)
def task_space_acceleration(
    n: int,
    J: np.ndarray,
    qdot: np.ndarray,
    x: np.ndarray,
    R: np.ndarray,
    x_des: np.ndarray,
    R_des: np.ndarray,
    xd_des: np.ndarray,
    K: np.ndarray,
    B: np.ndarray,
    xd: np.ndarray,
    e: np.ndarray,
    f: np.ndarray,
    product: np.ndarray,
) -> None:
    """For env n, into 6-vectors: the site velocity xd = J qdot, the pose error e =
    (x_des - x, rotvec(R_des R^T)) (world frame, angle in [0, pi]) and the commanded
    task acceleration f = K e + B (xd_des - xd) (m/s^2, rad/s^2; gains K[n] s^-2, B[n]
    s^-1); `product` is a 3 x 3 scratch array."""
    for r in range(6):
        xd[r] = dot(J[n, r], qdot[n])
    for r in range(3):
        e[r] = x_des[n, r] - x[n, r]
    log_relative(R_des[n], R[n], e[3:], product)
    for r in range(6):
        f[r] = K[n, r] * e[r] + B[n, r] * (xd_des[n, r] - xd[r])


@numba.njit(cache=True)
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """a . b of two vectors (numba's @ would need scipy's BLAS)."""
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


@numba.njit(cache=True)
def cholesky_solve(
    A: np.ndarray, b: np.ndarray, out: np.ndarray, L: np.ndarray, work: np.ndarray
) -> bool:
    """Solve A out = b for symmetric positive definite A (A = L L^T, L and `work` (the
    forward substitution) scratch arrays of A's shape and b's); False, with out
    untouched, if A is not positive definite."""
    if not cholesky_factor(A, L):
        return False
    cholesky_substitute(L, b, out, work)
    return True


@numba.njit(cache=True)
def cholesky_factor(A: np.ndarray, L: np.ndarray) -> bool:
    """L (lower triangular, zeros above) with A = L L^T, from A's lower triangle; False
    if A is not positive definite."""
    size = A.shape[0]
    L[:] = 0.0
    for i in range(size):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@numba.njit(cache=True)
def cholesky_substitute(L: np.ndarray, b: np.ndarray, out: np.ndarray, y: np.ndarray) -> None:
    """out = (L L^T)^-1 b by forward (into y) then back substitution."""
    size = L.shape[0]
    for i in range(size):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(size - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, size):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
