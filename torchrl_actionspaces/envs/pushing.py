"""Pushing: push a block standing on a table onto a target pose.

Gravity on; 2 s episodes (200 substeps, 20 policy steps); deterministic start
q = (-0.3964, 0.9037, 0.2983, -1.3277, 0.3214, 1.0627, -0.3716), zero velocity, the
peg tip near (0.83, -0.02, 1.18) beside the block, the block at rest on the table at
(0.7, 0, 1.2) (2 um sunk into the soft contact). Scene: `assets/pushing_scene.xml`
(block 30 x 2 x 6 cm, 1 kg; target (0.7, 0.1, 1.2) at +45 deg yaw).

Observation, `observation="full"` (26): 10 q (7), 10 qdot (7), block - peg_tip position
(3) and orientation rotvec(R_block R_tip^T) (3), peg tip linear and angular velocity
(6), world frame. `observation="tip_velocity"` (6, released, where a bug overwrote the
rest): 10 x the peg tip linear and angular velocity, world frame.
`observation="state"` (27, released before that bug, at gym-kuka-mujoco 7710098):
10 x the whole state, qpos then qvel: 10 q (7), 10 x the block's free-joint qpos
(position 3, m, and quaternion w x y z 4), 10 qdot (7), 10 x the block's free-joint qvel
(linear velocity 3, m/s, world frame; angular velocity 3, rad/s, block frame).
Reward per substep (per second): r = -w1 ||dp|| - w2 ||dtheta|| - w3 (z_tip - 1.18)^2
- w4 alpha^2, with dp = p_block - p_target (m), dtheta = rotvec(R_target R_block^T)
(rad), `reward_weights` w = (10, 1, 1, 0.01) (released; the paper's are unweighted) and
alpha the angle (rad) of the peg axis from straight down (`orientation_penalty="tilt"`)
or, as released, of the whole peg-tip rotation from "peg straight down" (R_down =
diag(1, -1, -1)), its turn about the peg axis included (`"rotation"`).
`block_solimp`: the block's contact solver impedance (None: MuJoCo's 0.9 0.95 0.001;
released "1 .9 0.001").
Metric: 1 - ||p_block - p_target|| / ||p_block,0 - p_target||, 0 at the start and 1
at the target (not clipped: moving the block away gives a negative score).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numba
import numpy as np

from torchrl_actionspaces.envs.base import OBS_JOINT_SCALE, ArmTaskEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.robot.rotations import log_relative, relative_rotvec

INITIAL_Q = np.array([-0.3964, 0.9037, 0.2983, -1.3277, 0.3214, 1.0627, -0.3716])
TIP_HEIGHT_M = 1.18
OBSERVATIONS = {"full": 26, "tip_velocity": 6, "state": 27}
ORIENTATION_PENALTIES = ("tilt", "rotation")
PEG_DOWN = np.diag([1.0, -1.0, -1.0])  # the tip frame of "peg straight down", quat (0, 1, 0, 0)


@numba.njit(cache=True)
def pushing_reward(
    qpos: np.ndarray,
    xmat: np.ndarray,
    site_xpos: np.ndarray,
    site_xmat: np.ndarray,
    block_qpos: int,
    block: int,
    tip: int,
    target_pos: np.ndarray,
    target_mat: np.ndarray,
    weights: np.ndarray,
    tilt: bool,
    reward: np.ndarray,
) -> None:
    """r = -w1 ||dp|| - w2 ||dtheta|| - w3 (z_tip - 1.18)^2 - w4 alpha^2 (per second) of
    every world, as the module states: dp = p_block - p_target, dtheta =
    rotvec(R_target R_block^T), alpha the tilt atan2(||a_xy||, -a_z) of the peg axis a
    (tilt) or ||rotvec(R_tip R_down^T)|| (not tilt); operations ordered as numpy's."""
    dtheta, tip_rotation, product = np.empty(3), np.empty(3), np.empty((3, 3))
    w1, w2, w3, w4 = weights[0], weights[1], weights[2], weights[3]
    for n in range(reward.shape[0]):
        d0 = qpos[n, block_qpos] - target_pos[0]
        d1 = qpos[n, block_qpos + 1] - target_pos[1]
        d2 = qpos[n, block_qpos + 2] - target_pos[2]
        position_error = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        log_relative(target_mat, xmat[n, block].reshape(3, 3), dtheta, product)
        rotation_error = np.sqrt(dtheta[0] ** 2 + dtheta[1] ** 2 + dtheta[2] ** 2)
        R_tip = site_xmat[n, tip].reshape(3, 3)
        if tilt:
            horizontal = np.sqrt(R_tip[0, 2] * R_tip[0, 2] + R_tip[1, 2] * R_tip[1, 2])
            angle = np.arctan2(horizontal, -R_tip[2, 2])
        else:
            log_relative(R_tip, PEG_DOWN, tip_rotation, product)
            angle = np.sqrt(tip_rotation[0] ** 2 + tip_rotation[1] ** 2 + tip_rotation[2] ** 2)
        height = site_xpos[n, tip, 2] - TIP_HEIGHT_M
        reward[n] = -w1 * position_error - w2 * rotation_error - w3 * height**2 - w4 * angle**2


class PushingEnv(ArmTaskEnv):
    """Push a block to a target pose: base env taking joint torques for one substep.

    Args:
        observation: "full" (26 numbers), "tip_velocity" (6, released) or "state" (27,
            released before "tip_velocity").
        reward_weights: (w1, w2, w3, w4) of the block position, block rotation, tip
            height and peg orientation terms.
        orientation_penalty: "tilt" (the peg axis from down) or "rotation" (released).
        block_solimp: the block's contact solimp (d0, dwidth, width); None: MuJoCo's.
        num_envs, **kwargs: as `ArmTaskEnv`.
    """

    scene = "pushing"
    tool = "peg"
    gravity = True
    episode_substeps = 200
    observation_size = 26

    def __init__(
        self,
        num_envs: int = 1,
        *,
        observation: str = "full",
        reward_weights: Sequence[float] = (10.0, 1.0, 1.0, 0.01),
        orientation_penalty: str = "tilt",
        block_solimp: Sequence[float] | None = None,
        **kwargs,
    ) -> None:
        if observation not in OBSERVATIONS:
            raise InputError(
                f"unknown observation {observation!r}; valid: {', '.join(OBSERVATIONS)}"
            )
        if orientation_penalty not in ORIENTATION_PENALTIES:
            raise InputError(
                f"unknown orientation_penalty {orientation_penalty!r}; valid: "
                f"{', '.join(ORIENTATION_PENALTIES)}"
            )
        if len(reward_weights) != 4:
            raise InputError(f"reward_weights takes 4 numbers, got {reward_weights}")
        if block_solimp is not None and len(block_solimp) != 3:
            raise InputError(f"block_solimp takes (d0, dwidth, width), got {block_solimp}")
        self.observation = observation
        self.observation_size = OBSERVATIONS[observation]
        self.reward_weights = tuple(float(w) for w in reward_weights)
        self.orientation_penalty = orientation_penalty
        self.block_solimp = block_solimp
        super().__init__(num_envs, **kwargs)

    def _build_model(self, timestep_s: float) -> mujoco.MjModel:
        model = super()._build_model(timestep_s)
        if self.block_solimp is not None:
            model.geom_solimp[model.geom("block").id, :3] = self.block_solimp
        return model

    def _setup(self) -> None:
        block = self.model.joint("block")
        self._block_qpos = slice(int(block.qposadr[0]), int(block.qposadr[0]) + 7)
        self._block = self.model.body("block").id
        self._tip = self.model.site("peg_tip").id
        target = self.model.site("block_target").id
        self.target_pos = self.model.site_pos[target].copy()
        self.target_mat = np.empty(9)
        mujoco.mju_quat2Mat(self.target_mat, self.model.site_quat[target])
        self.target_mat = self.target_mat.reshape(3, 3)
        self.block_start_qpos = self._settled_block_qpos()

    def _settled_block_qpos(self) -> np.ndarray:
        """Block pose (free-joint qpos) at rest on the table after 1 s from (0.7, 0, 1.2).

        Placed exactly touching, the block would fall freely for one step (no contact at
        zero distance) and bounce; at rest the soft contact sinks it by about 2 um.
        """
        d = mujoco.MjData(self.model)
        for _ in range(round(1.0 / self.model.opt.timestep)):
            d.qpos[:NUM_JOINTS] = INITIAL_Q
            d.qvel[:NUM_JOINTS] = 0.0
            mujoco.mj_step(self.model, d)
        return d.qpos[self._block_qpos].copy()

    def _initial_state(self, index: int, data: mujoco.MjData) -> None:
        data.qpos[:NUM_JOINTS] = INITIAL_Q
        data.qpos[self._block_qpos] = self.block_start_qpos

    def block_pos(self) -> np.ndarray:
        """Block centre (m) in every world, (num_envs, 3)."""
        return self._qpos[:, self._block_qpos][:, :3].copy()

    def block_mat(self) -> np.ndarray:
        """Block orientation in every world, (num_envs, 3, 3)."""
        return self.body_mat(self._block)

    def block_error(self) -> tuple[np.ndarray, np.ndarray]:
        """The reward's block errors in every world: dp = p_block - p_target (m) and
        dtheta = rotvec(R_target R_block^T) (rad), each (num_envs, 3)."""
        return self.block_pos() - self.target_pos, relative_rotvec(
            self.target_mat, self.block_mat()
        )

    def _observation(self) -> np.ndarray:
        if self.observation == "tip_velocity":
            return OBS_JOINT_SCALE * self.site_velocity(self._tip)
        if self.observation == "state":
            return OBS_JOINT_SCALE * np.concatenate([self._qpos, self._qvel], axis=1)
        tip_mat = self.site_mat(self._tip)
        return np.concatenate(
            [
                self.joint_observation(),
                self.block_pos() - self.site_pos(self._tip),
                relative_rotvec(self.block_mat(), tip_mat),
                self.site_velocity(self._tip),
            ],
            axis=1,
        )

    def _substep_reward(self) -> np.ndarray:
        reward = np.empty(self.num_envs)
        pushing_reward(
            self._qpos, self._xmat, self._site_xpos, self._site_xmat,
            self._block_qpos.start, self._block, self._tip, self.target_pos, self.target_mat,
            np.asarray(self.reward_weights), self.orientation_penalty == "tilt", reward,
        )  # fmt: skip
        return reward

    def _metric(self) -> np.ndarray:
        start_distance = np.linalg.norm(self.block_start_qpos[:3] - self.target_pos)
        return 1.0 - np.linalg.norm(self.block_pos() - self.target_pos, axis=1) / start_distance
