"""Joint-space PD control (paper eqs. 3-4).

    q_des = q(t_k) + s a[0:7],   qd_des = 0  (or s_v a[7:14] with velocity setpoints)
    u = Kp (q_des - q) + Kd (qd_des - qdot) + G(q)

Gains from the subtree masses m_s (kg): Kp = 0.27 m_s N m/rad (7.18, 5.63, 3.92, 2.97,
2.03, 1.08, 0.59), Kd = min(dt Kp, 2 sqrt(m_s Kp)) N m s/rad with dt = 0.01 s (paper
eq. 4). s = 0.4 rad per unit action. G(q) only where the task has gravity.

The released code evaluated eq. 4 with the per-kilogram gain k = Kp / m_s = 0.27 in
place of Kp (`kd_from="unscaled"`): Kd = min(dt Kp / m_s, 2 sqrt(Kp)) = 0.0027 N m s/rad
on every joint, against 0.0027 m_s with the scaled Kp.
"""

from __future__ import annotations

import numba
import numpy as np

from torchrl_actionspaces.envs.base import clip_and_save
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD, NUM_JOINTS
from torchrl_actionspaces.transforms.base import JointSetpointController
from torchrl_actionspaces.transforms.model import (
    NO_ROWS,
    KernelArrays,
    RobotState,
    read_quantities,
)

KP_PER_KG = 0.27
KD_DT_S = 0.01
KD_FROM = ("scaled", "unscaled")


class JointPDController(JointSetpointController):
    """Policy action -> joint position delta, tracked by a PD law.

    Args:
        scale_rad: joint setpoint change per unit action (rad).
        bound: action bound, policy units (PPO default: joint half-range / 0.4; SAC:
            0.2 x joint half-range).
        kp: stiffness per joint (N m/rad); default 0.27 m_s.
        kd: damping per joint (N m s/rad); default min(0.01 s Kp, 2 sqrt(m_s Kp)).
        kd_from: the gain the default Kd is computed from: "scaled" Kp (the formula
            above) or "unscaled" Kp / m_s (released: min(0.01 s Kp / m_s, 2 sqrt(Kp))).
        velocity_setpoints: the action also carries qd_des = velocity_scale_rad_s a[7:].
        velocity_scale_rad_s: qd_des per unit action (rad/s); default scale_rad / 1 s.
        gravity_compensation: add G(q) where the task has gravity.
    """

    def __init__(
        self,
        *,
        scale_rad: float = 0.4,
        bound: float | np.ndarray | None = None,
        kp: np.ndarray | None = None,
        kd: np.ndarray | None = None,
        kd_from: str = "scaled",
        velocity_setpoints: bool = False,
        velocity_scale_rad_s: float | None = None,
        gravity_compensation: bool = True,
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
    ) -> None:
        super().__init__(
            scale_rad=scale_rad,
            bound=JOINT_LIMIT_RAD / scale_rad if bound is None else bound,
            velocity_setpoints=velocity_setpoints,
            velocity_scale_rad_s=velocity_scale_rad_s,
            needs=frozenset({"gravity"} if gravity_compensation else ()),
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
        )
        if kd_from not in KD_FROM:
            raise InputError(f"unknown kd_from {kd_from!r}; valid choices: {', '.join(KD_FROM)}")
        self.kd_from = kd_from
        self.gravity_compensation = gravity_compensation
        self._kp = None if kp is None else np.broadcast_to(kp, (NUM_JOINTS,)).astype(float)
        self._kd = None if kd is None else np.broadcast_to(kd, (NUM_JOINTS,)).astype(float)

    def on_bind(self) -> None:
        m_s = self.subtree_mass
        self.kp = KP_PER_KG * m_s if self._kp is None else self._kp
        gain = self.kp if self.kd_from == "scaled" else self.kp / m_s
        kd = np.minimum(KD_DT_S * gain, 2 * np.sqrt(m_s * gain))
        self.kd = kd if self._kd is None else self._kd

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        q_des, qd_des = setpoint
        u = np.empty_like(state.q)
        G = state.gravity if self.gravity_compensation else NO_ROWS
        joint_pd_law(
            q_des, qd_des, self.kp, self.kd, self.gravity_compensation, state.q, state.qdot, G, u
        )
        return u

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        q_des, qd_des = setpoint
        return joint_pd_substep(
            q_des, qd_des, self.kp, self.kd, self.gravity_compensation, arrays.model,
            arrays.gravity_model, arrays.outputs, arrays.q, arrays.qdot, arrays.u, torque,
        )  # fmt: skip


@numba.njit(cache=True)
def joint_pd_law(
    q_des: np.ndarray,
    qd_des: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    gravity_compensation: bool,
    q: np.ndarray,
    qdot: np.ndarray,
    G: np.ndarray,
    u: np.ndarray,
) -> None:
    """u = Kp (q_des - q) + Kd (qd_des - qdot) (+ G with gravity compensation) (N m),
    per env; Kp (N m/rad) and Kd (N m s/rad) per joint."""
    for n in range(u.shape[0]):
        for j in range(u.shape[1]):
            u[n, j] = kp[j] * (q_des[n, j] - q[n, j]) + kd[j] * (qd_des[n, j] - qdot[n, j])
            if gravity_compensation:
                u[n, j] = u[n, j] + G[n, j]


@numba.njit(cache=True)
def joint_pd_substep(
    q_des: np.ndarray,
    qd_des: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    gravity_compensation: bool,
    model: tuple,
    gravity_model: tuple,
    outputs: tuple,
    q: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
    torque: tuple,
) -> bool:
    """A substep's torque, applied: G read from the worlds, u = `joint_pd_law`, ctrl =
    clip(u) (`clip_and_save` of the base env's `torque` arrays); whether any world is
    finished."""
    read_quantities(model, gravity_model, outputs)
    joint_pd_law(q_des, qd_des, kp, kd, gravity_compensation, q, qdot, outputs[5], u)
    return clip_and_save(u, *torque)
