"""Hammering: drive a nail with 20 N of static friction 10 cm into a block.

Gravity off; 3 s episodes (300 substeps, 30 policy steps); deterministic start
q = (0, -0.5, 0, -2, 0, 0, 0) with the hammer face about 14 cm above the nail head.

Observation, `observation="full"` (28): 10 q (7), 10 qdot (7), nail position h and
velocity hdot (2, m and m/s, h = 0 at the start, -0.10 fully driven), hammer_face - nail
head top (3), the rotation vector turning the face's outward normal (tool -x) onto world
-z (3), hammer_face linear and angular velocity in the world frame (6).
`observation="state"` (16, released): 10 q (7), h, 10 qdot (7), hdot. The nail terms
are multiplied by `nail_observation_scale` (1; released 10, like the joints).
Reward per substep: r = -h - hdot (per second). Metric: depth / 0.10 m, clipped to [0, 1].

The nail's static friction (frictionloss 20 N) and its joint limit are MuJoCo soft
constraints whose impedance `solimp` = (d0, dwidth, width) is a setting. Defaults (stiff):
friction (0.9999, 0.9999, 0.001), limit (0.999, 0.999, 0.001). Released: friction
(1, 0.9, 0.001) (`nail_collision.xml`), limit MuJoCo's default (0.9, 0.95, 0.001).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.robot.rotations import rotvec_aligning

NAIL_TRAVEL_M = 0.10
INITIAL_Q = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 0.0, 0.0])
OBSERVATIONS = {"full": 28, "state": 16}
MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001)


class HammerEnv(ArmTaskEnv):
    """Hammer a nail: base env taking joint torques for one 100 Hz substep.

    Args:
        observation: "full" (28 numbers) or "state" (16, released); see the module.
        nail_observation_scale: factor on the nail's h and hdot in the observation.
        nail_friction_solimp, nail_limit_solimp: solver impedance (d0, dwidth, width)
            of the nail's static friction and of its joint limit.
        num_envs, **kwargs: as `ArmTaskEnv`.
    """

    scene = "hammer"
    tool = "hammer"
    gravity = False
    episode_substeps = 300
    observation_size = 28

    def __init__(
        self,
        num_envs: int = 1,
        *,
        observation: str = "full",
        nail_observation_scale: float = 1.0,
        nail_friction_solimp: Sequence[float] = (0.9999, 0.9999, 0.001),
        nail_limit_solimp: Sequence[float] = (0.999, 0.999, 0.001),
        **kwargs,
    ) -> None:
        if observation not in OBSERVATIONS:
            raise InputError(
                f"unknown observation {observation!r}; valid: {', '.join(OBSERVATIONS)}"
            )
        self.observation = observation
        self.observation_size = OBSERVATIONS[observation]
        self.nail_observation_scale = float(nail_observation_scale)
        self._solimp = {
            "nail_friction_solimp": nail_friction_solimp,
            "nail_limit_solimp": nail_limit_solimp,
        }
        for name, value in self._solimp.items():
            if len(value) != 3 or not all(0 < v <= 1 for v in value[:2]) or not value[2] > 0:
                raise InputError(
                    f"{name} must be (d0, dwidth, width) with d0, dwidth in (0, 1] and "
                    f"width > 0, got {value}"
                )
        super().__init__(num_envs, **kwargs)

    def _build_model(self, timestep_s: float) -> mujoco.MjModel:
        model = super()._build_model(timestep_s)
        nail = model.joint("nail")
        model.dof_solimp[nail.dofadr[0], :3] = self._solimp["nail_friction_solimp"]
        model.jnt_solimp[nail.id, :3] = self._solimp["nail_limit_solimp"]
        return model

    def _setup(self) -> None:
        nail = self.model.joint("nail")
        self._nail_qpos = int(nail.qposadr[0])
        self._nail_dof = int(nail.dofadr[0])
        self._face = self.model.site("hammer_face").id
        self._nail_top = self.model.site("nail_top").id

    def _initial_state(self, index: int, data: mujoco.MjData) -> None:
        data.qpos[:NUM_JOINTS] = INITIAL_Q

    def nail_height(self) -> np.ndarray:
        """Nail position h (m) relative to its start, (num_envs,): -0.10 is fully driven."""
        return self._qpos[:, self._nail_qpos]

    def _observation(self) -> np.ndarray:
        scale = self.nail_observation_scale
        height = scale * self.nail_height()[:, None]
        speed = scale * self._qvel[:, self._nail_dof, None]
        if self.observation == "state":
            q, qdot = np.split(self.joint_observation(), 2, axis=1)
            return np.concatenate([q, height, qdot, speed], axis=1)
        face_mat = self.site_mat(self._face)
        face_normal = -face_mat[:, :, 0]
        down = np.broadcast_to([0.0, 0.0, -1.0], face_normal.shape)
        return np.concatenate(
            [
                self.joint_observation(),
                height,
                speed,
                self.site_pos(self._face) - self.site_pos(self._nail_top),
                rotvec_aligning(face_normal, down),
                self.site_velocity(self._face),
            ],
            axis=1,
        )

    def _substep_reward(self) -> np.ndarray:
        return -self.nail_height() - self._qvel[:, self._nail_dof]

    def _metric(self) -> np.ndarray:
        return np.clip(-self.nail_height() / NAIL_TRAVEL_M, 0.0, 1.0) + 0.0  # no -0.0
