"""Direct torque control (paper eq. 2).

    u = u_ff + G(q),    u_ff = s (m_s / m_s[0]) a

with s = 2.2 N m per unit action, m_s the subtree masses (kg, tool included) so each
joint's authority scales with the mass it carries, and G(q) the gravity torque of the
controller's model (added only where the task has gravity). No setpoint is tracked:
u_ff is held over the substeps, G is recomputed each substep.
"""

from __future__ import annotations

import numba
import numpy as np

from torchrl_actionspaces.envs.base import clip_and_save
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.transforms.base import ControllerTransform
from torchrl_actionspaces.transforms.model import (
    NO_ROWS,
    KernelArrays,
    RobotState,
    read_quantities,
)


class TorqueController(ControllerTransform):
    """Policy action -> feed-forward joint torque, plus gravity compensation.

    Args:
        scale_nm: joint-1 torque per unit action (N m); joint i gets
            scale_nm * m_s[i] / m_s[0].
        bound: action bound, policy units (PPO default 136: joint 1 up to 300 N m;
            SAC 2.73: up to 6 N m).
        gravity_compensation: add G(q) where the task has gravity.
    """

    def __init__(
        self,
        *,
        scale_nm: float = 2.2,
        bound: float | np.ndarray = 136.0,
        gravity_compensation: bool = True,
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
    ) -> None:
        super().__init__(
            action_dim=NUM_JOINTS,
            bound=bound,
            needs=frozenset({"gravity"} if gravity_compensation else ()),
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
        )
        self.scale_nm = float(scale_nm)
        self.gravity_compensation = gravity_compensation

    def on_bind(self) -> None:
        self.torque_per_unit = self.scale_nm * self.subtree_mass / self.subtree_mass[0]

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        return (self.torque_per_unit * action,)

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        (u_ff,) = setpoint
        u = np.empty_like(u_ff)
        G = state.gravity if self.gravity_compensation else NO_ROWS
        torque_law(u_ff, self.gravity_compensation, G, u)
        return u

    def fused_torque(
        self, setpoint: tuple[np.ndarray, ...], arrays: KernelArrays, torque: tuple
    ) -> bool:
        (u_ff,) = setpoint
        return torque_substep(
            u_ff, self.gravity_compensation, arrays.model, arrays.gravity_model,
            arrays.outputs, arrays.u, torque,
        )  # fmt: skip


@numba.njit(cache=True)
def torque_law(u_ff: np.ndarray, gravity_compensation: bool, G: np.ndarray, u: np.ndarray) -> None:
    """u = u_ff (+ G with gravity compensation) (N m), per env."""
    for n in range(u.shape[0]):
        for j in range(u.shape[1]):
            u[n, j] = u_ff[n, j] + G[n, j] if gravity_compensation else u_ff[n, j]


@numba.njit(cache=True)
def torque_substep(
    u_ff: np.ndarray,
    gravity_compensation: bool,
    model: tuple,
    gravity_model: tuple,
    outputs: tuple,
    u: np.ndarray,
    torque: tuple,
) -> bool:
    """A substep's torque, applied: G read from the worlds, u = `torque_law`, ctrl =
    clip(u) (`clip_and_save` of the base env's `torque` arrays); whether any world is
    finished."""
    read_quantities(model, gravity_model, outputs)
    torque_law(u_ff, gravity_compensation, outputs[5], u)
    return clip_and_save(u, *torque)
