"""The batched base env (its 100 Hz substeps and 10 Hz steps) and the hammering task."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_actionspaces.envs import HammerEnv
from torchrl_actionspaces.envs.hammer import INITIAL_Q


def torque_td(env: HammerEnv, torque: np.ndarray) -> TensorDict:
    action = torch.as_tensor(torque, dtype=torch.float32).expand(env.num_envs, 7)
    return TensorDict({"action": action}, batch_size=env.batch_size)


def push_nail(env: HammerEnv, force_n: float, seconds: float) -> float:
    """Press the nail down with `force_n` for `seconds`, arm idle; return depth (m)."""
    env.reset()
    env.batch.bind("qfrc_applied")[:, env._nail_dof] = -force_n
    for _ in range(round(seconds / 0.01)):
        env.substep(np.zeros((env.num_envs, 7)))
    return float(-env.nail_height()[0])


@pytest.mark.parametrize("num_envs", [1, 8])
def test_specs(num_envs):
    check_env_specs(HammerEnv(num_envs=num_envs, seed=0))


def test_nail_static_friction_holds_below_20_newtons():
    """19 N for 1 s moves the nail less than 1 mm (stiff frictionloss; soft creeps ~19 cm)."""
    assert push_nail(HammerEnv(seed=0), 19.0, 1.0) < 1e-3


def test_nail_driven_above_20_newtons_and_stops_at_10_cm():
    """40 N drives the nail over 1 cm within 0.1 s; 100 N for 1 s stops it at 10 cm (+-0.5 mm)."""
    env = HammerEnv(seed=0)
    assert push_nail(env, 40.0, 0.1) > 0.01
    depth = push_nail(env, 100.0, 1.0)
    assert depth == pytest.approx(0.10, abs=5e-4)
    td = env._output(with_reward=False)
    assert td["metric"].item() == pytest.approx(1.0, abs=5e-3)


def test_arm_at_rest_stays_at_rest_without_gravity():
    """Gravity off, zero torque, zero velocity: the arm moves less than 1e-9 rad in 3 s."""
    env = HammerEnv(num_envs=2, seed=0)
    env.reset()
    for _ in range(300):
        env.substep(np.zeros((2, 7)))
    assert np.abs(env.qpos[:, :7] - INITIAL_Q).max() < 1e-9
    assert np.abs(env.qvel[:, :7]).max() < 1e-9


def test_episode_is_300_substeps_then_truncated():
    """Done only at substep 300, as truncation (not termination), for every env."""
    env = HammerEnv(num_envs=3, seed=0)
    rollout = env.rollout(
        301, policy=lambda td: td.update(torque_td(env, np.zeros(7))), break_when_any_done=False
    )
    done = rollout["next", "done"][..., 0]
    assert not done[:, :299].any()
    assert done[:, 299].all()
    assert rollout["next", "truncated"][:, 299].all()
    assert not rollout["next", "terminated"].any()
    # step 301 is the first of a new episode (rollout resets done envs)
    assert not done[:, 300].any()


def test_partial_reset_leaves_other_envs_untouched():
    """Resetting env 3 of 8 restores its start state and changes no other env's state."""
    env = HammerEnv(num_envs=8, seed=0)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step(torque_td(env, rng.uniform(-5, 5, size=(8, 7))))
    before_q, before_v = env.qpos.copy(), env.qvel.copy()
    mask = torch.zeros(8, 1, dtype=torch.bool)
    mask[3] = True
    out = env.reset(TensorDict({"_reset": mask}, batch_size=[8]))
    others = np.arange(8) != 3
    np.testing.assert_array_equal(env.qpos[others], before_q[others])
    np.testing.assert_array_equal(env.qvel[others], before_v[others])
    np.testing.assert_allclose(env.qpos[3, :7], INITIAL_Q)
    assert np.abs(before_q[3, :7] - INITIAL_Q).max() > 1e-3  # it had moved
    np.testing.assert_allclose(out["q"][3].numpy(), INITIAL_Q, atol=1e-7)
    assert env._substep_count[3] == 0 and (env._substep_count[others] == 20).all()


def _rollout(seed: int) -> TensorDict:
    env = HammerEnv(num_envs=2, seed=seed)
    torch.manual_seed(123)
    return env.rollout(50, break_when_any_done=False)


def test_same_seed_same_rollout_and_hammering_is_deterministic():
    """Same seed and actions give identical rollouts. Hammering has no randomness (fixed
    start, fixed nail), so a different env seed gives the same rollout too."""
    a, b, c = _rollout(0), _rollout(0), _rollout(7)
    for key in [("next", "observation"), ("next", "reward"), ("next", "metric")]:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
        torch.testing.assert_close(a[key], c[key], rtol=0, atol=0)


def test_observation_layout_at_start():
    """28 numbers: 10 q, 10 qdot, nail h and hdot, face - nail top, face-normal rotvec,
    face velocity. At the start the face is 14 cm above the nail, pointing 4 deg off down."""
    obs = HammerEnv(seed=0).reset()["observation"][0].double().numpy()
    assert obs.shape == (28,)
    np.testing.assert_allclose(obs[:7], 10 * INITIAL_Q, atol=1e-6)
    np.testing.assert_allclose(obs[7:16], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs[16:19], [0.0201, 0.0, 0.1412], atol=1e-3)
    # tool -x at the start is (0.0707, 0, -0.9975): 0.0708 rad from -z, about world y
    np.testing.assert_allclose(obs[19:22], [0.0, 0.0708, 0.0], atol=1e-3)
    np.testing.assert_allclose(obs[22:], 0.0, atol=1e-6)


def test_reward_is_minus_height_minus_velocity_times_dt():
    """Reward of one substep = (-h - hdot) x 0.01 s at the state after it."""
    env = HammerEnv(seed=0)
    env.reset()
    env.qpos[0, env._nail_qpos] = -0.03
    env.qvel[0, env._nail_dof] = -0.2
    env.batch.bind("qfrc_applied")[0, env._nail_dof] = -50.0
    out = env.step(torque_td(env, np.zeros(7)))["next"]
    h, hdot = out["observation"][0, 14].item(), out["observation"][0, 15].item()
    assert h < -0.03 and hdot < 0
    assert out["reward"].item() == pytest.approx((-h - hdot) * 0.01, rel=1e-5)
    assert out["metric"].item() == pytest.approx(-h / 0.1, rel=1e-5)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="num_envs"):
        HammerEnv(num_envs=0)
    with pytest.raises(ValueError, match="physics_steps_per_substep"):
        HammerEnv(physics_steps_per_substep=0)
    env = HammerEnv(num_envs=2, seed=0)
    env.reset()
    torque = np.zeros((2, 7))
    torque[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"env index\(es\) \[1\]"):
        env.step(torque_td(env, torque))
    with pytest.raises(ValueError, match="shape"):
        env.step(TensorDict({"action": torch.zeros(2, 6)}, batch_size=[2]))


def test_finer_physics_is_one_setting():
    """physics_steps_per_substep=5 steps 5 x 0.002 s per substep; the nail still holds."""
    env = HammerEnv(seed=0, physics_steps_per_substep=5)
    assert env.model.opt.timestep == pytest.approx(0.002)
    assert push_nail(env, 19.0, 1.0) < 1e-3
