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
from collections.abc import Iterable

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
LOSS_TERMS = ("loss_actor", "loss_qvalue", "loss_value", "loss_alpha")  # summed for backward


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

    def forward(self, batch: dict[str, Tensor], noise: Tensor, gamma: float) -> dict[str, Tensor]:
        """`sac_agents_loss` of these agents (the call `torch.func.functional_call` makes)."""
        return sac_agents_loss(self, batch, noise, gamma=gamma)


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


def sac_update(
    agents: SACAgents,
    optim: torch.optim.Optimizer,
    batch: dict[str, Tensor],
    noise: Tensor,
    *,
    gamma: float,
    tau: float,
) -> dict[str, Tensor]:
    """One gradient step of every agent, eagerly: backward of the LOSS_TERMS summed over
    terms and agents, `optim.step()`, then V' <- (1 - tau) V' + tau V. Returns the losses."""
    losses = sac_agents_loss(agents, batch, noise, gamma=gamma)
    optim.zero_grad()
    sum(losses[term] for term in LOSS_TERMS).sum().backward()
    optim.step()
    agents.update_target(tau)
    return losses


class CompiledSACUpdate:
    """`sac_update` with Adam as one `torch.compile`d graph (inductor's C++ kernels on the
    CPU): the losses, their gradient (`torch.func.grad`), Adam and the Polyak update, with
    no per-op Python, autograd or optimiser overhead. Called as `update(batch, noise)`.

    The trainable parameters, V', Adam's two moments and its step counts each live in one
    flat buffer, and every parameter and every entry of `optim.state` is a view into them,
    so that the module, the optimiser's state_dict (checkpoints) and an eager `sac_update`
    see the compiled steps. Adam at step t with gradient g: m <- b1 m + (1 - b1) g,
    v <- b2 v + (1 - b2) g^2, p <- p - lr / (1 - b1^t) m / (sqrt(v) / sqrt(1 - b2^t) + eps),
    torch.optim.Adam's up to float rounding. Build it after any `load_state_dict` (resume):
    loading gives the optimiser state tensors outside the buffers.
    """

    def __init__(
        self, agents: SACAgents, optim: torch.optim.Adam, *, gamma: float, tau: float
    ) -> None:
        (group,) = optim.param_groups
        if group["amsgrad"] or group["maximize"] or group["weight_decay"]:
            raise ValueError("CompiledSACUpdate implements Adam without amsgrad, maximize, decay")
        self.agents, self.gamma, self.tau = agents, gamma, tau
        self.lr, (self.beta1, self.beta2), self.eps = group["lr"], group["betas"], group["eps"]
        trained = {n: p for n, p in agents.named_parameters() if p.requires_grad}
        target = {f"target_value.{n}": p for n, p in agents.target_value.named_parameters()}
        self.names, self.target_names = list(trained), list(target)
        self.shapes = {n: p.shape for n, p in (trained | target).items()}
        states = [optim.state.get(p, {}) for p in trained.values()]
        if any(states) and not all(states):
            raise ValueError("Adam has state for some of the parameters only")
        self.steps = torch.tensor([float(s["step"]) if s else 0.0 for s in states])
        if self.steps.unique().numel() > 1:
            raise ValueError("Adam's parameters are at different steps")
        self.params, self.target = _flat(trained.values()), _flat(target.values())
        self.exp_avg, self.exp_avg_sq = (
            _flat(
                s[key] if s else torch.zeros_like(p)
                for s, p in zip(states, trained.values(), strict=True)
            )
            for key in ("exp_avg", "exp_avg_sq")
        )
        views = zip(
            trained.values(),
            self._views(self.params, self.names).values(),
            self._views(self.exp_avg, self.names).values(),
            self._views(self.exp_avg_sq, self.names).values(),
            strict=True,
        )
        for i, (p, param, exp_avg, exp_avg_sq) in enumerate(views):
            p.data = param
            optim.state[p] = {"step": self.steps[i], "exp_avg": exp_avg, "exp_avg_sq": exp_avg_sq}
        for name, view in self._views(self.target, self.target_names).items():
            target[name].data = view
        first = self.names.index(self.target_names[0].removeprefix("target_"))
        start = sum(self.shapes[n].numel() for n in self.names[:first])
        self.value = slice(start, start + self.target.numel())  # V's piece of self.params
        self._compiled = torch.compile(self._update, fullgraph=True, dynamic=False)
        self._shapes: dict[str, torch.Size] | None = None  # of the batch it compiled for

    def _views(self, flat: Tensor, names: list[str]) -> dict[str, Tensor]:
        """`flat`'s consecutive pieces shaped as the parameters `names`, by name."""
        pieces = flat.split([self.shapes[n].numel() for n in names])
        return {n: piece.view(self.shapes[n]) for piece, n in zip(pieces, names, strict=True)}

    def _update(
        self,
        params: Tensor,
        exp_avg: Tensor,
        exp_avg_sq: Tensor,
        steps: Tensor,
        target: Tensor,
        bias: Tensor,
        batch: dict[str, Tensor],
        noise: Tensor,
    ) -> dict[str, Tensor]:
        """The step on the flat buffers, in place; returns the losses. `bias`: Adam's
        lr / (1 - b1^t) and sqrt(1 - b2^t), computed outside (inside, inductor would
        evaluate the powers once per vector of every parameter)."""
        fixed = self._views(target, self.target_names)

        def total(flat: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
            weights = self._views(flat, self.names) | fixed
            losses = torch.func.functional_call(self.agents, weights, (batch, noise, self.gamma))
            return sum(losses[term] for term in LOSS_TERMS).sum(), losses

        grad, losses = torch.func.grad(total, has_aux=True)(params)
        steps += 1
        exp_avg.lerp_(grad, 1 - self.beta1)
        exp_avg_sq.mul_(self.beta2).addcmul_(grad, grad, value=1 - self.beta2)
        params.sub_(bias[0] * exp_avg / (exp_avg_sq.sqrt() / bias[1] + self.eps))
        target.lerp_(params[self.value], self.tau)
        return losses

    def __call__(self, batch: dict[str, Tensor], noise: Tensor) -> dict[str, Tensor]:
        """One gradient step of every agent on `batch` with `noise` (as `sac_update`).

        The first call compiles. Later calls skip dynamo's guards (about 1,500 checks of
        the module tree and constants, a quarter of the step at K = 1): what they check
        cannot change between steps but the inputs' shapes, which are checked here."""
        t = self.steps[0].item() + 1  # this step's t
        bias = torch.tensor([self.lr / (1 - self.beta1**t), math.sqrt(1 - self.beta2**t)])
        buffers = (self.params, self.exp_avg, self.exp_avg_sq, self.steps, self.target, bias)
        shapes = {key: value.shape for key, value in batch.items()} | {"noise": noise.shape}
        if self._shapes is None:
            self._shapes = shapes
            return self._compiled(*buffers, batch, noise)
        if shapes != self._shapes:
            raise ValueError(f"compiled for batch shapes {self._shapes}, got {shapes}")
        with torch.compiler.set_stance(skip_guard_eval_unsafe=True):
            return self._compiled(*buffers, batch, noise)


def _flat(tensors: Iterable[Tensor]) -> Tensor:
    """The tensors' values, concatenated into one new 1-d tensor."""
    return torch.cat([t.detach().reshape(-1) for t in tensors])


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
