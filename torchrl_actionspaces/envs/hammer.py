"""Hammering (SPEC 4.2): drive a nail with 20 N of static friction 10 cm into a block.

Gravity off; 3 s episodes (300 substeps, 30 policy steps); deterministic start
q = (0, -0.5, 0, -2, 0, 0, 0) with the hammer face about 14 cm above the nail head.

Observation (28): 10 q (7), 10 qdot (7), nail position h and velocity hdot (2, m and
m/s, h = 0 at the start, -0.10 fully driven), hammer_face - nail head top (3), the
rotation vector turning the face's outward normal (tool -x) onto world -z (3),
hammer_face linear and angular velocity in the world frame (6).
Reward per substep: r = -h - hdot (per second). Metric: depth / 0.10 m, clipped to [0, 1].
"""

from __future__ import annotations

import mujoco
import numpy as np

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.robot import NUM_JOINTS
from torchrl_actionspaces.rotations import rotvec_aligning

NAIL_TRAVEL_M = 0.10
INITIAL_Q = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 0.0, 0.0])


class HammerEnv(ArmTaskEnv):
    """Hammer a nail: base env taking joint torques for one 100 Hz substep."""

    scene = "hammer"
    tool = "hammer"
    gravity = False
    episode_substeps = 300
    observation_size = 28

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
        face_mat = self.site_mat(self._face)
        face_normal = -face_mat[:, :, 0]
        down = np.broadcast_to([0.0, 0.0, -1.0], face_normal.shape)
        return np.concatenate(
            [
                self.joint_observation(),
                self.nail_height()[:, None],
                self._qvel[:, self._nail_dof, None],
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
