"""PPO as in the paper (stable-baselines PPO2 on TorchRL's ClipPPOLoss).

Separate policy and value networks, two hidden layers of 64 with tanh, orthogonal
initialisation (gain sqrt 2; 0.01 for the policy head, 1 for the value head). The policy
is a Gaussian with a state-independent log-std initialised at 0 (std 1 in policy
units); its samples are clipped to the action bound by the controller, and the
unclipped sample is what the log-probability is evaluated at. The loss is

    L = -min(r A, clip(r, 1 - eps, 1 + eps) A) + vf_coef * 0.5 max((V - R)^2, (V_clip - R)^2)
        - ent_coef * H(pi)

with minibatch-normalised advantages A and the value clipped to eps around its old
value (PPO2's cliprange_vf defaulting to cliprange).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import (
    AddStateIndependentNormalScale,
    InteractionType,
    TensorDictModule,
    TensorDictModuleBase,
)
from tensordict.nn.probabilistic import interaction_type
from torch import Tensor, nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value.functional import generalized_advantage_estimate

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators, StackedMLP, per_agent


def _orthogonal(mlp: nn.Module, last_gain: float) -> nn.Module:
    layers = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    for layer in layers:
        nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
        nn.init.zeros_(layer.bias)
    nn.init.orthogonal_(layers[-1].weight, gain=last_gain)
    return mlp


def make_ppo_actor_critic(
    observation_size: int, action_spec: TensorSpec, hidden: int = 64
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Gaussian policy (state-independent std) and value network on "observation"."""
    action_dim = action_spec.shape[-1]
    policy_mlp = _orthogonal(
        MLP(
            in_features=observation_size,
            out_features=action_dim,
            num_cells=[hidden, hidden],
            activation_class=nn.Tanh,
        ),
        last_gain=0.01,
    )
    policy = TensorDictModule(
        nn.Sequential(policy_mlp, AddStateIndependentNormalScale(action_dim, init_value=0.0)),
        in_keys=["observation"],
        out_keys=["loc", "scale"],
    )
    actor = ProbabilisticActor(
        policy,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )
    value_mlp = _orthogonal(
        MLP(
            in_features=observation_size,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.Tanh,
        ),
        last_gain=1.0,
    )
    critic = ValueOperator(value_mlp, in_keys=["observation"])
    return actor, critic


_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class PaperPPOLoss(ClipPPOLoss):
    """ClipPPOLoss configured as stable-baselines PPO2 (the paper's PPO).

    Args:
        clip_epsilon: policy ratio clip, also the value clip (PPO2's cliprange_vf).
        ent_coef: entropy bonus coefficient. vf_coef: value loss coefficient, applied
            to 0.5 (V - R)^2 as in PPO2.
    """

    def __init__(
        self,
        actor: ProbabilisticActor,
        critic: ValueOperator,
        *,
        clip_epsilon: float = 0.2,
        ent_coef: float = 0.01,
        vf_coef: float = 0.5,
    ) -> None:
        super().__init__(
            actor,
            critic,
            clip_epsilon=clip_epsilon,
            entropy_bonus=ent_coef > 0,
            entropy_coeff=ent_coef,
            critic_coeff=0.5 * vf_coef,
            loss_critic_type="l2",
            normalize_advantage=True,
            clip_value=True,
        )

    @staticmethod
    def total(losses) -> torch.Tensor:
        """Sum of the loss terms of one forward pass."""
        return sum(v for k, v in losses.items() if k.startswith("loss_"))


class PPOAgents(nn.Module):
    """K PPO agents (one per seed): each one's policy MLP, log-std and value MLP, stacked.

    Built from K single-agent (actor, critic) pairs of `make_ppo_actor_critic`, so agent
    k starts with exactly the parameters a single-seed run would. `distribution(obs)`
    gives the Gaussian's loc and scale = max(exp(log_std), 1e-4) (TorchRL's
    AddStateIndependentNormalScale), `value(obs)` V(s); obs is [K, N, observation].
    """

    def __init__(self, actors: list[ProbabilisticActor], critics: list[ValueOperator]) -> None:
        super().__init__()
        self.num_agents = len(actors)
        self.policy = StackedMLP.from_modules([a.module[0].module[0] for a in actors])
        scales = [a.module[0].module[1] for a in actors]
        self.scale_lb = scales[0].scale_lb
        # in a submodule, so parameters() lists policy, log-std, value as the actor-critic does
        self.scale = nn.ParameterDict(
            {"log_std": torch.stack([s.state_independent_scale.detach() for s in scales])}
        )
        self.value_net = StackedMLP.from_modules([c.module for c in critics])

    def distribution(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        loc = self.policy(obs)
        log_std = self.scale["log_std"].unsqueeze(1)  # [K, 1, A]
        scale = (torch.zeros_like(loc) + log_std).exp().clamp_min(self.scale_lb)
        return loc, scale

    def value(self, obs: Tensor) -> Tensor:
        return self.value_net(obs)


class PPOAgentsPolicy(TensorDictModuleBase):
    """The K agents' policy for the collector on agent-major rows: "observation" [K n, .]
    -> "action", "action_log_prob". Under random exploration a = loc + scale eps with
    eps ~ N(0, I) from agent k's own generator and log pi(a) = sum(-eps^2 / 2 - log scale
    - log(2 pi) / 2) (what IndependentNormal draws and evaluates); otherwise a = loc."""

    def __init__(self, agents: PPOAgents, generators: AgentGenerators) -> None:
        super().__init__()
        self.in_keys, self.out_keys = ["observation"], ["action", "action_log_prob"]
        self.agents = agents
        self.generators = generators

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get("observation")
        loc, scale = self.agents.distribution(per_agent(obs, self.agents.num_agents))
        if interaction_type() is InteractionType.RANDOM:
            noise = self.generators.normal(loc.shape[1:])
            action = loc + noise * scale
            log_prob = (-0.5 * noise**2 - scale.log() - _HALF_LOG_2PI).sum(-1)
        else:
            action, log_prob = loc, (-scale.log() - _HALF_LOG_2PI).sum(-1)
        return tensordict.set("action", action.reshape(obs.shape[0], -1)).set(
            "action_log_prob", log_prob.reshape(-1)
        )


def agents_advantages(
    agents: PPOAgents,
    batch: TensorDictBase,
    *,
    gamma: float,
    lmbda: float,
    timeout_terminal: bool = True,
) -> dict[str, Tensor]:
    """GAE for each env row of a collected batch [K n, T] (agent-major rows), with each
    agent's own value network: delta_t = r_t + gamma V(s'_t) (1 - terminated_t) - V(s_t),
    A_t = delta_t + gamma lambda (1 - done_t) A_t+1 (TorchRL's generalized_advantage_estimate),
    terminated = done when `timeout_terminal` (a time-limit end is not bootstrapped).
    Returns the loss inputs per agent, [K, n T, ...]: observation, action,
    action_log_prob, advantage, state_value (V before the update), value_target."""
    num_agents = agents.num_agents
    with torch.no_grad():
        obs = batch["observation"].reshape(num_agents, -1, batch["observation"].shape[-1])
        next_obs = batch["next", "observation"].reshape(obs.shape)
        value = agents.value(obs).reshape(*batch.shape, 1)
        next_value = agents.value(next_obs).reshape(*batch.shape, 1)
        done = batch["next", "done"]
        terminated = done if timeout_terminal else batch["next", "terminated"]
        advantage, value_target = generalized_advantage_estimate(
            gamma,
            lmbda,
            value,
            next_value,
            batch["next", "reward"],
            done=done,
            terminated=terminated,
        )
    return {
        "observation": obs,
        "action": batch["action"].reshape(num_agents, -1, batch["action"].shape[-1]),
        "action_log_prob": batch["action_log_prob"].reshape(num_agents, -1),
        "advantage": advantage.reshape(num_agents, -1),
        "state_value": value.reshape(num_agents, -1),
        "value_target": value_target.reshape(num_agents, -1),
    }


def _mean(x: Tensor, mask: Tensor | None) -> Tensor:
    """Per-agent mean over the batch dimension of x [K, M] (valid entries only)."""
    if mask is None:
        return x.mean(1)
    return (x * mask).sum(1) / mask.sum(1).clamp_min(1)


def _standardize(x: Tensor, mask: Tensor | None) -> Tensor:
    """(x - mean) / max(std, float32 resolution) per agent, std with Bessel's correction
    (TorchRL's advantage normalisation), over the valid entries of x [K, M]."""
    eps = torch.finfo(torch.float).resolution
    if mask is None:
        return (x - x.mean(1, keepdim=True)) / x.std(1, keepdim=True).clamp_min(eps)
    count = mask.sum(1, keepdim=True)
    loc = (x * mask).sum(1, keepdim=True) / count.clamp_min(1)
    var = ((x - loc) ** 2 * mask).sum(1, keepdim=True) / (count - 1).clamp_min(1)
    return (x - loc) / var.sqrt().clamp_min(eps)


def ppo_agents_loss(
    agents: PPOAgents,
    batch: dict[str, Tensor],
    *,
    clip_epsilon: float = 0.2,
    ent_coef: float = 0.01,
    vf_coef: float = 0.5,
) -> dict[str, Tensor]:
    """`PaperPPOLoss` (ClipPPOLoss as PPO2) for each agent on its own minibatch.

    `batch` holds [K, M, ...] tensors: observation, action, action_log_prob, advantage,
    state_value (V before the update), value_target, and optionally mask (bool [K, M]:
    the transitions that count). Returns each loss term per agent, shape [K].
    """
    mask = batch.get("mask")
    loc, scale = agents.distribution(batch["observation"])
    action = batch["action"]
    log_prob = (
        -((action - loc) ** 2) / (2 * scale**2) - scale.log() - math.log(math.sqrt(2 * math.pi))
    ).sum(-1)
    advantage = _standardize(batch["advantage"], mask)
    log_weight = log_prob - batch["action_log_prob"]
    low, high = math.log1p(-clip_epsilon), math.log1p(clip_epsilon)
    gain = torch.minimum(
        log_weight.exp() * advantage, log_weight.clamp(low, high).exp() * advantage
    )
    entropy = (0.5 + 0.5 * math.log(2 * math.pi) + torch.log(scale)).sum(-1)
    value = agents.value(batch["observation"]).squeeze(-1)
    old_value, target = batch["state_value"], batch["value_target"]
    clipped = old_value + (value - old_value).clamp(-clip_epsilon, clip_epsilon)
    value_loss = torch.maximum((target - value) ** 2, (target - clipped) ** 2)
    return {
        "loss_objective": _mean(-gain, mask),
        "loss_entropy": _mean(-ent_coef * entropy, mask),
        "loss_critic": _mean(0.5 * vf_coef * value_loss, mask),
        "entropy": _mean(entropy, mask).detach(),
    }
