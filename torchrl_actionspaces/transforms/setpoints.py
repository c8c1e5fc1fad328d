"""The setpoint classes: a joint setpoint (joint PD, inverse dynamics) and a tool-site
pose setpoint (impedance, OSC, variable impedance), each computed once per policy step
from the action and the state at t_k, and the gain helpers of the laws they feed."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.envs.robot import NUM_JOINTS
from torchrl_actionspaces.envs.rotations import rotvec_to_mat
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.transforms.base import ControllerTransform
from torchrl_actionspaces.transforms.model import RobotState

FRAMES = ("world", "tool")
STIFFNESS = (2.0, 2.0, 2.0, 6.0, 6.0, 6.0)  # the paper's task-space K (s^-2)


def critical_damping(stiffness: float | np.ndarray) -> float | np.ndarray:
    """B = 2 sqrt(K) (s^-1): e'' = -K e - B e' is critically damped."""
    return 2 * np.sqrt(stiffness)


def six(values: float | np.ndarray) -> np.ndarray:
    """One number per task-space axis: `values` broadcast to 6 floats (a copy)."""
    return np.broadcast_to(np.asarray(values, dtype=float), (6,)).copy()


def task_gains(stiffness: float | np.ndarray, damping: float | np.ndarray | None):
    """(K (s^-2), B (s^-1)), 6 each: B = `critical_damping`(K) unless given."""
    K = six(stiffness)
    return K, critical_damping(K) if damping is None else six(damping)


def positive(name: str, value: float) -> float:
    """`value` as a float; InputError unless it is > 0."""
    if not value > 0:
        raise InputError(f"{name} must be positive, got {value}")
    return float(value)


class JointSetpointController(ControllerTransform):
    """Shared by joint PD and inverse dynamics: a joint position (and velocity) setpoint.

        q_des = q(t_k) + s a[0:7],   qd_des = 0, or s_v a[7:14] with velocity setpoints

    Args:
        scale_rad: s, joint setpoint change per unit action (rad).
        bound: action bound (policy units), one value or one per action number.
        velocity_setpoints: the action also carries qd_des (14 numbers instead of 7).
        velocity_scale_rad_s: s_v, qd_des per unit action (rad/s); default s per 1 s.
        needs, mass_scale, model_tool_mass_kg, substeps, inverse_dynamics_form,
            compensation: as for `ControllerTransform`.
    """

    def __init__(
        self,
        *,
        scale_rad: float,
        bound: float | np.ndarray,
        velocity_setpoints: bool,
        velocity_scale_rad_s: float | None,
        needs: frozenset[str],
        mass_scale: float,
        model_tool_mass_kg: float | None,
        substeps: int,
        inverse_dynamics_form: str = "discrete",
        compensation: str = "full",
    ) -> None:
        dim = NUM_JOINTS * (2 if velocity_setpoints else 1)
        bound = np.asarray(bound, dtype=np.float64)
        if bound.shape == (NUM_JOINTS,) and velocity_setpoints:
            bound = np.tile(bound, 2)
        super().__init__(
            action_dim=dim,
            bound=bound,
            needs=needs,
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
            inverse_dynamics_form=inverse_dynamics_form,
            compensation=compensation,
        )
        self.scale_rad = float(scale_rad)
        self.velocity_setpoints = velocity_setpoints
        self.velocity_scale_rad_s = (
            self.scale_rad if velocity_scale_rad_s is None else float(velocity_scale_rad_s)
        )

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        q_des = state.q + self.scale_rad * action[:, :NUM_JOINTS]
        if self.velocity_setpoints:
            qd_des = self.velocity_scale_rad_s * action[:, NUM_JOINTS:]
        else:
            qd_des = np.zeros_like(q_des)
        return q_des, qd_des


class PoseSetpointController(ControllerTransform):
    """Shared by the task-space controllers: a tool-site pose (and velocity) setpoint,
    and the settings every one of them takes (a subclass adds its law's own and passes
    these on as `**pose`).

        x_des = x(t_k) + s_p a[0:3]          (world frame; "tool": R(t_k) s_p a[0:3])
        R_des = Exp(s_r a[3:6]) R(t_k)
        xd_des = 0                           (or (s_p a[6:9], s_r a[9:12]) per second)

    The pose part of the action comes first (`pose_dim` numbers: 6, or 12 with velocity
    setpoints); a subclass may append `extra_dim` numbers of its own, each in [-1, 1].
    Every law reads H, C + G and the site's Jacobian and pose.

    Args:
        position_scale_m: s_p (m per unit action); default the task's (0.3 peg
            insertion, 0.9 otherwise).
        rotation_scale_rad: s_r (rad per unit action); default the task's (0.1 peg
            insertion, 0.3 otherwise).
        position_frame: "world" or "tool" (the site frame at t_k); default the task's.
        bound: action bound, policy units (PPO default 1; SAC (1.67 x3, 0.6 x3)): one
            number or one per pose number (the `extra_dim` numbers' bound is then 1), or
            one per action number.
        velocity_setpoints: the action also carries xd_des (12 pose numbers, not 6).
        null_damping_s: B_null (s^-1), the damping of joint motion that leaves the site
            still.
        compensation: "full" (C + G + D qdot, released) or "rigid_body" (C + G, the
            joint damping left to act), as for `ControllerTransform`.
        mass_scale, model_tool_mass_kg, substeps: as for `ControllerTransform`.
    """

    extra_dim = 0

    def __init__(
        self,
        *,
        position_scale_m: float | None = None,
        rotation_scale_rad: float | None = None,
        position_frame: str | None = None,
        bound: float | np.ndarray = 1.0,
        velocity_setpoints: bool = False,
        null_damping_s: float = 1.0,
        compensation: str = "full",
        mass_scale: float = 1.0,
        model_tool_mass_kg: float | None = None,
        substeps: int = 10,
    ) -> None:
        self.pose_dim = 12 if velocity_setpoints else 6
        if self.extra_dim:
            bound = np.asarray(bound, dtype=np.float64)
            if bound.size != self.pose_dim + self.extra_dim:
                pose_bound = np.broadcast_to(bound, (self.pose_dim,))
                bound = np.concatenate([pose_bound, np.ones(self.extra_dim)])
        super().__init__(
            action_dim=self.pose_dim + self.extra_dim,
            bound=bound,
            needs=frozenset({"mass_matrix", "bias", "jacobian"}),
            mass_scale=mass_scale,
            model_tool_mass_kg=model_tool_mass_kg,
            substeps=substeps,
            compensation=compensation,
        )
        if position_frame is not None and position_frame not in FRAMES:
            raise InputError(f"position_frame must be one of {FRAMES}, got {position_frame!r}")
        self._scales = (position_scale_m, rotation_scale_rad, position_frame)
        self.position_scale_m = 0.9 if position_scale_m is None else float(position_scale_m)
        self.rotation_scale_rad = 0.3 if rotation_scale_rad is None else float(rotation_scale_rad)
        self.position_frame = "world" if position_frame is None else position_frame
        self.velocity_setpoints = velocity_setpoints
        self.null_damping_s = float(null_damping_s)

    def pose_torque(
        self,
        law: Callable,
        regularisation: float,
        state: RobotState,
        pose: tuple[np.ndarray, np.ndarray, np.ndarray],
        K: np.ndarray,
        B: np.ndarray,
    ) -> np.ndarray:
        """u (N m, (N, 7)) of a task-space law kernel (`impedance_law`, `osc_law`) at
        `state` for the pose setpoint (x_des, R_des, xd_des), with per-env gains K (s^-2)
        and B (s^-1), each (N, 6), and the law's `regularisation` (J+'s damping, or
        Lambda's lambda)."""
        u = np.empty_like(state.qdot)
        law(
            pose, K, B, regularisation, self.null_damping_s, self.dt_damping,
            self.cancelled_damping, state.H, state.bias, state.J, state.x, state.R,
            state.qdot, u,
        )  # fmt: skip
        return u

    def configure_for_task(self, env: ArmTaskEnv) -> None:
        position, rotation, frame = self._scales
        task_position, task_rotation, task_frame = env.impedance_scales
        self.position_scale_m = task_position if position is None else position
        self.rotation_scale_rad = task_rotation if rotation is None else rotation
        self.position_frame = task_frame if frame is None else frame

    def pose_setpoint(
        self, action: np.ndarray, state: RobotState
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_des (N, 3), R_des (N, 3, 3), xd_des (N, 6)) from the pose part of `action`."""
        delta = self.position_scale_m * action[:, 0:3]
        if self.position_frame == "tool":
            delta = np.einsum("nij,nj->ni", state.R, delta)
        x_des = state.x + delta
        R_des = rotvec_to_mat(self.rotation_scale_rad * action[:, 3:6]) @ state.R
        if self.velocity_setpoints:
            xd_des = np.concatenate(
                [self.position_scale_m * action[:, 6:9], self.rotation_scale_rad * action[:, 9:12]],
                axis=1,
            )
        else:
            xd_des = np.zeros((action.shape[0], 6))
        return x_des, R_des, xd_des

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        return self.pose_setpoint(action, state)
