"""Inverse-dynamics (computed-torque) PD control (paper eq. 5).

    q_des = q(t_k) + s a[0:7],   qd_des = 0  (or s_v a[7:14] with velocity setpoints)
    qdd* = Kp (q_des - q) + Kd (qd_des - qdot)
    u = ID(qdd*) = (H + dt D) qdd* + C + G + D_c qdot

ID inverts MuJoCo's Euler step, which treats the joint damping D implicitly: H + dt D
is the inertia one step sees. The continuous-time H qdd + C + G + D qdot, the released
code's law (`inverse_dynamics_form="continuous"`), gives joint 7 only 27% of qdd*.
Kp = 1.1 s^-2 and Kd = 2 sqrt(Kp) = 2.098 s^-1 (critical damping); s = 2.0 rad per unit
action. What the law cancels of the joint damping (`compensation`):

- "full" (released): D_c = D. The commanded acceleration is reached exactly and every
  joint follows the same decoupled second-order response; but a world whose damping is
  below D (or whose actuators give more than commanded) is left with a positive
  velocity feedback, which joint 7 cannot absorb: its own damping, Kd (H_77 + dt D_77),
  is 3% of D_77, so a world damping 3% low destabilises it.
- "rigid_body": D_c = 0, only C + G cancelled and the damping left to act (passive):
  qdd = qdd* - (H + dt D)^-1 D qdot in the nominal world (exact at rest), stable for
  any world damping and actuator gain. The wrist, whose passive damping
  D_jj / (H_jj + dt D_jj) is 12-71 s^-1 against Kd = 2.1 s^-1, then follows its
  setpoint at a crawl.
"""

from __future__ import annotations

from typing import ClassVar

import numba
import numpy as np

from torchrl_actionspaces.envs.base import clip_and_save
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD
from torchrl_actionspaces.transforms.base import (
    JointSetpointController,
    critical_damping,
    positive,
)
from torchrl_actionspaces.transforms.kernels import inverse_dynamics_torque
from torchrl_actionspaces.transforms.model import KernelArrays, RobotState, read_quantities


class InverseDynamicsController(JointSetpointController):
    """Policy action -> joint position delta, tracked with a decoupled linear response.

    Args:
        scale_rad: joint setpoint change per unit action (rad).
        bound: action bound, policy units (PPO default: the joint half-range in rad;
            SAC: 3 x half-range with scale 1.0 rad and stiffness 1.0 s^-2).
        stiffness: Kp, a gain on the joint acceleration (s^-2), the same for every
            joint. damping: Kd (s^-1), default 2 sqrt(stiffness).
        velocity_setpoints: the action also carries qd_des = velocity_scale_rad_s a[7:].
        velocity_scale_rad_s: qd_des per unit action (rad/s); default scale_rad / 1 s.
        inverse_dynamics_form: "discrete" (exact for the Euler step) or "continuous"
            (the released code's mj_inverse; joint 7 then gets about 27% of qdd*).
        compensation: "full" (C + G + D qdot, released) or "rigid_body" (C + G, the
            joint damping left to act).
    """

    renamed_settings: ClassVar[dict[str, str]] = {"kp": "stiffness", "kd": "damping"}

    def __init__(
        self,
        *,
        scale_rad: float = 2.0,
        bound: float | np.ndarray | None = None,
        stiffness: float = 1.1,
        damping: float | None = None,
        velocity_setpoints: bool = False,
        velocity_scale_rad_s: float | None = None,
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
        inverse_dynamics_form: str = "discrete",
        compensation: str = "full",
    ) -> None:
        super().__init__(
            scale_rad=scale_rad,
            bound=JOINT_LIMIT_RAD if bound is None else bound,
            velocity_setpoints=velocity_setpoints,
            velocity_scale_rad_s=velocity_scale_rad_s,
            needs=frozenset({"mass_matrix", "bias"}),
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
            compensation=compensation,
        )
        self.stiffness = positive("stiffness", stiffness)
        self.damping_gain = critical_damping(self.stiffness) if damping is None else float(damping)

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        q_des, qd_des = setpoint
        u = np.empty_like(state.q)
        inverse_dynamics_law(
            q_des, qd_des, self.stiffness, self.damping_gain, self.dt_damping,
            self.cancelled_damping, state.H, state.bias, state.q, state.qdot, u,
        )  # fmt: skip
        return u

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        q_des, qd_des = setpoint
        return inverse_dynamics_substep(
            q_des, qd_des, self.stiffness, self.damping_gain, self.dt_damping,
            self.cancelled_damping, arrays.model, arrays.gravity_model, arrays.outputs,
            arrays.q, arrays.qdot, arrays.u, torque,
        )  # fmt: skip


@numba.njit(cache=True)
def inverse_dynamics_law(
    q_des: np.ndarray,
    qd_des: np.ndarray,
    stiffness: float,
    damping: float,
    dt_damping: np.ndarray,
    cancelled_damping: np.ndarray,
    H: np.ndarray,
    bias: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
) -> None:
    """qdd* = Kp (q_des - q) + Kd (qd_des - qdot) (rad/s^2; Kp s^-2, Kd s^-1), then
    u = ID(qdd*) (`inverse_dynamics_torque`, N m), per env."""
    qdd = np.empty_like(u)
    for n in range(u.shape[0]):
        for j in range(u.shape[1]):
            qdd[n, j] = stiffness * (q_des[n, j] - q[n, j]) + damping * (qd_des[n, j] - qdot[n, j])
    inverse_dynamics_torque(H, dt_damping, qdd, bias, cancelled_damping, qdot, u)


@numba.njit(cache=True)
def inverse_dynamics_substep(
    q_des: np.ndarray,
    qd_des: np.ndarray,
    stiffness: float,
    damping: float,
    dt_damping: np.ndarray,
    cancelled_damping: np.ndarray,
    model: tuple,
    gravity_model: tuple,
    outputs: tuple,
    q: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
    torque: tuple,
) -> bool:
    """A substep's torque, applied: H and C + G read from the worlds, u =
    `inverse_dynamics_law`, ctrl = clip(u) (`clip_and_save` of the base env's `torque`
    arrays); whether any world is finished."""
    read_quantities(model, gravity_model, outputs)
    inverse_dynamics_law(
        q_des, qd_des, stiffness, damping, dt_damping, cancelled_damping, outputs[0], outputs[1], q,
        qdot, u,
    )  # fmt: skip
    return clip_and_save(u, *torque)
