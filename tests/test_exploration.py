"""The exploration measurement: what an untrained policy does in each action space."""

import math

import numpy as np
import pytest
import torch

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.study.exploration import (
    cell_config,
    critic_lag_steps,
    explore,
    explore_cell,
    main,
)
from torchrl_actionspaces.training.make import make_training_env


def test_critic_lag_is_the_clipped_updates_times_the_batch():
    # |mean return 1.5 - mean value 0.2| / 0.2 = 6.5 -> 7 updates of 2048 steps
    lag = critic_lag_steps(np.array([1.0, 2.0]), np.array([0.1, 0.3]), 0.2, 2048)
    assert lag == 7 * 2048
    assert critic_lag_steps(np.array([0.5]), np.array([0.5]), 0.2, 2048) == 0.0


def test_untrained_ppo_draws_std_one_in_the_controllers_units():
    """PPO's initial policy is N(~0, 1) per component in the controller's units, so
    with impedance's +-1 bound a fraction 2 (1 - Phi(1)) = 0.317 of the components is
    clipped; 16 episodes x 30 steps x 6 components give a standard error of 0.009, and
    the mean's offset (head gain 0.01) changes the fraction by far less."""
    expected = 2 * (1 - 0.5 * (1 + math.erf(1 / math.sqrt(2))))
    row = explore_cell("ppo", "hammer", "impedance", "paper", episodes=16)
    assert row.clipped == pytest.approx(expected, abs=0.04)
    assert row.episodes == 16 and row.critic_lag_steps is not None


def test_a_held_pose_moves_the_tool_less_than_exploration_does():
    """With a zero action the impedance controller holds the tool's pose (gravity
    compensated, the arm starting at rest), so the tool moves under a millimetre per
    policy step; the untrained policy's draws move it by centimetres."""
    cfg = cell_config("ppo", "hammer", "impedance", "paper")
    env = make_training_env({**cfg, "num_envs": 4, "seed": 0}, "ppo")
    held = explore(env, lambda observation: torch.zeros(observation.shape[0], 6))
    assert np.sqrt(np.mean(held["step_m"] ** 2)) < 1e-3
    assert len(held["score"]) == 4
    row = explore_cell("ppo", "hammer", "impedance", "paper", episodes=4)
    assert row.tool_step_mm > 10.0


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="controller"):
        main(["--controllers", "osc2", "--episodes", "2"])
    with pytest.raises(InputError, match="difference"):
        main(["--released", "ppo_lr,no_such_row", "--episodes", "2"])
    with pytest.raises(InputError, match="episodes"):
        main(["--episodes", "0"])
    with pytest.raises(InputError, match="bound-scales"):
        main(["--bound-scales", "1,0", "--episodes", "2"])
    with pytest.raises(InputError, match="bound-scales"):
        main(["--bound-scales", "wide", "--episodes", "2"])
    with pytest.raises(InputError, match="bound-scales"):
        main(["--bound-scales", "inf", "--episodes", "2"])
    with pytest.raises(InputError, match="seed"):
        main(["--seed", "-1", "--episodes", "2"])


def test_the_bound_scales_how_far_sac_moves_joint_pds_tool():
    """SAC squashes onto the Box and joint PD's setpoint is q(t_k) + 0.4 a, so a bound
    twice as wide doubles every setpoint step of the same draws. With the low joint PD
    gains the tool's step follows the setpoint's, so the RMS tool step doubles too
    (measured 2.02 over 128 episodes; 16 episodes here, 20% allowed for the arm's
    nonlinearity and the sampling)."""
    narrow = explore_cell("sac", "hammer", "joint_pd", "released", episodes=16)
    wide = explore_cell("sac", "hammer", "joint_pd", "released", episodes=16, bound_scale=2.0)
    assert wide.profile == "released x2" and narrow.profile == "released"
    assert wide.tool_step_mm / narrow.tool_step_mm == pytest.approx(2.0, rel=0.2)
