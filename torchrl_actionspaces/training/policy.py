"""A policy as a function of the raw observation: one agent of a stacked module, acting
in the controller's units (`Policy`), and one agent's freshly built networks
(`single_agent`). Loading a trained one from its run: `trained.load_policies`."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs import Transform, TransformedEnv

from torchrl_actionspaces import registry
from torchrl_actionspaces.algorithms.ensemble import agent_slice, stack_agents


def single_agent(algorithm: str, env: TransformedEnv, cfg: dict[str, Any]) -> nn.Module:
    """A one-agent stacked module of `algorithm`'s networks for `env` and the run's
    config `cfg` (to load into), from its registry entry."""
    entry = registry.algorithm(algorithm)
    obs_size = env.observation_spec["observation"].shape[-1]
    return entry.stack([entry.networks(obs_size, env.action_spec, cfg)], cfg)


class Policy:
    """observation [n, obs] -> action [n, A] of one trained agent: a draw of its policy
    (from torch's global generator), or with `deterministic` its mode (a Gaussian's mean,
    a squashed Gaussian's squashed mean, a deterministic actor's output), in the
    controller's units: the registry entry's `act`, mapped onto the bound as mid + half a
    for a squashed action family.

    Args:
        algorithm: a registered algorithm's name.
        agents: a one-agent module of it (its parameters are used, not copied).
        env: the env it acts in (the action bound; its observation normalisation, if any,
            is copied and applied frozen).
    """

    def __init__(self, algorithm: str, agents: nn.Module, env: TransformedEnv):
        self.entry = registry.algorithm(algorithm)
        if agents.num_agents != 1:
            raise ValueError(f"a Policy is one agent's, got {agents.num_agents}")
        self.algorithm, self.agents = algorithm, agents
        self.observation_size = env.observation_spec["observation"].shape[-1]
        space = env.action_spec.space
        self.mid, self.half = (space.high + space.low) / 2, (space.high - space.low) / 2
        norms = [t for t in env.transform if hasattr(t, "frozen_copy")]
        self.normalizer: Transform | None = norms[-1].frozen_copy() if norms else None

    @classmethod
    def of_agent(
        cls, algorithm: str, agents: nn.Module, k: int, env: TransformedEnv, cfg: dict[str, Any]
    ) -> Policy:
        """A copy of agent k of the stacked `agents`, as it is now (`cfg`: the run's)."""
        single = single_agent(algorithm, env, cfg)
        state = {name: agent_slice(value, k) for name, value in agents.state_dict().items()}
        single.load_state_dict(stack_agents([state], single.state_dict()))
        return cls(algorithm, single, env)

    def __call__(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        if self.normalizer is not None:
            data = TensorDict({"observation": observation}, batch_size=observation.shape[:1])
            observation = self.normalizer._step(data, data).get("observation")
        with torch.no_grad():
            action = self.entry.act(self.agents, observation.unsqueeze(0), deterministic)[0]
        if self.entry.family == "squashed":
            return self.mid + self.half * action
        return action
