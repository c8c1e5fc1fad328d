"""The base env steps its worlds through mujoco.batch: the physics and the derived
quantities must be those of a plain loop of mj_step over one MjData per world."""

import mujoco
import numpy as np
import pytest

from torchrl_actionspaces.registry import TASKS
from torchrl_actionspaces.robot.arm import TOOL_SITES


@pytest.mark.parametrize("task", sorted(TASKS))
@pytest.mark.parametrize("threads", [1, 2])
def test_batch_stepping_is_bit_identical_to_an_mj_step_loop(task, threads):
    """50 substeps of random torques (about 15% of the limit) in 4 worlds, one of them
    finished half way and so not stepped: qpos, qvel and site poses equal, to the bit,
    those of mj_step on copies of the start data."""
    env = TASKS[task](num_envs=4, seed=0, physics_threads=threads)
    env.reset()
    loop = [env.data(i) for i in range(4)]
    rng = np.random.default_rng(0)
    for k in range(50):
        if k == 25:
            env._finished[2] = True
        torque = 0.15 * env.torque_limit_nm * rng.uniform(-1, 1, (4, 7))
        env.substep(torque)
        for i, d in enumerate(loop):
            if i == 2 and k >= 25:
                continue
            d.ctrl[:7] = torque[i]
            mujoco.mj_step(env.model, d)
    assert not env._unstable.any()
    for i, d in enumerate(loop):
        mujoco.mj_forward(env.model, d)
        np.testing.assert_array_equal(env.qpos[i], d.qpos)
        np.testing.assert_array_equal(env.qvel[i], d.qvel)
        np.testing.assert_array_equal(env._site_xpos[i], d.site_xpos)
    assert np.abs(env.qpos[:, :7] - loop[0].qpos[:7]).max() > 1e-3  # the worlds moved


@pytest.mark.parametrize("task", sorted(TASKS))
def test_site_velocity_matches_mj_object_velocity(task):
    """v_site = v + w x (x_site - c) from cvel equals mj_objectVelocity (world frame) to
    1e-12 on a moving arm, for every site of the scene."""
    env = TASKS[task](num_envs=3, seed=1)
    env.reset()
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.substep(0.1 * env.torque_limit_nm * rng.uniform(-1, 1, (3, 7)))
    for site in range(env.model.nsite):
        ours = env.site_velocity(site)
        for i in range(3):
            d = env.data(i)
            res = np.empty(6)
            mujoco.mj_objectVelocity(env.model, d, mujoco.mjtObj.mjOBJ_SITE, site, res, 0)
            np.testing.assert_allclose(ours[i], np.concatenate([res[3:], res[:3]]), atol=1e-12)
    tool_site = env.model.site(TOOL_SITES[env.tool]).id
    assert np.abs(env.site_velocity(tool_site)).max() > 1e-3  # the tool moves
