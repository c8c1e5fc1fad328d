"""Peg insertion: put the peg to the bottom of a 50 mm deep hole.

Gravity off; 2 s episodes (200 substeps, 20 policy steps).

The hole is generated in code: 16 box facets around the axis whose inner faces form a
16-gon with apothem peg radius + `hole_clearance_m` (6.725 mm + 2 mm), 50 mm deep, on a
base plate r 0.1 m, all on one mocap body so that each world has its own hole pose
(`data.mocap_pos`, `data.mocap_quat`) with one MjModel. Site `hole_base` is the bottom
centre and `hole_top` the opening centre; both have z along the axis into the hole, so
the peg is aligned when its frame equals theirs.

At every reset the hole base is drawn uniformly from a 0.2 m cube centred at
(0.85, 0, 1.3) and its axis tilted from vertical by an angle uniform in [0, 45 deg]
about a horizontal axis of uniform direction (`hole_rotation="horizontal_axis"`), or,
as the released generator drew its list of 250 holes (`"random_axis"`), rotated by an
angle uniform in [-45, 45 deg] about the axis u / |u|, u uniform in [-1, 1]^3 (tilt
mean 12.7 deg in the released list, against 22.5 deg about a horizontal axis). A pose
is drawn again when the arm cannot reach it (the released code kept a list of reachable
holes): when the wrist centre would be less than 1 cm inside the arm's reach (the
stretched-arm singularity) or the IK does not converge, for the start or for the peg at
the bottom. The start is the damped-least-squares IK solution that puts the peg on the
hole axis, aligned, tip 1 cm above the opening (`aligned_q`), plus uniform +-0.01 rad
noise per joint, redrawn while anything is in contact (the hole is redrawn after 20
draws); zero velocity.

Observation (29): 10 q (7), 10 qdot (7), hole_base - peg_tip (3), orientation error
rotvec(R_hole R_peg^T) (3), peg tip linear and angular velocity (6), hole_top - peg_tip
(3), all in the world frame (m, rad, m/s, rad/s). `observe_joints=False` drops the
joint terms (15 numbers; the released impedance config); `observation_frame="peg_tip"`
expresses the two position differences and the two velocities in the peg-tip frame
(R_tip^T v; the orientation error stays in the world frame), as released.

Reward per substep: r = -w1 ||hole_base - peg_tip||^2 - w2 ||rotvec error||^2 (per
second), `reward_weights` (w1, w2) = (100, 30) as released (the paper's are unweighted).
Metric: 1.0 when ||hole_base - peg_tip|| < 1 cm, else 0.0.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import mujoco
import numba
import numpy as np

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD, NUM_JOINTS, robot_model, scene_model
from torchrl_actionspaces.robot.rotations import (
    log_relative,
    mat_to_quat,
    relative_rotvec,
    rotvec_to_mat,
)

PEG_RADIUS_M = 0.006725
HOLE_DEPTH_M = 0.05
HOLE_FACETS = 16
HOLE_WALL_OUTER_RADIUS_M = 0.05
BASE_PLATE_RADIUS_M = 0.1
BASE_PLATE_THICKNESS_M = 0.01
HOLE_CENTRE_M = np.array([0.85, 0.0, 1.3])
HOLE_POSITION_HALF_RANGE_M = 0.1
HOLE_MAX_TILT_RAD = np.radians(45.0)
START_HEIGHT_M = 0.01
JOINT_NOISE_RAD = 0.01
SUCCESS_DISTANCE_M = 0.01
# Hole frame -> hole_base/hole_top site frame: half a turn about x, so z points inwards.
INWARD = np.diag([1.0, -1.0, -1.0])
# IK seed: the solution for the untilted hole at HOLE_CENTRE_M (peg down, tip at z 1.36).
NOMINAL_Q = np.array([0.0, 0.6681, 0.0, -1.1289, 0.0, 1.3446, 0.0])
IK_JOINT_MARGIN_RAD = 2 * JOINT_NOISE_RAD
MAX_NOISE_DRAWS = 20
REACH_MARGIN_M = 0.01
HOLE_ROTATIONS = ("horizontal_axis", "random_axis")
OBSERVATION_FRAMES = ("world", "peg_tip")


def hole_scene(clearance_m: float) -> ET.Element:
    """MJCF `<mujoco>` of the robot's table and the hole on a mocap body (m)."""
    apothem = PEG_RADIUS_M + clearance_m
    outer = HOLE_WALL_OUTER_RADIUS_M
    half_angle = np.pi / HOLE_FACETS
    root = ET.Element("mujoco", model="peg_insertion_scene")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "geom", name="floor", type="plane", size="3 3 0.1", rgba="0.8 0.8 0.8 1")
    ET.SubElement(
        world, "light", name="key", pos="0.6 0.8 3", dir="-0.1 -0.25 -1", diffuse="0.6 0.6 0.6"
    )
    # for rendering: the arm and the whole region the hole is drawn from
    ET.SubElement(
        world,
        "camera",
        name="peg_insertion",
        pos="1.1 1.6 1.75",
        xyaxes="-0.954 0.298 0 -0.077 -0.247 0.966",
        fovy="45",
    )
    ET.SubElement(
        world,
        "geom",
        name="robot_table",
        type="box",
        size="0.5 0.5 0.5",
        pos="0.2 0 0.5",
        rgba="0.5 0.4 0.3 1",
    )
    hole = ET.SubElement(world, "body", name="hole", mocap="true", pos=_fmt(HOLE_CENTRE_M))
    # Facet k: a box whose inner face is at distance `apothem` from the axis, normal at
    # angle 2 pi k / 16; its tangential half-width outer * tan(pi/16) closes the ring.
    half_size = ((outer - apothem) / 2, outer * np.tan(half_angle), HOLE_DEPTH_M / 2)
    radius = (outer + apothem) / 2
    for k in range(HOLE_FACETS):
        angle = 2 * half_angle * k
        ET.SubElement(
            hole,
            "geom",
            name=f"hole_facet{k}",
            type="box",
            size=_fmt(half_size),
            pos=_fmt((radius * np.cos(angle), radius * np.sin(angle), HOLE_DEPTH_M / 2)),
            euler=_fmt((0.0, 0.0, angle)),
            rgba="0.5 0.5 0.55 1",
        )
    ET.SubElement(
        hole,
        "geom",
        name="hole_plate",
        type="cylinder",
        size=_fmt((BASE_PLATE_RADIUS_M, BASE_PLATE_THICKNESS_M / 2)),
        pos=_fmt((0.0, 0.0, -BASE_PLATE_THICKNESS_M / 2)),
        rgba="0.45 0.45 0.5 1",
    )
    for name, z in (("hole_base", 0.0), ("hole_top", HOLE_DEPTH_M)):
        ET.SubElement(
            hole, "site", name=name, pos=_fmt((0.0, 0.0, z)), quat="0 1 0 0", size="0.003"
        )
    return root


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def site_pose_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    site_id: int,
    pos: np.ndarray,
    mat: np.ndarray,
    q_seed: np.ndarray,
    *,
    max_iterations: int = 30,
    tolerance: float = 1e-7,
    damping: float = 1e-3,
    margin_rad: float = IK_JOINT_MARGIN_RAD,
) -> np.ndarray | None:
    """Arm q putting site `site_id` at world pose (pos m, mat 3x3), or None if not found.

    Damped least squares from `q_seed`: q <- clip(q + J^T (J J^T + damping^2 I)^-1 e)
    with e = (pos - x, rotvec(mat R^T)) and J the site's 6x7 world Jacobian, clipped to
    the joint limits minus `margin_rad`; converged when both |e| parts < `tolerance`
    (m, rad). Uses `data` (of an arm-only `model`) as scratch.
    """
    q = np.array(q_seed, dtype=np.float64)
    upper = JOINT_LIMIT_RAD - margin_rad
    lower = -upper
    jac = np.empty((6, model.nv))
    jac_pos, jac_rot, j = jac[:3], jac[3:], jac[:, :NUM_JOINTS]
    error = np.empty(6)
    position_error, rotation_error = error[:3], error[3:]
    quat = np.empty(4)
    relative = np.empty((3, 3))
    regulariser = damping**2 * np.eye(6)
    # views into `data`, taken once (each attribute access of an MjData builds a new one)
    arm_q, x = data.qpos[:NUM_JOINTS], data.site_xpos[site_id]
    R_transposed = data.site_xmat[site_id].reshape(3, 3).T
    for _ in range(max_iterations):
        arm_q[:] = q
        mujoco.mj_kinematics(model, data)
        np.subtract(pos, x, out=position_error)
        np.matmul(mat, R_transposed, out=relative)
        mujoco.mju_mat2Quat(quat, relative.ravel())
        mujoco.mju_quat2Vel(rotation_error, quat, 1.0)
        # |e| as np.linalg.norm computes it, sqrt(e . e), without its dispatch
        distance = math.sqrt(position_error.dot(position_error))
        if max(distance, math.sqrt(rotation_error.dot(rotation_error))) < tolerance:
            return q
        mujoco.mj_comPos(model, data)  # the Jacobian's com-based frames
        mujoco.mj_jacSite(model, data, jac_pos, jac_rot, site_id)
        q = q + j.T @ np.linalg.solve(j @ j.T + regulariser, error)
        np.minimum(np.maximum(q, lower, out=q), upper, out=q)  # np.clip's result
    return None


@numba.njit(cache=True)
def insertion_reward(
    site_xpos: np.ndarray,
    site_xmat: np.ndarray,
    hole_base: int,
    tip: int,
    w1: float,
    w2: float,
    reward: np.ndarray,
) -> None:
    """r = -w1 ||hole_base - peg_tip||^2 - w2 ||rotvec(R_hole R_tip^T)||^2 (per second)
    of every world; operations ordered as numpy's."""
    rotation, product = np.empty(3), np.empty((3, 3))
    for n in range(reward.shape[0]):
        distance = 0.0
        for r in range(3):
            distance += (site_xpos[n, hole_base, r] - site_xpos[n, tip, r]) ** 2
        log_relative(
            site_xmat[n, hole_base].reshape(3, 3),
            site_xmat[n, tip].reshape(3, 3),
            rotation,
            product,
        )
        angle = rotation[0] ** 2 + rotation[1] ** 2 + rotation[2] ** 2
        reward[n] = -w1 * distance - w2 * angle


class PegInsertionEnv(ArmTaskEnv):
    """Insert the peg into a randomly posed hole: base env taking joint torques.

    Args:
        hole_clearance_m: radial clearance between the peg (r 6.725 mm) and the hole's
            facets (2 mm in the paper; the released code had about 7.1 mm).
        hole_rotation: "horizontal_axis" or "random_axis" (the released generator's).
        observe_joints: whether the observation starts with 10 q and 10 qdot.
        observation_frame: "world" or "peg_tip" (released) for the positions and
            velocities in the observation.
        reward_weights: (w1, w2) of the position and orientation terms.
        num_envs, **kwargs: as `ArmTaskEnv`.
    """

    scene = "peg_insertion"  # generated by hole_scene(), no asset file
    tool = "peg"
    gravity = False
    episode_substeps = 200
    observation_size = 29
    # impedance: 0.3 m and 0.1 rad per unit action, position delta in the peg-tip frame
    impedance_scales = (0.3, 0.1, "tool")
    world_records = ("aligned_q", "hole_pos", "hole_quat")

    def __init__(
        self,
        num_envs: int = 1,
        *,
        hole_clearance_m: float = 0.002,
        hole_rotation: str = "horizontal_axis",
        observe_joints: bool = True,
        observation_frame: str = "world",
        reward_weights: Sequence[float] = (100.0, 30.0),
        **kwargs,
    ) -> None:
        if not 0 < hole_clearance_m < HOLE_WALL_OUTER_RADIUS_M - PEG_RADIUS_M:
            raise InputError(f"hole_clearance_m must be in (0, 0.043) m, got {hole_clearance_m}")
        for name, value, valid in (
            ("hole_rotation", hole_rotation, HOLE_ROTATIONS),
            ("observation_frame", observation_frame, OBSERVATION_FRAMES),
        ):
            if value not in valid:
                raise InputError(f"unknown {name} {value!r}; valid: {', '.join(valid)}")
        self.hole_clearance_m = float(hole_clearance_m)
        self.hole_rotation = hole_rotation
        self.observe_joints = bool(observe_joints)
        self.observation_frame = observation_frame
        self.observation_size = 29 if self.observe_joints else 15
        if len(reward_weights) != 2:
            raise InputError(f"reward_weights takes 2 numbers, got {reward_weights}")
        self.reward_weights = tuple(float(w) for w in reward_weights)
        super().__init__(num_envs, **kwargs)

    def _build_model(self, timestep_s: float) -> mujoco.MjModel:
        scene = hole_scene(self.hole_clearance_m)
        return scene_model(scene, self.tool, gravity=self.gravity, timestep_s=timestep_s)

    def _setup(self) -> None:
        self._tip = self.model.site("peg_tip").id
        self._hole_base = self.model.site("hole_base").id
        self._hole_top = self.model.site("hole_top").id
        self._hole_mocap = int(self.model.body("hole").mocapid[0])
        self._ik_model = robot_model(self.tool, gravity=False)
        self._ik_data = mujoco.MjData(self._ik_model)
        self._ik_tip = self._ik_model.site("peg_tip").id
        # Reach pre-check: shoulder (link2) to wrist centre (link6, on joint 7's axis,
        # 0.24 m behind the tip) is at most |link2 link4| + |link4 link6| = 0.82 m.
        d = self._ik_data
        mujoco.mj_kinematics(self._ik_model, d)
        link = {i: d.body(f"link{i}").xpos.copy() for i in (2, 4, 6)}
        self._shoulder = link[2]
        self._reach_m = np.linalg.norm(link[4] - link[2]) + np.linalg.norm(link[6] - link[4])
        self._wrist_to_tip_m = np.linalg.norm(d.site_xpos[self._ik_tip] - link[6])
        self.aligned_q = np.zeros((self.num_envs, NUM_JOINTS))
        self.hole_pos = np.zeros((self.num_envs, 3))
        self.hole_quat = np.zeros((self.num_envs, 4))

    def sample_hole_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Hole base position (m) and hole frame rotation matrix, drawn with self.rng."""
        pos = HOLE_CENTRE_M + self.rng.uniform(-1, 1, 3) * HOLE_POSITION_HALF_RANGE_M
        if self.hole_rotation == "random_axis":
            axis = self.rng.uniform(-1, 1, 3)
            angle = self.rng.uniform(-HOLE_MAX_TILT_RAD, HOLE_MAX_TILT_RAD)
            return pos, rotvec_to_mat(angle * axis / np.linalg.norm(axis))
        azimuth = self.rng.uniform(0.0, 2 * np.pi)
        tilt = self.rng.uniform(0.0, HOLE_MAX_TILT_RAD)
        mat = rotvec_to_mat(tilt * np.array([np.cos(azimuth), np.sin(azimuth), 0.0]))
        return pos, mat

    def aligned_pose_ik(
        self, hole_pos: np.ndarray, hole_mat: np.ndarray, tip_height_m: float, q_seed: np.ndarray
    ) -> np.ndarray | None:
        """q with the peg aligned on the hole axis, its tip `tip_height_m` above the hole
        base, from `q_seed`; None if the wrist centre is not `REACH_MARGIN_M` inside the
        arm's reach or the IK does not converge."""
        axis = hole_mat[:, 2]
        tip = hole_pos + tip_height_m * axis
        wrist = tip + self._wrist_to_tip_m * axis
        if np.linalg.norm(wrist - self._shoulder) > self._reach_m - REACH_MARGIN_M:
            return None
        return site_pose_ik(
            self._ik_model, self._ik_data, self._ik_tip, tip, hole_mat @ INWARD, q_seed
        )

    def _initial_state(self, index: int, data: mujoco.MjData) -> None:
        while True:
            hole_pos, hole_mat = self.sample_hole_pose()
            q = self.aligned_pose_ik(hole_pos, hole_mat, HOLE_DEPTH_M + START_HEIGHT_M, NOMINAL_Q)
            if q is None or self.aligned_pose_ik(hole_pos, hole_mat, 0.0, q) is None:
                continue
            hole_quat = mat_to_quat(hole_mat)
            data.mocap_pos[self._hole_mocap] = hole_pos
            data.mocap_quat[self._hole_mocap] = hole_quat
            for _ in range(MAX_NOISE_DRAWS):
                data.qpos[:NUM_JOINTS] = q + self.rng.uniform(
                    -JOINT_NOISE_RAD, JOINT_NOISE_RAD, NUM_JOINTS
                )
                mujoco.mj_forward(self.model, data)
                if data.ncon == 0:
                    self.aligned_q[index] = q
                    self.hole_pos[index] = hole_pos
                    self.hole_quat[index] = hole_quat
                    return

    def _orientation_error(self) -> np.ndarray:
        return relative_rotvec(self.site_mat(self._hole_base), self.site_mat(self._tip))

    def _observation(self) -> np.ndarray:
        tip = self.site_pos(self._tip)
        to_base = self.site_pos(self._hole_base) - tip
        velocity = self.site_velocity(self._tip).reshape(self.num_envs, 2, 3)
        to_top = self.site_pos(self._hole_top) - tip
        if self.observation_frame == "peg_tip":  # v -> R_tip^T v
            R = self.site_mat(self._tip)
            to_base, to_top = (np.einsum("nji,nj->ni", R, v) for v in (to_base, to_top))
            velocity = np.einsum("nji,nkj->nki", R, velocity)
        terms = [to_base, self._orientation_error(), velocity.reshape(-1, 6), to_top]
        if self.observe_joints:
            terms.insert(0, self.joint_observation())
        return np.concatenate(terms, axis=1)

    def _substep_reward(self) -> np.ndarray:
        reward = np.empty(self.num_envs)
        w1, w2 = self.reward_weights
        insertion_reward(
            self._site_xpos, self._site_xmat, self._hole_base, self._tip, w1, w2, reward
        )
        return reward

    def _metric(self) -> np.ndarray:
        distance = np.linalg.norm(self.site_pos(self._hole_base) - self.site_pos(self._tip), axis=1)
        return (distance < SUCCESS_DISTANCE_M).astype(np.float64)
