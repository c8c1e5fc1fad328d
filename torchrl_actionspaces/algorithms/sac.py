"""SAC as in the paper: the first version, with stable-baselines 2.5.0's semantics.

Per agent, separate networks with two hidden layers of 64 and ReLU: a tanh-squashed
Gaussian policy pi(s) -> (mu, log sigma), log sigma clipped to [-20, 2]; two Q networks
Q_i(s, a) and a state-value network V(s) with a Polyak-averaged target V' (no target Q
networks). Actions are in normalised units a in [-1, 1] everywhere inside SAC (the
policy's output, the replay buffer, the Q networks' input, log pi and the entropy
target); the env receives mid + half a, the controller's bound. With one draw
a~ = tanh(u), u ~ N(mu, sigma), from the policy at s, and
log pi(a~|s) = log N(u; mu, sigma) - sum log(1 - tanh(u)^2 + 1e-6):

    L_Q = sum_i 0.5 mean (Q_i(s, a) - (r + gamma (1 - terminated) V'(s')))^2
    L_V = 0.5 mean (V(s) - (min_i Q_i(s, a~) - alpha log pi(a~|s)))^2
    L_pi = mean (alpha log pi(a~|s) - Q_1(s, a~))
    L_alpha = -mean log(alpha) (log pi(a~|s) - dim(A))

(stable_baselines/sac/sac.py: the policy loss on Q1 only, each Q on the full batch, one
draw for V's target and the policy loss, the entropy target -dim(A) in normalised
units.) Each loss term's gradient reaches only its own networks. K agents (one per
seed) are one `SACAgents` module of stacked parameters; every term is per agent.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModuleBase
from tensordict.nn.probabilistic import interaction_type
from torch import Tensor, nn
from torchrl.modules import MLP

from torchrl_actionspaces.algorithms.ensemble import (
    AgentGenerators,
    PerAgent,
    StackedMLP,
    per_agent,
)

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # stable-baselines' clip of the policy's log-std
SQUASH_EPS = 1e-6  # stable-baselines' log(1 - tanh(u)^2 + eps)
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def make_sac_networks(
    observation_size: int, action_dim: int, hidden: int = 64
) -> tuple[MLP, MLP, MLP, MLP]:
    """One agent's policy (observation -> mu, log sigma), Q1, Q2 (observation + action
    -> Q) and V (observation -> V) MLPs, PyTorch's default initialisation."""

    def mlp(n_in: int, n_out: int) -> MLP:
        return MLP(
            in_features=n_in,
            out_features=n_out,
            num_cells=[hidden, hidden],
            activation_class=nn.ReLU,
        )

    q_in = observation_size + action_dim
    return (
        mlp(observation_size, 2 * action_dim),
        mlp(q_in, 1),
        mlp(q_in, 1),
        mlp(observation_size, 1),
    )


def squashed_sample(mu: Tensor, log_std: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """a = tanh(mu + sigma noise) and log pi(a) = log N(u; mu, sigma) - sum log(1 - a^2 +
    1e-6), summed over the action's dimensions (stable-baselines' squashed Gaussian)."""
    u = mu + noise * log_std.exp()
    action = torch.tanh(u)
    log_prob = (-0.5 * noise**2 - log_std - _HALF_LOG_2PI).sum(-1)
    return action, log_prob - torch.log(1.0 - action**2 + SQUASH_EPS).sum(-1)


class SACAgents(nn.Module):
    """K SAC agents (one per seed) as stacked networks, built from each agent's
    `make_sac_networks` MLPs; the target V' starts as a copy of V. `log_alpha` [K]."""

    def __init__(self, networks: list[tuple[MLP, MLP, MLP, MLP]], alpha_init: float) -> None:
        super().__init__()
        self.num_agents = len(networks)
        self.policy = StackedMLP.from_modules([n[0] for n in networks])
        self.q1 = StackedMLP.from_modules([n[1] for n in networks])
        self.q2 = StackedMLP.from_modules([n[2] for n in networks])
        self.value = StackedMLP.from_modules([n[3] for n in networks])
        self.target_value = StackedMLP.from_modules([n[3] for n in networks])
        self.target_value.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.full((self.num_agents,), math.log(alpha_init)))

    def policy_params(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """mu and the clipped log sigma at obs [K, N, observation]."""
        mu, log_std = self.policy(obs).chunk(2, -1)
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def update_target(self, tau: float) -> None:
        """V' <- (1 - tau) V' + tau V."""
        with torch.no_grad():
            torch._foreach_lerp_(
                list(self.target_value.parameters()), list(self.value.parameters()), tau
            )


def _q(net: StackedMLP, obs: Tensor, action: Tensor, detach: bool = False) -> Tensor:
    x = torch.cat([obs, action], -1)
    if not detach:
        return net(x).squeeze(-1)
    last = len(net.layers) - 1
    for i, layer in enumerate(net.layers):
        x = torch.baddbmm(layer.bias.detach(), x, layer.weight.detach().transpose(1, 2))
        if i < last:
            x = net.activation(x)
    return x.squeeze(-1)


def sac_agents_loss(
    agents: SACAgents, batch: dict[str, Tensor], noise: Tensor, *, gamma: float
) -> dict[str, Tensor]:
    """The four losses of the module docstring for each agent, shape [K], on its own
    batch: [K, B, ...] tensors observation, action (normalised), reward, terminated,
    next_observation; `noise` [K, B, A] is the standard-normal draw for a~."""
    obs, action = batch["observation"], batch["action"]
    alpha = agents.log_alpha.exp().detach().unsqueeze(-1)
    with torch.no_grad():
        next_value = agents.target_value(batch["next_observation"]).squeeze(-1)
        q_target = batch["reward"] + (1.0 - batch["terminated"]) * gamma * next_value
    loss_qvalue = 0.5 * ((agents.q1(torch.cat([obs, action], -1)).squeeze(-1) - q_target) ** 2)
    loss_qvalue = loss_qvalue + 0.5 * (
        (agents.q2(torch.cat([obs, action], -1)).squeeze(-1) - q_target) ** 2
    )
    mu, log_std = agents.policy_params(obs)
    policy_action, log_prob = squashed_sample(mu, log_std, noise)
    q1_pi = _q(agents.q1, obs, policy_action, detach=True)
    q2_pi = _q(agents.q2, obs, policy_action, detach=True)
    v_target = (torch.minimum(q1_pi, q2_pi) - alpha * log_prob).detach()
    loss_value = 0.5 * (agents.value(obs).squeeze(-1) - v_target) ** 2
    loss_actor = alpha * log_prob - q1_pi
    target_entropy = -float(action.shape[-1])
    loss_alpha = -agents.log_alpha.unsqueeze(-1) * (log_prob.detach() + target_entropy)
    return {
        "loss_actor": loss_actor.mean(1),
        "loss_qvalue": loss_qvalue.mean(1),
        "loss_value": loss_value.mean(1),
        "loss_alpha": loss_alpha.mean(1),
        "alpha": alpha.squeeze(-1),
        "entropy": -log_prob.detach().mean(1),
    }


class SACAgentsPolicy(TensorDictModuleBase):
    """The K agents' policy for the collector on agent-major rows: "observation" [K n, .]
    -> "action_unit" (normalised, in [-1, 1]) and "action" = mid + half action_unit (the
    env's). Under random exploration a draw of the squashed Gaussian (noise from agent
    k's own generator), or uniform in [-1, 1] while `warmup` is set (stable-baselines'
    random actions before learning starts); otherwise tanh(mu)."""

    def __init__(
        self, agents: SACAgents, generators: AgentGenerators, mid: Tensor, half: Tensor
    ) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["observation"], ["action", "action_unit"]
        self.agents = agents
        self.generators = generators
        self.register_buffer("action_mid", mid, persistent=False)
        self.register_buffer("action_half", half, persistent=False)
        # a buffer, so that collector worker processes share it with the policy's weights
        self.register_buffer("warmup_flag", torch.zeros((), dtype=torch.bool), persistent=False)

    @property
    def warmup(self) -> bool:
        """Uniform random actions (set by the recipe until learning starts)."""
        return bool(self.warmup_flag)

    @warmup.setter
    def warmup(self, value: bool) -> None:
        self.warmup_flag.fill_(value)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        rows = obs.shape[0]
        if self.warmup:
            shape = (rows // self.agents.num_agents, self.action_mid.shape[-1])
            unit = 2.0 * self.generators.rand(shape) - 1.0
        else:
            mu, log_std = self.agents.policy_params(per_agent(obs, self.agents.num_agents))
            if interaction_type() is InteractionType.RANDOM:
                unit = squashed_sample(mu, log_std, self.generators.normal(mu.shape[1:]))[0]
            else:
                unit = torch.tanh(mu)
        unit = unit.reshape(rows, -1)
        action = self.action_mid + self.action_half * unit
        return tensordict.set("action_unit", unit).set("action", action)


class AgentReplayBuffer:
    """K replay buffers of `capacity` transitions, one per agent, in one storage: tensors
    [K, capacity, ...], each agent its own write position and size (a transition left out
    for one agent, e.g. unstable, does not shift the others). `sample` draws each agent's
    batch uniformly from that agent's transitions only, with its own generator."""

    def __init__(self, num_agents: int, capacity: int) -> None:
        self.num_agents, self.capacity = num_agents, capacity
        self.storage: dict[str, Tensor] = {}
        self.cursor = torch.zeros(num_agents, dtype=torch.long)
        self.size = torch.zeros(num_agents, dtype=torch.long)

    def __len__(self) -> int:
        return int(self.size.min())

    def extend(self, data: dict[str, Tensor], valid: Tensor) -> None:
        """Store one transition per agent, data[key] [K, ...], for the agents in `valid`."""
        if not self.storage:
            self.storage = {
                key: torch.zeros(
                    self.num_agents, self.capacity, *value.shape[1:], dtype=value.dtype
                )
                for key, value in data.items()
            }
        agents = valid.nonzero().squeeze(-1)
        positions = self.cursor[agents]
        for key, value in data.items():
            self.storage[key][agents, positions] = value[agents]
        self.cursor[agents] = (positions + 1) % self.capacity
        self.size[agents] = torch.clamp(self.size[agents] + 1, max=self.capacity)

    def sample(self, batch_size: int, generators: AgentGenerators) -> dict[str, Tensor]:
        """[K, batch_size, ...] tensors: agent k's rows drawn uniformly from its own data."""
        index = torch.stack(
            [
                torch.randint(int(n), (batch_size,), generator=g)
                for n, g in zip(self.size.tolist(), generators.generators, strict=True)
            ]
        )
        agent = torch.arange(self.num_agents).unsqueeze(-1)
        return {key: value[agent, index] for key, value in self.storage.items()}

    def state_dict(self) -> dict:
        """Each agent's storage (an entry of a PerAgent list), write positions and sizes."""
        storage = PerAgent(
            {key: value[k] for key, value in self.storage.items()} for k in range(self.num_agents)
        )
        return {"storage": storage, "cursor": self.cursor, "size": self.size}

    def load_state_dict(self, state: dict) -> None:
        per_agent_storage = list(state["storage"])
        self.storage = {
            key: torch.stack([agent[key] for agent in per_agent_storage])
            for key in per_agent_storage[0]
        }
        self.cursor, self.size = state["cursor"].clone(), state["size"].clone()
