"""Task-space impedance control (paper eq. 6), realised through inverse dynamics.

Setpoint at t_k, for the tool site (peg_tip or hammer_face) at pose (x, R):

    x_des = x(t_k) + s_p a[0:3]          (world frame; peg insertion: R(t_k) s_p a[0:3])
    R_des = Exp(s_r a[3:6]) R(t_k)
    xd_des = 0                           (or (s_p a[6:9], s_r a[9:12]) per second)

At each substep, with e = (x_des - x, rotvec(R_des R^T)) in the world frame (rotation
angle in [0, pi]) and J the 6 x 7 site Jacobian (linear rows first):

    xdd* = K e + B (xd_des - J qdot)
    qdd* = J+ xdd* - (I - J# J) B_null qdot
    u = ID(qdd*) = (H + dt D) qdd* + C + G + D_c qdot

J+ = J^T (J J^T + 1e-6 I)^-1 (damped), J# the undamped pseudoinverse for the null-space
projector (where J J^T is exactly singular, not positive definite, the damped one), Jdot
qdot omitted (paper). K = diag(2, 2, 2, 6, 6, 6) s^-2, B = 2 sqrt(K) s^-1
(critical damping), B_null = 1.0 s^-1. Scales: s_p = 0.3 m, s_r = 0.1 rad for peg
insertion; s_p = 0.9 m, s_r = 0.3 rad for hammering and pushing (the task sets them).

`compensation`, as for inverse dynamics: "full" (released) D_c = D, the joint damping
cancelled, so the site's acceleration is J qdd* exactly, and a world damping below the
model's leaves the wrist with negative net damping; "rigid_body" D_c = 0, the damping
left to act, so qdd = qdd* - (H + dt D)^-1 D qdot, stable whatever the world's damping
and actuator gain, the site reaching its setpoint at rest (J+ K e = 0) but by a path the
wrist's passive damping bends and slows.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from torchrl_actionspaces.envs.base import clip_and_save
from torchrl_actionspaces.transforms.base import (
    INVERSE_DYNAMICS_FORMS,
    STIFFNESS,
    PoseSetpointController,
    checked_choice,
    task_gains,
)
from torchrl_actionspaces.transforms.kernels import (
    cholesky_solve,
    dot,
    inverse_dynamics_torque,
    task_space_acceleration,
)
from torchrl_actionspaces.transforms.model import KernelArrays, RobotState, read_quantities


class ImpedanceController(PoseSetpointController):
    """Policy action -> tool-site pose delta, tracked by a critically damped impedance.

    Args:
        stiffness: K diagonal (s^-2), 6 numbers. damping: B diagonal (s^-1), default
            2 sqrt(K). pinv_damping: J+ damping.
        inverse_dynamics_form: "discrete" (exact for the Euler step) or "continuous"
            (H qdd + C + G + D qdot, the released code's mj_inverse).
        **pose: the setpoint's settings (`PoseSetpointController`: scales and frame,
            default the task's; bound, PPO default 1, SAC (1.67 x3, 0.6 x3); velocity
            setpoints; B_null, `null_damping_s`; `compensation`).
    """

    def __init__(
        self,
        *,
        stiffness: np.ndarray = STIFFNESS,
        damping: np.ndarray | None = None,
        pinv_damping: float = 1e-6,
        inverse_dynamics_form: str = "discrete",
        **pose: Any,
    ) -> None:
        super().__init__(**pose)
        self.inverse_dynamics_form = checked_choice(
            "inverse_dynamics_form", inverse_dynamics_form, INVERSE_DYNAMICS_FORMS
        )
        self.stiffness, self.damping_gain = task_gains(stiffness, damping)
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
        return self.pose_torque(impedance_law, self.pinv_damping, state, setpoint, K, B)

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        K, B = self.gains(arrays.q.shape[0])
        return impedance_substep(
            setpoint, K, B, self.pinv_damping, self.null_damping_s, self.dt_damping,
            self.cancelled_damping, arrays.model, arrays.gravity_model, arrays.outputs,
            arrays.qdot, arrays.u, torque,
        )  # fmt: skip


@numba.njit(cache=True)
def impedance_law(
    setpoint: tuple,
    K: np.ndarray,
    B: np.ndarray,
    pinv_damping: float,
    null_damping_s: float,
    dt_damping: np.ndarray,
    cancelled_damping: np.ndarray,
    H: np.ndarray,
    bias: np.ndarray,
    J: np.ndarray,
    x: np.ndarray,
    R: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
) -> None:
    """u = ID(qdd*) (`inverse_dynamics_torque`, N m), qdd* the impedance law's joint
    acceleration (`task_acceleration`) for the setpoint (x_des, R_des, xd_des), per env."""
    x_des, R_des, xd_des = setpoint
    qdd = np.empty_like(u)
    task_acceleration(J, qdot, x, R, x_des, R_des, xd_des, K, B, pinv_damping, null_damping_s, qdd)
    inverse_dynamics_torque(H, dt_damping, qdd, bias, cancelled_damping, qdot, u)


@numba.njit(cache=True)
def impedance_substep(
    setpoint: tuple,
    K: np.ndarray,
    B: np.ndarray,
    pinv_damping: float,
    null_damping_s: float,
    dt_damping: np.ndarray,
    cancelled_damping: np.ndarray,
    model: tuple,
    gravity_model: tuple,
    outputs: tuple,
    qdot: np.ndarray,
    u: np.ndarray,
    torque: tuple,
) -> bool:
    """A substep's torque, applied: H, C + G, J and the site pose read from the worlds,
    u = `impedance_law`, ctrl = clip(u) (`clip_and_save` of the base env's `torque`
    arrays); whether any world is finished."""
    read_quantities(model, gravity_model, outputs)
    H, bias, J, x, R, _ = outputs
    impedance_law(
        setpoint, K, B, pinv_damping, null_damping_s, dt_damping, cancelled_damping, H,
        bias, J, x, R, qdot, u,
    )  # fmt: skip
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

    e = (x_des - x, rotvec(R_des R^T)) and xdd = K e + B (xd_des - J qdot)
    (`task_space_acceleration`); with A = J J^T, J+ y = J^T (A + 1e-6 I)^-1 y and
    (I - J# J) qdot = qdot - J^T A^-1 J qdot, so qdd* = J^T (y1 + B_null y2) - B_null qdot
    with (A + 1e-6 I) y1 = xdd and A y2 = J qdot (Cholesky).
    """
    e, xd, xdd = np.empty(6), np.empty(6), np.empty(6)
    y1, y2, work = np.empty(6), np.empty(6), np.empty(6)
    A, L, product = np.empty((6, 6)), np.empty((6, 6)), np.empty((3, 3))
    for n in range(J.shape[0]):
        Jn = J[n]
        task_space_acceleration(n, J, qdot, x, R, x_des, R_des, xd_des, K, B, xd, e, xdd, product)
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
