"""The PPO collector's lean policy draws the actor's actions and log-probabilities."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Bounded

from torchrl_actionspaces.algorithms.ppo import GaussianPolicy, make_ppo_actor_critic


@pytest.mark.parametrize("mode", [InteractionType.RANDOM, InteractionType.DETERMINISTIC])
def test_gaussian_policy_acts_as_the_probabilistic_actor(mode):
    """Same seed, same observations, a learned-looking log-std: the same actions and
    action_log_prob as ProbabilisticActor with IndependentNormal (to float32 rounding)."""
    torch.manual_seed(0)
    actor, _ = make_ppo_actor_critic(28, Bounded(-1, 1, shape=(6,)))
    with torch.no_grad():
        for p in actor.parameters():
            if p.shape == (6,):  # the state-independent log-std
                p.copy_(torch.linspace(-1.0, 0.5, 6))
    obs = torch.randn(64, 28)
    with set_interaction_type(mode), torch.no_grad():
        torch.manual_seed(1)
        expected = actor(TensorDict({"observation": obs}, [64]))
        torch.manual_seed(1)
        ours = GaussianPolicy(actor)(TensorDict({"observation": obs}, [64]))
    torch.testing.assert_close(ours["action"], expected["action"])
    torch.testing.assert_close(ours["action_log_prob"], expected["action_log_prob"])
    assert expected["scale"].std() > 0.1  # the log-std is not the trivial 0
