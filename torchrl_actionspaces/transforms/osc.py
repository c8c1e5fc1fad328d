"""Operational-space control (Khatib 1987): the task-space inertia Lambda decouples.

Setpoint at t_k: the impedance controller's, a tool-site pose delta per action with the
task's scales (`PoseSetpointController`). At each substep, with e = (x_des - x,
rotvec(R_des R^T)) in the world frame and J the 6 x 7 site Jacobian (linear rows first):

    f = K e + B (xd_des - J qdot)                          (task acceleration, m/s^2, rad/s^2)
    Lambda = (J Hd^-1 J^T + lambda I)^-1                   (task-space inertia, damped)
    Jbar = Hd^-1 J^T Lambda                                (dynamically consistent inverse)
    u = J^T Lambda f + (I - J^T Jbar^T) u_null + C + G + D_c qdot,   u_null = -B_null Hd qdot

Hd = H + dt D is the inertia one Euler step sees (its joint damping D is implicit), so
with an exact model the site's acceleration over a substep is J qdd = f whatever the
configuration (Jdot qdot omitted, as in the impedance controller), and u_null damps
joint motion that leaves the site still (qdd_null = -B_null qdot_null) without
disturbing it. K (s^-2) and B = 2 sqrt(K) (s^-1) are gains on accelerations, so the
task-space response e'' = -K e - B e' is critically damped and independent of the arm's
configuration. lambda (1e-4; kg^-1 on the linear rows, kg^-1 m^-2 on the angular) bounds
Lambda near singularities, at a 0.2% error of f where J Hd^-1 J^T >= 0.05 I.

Default gains: the impedance controller's (K = diag(2, 2, 2, 6, 6, 6) s^-2, B_null =
1.0 s^-1), so that in task space the two controllers follow the same response and differ
in how they distribute it over the joints: the impedance controller takes the joint
acceleration of least norm J+ f, OSC the one of least kinetic energy Jbar f.

`compensation`: "full" D_c = D, the joint damping cancelled (J qdd = f as above);
"rigid_body" D_c = 0, C + G alone, as robosuite's OSC compensates its arm's bias forces
(`qfrc_bias`) and leaves the joint damping to act: then J qdd = f - J Hd^-1 D qdot, and
no world damping below the model's or actuator gain above 1 leaves the arm with
negative damping (the impedance controller's docstring).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from torchrl_actionspaces.transforms.base import (
    STIFFNESS,
    PoseSetpointController,
    positive,
    task_gains,
)
from torchrl_actionspaces.transforms.kernels import (
    add_bias_and_damping,
    cholesky_factor,
    cholesky_substitute,
    discrete_inertia,
    dot,
    task_space_acceleration,
)
from torchrl_actionspaces.transforms.model import RobotState


class OperationalSpaceController(PoseSetpointController):
    """Policy action -> tool-site pose delta, tracked through the task-space inertia.

    Args:
        stiffness: K diagonal (s^-2), 6 numbers. damping: B diagonal (s^-1), default
            2 sqrt(K).
        inertia_damping: lambda added to J Hd^-1 J^T before inverting it (kg^-1).
        **pose: the setpoint's settings, as for `ImpedanceController`
            (`PoseSetpointController`; `compensation` "full" or "rigid_body").
    """

    def __init__(
        self,
        *,
        stiffness: np.ndarray = STIFFNESS,
        damping: np.ndarray | None = None,
        inertia_damping: float = 1e-4,
        **pose: Any,
    ) -> None:
        super().__init__(**pose)
        self.inertia_damping = positive("inertia_damping", inertia_damping)
        self.stiffness, self.damping_gain = task_gains(stiffness, damping)

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        n = state.q.shape[0]
        K = np.broadcast_to(self.stiffness, (n, 6))
        B = np.broadcast_to(self.damping_gain, (n, 6))
        return self.pose_torque(osc_law, self.inertia_damping, state, setpoint, K, B)


@numba.njit(cache=True)
def osc_law(
    setpoint: tuple,
    K: np.ndarray,
    B: np.ndarray,
    inertia_damping: float,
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
    """u = J^T Lambda f + (I - J^T Jbar^T) u_null (`task_torque`, with Hd = H + dt D:
    `discrete_inertia`) + C + G + D_c qdot (`add_bias_and_damping`), N m, per env, for
    the setpoint (x_des, R_des, xd_des)."""
    x_des, R_des, xd_des = setpoint
    Hd = np.empty_like(H)
    discrete_inertia(H, dt_damping, Hd)
    task_torque(J, Hd, qdot, x, R, x_des, R_des, xd_des, K, B, inertia_damping, null_damping_s, u)
    add_bias_and_damping(u, bias, cancelled_damping, qdot)


@numba.njit(cache=True)
def task_torque(
    J: np.ndarray,
    Hd: np.ndarray,
    qdot: np.ndarray,
    x: np.ndarray,
    R: np.ndarray,
    x_des: np.ndarray,
    R_des: np.ndarray,
    xd_des: np.ndarray,
    K: np.ndarray,
    B: np.ndarray,
    inertia_damping: float,
    null_damping: float,
    u: np.ndarray,
) -> None:
    """u = J^T Lambda f + (I - J^T Jbar^T)(-B_null Hd qdot), each env (row n, gains K[n],
    B[n]), without C + G + D_c qdot:

    f = K e + B (xd_des - J qdot) (`task_space_acceleration`); with Hd = L L^T,
    Z = L^-1 J^T and A = Z^T Z + lambda I = Lambda^-1, and since Jbar^T Hd qdot =
    Lambda J qdot, u = J^T (w + B_null z) - B_null Hd qdot with A w = f and A z = J qdot
    (Cholesky).
    """
    e, xd, f = np.empty(6), np.empty(6), np.empty(6)
    w, z, work = np.empty(6), np.empty(6), np.empty(6)
    L, LA, product = np.empty((7, 7)), np.empty((6, 6)), np.empty((3, 3))
    Z, A = np.empty((7, 6)), np.empty((6, 6))
    for n in range(J.shape[0]):
        Jn = J[n]
        task_space_acceleration(n, J, qdot, x, R, x_des, R_des, xd_des, K, B, xd, e, f, product)
        cholesky_factor(Hd[n], L)  # a mass matrix: positive definite
        for c in range(6):  # Z[:, c] = L^-1 J[c]
            for i in range(7):
                s = Jn[c, i]
                for k in range(i):
                    s -= L[i, k] * Z[k, c]
                Z[i, c] = s / L[i, i]
        for r in range(6):
            for c in range(6):
                s = 0.0
                for i in range(7):
                    s += Z[i, r] * Z[i, c]
                A[r, c] = s
            A[r, r] += inertia_damping
        cholesky_factor(A, LA)  # positive definite: lambda > 0
        cholesky_substitute(LA, f, w, work)
        cholesky_substitute(LA, xd, z, work)
        for c in range(7):
            total = 0.0
            for r in range(6):
                total += Jn[r, c] * (w[r] + null_damping * z[r])
            u[n, c] = total - null_damping * dot(Hd[n, c], qdot[n])
