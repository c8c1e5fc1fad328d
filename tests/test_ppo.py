"""PPO: the collector's policy draws each agent's actor's actions; PaperPPOLoss and the
recipe's advantages against hand computations."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Bounded

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.ppo import (
    PaperPPOLoss,
    PPOAgents,
    PPOAgentsPolicy,
    agents_advantages,
    make_ppo_actor_critic,
)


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


def small_actor_critic(seed: int = 0):
    torch.manual_seed(seed)
    spec = Bounded(-torch.ones(2), torch.ones(2), (2,))
    actor, critic = make_ppo_actor_critic(3, spec, hidden=8)
    with torch.no_grad():  # a policy whose std is not 1 and a value that is not ~0
        for p in [*actor.parameters(), *critic.parameters()]:
            p.add_(0.3 * torch.randn_like(p))
    return actor, critic


def test_paper_ppo_loss_against_a_hand_computed_reference():
    """On 6 transitions whose ratios and values fall on both sides of the clips:
    A' = (A - mean A) / std A (the minibatch's sample std, n - 1; PPO2's numpy std used n:
    a factor sqrt(1 - 1/n), 0.1% at the recipe's 512-transition minibatches);
    loss_objective = -mean min(r A', clip(r, 0.8, 1.2) A'), r = pi(a|s) / pi_old(a|s);
    loss_critic = vf_coef 0.5 mean max((V - R)^2, (V_old + clip(V - V_old, +-0.2) - R)^2)
    (PPO2's 1/2); loss_entropy = -ent_coef mean H, H = sum(1/2 log(2 pi e) + log std)."""
    actor, critic = small_actor_critic()
    loss = PaperPPOLoss(actor, critic, clip_epsilon=0.2, ent_coef=0.01, vf_coef=0.5)
    gen = torch.Generator().manual_seed(1)
    obs = torch.randn(6, 3, generator=gen)
    action = torch.randn(6, 2, generator=gen)
    with torch.no_grad():
        dist_params = actor.module[0](TensorDict({"observation": obs}, [6]))
        loc, scale = dist_params["loc"], dist_params["scale"]
        value = critic(TensorDict({"observation": obs}, [6]))["state_value"][:, 0]
    log_prob = (
        -0.5 * ((action - loc) / scale) ** 2 - scale.log() - 0.5 * math.log(2 * math.pi)
    ).sum(-1)
    ratio = torch.tensor([1.5, 0.6, 1.1, 0.7, 1.3, 0.95])  # beyond 1.2, below 0.8, inside
    advantage = torch.tensor([2.0, -1.0, 0.5, 1.5, -2.0, 0.3])
    old_value = value + torch.tensor([0.5, -0.05, 0.3, 0.0, -0.4, 0.1])
    target = value + torch.tensor([1.0, -0.3, -0.2, 0.4, 0.6, -0.1])
    batch = TensorDict(
        {
            "observation": obs,
            "action": action,
            "action_log_prob": log_prob - ratio.log(),
            "advantage": advantage[:, None],
            "state_value": old_value[:, None],
            "value_target": target[:, None],
        },
        [6],
    )
    out = loss(batch)

    a = (advantage - advantage.mean()) / advantage.std(correction=1)
    clipped_ratio = ratio.clamp(0.8, 1.2)
    objective = -torch.minimum(ratio * a, clipped_ratio * a).mean()
    clipped_value = old_value + (value - old_value).clamp(-0.2, 0.2)
    critic_loss = 0.5 * 0.5 * torch.maximum((value - target) ** 2, (clipped_value - target) ** 2)
    entropy = (0.5 * math.log(2 * math.pi * math.e) + scale.log()).sum(-1)
    torch.testing.assert_close(out["loss_objective"], objective, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["loss_critic"], critic_loss.mean(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["loss_entropy"], -0.01 * entropy.mean(), rtol=1e-5, atol=1e-6)
    assert out["clip_fraction"].item() == pytest.approx(4 / 6)  # 1.5, 0.6, 0.7, 1.3
    assert out["value_clip_fraction"].item() == pytest.approx(3 / 6)  # 0.5, 0.3, -0.4
    # the clipped branches matter: without the clips the numbers differ
    assert abs(objective + (ratio * a).mean()) > 0.05
    assert abs(critic_loss.mean() - 0.25 * ((value - target) ** 2).mean()) > 0.01


def test_gae_at_gamma_one_counts_a_time_limit_end_as_terminal():
    """agents_advantages at gamma 1, lambda 0.95 on two agents' envs of 5 steps whose
    episode hits its time limit after step 3 (done, truncated, not terminated), with
    timeout_terminal: delta_t = r_t + V(s_t+1) (1 - done_t) - V(s_t),
    A_t = delta_t + 0.95 (1 - done_t) A_t+1, the end not bootstrapped from V(s'_3), each
    agent with its own value network. Without timeout_terminal the end is bootstrapped."""
    pairs = [small_actor_critic(seed) for seed in (0, 1)]
    agents = PPOAgents([a for a, _ in pairs], [c for _, c in pairs])
    gen = torch.Generator().manual_seed(2)
    obs, next_obs = torch.randn(2, 5, 3, generator=gen), torch.randn(2, 5, 3, generator=gen)
    next_obs[:, :2], next_obs[:, 3] = obs[:, 1:3], obs[:, 4]  # s'_t = s_t+1 in the episode
    reward = torch.randn(2, 5, generator=gen)
    done = torch.tensor([False, False, True, False, False]).expand(2, 5)
    batch = TensorDict(
        {
            "observation": obs,
            "action": torch.zeros(2, 5, 2),
            "action_log_prob": torch.zeros(2, 5),
            "next": {
                "observation": next_obs,
                "reward": reward[..., None],
                "done": done[..., None],
                "truncated": done[..., None],
                "terminated": torch.zeros(2, 5, 1, dtype=torch.bool),
            },
        },
        [2, 5],
    )
    out = agents_advantages(agents, batch, gamma=1.0, lmbda=0.95, timeout_terminal=True)
    bootstrapped = agents_advantages(agents, batch, gamma=1.0, lmbda=0.95, timeout_terminal=False)
    for k, (_, critic) in enumerate(pairs):
        with torch.no_grad():
            v = critic(TensorDict({"observation": obs[k]}, [5]))["state_value"][:, 0]
            v_next = critic(TensorDict({"observation": next_obs[k]}, [5]))["state_value"][:, 0]
        keep = (~done[k]).float()
        delta = reward[k] + v_next * keep - v
        expected = torch.zeros(5)
        running = 0.0
        for t in reversed(range(5)):
            running = delta[t] + 0.95 * keep[t] * running
            expected[t] = running
        torch.testing.assert_close(out["advantage"][k], expected, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out["value_target"][k], expected + v, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(out["state_value"][k], v)
        # a truncation left as not terminal bootstraps the end from V(s'_2)
        assert abs(v_next[2]) > 0.05
        torch.testing.assert_close(
            bootstrapped["advantage"][k, 2], reward[k, 2] + v_next[2] - v[2], rtol=1e-5, atol=1e-6
        )
