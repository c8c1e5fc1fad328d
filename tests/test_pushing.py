"""The pushing task: scene, start, block physics, observation, reward, metric."""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_actionspaces.envs import PushingEnv
from torchrl_actionspaces.envs.peg_insertion import site_pose_ik
from torchrl_actionspaces.envs.pushing import INITIAL_Q
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.robot.arm import robot_model
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import make_training_env

ROOT = Path(__file__).resolve().parents[1]

TARGET_POS = np.array([0.7, 0.1, 1.2])
TARGET_QUAT = np.array([np.cos(np.pi / 8), 0.0, 0.0, np.sin(np.pi / 8)])  # +45 deg yaw


class JointHold:
    """Computed-torque tracking with gravity compensation on the arm model (gravity on):
    u = H(q) (w^2 (q_des - q) - 2 w qdot) + C(q, qdot) + G(q) + D qdot, w = 30 rad/s."""

    def __init__(self) -> None:
        self.model = robot_model("peg", gravity=True)
        self.data = mujoco.MjData(self.model)
        self.mass = np.zeros((7, 7))

    def torque(self, env: PushingEnv, q_des: np.ndarray) -> np.ndarray:
        w = 30.0
        q, qdot = env.qpos[0, :7], env.qvel[0, :7]
        self.data.qpos[:] = q
        self.data.qvel[:] = qdot
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_fullM(self.model, self.data, self.mass)
        accel = w * w * (q_des - q) - 2 * w * qdot
        return (self.mass @ accel + self.data.qfrc_bias + 0.5 * qdot)[None]


def block_yaw_deg(env: PushingEnv) -> float:
    mat = env.block_mat()[0]
    return float(np.degrees(np.arctan2(mat[1, 0], mat[0, 0])))


def set_block(env: PushingEnv, xy, yaw_rad: float = 0.0) -> None:
    """Put the block at rest on the table at (x, y), its start height, turned by yaw."""
    quat = [np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)]
    env.qpos[0, env._block_qpos] = [*xy, env.block_start_qpos[2], *quat]
    env.qvel[0] = 0.0
    env.forward()


@pytest.mark.parametrize("num_envs", [1, 8])
def test_specs(num_envs):
    check_env_specs(PushingEnv(num_envs=num_envs, seed=0))


def _rollout(seed: int) -> TensorDict:
    env = PushingEnv(num_envs=2, seed=seed)
    torch.manual_seed(123)
    return env.rollout(20, break_when_any_done=False)


def test_same_seed_same_rollout_and_pushing_is_deterministic():
    """Same seed and actions give identical rollouts. Pushing has no randomness (fixed
    start, fixed block and target), so a different env seed gives the same rollout too."""
    a, b, c = _rollout(0), _rollout(0), _rollout(7)
    for key in [("next", "observation"), ("next", "reward"), ("next", "metric")]:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
        torch.testing.assert_close(a[key], c[key], rtol=0, atol=0)


def test_start_state_and_contacts():
    """The start puts the peg tip at (0.83, -0.02, 1.18) (1 mm, the spec's digits), the
    block at rest at (0.7, 0, 1.2) (sunk < 10 um into the table, upright), all at rest;
    the only contacts are the block's underside on the table top (z 1.17 within 0.1 mm);
    the progress metric is 0."""
    env = PushingEnv(seed=0)
    assert env.reset()["metric"].item() == 0.0
    d = env.data(0)
    np.testing.assert_allclose(env.qpos[0, :7], INITIAL_Q)
    assert np.abs(env.qvel).max() == 0.0
    np.testing.assert_allclose(d.site("peg_tip").xpos, [0.83, -0.02, 1.18], atol=1e-3)
    np.testing.assert_allclose(env.block_pos()[0], [0.7, 0.0, 1.2], atol=1e-5)
    np.testing.assert_allclose(env.block_mat()[0], np.eye(3), atol=1e-6)
    pairs = {
        frozenset((env.model.geom(c.geom1).name, env.model.geom(c.geom2).name))
        for c in (d.contact[i] for i in range(d.ncon))
    }
    assert pairs == {frozenset(("block", "pushing_table"))}
    np.testing.assert_allclose([d.contact[i].pos[2] for i in range(d.ncon)], 1.17, atol=1e-4)
    # the block's errors at the start: 10 cm short in y, and the target's +45 deg of yaw
    dp, dtheta = env.block_error()
    np.testing.assert_allclose(dp[0], [0.0, -0.1, 0.0], atol=1e-5)
    np.testing.assert_allclose(dtheta[0], [0.0, 0.0, np.pi / 4], atol=1e-6)


def test_block_at_rest_stays_upright_and_still_for_2_s():
    """Gravity on, arm held at the start: after 2 s the block has moved less than 0.1 mm,
    tilted less than 0.1 deg and is at rest (speed < 1 mm/s); the arm is held to 1 mrad."""
    env = PushingEnv(seed=0)
    env.reset()
    hold = JointHold()
    start = env.block_pos()
    for _ in range(200):
        env.substep(hold.torque(env, INITIAL_Q))
    assert np.linalg.norm(env.block_pos() - start) < 1e-4
    up = env.block_mat()[0][:, 2]
    assert np.degrees(np.arccos(min(up[2], 1.0))) < 0.1
    assert np.linalg.norm(env.qvel[0, 7:10]) < 1e-3
    assert np.abs(env.qpos[0, :7] - INITIAL_Q).max() < 1e-3
    assert not env._unstable.any()


def test_scripted_push_moves_the_block_towards_the_target():
    """Pushing the peg tip 10 cm along +y (IK waypoints at the start height and
    orientation, tracked with gravity compensation) against the block's -y face near its
    +x end moves the block over 3 cm in +y and turns it by over 5 deg (+yaw, towards the
    target's 45 deg): progress metric over 0.3; the block stays upright (< 2 deg)."""
    env = PushingEnv(seed=0)
    env.reset()
    hold = JointHold()
    ik = robot_model("peg", gravity=False)
    ik_data = mujoco.MjData(ik)
    tip = ik.site("peg_tip").id
    ik_data.qpos[:] = INITIAL_Q
    mujoco.mj_kinematics(ik, ik_data)
    start_tip = ik_data.site_xpos[tip].copy()
    tip_mat = ik_data.site_xmat[tip].reshape(3, 3).copy()
    waypoints, q = [], INITIAL_Q
    for dy in np.linspace(0.0, 0.1, 20):
        q = site_pose_ik(ik, ik_data, tip, start_tip + [0.0, dy, 0.0], tip_mat, q)
        waypoints.append(q)
    for k in range(200):
        env.substep(hold.torque(env, waypoints[min(k // 8, 19)]))
    out = env._output(with_reward=False)
    assert env.block_pos()[0, 1] > 0.03
    assert block_yaw_deg(env) > 5.0
    assert out["metric"].item() > 0.3
    assert env.block_mat()[0][2, 2] > np.cos(np.radians(2.0))


@pytest.mark.parametrize(
    "xy, metric",
    [
        ((0.7, 0.0), 0.0),  # start
        ((0.7, 0.1), 1.0),  # target
        ((0.7, 0.05), 0.5),  # half way
        ((0.76, 0.1), 0.4),  # 6 cm from the target
        ((0.5, 0.1), -1.0),  # pushed the wrong way: twice the start distance
    ],
)
def test_metric_is_normalised_progress(xy, metric):
    """Metric = 1 - |p_block - p_target| / |p_block,0 - p_target| (0.1 m) on hand-set
    block positions at rest on the table, after one held substep (to 1e-4: float32 and
    the block's micrometre settling)."""
    env = PushingEnv(seed=0)
    env.reset()
    set_block(env, xy, yaw_rad=0.3)
    env.substep(JointHold().torque(env, INITIAL_Q))
    assert env._output(with_reward=False)["metric"].item() == pytest.approx(metric, abs=1e-4)


def test_observation_and_reward_on_a_hand_set_state():
    """Block placed at (0.75, 0.05) on the table, yaw 20 deg; peg tilted by a 0.3 rad joint 6
    offset; one substep. The observation holds block - tip and rotvec(q_block q_tip^-1),
    and the reward is (-10 |dp| - |dtheta| - (z_tip - 1.18)^2 - 0.01 alpha^2) x 0.01 s,
    recomputed from the post-step state with MuJoCo quaternion functions on a separate
    MjData (float32 output: relative 1e-5)."""
    env = PushingEnv(seed=0)
    env.reset()
    q_arm = INITIAL_Q + [0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0]
    env.qpos[0, :7] = q_arm
    set_block(env, (0.75, 0.05), yaw_rad=np.radians(20.0))
    hold = JointHold()
    action = torch.as_tensor(hold.torque(env, q_arm), dtype=torch.float32)
    out = env.step(TensorDict({"action": action}, batch_size=[1]))["next"]

    check = mujoco.MjData(env.model)
    check.qpos[:] = env.qpos[0]
    mujoco.mj_kinematics(env.model, check)
    tip = check.site("peg_tip")
    block = check.body("block")
    q_tip, q_inv, q_rel, q_target_err, q_block_inv = (np.empty(4) for _ in range(5))
    mujoco.mju_mat2Quat(q_tip, tip.xmat)
    mujoco.mju_negQuat(q_inv, q_tip)
    mujoco.mju_mulQuat(q_rel, block.xquat, q_inv)
    rel_rotvec = np.empty(3)
    mujoco.mju_quat2Vel(rel_rotvec, q_rel, 1.0)
    mujoco.mju_negQuat(q_block_inv, block.xquat)
    mujoco.mju_mulQuat(q_target_err, TARGET_QUAT, q_block_inv)
    dtheta = np.empty(3)
    mujoco.mju_quat2Vel(dtheta, q_target_err, 1.0)
    axis = tip.xmat.reshape(3, 3)[:, 2]
    alpha = np.arccos(-axis[2])
    expected = (
        -10 * np.linalg.norm(block.xpos - TARGET_POS)
        - np.linalg.norm(dtheta)
        - (tip.xpos[2] - 1.18) ** 2
        - 0.01 * alpha**2
    ) * 0.01

    obs = out["observation"][0].double().numpy()
    assert obs.shape == (26,)
    np.testing.assert_allclose(obs[:7], 10 * env.qpos[0, :7], rtol=1e-6)
    np.testing.assert_allclose(obs[14:17], block.xpos - tip.xpos, atol=1e-6)
    np.testing.assert_allclose(obs[17:20], rel_rotvec, atol=1e-6)
    assert np.degrees(alpha) > 10 and np.linalg.norm(dtheta) > 0.4
    assert out["reward"].item() == pytest.approx(expected, rel=1e-5)


def test_state_observation_is_the_released_whole_state_times_10():
    """observation="state" (gym-kuka-mujoco 7710098: KukaEnv's [qpos, qvel] / 0.1): 27
    numbers, 10 x every world's qpos then qvel, the block's free joint included and
    scaled too. Checked on a yawed block sliding at 0.3 m/s and spinning, against
    MuJoCo's own reading of the block (body pose, and mj_objectVelocity: linear velocity
    in the world frame, angular in the block's) on a separate MjData."""
    env = PushingEnv(seed=0, observation="state")
    check_env_specs(env)
    start = env.reset()["observation"][0].double().numpy()
    assert start.shape == (27,) and env.observation_spec["observation"].shape == (1, 27)
    np.testing.assert_allclose(start[:7], 10 * INITIAL_Q, rtol=1e-6)
    np.testing.assert_allclose(start[10:14], [10.0, 0.0, 0.0, 0.0], atol=1e-5)
    set_block(env, (0.75, 0.0), yaw_rad=0.3)
    env.qvel[0, 7:13] = [0.3, 0.0, 0.0, 0.5, 0.0, 2.0]  # free joint: linear, angular
    hold = JointHold()
    action = torch.as_tensor(hold.torque(env, INITIAL_Q), dtype=torch.float32)
    obs = env.step(TensorDict({"action": action}, batch_size=[1]))["next", "observation"]
    obs = obs[0].double().numpy()
    np.testing.assert_allclose(obs, 10 * np.concatenate([env.qpos[0], env.qvel[0]]), rtol=1e-6)

    check = mujoco.MjData(env.model)
    check.qpos[:], check.qvel[:] = env.qpos[0], env.qvel[0]
    mujoco.mj_forward(env.model, check)
    block = check.body("block")
    world, local = np.empty(6), np.empty(6)  # (angular, linear)
    mujoco.mj_objectVelocity(env.model, check, mujoco.mjtObj.mjOBJ_BODY, block.id, world, 0)
    mujoco.mj_objectVelocity(env.model, check, mujoco.mjtObj.mjOBJ_BODY, block.id, local, 1)
    np.testing.assert_allclose(obs[7:10], 10 * block.xpos, rtol=1e-6)
    np.testing.assert_allclose(obs[10:14], 10 * block.xquat, atol=1e-5)
    np.testing.assert_allclose(obs[14:21], 10 * env.qvel[0, :7], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(obs[21:24], 10 * world[3:], atol=1e-5)
    np.testing.assert_allclose(obs[24:27], 10 * local[:3], atol=1e-5)
    assert obs[21] > 1.0 and abs(obs[26]) > 10.0  # still sliding and spinning
    assert np.abs(world[:3] - local[:3]).max() > 0.05  # the frames differ: checked


PLANS = ROOT / "docs" / "results" / "pushing"


def _replay(plan: dict, overrides: list[str]) -> tuple[float, float]:
    """(return, score) of one episode of `plan`'s actions on the PPO training env the
    planner ran (`overrides`: pushing, impedance, profile=released), one world."""
    overrides = [o for o in overrides if not o.startswith("num_envs=")]
    cfg = load_config(RECIPES / "ppo.yaml", [*overrides, "num_envs=1"], algorithm="ppo")
    env = make_training_env(cfg, "ppo")
    total, td = 0.0, env.reset()
    low, high = env.action_spec.space.low, env.action_spec.space.high
    for action in plan["actions"]:
        td["action"] = torch.tensor([action], dtype=torch.float32).clamp(low, high)
        td = env.step(td)
        total += td["next", "reward"].item()
        td = td["next"]
    return total, td["metric"].item()


def test_a_planned_push_through_the_impedance_transform_solves_the_task():
    """The task is solvable in one 2 s episode through this project's own impedance
    controller: the open-loop plan that `docs/pushing_planner.py` found for the score
    (released profile, PPO bounds) ends with the block within 2 cm of the target (score
    >= 0.8). The plan found for the released return instead scores below the criterion
    with a higher return: the released reward ranks the solving push below it. Each
    replay gives the numbers the plan file records (float32 rewards: 1e-4)."""
    record = json.loads((PLANS / "plans_impedance.json").read_text())
    plans = record["plans"]
    replayed = {name: _replay(plans[name], record["overrides"]) for name in ("metric", "return")}
    for name, (total, score) in replayed.items():
        assert total == pytest.approx(plans[name]["return"], abs=1e-4)
        assert score == pytest.approx(plans[name]["score"], abs=1e-4)
    assert replayed["metric"][1] >= 0.8
    assert replayed["return"][1] < 0.8
    assert replayed["return"][0] > replayed["metric"][0]
