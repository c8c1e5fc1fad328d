"""The PPO collector's policy draws each agent's actor's actions and log-probabilities."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Bounded

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.ppo import PPOAgents, PPOAgentsPolicy, make_ppo_actor_critic


@pytest.mark.parametrize("mode", [InteractionType.RANDOM, InteractionType.DETERMINISTIC])
def test_agents_policy_acts_as_each_probabilistic_actor(mode):
    """Two agents, each with a learned-looking log-std, on agent-major rows: agent k's
    actions and action_log_prob are what its ProbabilisticActor (IndependentNormal) gives
    with the global generator in the state of agent k's own (to float32 rounding)."""
    actors, critics = [], []
    for seed in (0, 1):
        torch.manual_seed(seed)
        actor, critic = make_ppo_actor_critic(28, Bounded(-1, 1, shape=(6,)))
        with torch.no_grad():
            actor.module[0].module[1].state_independent_scale.copy_(
                torch.linspace(-1.0, 0.5, 6) + seed
            )
        actors.append(actor)
        critics.append(critic)
    generators = AgentGenerators(2)
    for k in range(2):
        generators[k].manual_seed(10 + k)
    policy = PPOAgentsPolicy(PPOAgents(actors, critics), generators)
    obs = torch.randn(2 * 16, 28)
    with set_interaction_type(mode), torch.no_grad():
        ours = policy(TensorDict({"observation": obs}, [32]))
        for k, actor in enumerate(actors):
            torch.manual_seed(10 + k)
            expected = actor(TensorDict({"observation": obs[16 * k : 16 * (k + 1)]}, [16]))
            rows = slice(16 * k, 16 * (k + 1))
            torch.testing.assert_close(ours["action"][rows], expected["action"])
            torch.testing.assert_close(ours["action_log_prob"][rows], expected["action_log_prob"])
            assert expected["scale"].std() > 0.1  # the log-std is not the trivial 0
