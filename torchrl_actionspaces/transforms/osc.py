"""Operational-space control (Khatib 1987): the task-space inertia Lambda decouples.

Setpoint at t_k: the impedance controller's, a tool-site pose delta per action with the
task's scales (`PoseSetpointController`). At each substep, with e = (x_des - x,
rotvec(R_des R^T)) in the world frame and J the 6 x 7 site Jacobian (linear rows first):

    f = K e + B (xd_des - J qdot)                          (task acceleration, m/s^2, rad/s^2)
    Lambda = (J Hd^-1 J^T + lambda I)^-1                   (task-space inertia, damped)
    Jbar = Hd^-1 J^T Lambda                                (dynamically consistent inverse)
    u = J^T Lambda f + (I - J^T Jbar^T) u_null + C + G + D qdot,   u_null = -B_null Hd qdot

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
"""

from __future__ import annotations

import numba
import numpy as np

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.rotations import log_relative
from torchrl_actionspaces.transforms.base import PoseSetpointController, RobotState
from torchrl_actionspaces.transforms.impedance import cholesky_factor, cholesky_substitute, dot


class OperationalSpaceController(PoseSetpointController):
    """Policy action -> tool-site pose delta, tracked through the task-space inertia.

    Args:
        position_scale_m, rotation_scale_rad, position_frame, velocity_setpoints: the
            setpoint, as for `ImpedanceController` (defaults: the task's).
        bound: action bound, policy units (PPO default 1; SAC (1.67 x3, 0.6 x3)).
        stiffness: K diagonal (s^-2), 6 numbers. damping: B diagonal (s^-1), default
            2 sqrt(K). null_damping_s: B_null (s^-1).
        inertia_damping: lambda added to J Hd^-1 J^T before inverting it (kg^-1).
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
        inertia_damping: float = 1e-4,
        velocity_setpoints: bool = False,
        mass_scale: float = 1.0,
        substeps: int = 10,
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
        )
        if not inertia_damping > 0:
            raise InputError(f"inertia_damping must be positive, got {inertia_damping}")
        self.stiffness = np.broadcast_to(np.asarray(stiffness, dtype=float), (6,)).copy()
        self.damping_gain = (
            2 * np.sqrt(self.stiffness)
            if damping is None
            else np.broadcast_to(np.asarray(damping, dtype=float), (6,)).copy()
        )
        self.null_damping_s = float(null_damping_s)
        self.inertia_damping = float(inertia_damping)

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        n = state.q.shape[0]
        K = np.broadcast_to(self.stiffness, (n, 6))
        B = np.broadcast_to(self.damping_gain, (n, 6))
        return operational_space_torque(
            self, state, setpoint, K, B, self.inertia_damping, self.null_damping_s
        )


def operational_space_torque(
    ctrl: PoseSetpointController,
    state: RobotState,
    setpoint: tuple[np.ndarray, np.ndarray, np.ndarray],
    K: np.ndarray,
    B: np.ndarray,
    inertia_damping: float,
    null_damping_s: float,
) -> np.ndarray:
    """u (N m, (N, 7)) of the OSC law on `ctrl`'s model for the pose setpoint
    (x_des, R_des, xd_des), with per-env gains K (s^-2) and B (s^-1), each (N, 6)."""
    x_des, R_des, xd_des = setpoint
    u = np.empty_like(state.qdot)
    task_torque(
        state.J, ctrl.discrete_mass_matrix(state), state.qdot, state.x, state.R,
        x_des, R_des, xd_des, K, B, inertia_damping, null_damping_s, u,
    )  # fmt: skip
    return u + state.bias + ctrl.damping * state.qdot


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
    B[n]), without C + G + D qdot:

    f = K e + B (xd_des - J qdot); with Hd = L L^T, Z = L^-1 J^T and A = Z^T Z + lambda I
    = Lambda^-1, and since Jbar^T Hd qdot = Lambda J qdot, u = J^T (w + B_null z) -
    B_null Hd qdot with A w = f and A z = J qdot (Cholesky).
    """
    e, xd, f = np.empty(6), np.empty(6), np.empty(6)
    w, z, work = np.empty(6), np.empty(6), np.empty(6)
    L, LA, product = np.empty((7, 7)), np.empty((6, 6)), np.empty((3, 3))
    Z, A = np.empty((7, 6)), np.empty((6, 6))
    for n in range(J.shape[0]):
        Jn = J[n]
        for r in range(6):
            xd[r] = dot(Jn[r], qdot[n])
        for r in range(3):
            e[r] = x_des[n, r] - x[n, r]
        log_relative(R_des[n], R[n], e[3:], product)
        for r in range(6):
            f[r] = K[n, r] * e[r] + B[n, r] * (xd_des[n, r] - xd[r])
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
