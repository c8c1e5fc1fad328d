"""A trained policy as a function of the raw observation, and loading it from a run.

`load_policies(run_dir)` is the only code that reads checkpoints for evaluation and
videos. It rebuilds each agent from its run's `config.yaml` and the newest readable
checkpoint. Every returned agent maps the env's raw "observation" [n, obs] to an
action [n, A] in the controller's units (`agent(observation)`), and builds the env it was
trained on (`agent.make_env()`: the run's task, controller and their settings). A run
trained with `obs_norm` applies its checkpointed normalisation first, frozen.

    (agent,) = load_policies("runs/my_run")
    env = agent.make_env(num_envs=4, seed=0)
    td = env.reset()
    td = env.step(td.set("action", agent(td["observation"], deterministic=True)))
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn
from torchrl.envs import Transform, TransformedEnv

from torchrl_actionspaces import registry
from torchrl_actionspaces.algorithms.ensemble import agent_slice, stack_agents
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.training.config import read_yaml_file
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.training.runs import CorruptCheckpointError, load_checkpoint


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


@dataclass
class LoadedPolicy:
    """One trained agent of a run directory: `agent(observation, deterministic=False)`
    is its action (`Policy`), `agent.make_env()` the env it acts in."""

    seed: int
    cfg: dict[str, Any]  # the run's config.yaml, "algorithm" included
    algorithm: str
    policy: Policy  # or an exported actor: observation, deterministic -> action
    frames: int  # environment steps it was trained for
    run_dir: Path  # where its config.yaml (and eval.json) live

    def __call__(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """The action [n, A] for the raw observation [n, obs] of the run's env; InputError
        when the observation is not of that env's size."""
        size = getattr(self.policy, "observation_size", None)
        if size is not None and observation.shape[-1] != size:
            raise InputError(
                f"this {self.algorithm} policy ({self.cfg['task']}, {self.cfg['controller']}, "
                f"env_settings {self.cfg.get('env_settings') or {}}) takes observations of "
                f"{size} numbers, got {observation.shape[-1]}: build its env with make_env()"
            )
        return self.policy(observation, deterministic)

    def make_env(self, num_envs: int = 1, seed: int = 0) -> TransformedEnv:
        """The env it was trained on (its task and controller with the run's settings,
        the episode return), `num_envs` worlds seeded `seed`, raw observations: the
        policy applies a trained normalisation itself."""
        cfg = {**self.cfg, "obs_norm": False, "seed": seed, "num_envs": num_envs}
        return make_training_env(cfg, self.algorithm, seeds=[seed])


def newest_checkpoint(checkpoint_dir: Path) -> dict[str, Any]:
    """The newest readable `ckpt_*.pt` (corrupt ones are skipped with a warning), read
    as tensors and plain data only (`runs.load_checkpoint`: UnsafeCheckpointError at one
    holding other objects; CorruptCheckpointError when every one is corrupt)."""
    corrupt: list[CorruptCheckpointError] = []
    for path in sorted(checkpoint_dir.glob("ckpt_*.pt"), reverse=True):
        try:
            state = load_checkpoint(path)
        except CorruptCheckpointError as error:  # truncated, say: try the previous one
            corrupt.append(error)
            continue
        for error in corrupt:
            warnings.warn(f"{error}: unreadable, using the older {path.name}", stacklevel=2)
        return state
    if corrupt:
        raise CorruptCheckpointError(f"{corrupt[0]}; no older checkpoint is readable")
    raise MissingInputError(f"no checkpoint in {checkpoint_dir}")


def _load_run(run_dir: Path) -> LoadedPolicy:
    cfg = read_yaml_file(run_dir / "config.yaml")
    algorithm = cfg["algorithm"]
    state = newest_checkpoint(run_dir / "checkpoints")  # this seed's slice of each component
    env = make_training_env({**cfg, "num_envs": 1}, algorithm, seeds=[cfg["seed"]])
    agents = single_agent(algorithm, env, cfg)
    agents.load_state_dict(stack_agents([state["agents"]], agents.state_dict()))
    env.transform.load_state_dict(state["env"]["transform"])
    policy = Policy(algorithm, agents, env)
    env.close()
    return LoadedPolicy(cfg["seed"], cfg, algorithm, policy, state["frames"], run_dir)


def load_policies(run_dir: str | Path) -> list[LoadedPolicy]:
    """The agents of `run_dir`, by seed: the run itself (it holds config.yaml), or each
    `seed<k>/` run directory under it."""
    run_dir = Path(run_dir)
    if (run_dir / "config.yaml").exists():
        return [_load_run(run_dir)]
    seeds = sorted(
        (p for p in run_dir.glob("seed*") if p.name[4:].isdigit() and (p / "config.yaml").exists()),
        key=lambda p: int(p.name[4:]),
    )
    if not seeds:
        raise MissingInputError(
            f"{run_dir} is not a run directory: no config.yaml in it nor in a seed<k>/ under it"
        )
    return [_load_run(p) for p in seeds]
