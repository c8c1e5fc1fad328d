"""The peg insertion task: hole, randomised start, observation, reward, metric."""

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_actionspaces.envs import PegInsertionEnv
from torchrl_actionspaces.envs.peg_insertion import IK_JOINT_MARGIN_RAD, INWARD, site_pose_ik
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD, robot_model

PEG_RADIUS_M = 0.006725
DEPTH_M = 0.05


def hole_frame(env: PegInsertionEnv, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Hole base position and hole frame (z out of the hole) of world i, from its mocap."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, env.batch.bind("mocap_quat")[i, 0])
    return env.batch.bind("mocap_pos")[i, 0].copy(), mat.reshape(3, 3)


class JointTracker:
    """Stiff computed-torque tracking of joint targets on the controller-side arm model:
    u = H(q) (w^2 (q_des - q) - 2 w qdot) + C(q, qdot) + D qdot, w = 30 rad/s."""

    def __init__(self) -> None:
        self.model = robot_model("peg", gravity=False)
        self.data = mujoco.MjData(self.model)
        self.tip = self.model.site("peg_tip").id
        self.mass = np.zeros((7, 7))

    def torque(self, q: np.ndarray, qdot: np.ndarray, q_des: np.ndarray) -> np.ndarray:
        w = 30.0
        self.data.qpos[:] = q
        self.data.qvel[:] = qdot
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_fullM(self.model, self.data, self.mass)
        accel = w * w * (q_des - q) - 2 * w * qdot
        return self.mass @ accel + self.data.qfrc_bias + 0.5 * qdot

    def waypoints(self, env: PegInsertionEnv, i: int, offset_m: float, depths_m) -> list:
        """IK joint targets along the hole axis of world i, `offset_m` beside it along the
        hole's x, the peg aligned; `depths_m` are tip heights above the hole base."""
        pos, mat = hole_frame(env, i)
        q = env.aligned_q[i]
        out = [q]
        for h in depths_m:
            target = pos + h * mat[:, 2] + offset_m * mat[:, 0]
            q = site_pose_ik(self.model, self.data, self.tip, target, mat @ INWARD, q)
            assert q is not None
            out.append(q)
        return out


def track(env: PegInsertionEnv, waypoints: list, substeps_per_waypoint: int = 8) -> np.ndarray:
    """Track each world's waypoint list for one episode; return the tip height above the
    hole base plane (m) at every substep, (substeps, num_envs)."""
    tracker = JointTracker()
    heights = []
    for k in range(env.episode_substeps):
        torque = np.stack(
            [
                tracker.torque(
                    env.qpos[i, :7],
                    env.qvel[i, :7],
                    wps[min(k // substeps_per_waypoint, len(wps) - 1)],
                )
                for i, wps in enumerate(waypoints)
            ]
        )
        env.substep(torque)
        heights.append(
            [
                (env.site_pos(env._tip)[i] - hole_frame(env, i)[0]) @ hole_frame(env, i)[1][:, 2]
                for i in range(env.num_envs)
            ]
        )
    assert not env._unstable.any()
    return np.array(heights)


@pytest.mark.parametrize("num_envs", [1, 8])
def test_specs(num_envs):
    check_env_specs(PegInsertionEnv(num_envs=num_envs, seed=0))


def _rollout(seed: int):
    env = PegInsertionEnv(num_envs=2, seed=seed)
    torch.manual_seed(123)
    rollout = env.rollout(20, break_when_any_done=False)
    return rollout, env.hole_pos.copy()


def test_same_seed_same_rollout_different_seed_different_hole():
    """Same seed and actions give bit-identical rollouts and hole poses; another seed
    draws other hole poses (positions differ by far more than 1 mm)."""
    (a, hole_a), (b, hole_b), (_, hole_c) = _rollout(0), _rollout(0), _rollout(7)
    for key in [("next", "observation"), ("next", "reward"), ("next", "metric")]:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    np.testing.assert_array_equal(hole_a, hole_b)
    assert np.linalg.norm(hole_a - hole_c, axis=1).min() > 1e-3


def test_start_is_aligned_ik_plus_small_noise_without_contact():
    """Over 100 seeded resets the IK solution puts the peg tip on the hole axis (within
    1 mm), 1 cm (+-1 mm) above the opening, its axis along the hole axis into the hole
    (within 1 deg); the start adds at most 0.01 rad per joint and has no contact; zero
    velocity."""
    env = PegInsertionEnv(num_envs=100, seed=0)
    env.reset()
    tracker = JointTracker()
    for i in range(env.num_envs):
        pos, mat = hole_frame(env, i)
        tracker.data.qpos[:] = env.aligned_q[i]
        mujoco.mj_kinematics(tracker.model, tracker.data)
        rel = tracker.data.site_xpos[tracker.tip] - pos
        axial = rel @ mat[:, 2]
        assert np.linalg.norm(rel - axial * mat[:, 2]) < 1e-3
        assert axial == pytest.approx(DEPTH_M + 0.01, abs=1e-3)
        peg_axis = tracker.data.site_xmat[tracker.tip].reshape(3, 3)[:, 2]
        assert np.degrees(np.arccos(np.clip(peg_axis @ -mat[:, 2], -1, 1))) < 1.0
        assert env.data(i).ncon == 0
    noise = env.qpos[:, :7] - env.aligned_q
    assert np.abs(noise).max() <= 0.01
    assert np.abs(noise).max() > 0.009  # the noise is there
    assert np.abs(env.qvel).max() == 0.0


def test_hole_poses_cover_the_specified_ranges():
    """100 hole poses: base positions spread over the 0.2 m cube around (0.85, 0, 1.3)
    (each coordinate spans more than 0.15 m, none outside), tilts from vertical up to
    between 40 and 45 deg, tilted in all four horizontal quadrants."""
    env = PegInsertionEnv(num_envs=100, seed=1)
    env.reset()
    rel = env.hole_pos - [0.85, 0.0, 1.3]
    assert np.abs(rel).max() <= 0.1
    assert (rel.max(0) - rel.min(0) > 0.15).all()
    axes = np.stack([hole_frame(env, i)[1][:, 2] for i in range(env.num_envs)])
    tilt = np.degrees(np.arccos(axes[:, 2]))
    assert 40.0 < tilt.max() <= 45.0 + 1e-9
    quadrant = (axes[:, 0] > 0).astype(int) * 2 + (axes[:, 1] > 0)
    assert set(quadrant[tilt > 5]) == {0, 1, 2, 3}


def test_hole_geometry_and_finer_physics_setting():
    """The hole is 16 box facets 50 mm deep on a r 0.1 m plate; hole_top is 50 mm above
    hole_base along the axis. physics_steps_per_substep=5 (0.002 s) builds and resets."""
    env = PegInsertionEnv(seed=0, physics_steps_per_substep=5)
    env.reset()
    m = env.model
    facets = [m.geom(f"hole_facet{k}") for k in range(16)]
    assert all(g.type[0] == mujoco.mjtGeom.mjGEOM_BOX for g in facets)
    np.testing.assert_allclose([2 * g.size[2] for g in facets], DEPTH_M)
    assert m.geom("hole_plate").size[0] == pytest.approx(0.1)
    pos, mat = hole_frame(env, 0)
    d = env.data(0)
    np.testing.assert_allclose(d.site("hole_base").xpos, pos, atol=1e-12)
    np.testing.assert_allclose(d.site("hole_top").xpos, pos + DEPTH_M * mat[:, 2], atol=1e-12)
    assert m.opt.timestep == pytest.approx(0.002)


def test_hole_has_2_mm_radial_clearance():
    """With the peg aligned at mid-depth, shifting it 1.8 mm sideways touches nothing and
    2.3 mm touches a facet (the facets' inner faces are a 16-gon of apothem 8.725 mm;
    1.8/2.3 mm leave 0.2 mm for the IK tolerance); with hole_clearance_m=0.007 a 6.5 mm
    shift is still free."""
    for clearance, free, blocked in ((0.002, 0.0018, 0.0023), (0.007, 0.0065, 0.0075)):
        env = PegInsertionEnv(seed=2, hole_clearance_m=clearance)
        env.reset()
        tracker = JointTracker()
        pos, mat = hole_frame(env, 0)
        d = env.data(0)
        for shift, contact in ((0.0, False), (free, False), (blocked, True)):
            target = pos + 0.03 * mat[:, 2] + shift * mat[:, 0]
            q = site_pose_ik(
                tracker.model, tracker.data, tracker.tip, target, mat @ INWARD, env.aligned_q[0]
            )
            d.qpos[:7] = q
            mujoco.mj_forward(env.model, d)
            assert (d.ncon > 0) == contact, (clearance, shift)


def test_scripted_insertion_reaches_the_bottom():
    """Stiff joint tracking of IK waypoints along the hole axis (down to 2 mm past the
    bottom) puts the tip within 1 mm of hole_base: metric 1.0, for 4 random hole poses."""
    env = PegInsertionEnv(num_envs=4, seed=3)
    env.reset()
    depths = np.linspace(DEPTH_M + 0.01, -0.002, 20)
    heights = track(env, [JointTracker().waypoints(env, i, 0.0, depths) for i in range(4)])
    assert np.abs(heights[-1]).max() < 1e-3
    out = env._output(with_reward=False)
    assert (out["metric"] == 1.0).all()
    assert (out["observation"][:, 14:17].norm(dim=1) < 1e-3).all()


def test_peg_off_axis_by_more_than_the_clearance_is_blocked_by_the_rim():
    """Driven 3 mm off the axis (> 2 mm clearance: the peg overlaps the rim by at least
    0.8 mm) towards a point 2 cm below the opening, the tip never goes more than 0.5 mm
    below the opening plane (soft-contact penetration) in the 2 s episode; metric 0."""
    env = PegInsertionEnv(num_envs=4, seed=3)
    env.reset()
    depths = np.linspace(DEPTH_M + 0.01, DEPTH_M - 0.02, 20)
    heights = track(env, [JointTracker().waypoints(env, i, 0.003, depths) for i in range(4)])
    assert heights.min() > DEPTH_M - 5e-4
    assert (env._output(with_reward=False)["metric"] == 0.0).all()


def test_observation_reward_and_metric_on_a_hand_set_state():
    """On a hand-set arm pose (gravity off, at rest, no contact, so the substep leaves it
    unchanged) the observation holds hole_base - tip, rotvec(q_hole q_peg^-1) and
    hole_top - tip, and the reward is (-100 |dp|^2 - 30 |rotvec|^2) x 0.01 s, all
    recomputed with MuJoCo quaternion functions on a separate MjData (float32 output)."""
    env = PegInsertionEnv(seed=4)
    env.reset()
    env.qpos[0, :7] = env.aligned_q[0] + [0.05, 0.0, -0.04, 0.0, 0.03, 0.06, 0.2]
    check = mujoco.MjData(env.model)
    check.qpos[:] = env.qpos[0]
    check.mocap_pos[:] = env.batch.bind("mocap_pos")[0]
    check.mocap_quat[:] = env.batch.bind("mocap_quat")[0]
    mujoco.mj_kinematics(env.model, check)
    tip, base, top = (check.site(n).xpos.copy() for n in ("peg_tip", "hole_base", "hole_top"))
    q_peg, q_hole, q_err, q_inv = (np.empty(4) for _ in range(4))
    mujoco.mju_mat2Quat(q_peg, check.site("peg_tip").xmat)
    mujoco.mju_mat2Quat(q_hole, check.site("hole_base").xmat)
    mujoco.mju_negQuat(q_inv, q_peg)
    mujoco.mju_mulQuat(q_err, q_hole, q_inv)
    rotvec = np.empty(3)
    mujoco.mju_quat2Vel(rotvec, q_err, 1.0)
    expected_reward = (-100 * np.sum((base - tip) ** 2) - 30 * np.sum(rotvec**2)) * 0.01

    out = env.step(TensorDict({"action": torch.zeros(1, 7)}, batch_size=[1]))["next"]
    assert env.data(0).ncon == 0
    obs = out["observation"][0].double().numpy()
    np.testing.assert_allclose(obs[14:17], base - tip, atol=1e-6)
    np.testing.assert_allclose(obs[17:20], rotvec, atol=1e-6)
    np.testing.assert_allclose(obs[26:29], top - tip, atol=1e-6)
    assert np.linalg.norm(rotvec) > 0.1 and np.linalg.norm(base - tip) > 0.05
    assert out["reward"].item() == pytest.approx(expected_reward, rel=1e-5)
    assert out["metric"].item() == 0.0


def test_metric_is_one_within_1_cm_of_the_hole_base():
    """Moving the (mocap) hole so that its base is 9 mm / 11 mm from the peg tip gives
    metric 1.0 / 0.0."""
    env = PegInsertionEnv(seed=5)
    env.reset()
    tip = env.site_pos(env._tip)[0]
    mocap_pos = env.batch.bind("mocap_pos")
    for distance, metric in ((0.009, 1.0), (0.011, 0.0)):
        mocap_pos[0, 0] += tip + [0.0, 0.0, -distance] - env.site_pos(env._hole_base)[0]
        env.forward()
        assert env._output(with_reward=False)["metric"].item() == metric


def test_bad_clearance_raises():
    with pytest.raises(ValueError, match="hole_clearance_m"):
        PegInsertionEnv(hole_clearance_m=0.0)


def textbook_ik(model, data, site_id, pos, mat, q_seed, margin_rad):
    """`site_pose_ik`'s damped least squares written plainly (np.clip, np.linalg.norm,
    the Jacobian's frames every iteration), as it was before its Python was trimmed."""
    q = np.array(q_seed, dtype=np.float64)
    limit = JOINT_LIMIT_RAD - margin_rad
    jac, error, quat = np.empty((6, model.nv)), np.empty(6), np.empty(4)
    for _ in range(30):
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        error[:3] = pos - data.site_xpos[site_id]
        mujoco.mju_mat2Quat(quat, (mat @ data.site_xmat[site_id].reshape(3, 3).T).ravel())
        mujoco.mju_quat2Vel(error[3:], quat, 1.0)
        if max(np.linalg.norm(error[:3]), np.linalg.norm(error[3:])) < 1e-7:
            return q
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site_id)
        j = jac[:, :7]
        step = j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(6), error)
        q = np.clip(q + step, -limit, limit)
    return None


def test_ik_equals_the_textbook_iteration_bit_for_bit():
    """The start states rest on the IK: its trimmed loop must give the plain one's q
    exactly (same operations in the same order), converged or not, over 40 targets."""
    model = robot_model("peg", gravity=False)
    data = mujoco.MjData(model)
    tip = model.site("peg_tip").id
    env = PegInsertionEnv(num_envs=1, seed=7)
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(40):
        pos, mat = env.sample_hole_pose()
        pos = pos + rng.uniform(-0.2, 0.2, 3)
        seed = rng.uniform(-1, 1, 7)
        ours = site_pose_ik(model, data, tip, pos, mat @ INWARD, seed)
        plain = textbook_ik(model, data, tip, pos, mat @ INWARD, seed, IK_JOINT_MARGIN_RAD)
        assert (ours is None) == (plain is None)
        if ours is not None:
            found += 1
            assert np.array_equal(ours, plain)
    assert 5 < found < 40  # both branches exercised
