"""Task-space impedance control (paper eq. 6), realised through inverse dynamics.

Setpoint at t_k, for the tool site (peg_tip or hammer_face) at pose (x, R):

    x_des = x(t_k) + s_p a[0:3]          (world frame; peg insertion: R(t_k) s_p a[0:3])
    R_des = Exp(s_r a[3:6]) R(t_k)
    xd_des = 0                           (or (s_p a[6:9], s_r a[9:12]) per second)

At each substep, with e = (x_des - x, rotvec(R_des R^T)) in the world frame (rotation
angle in [0, pi]) and J the 6 x 7 site Jacobian (linear rows first):

    xdd* = K e + B (xd_des - J qdot)
    qdd* = J+ xdd* - (I - J# J) B_null qdot
    u = ID(qdd*) = (H + dt D) qdd* + C + G + D qdot

J+ = J^T (J J^T + 1e-6 I)^-1 (damped), J# the undamped pseudoinverse for the null-space
projector (where J J^T is exactly singular, not positive definite, the damped one), Jdot
qdot omitted (paper). K = diag(2, 2, 2, 6, 6, 6) s^-2, B = 2 sqrt(K) s^-1
(critical damping), B_null = 1.0 s^-1. Scales: s_p = 0.3 m, s_r = 0.1 rad for peg
insertion; s_p = 0.9 m, s_r = 0.3 rad for hammering and pushing (the task sets them).
"""

from __future__ import annotations

import numba
import numpy as np

from torchrl_actionspaces.envs.base import clip_and_save
from torchrl_actionspaces.rotations import log_relative
from torchrl_actionspaces.transforms.base import (
    KernelArrays,
    PoseSetpointController,
    RobotState,
    inverse_dynamics_torque,
    read_quantities,
)


class ImpedanceController(PoseSetpointController):
    """Policy action -> tool-site pose delta, tracked by a critically damped impedance.

    Args:
        position_scale_m: s_p, position setpoint change per unit action (m); default the
            task's (0.3 peg insertion, 0.9 otherwise).
        rotation_scale_rad: s_r, rotation setpoint change per unit action (rad); default
            the task's (0.1 peg insertion, 0.3 otherwise).
        position_frame: "world" or "tool" (the site frame at t_k); default the task's.
        bound: action bound, policy units (PPO default 1; SAC (1.67 x3, 0.6 x3)).
        stiffness: K diagonal (s^-2), 6 numbers. damping: B diagonal (s^-1), default
            2 sqrt(K). null_damping_s: B_null (s^-1). pinv_damping: J+ damping.
        velocity_setpoints: the action also carries xd_des (12 numbers instead of 6).
        inverse_dynamics_form: "discrete" (exact for the Euler step) or "continuous"
            (H qdd + C + G + D qdot, the released code's mj_inverse).
    """

    def __init__(
        self,
        *,
        position_scale_m: float | None = None,
        rotation_scale_rad: float | None = None,
        position_frame: str | None = None,
        bound: float | np.ndarray = 1.0,
        stiffness: np.ndarray = (2.0, 2.0, 2.0, 6.0, 6.0, 6.0),
        damping: np.ndarray | None = None,
        null_damping_s: float = 1.0,
        pinv_damping: float = 1e-6,
        velocity_setpoints: bool = False,
        mass_scale: float = 1.0,
        substeps: int = 10,
        inverse_dynamics_form: str = "discrete",
    ) -> None:
        super().__init__(
            position_scale_m=position_scale_m,
            rotation_scale_rad=rotation_scale_rad,
            position_frame=position_frame,
            velocity_setpoints=velocity_setpoints,
            bound=bound,
            needs=frozenset({"mass_matrix", "bias", "jacobian"}),
            mass_scale=mass_scale,
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
        )
        self.stiffness = np.broadcast_to(np.asarray(stiffness, dtype=float), (6,)).copy()
        self.damping_gain = (
            2 * np.sqrt(self.stiffness)
            if damping is None
            else np.broadcast_to(np.asarray(damping, dtype=float), (6,)).copy()
        )
        self.null_damping_s = float(null_damping_s)
        self.pinv_damping = float(pinv_damping)
        self._gains: dict[tuple[int, int, int], tuple[np.ndarray, ...]] = {}

    def gains(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """K (s^-2) and B (s^-1) for n envs, (n, 6) each (read-only broadcasts, cached)."""
        key = (n, id(self.stiffness), id(self.damping_gain))
        if key not in self._gains:
            gains = (self.stiffness, self.damping_gain)
            self._gains[key] = tuple(np.broadcast_to(g, (n, 6)) for g in gains)
        return self._gains[key]

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        K, B = self.gains(state.q.shape[0])
        qdd = impedance_acceleration(state, setpoint, K, B, self.pinv_damping, self.null_damping_s)
        return self.inverse_dynamics(state, qdd)

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        K, B = self.gains(arrays.q.shape[0])
        return impedance_substep(
            setpoint, K, B, self.pinv_damping, self.null_damping_s, self._dt_damping,
            self.damping, arrays.model, arrays.gravity_model, arrays.outputs, arrays.qdot,
            arrays.u, torque,
        )  # fmt: skip


def impedance_acceleration(
    state: RobotState,
    setpoint: tuple[np.ndarray, np.ndarray, np.ndarray],
    K: np.ndarray,
    B: np.ndarray,
    pinv_damping: float,
    null_damping_s: float,
) -> np.ndarray:
    """qdd* (rad/s^2, (N, 7)) of the impedance law for the pose setpoint
    (x_des, R_des, xd_des), with per-env gains K (s^-2) and B (s^-1), each (N, 6)."""
    x_des, R_des, xd_des = setpoint
    qdd = np.empty_like(state.qdot)
    task_acceleration(
        state.J, state.qdot, state.x, state.R, x_des, R_des, xd_des,
        K, B, pinv_damping, null_damping_s, qdd,
    )  # fmt: skip
    return qdd


@numba.njit(cache=True)
def impedance_substep(
    setpoint: tuple,
    K: np.ndarray,
    B: np.ndarray,
    pinv_damping: float,
    null_damping_s: float,
    dt_damping: np.ndarray,
    damping: np.ndarray,
    model: tuple,
    gravity_model: tuple,
    outputs: tuple,
    qdot: np.ndarray,
    u: np.ndarray,
    torque: tuple,
) -> bool:
    """A substep's torque, applied: H, C + G, J and the site pose read from the worlds,
    qdd* of the impedance law (`task_acceleration`) for the setpoint (x_des, R_des,
    xd_des), u = ID(qdd*) (`inverse_dynamics_torque`), ctrl = clip(u) (`clip_and_save`
    of the base env's `torque` arrays); whether any world is finished."""
    read_quantities(model, gravity_model, outputs)
    H, bias, J, x, R, _ = outputs
    x_des, R_des, xd_des = setpoint
    qdd = np.empty_like(u)
    task_acceleration(J, qdot, x, R, x_des, R_des, xd_des, K, B, pinv_damping, null_damping_s, qdd)
    inverse_dynamics_torque(H, dt_damping, qdd, bias, damping, qdot, u)
    return clip_and_save(u, *torque)


@numba.njit(cache=True)
def task_acceleration(
    J: np.ndarray,
    qdot: np.ndarray,
    x: np.ndarray,
    R: np.ndarray,
    x_des: np.ndarray,
    R_des: np.ndarray,
    xd_des: np.ndarray,
    K: np.ndarray,
    B: np.ndarray,
    pinv_damping: float,
    null_damping: float,
    qdd: np.ndarray,
) -> None:
    """qdd* = J+ (K e + B (xd_des - J qdot)) - (I - J# J) B_null qdot, each env (row n,
    its gains K[n], B[n]):

    e = (x_des - x, rotvec(R_des R^T)); with A = J J^T, J+ y = J^T (A + 1e-6 I)^-1 y and
    (I - J# J) qdot = qdot - J^T A^-1 J qdot, so qdd* = J^T (y1 + B_null y2) - B_null qdot
    with (A + 1e-6 I) y1 = K e + B (xd_des - J qdot) and A y2 = J qdot (Cholesky).
    """
    e, xd, xdd = np.empty(6), np.empty(6), np.empty(6)
    y1, y2, work = np.empty(6), np.empty(6), np.empty(6)
    A, L, product = np.empty((6, 6)), np.empty((6, 6)), np.empty((3, 3))
    for n in range(J.shape[0]):
        Jn = J[n]
        for r in range(6):
            xd[r] = dot(Jn[r], qdot[n])
        for r in range(3):
            e[r] = x_des[n, r] - x[n, r]
        log_relative(R_des[n], R[n], e[3:], product)
        for r in range(6):
            xdd[r] = K[n, r] * e[r] + B[n, r] * (xd_des[n, r] - xd[r])
        for r in range(6):  # the lower triangle: all that cholesky_factor reads
            for c in range(r + 1):
                A[r, c] = dot(Jn[r], Jn[c])
        undamped = cholesky_solve(A, xd, y2, L, work)
        for r in range(6):
            A[r, r] += pinv_damping
        cholesky_solve(A, xdd, y1, L, work)
        if not undamped:
            cholesky_solve(A, xd, y2, L, work)
        for c in range(7):
            total = 0.0
            for r in range(6):
                total += Jn[r, c] * (y1[r] + null_damping * y2[r])
            qdd[n, c] = total - null_damping * qdot[n, c]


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
