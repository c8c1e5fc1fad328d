"""A trained policy as a function of the raw observation, and loading it from a run.

`load_policies(run_dir)` is the only code that reads checkpoints for evaluation and
videos. It rebuilds each agent from its run's `config.yaml` and the newest readable
checkpoint. Every returned `Policy` maps the env's raw "observation" [n, obs] to an
action [n, A] in the controller's units. A run trained with `obs_norm` applies its
checkpointed normalisation first, frozen.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModuleBase, set_interaction_type
from torchrl.envs import Transform, TransformedEnv

from torchrl_actionspaces.algorithms.ppo import GaussianPolicy, PaperPPOLoss, make_ppo_actor_critic
from torchrl_actionspaces.algorithms.sac import (
    PaperSACLoss,
    SquashedGaussianPolicy,
    make_sac_networks,
)
from torchrl_actionspaces.defaults import ALGORITHMS
from torchrl_actionspaces.make import make_training_env


class Policy:
    """observation [n, obs] -> action [n, A]: a trained actor's draw (PPO: Gaussian,
    SAC: squashed Gaussian), or with `deterministic` its mean (SAC: the squashed mean).

    Args:
        algorithm: "ppo" or "sac".
        actor: the algorithm's ProbabilisticActor (its parameters are shared, not copied).
        normalizer: the run's observation normalisation (a VecNormV2), applied frozen.
    """

    def __init__(self, algorithm: str, actor: Any, normalizer: Transform | None = None) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {algorithm!r}; valid: {', '.join(ALGORITHMS)}")
        self.algorithm = algorithm
        self.module: TensorDictModuleBase = (
            GaussianPolicy(actor) if algorithm == "ppo" else SquashedGaussianPolicy(actor)
        )
        self.normalizer = None if normalizer is None else normalizer.frozen_copy()

    @classmethod
    def from_training_env(cls, algorithm: str, actor: Any, env: TransformedEnv) -> Policy:
        """The policy of an actor trained on `env` (with a copy of its observation
        normalisation, if it has one, as it is now)."""
        norms = [t for t in env.transform if hasattr(t, "frozen_copy")]
        return cls(algorithm, actor, norms[-1] if norms else None)

    def __call__(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        data = TensorDict({"observation": observation}, batch_size=observation.shape[:1])
        if self.normalizer is not None:
            data = self.normalizer._step(data, data)
        mode = InteractionType.DETERMINISTIC if deterministic else InteractionType.RANDOM
        with torch.no_grad(), set_interaction_type(mode):
            return self.module(data).get("action")


@dataclass
class LoadedPolicy:
    """One trained agent of a run directory."""

    seed: int
    cfg: dict[str, Any]  # the run's config.yaml, "algorithm" included
    algorithm: str
    policy: Policy
    frames: int  # environment steps it was trained for
    run_dir: Path  # where its config.yaml (and eval.json) live


def newest_checkpoint(checkpoint_dir: Path) -> dict[str, Any]:
    """The newest readable `ckpt_*.pt` (unreadable ones are skipped with a warning)."""
    for path in sorted(checkpoint_dir.glob("ckpt_*.pt"), reverse=True):
        try:
            return torch.load(path, weights_only=False)
        except Exception as error:  # a truncated or corrupt file: try the previous one
            warnings.warn(
                f"checkpoint {path} is unreadable ({error}); trying an older one", stacklevel=2
            )
    raise FileNotFoundError(f"no readable checkpoint in {checkpoint_dir}")


def _load_run(run_dir: Path) -> LoadedPolicy:
    with open(run_dir / "config.yaml") as f:
        cfg = yaml.safe_load(f)
    algorithm = cfg["algorithm"]
    state = newest_checkpoint(run_dir / "checkpoints")
    env = make_training_env(cfg, algorithm, num_envs=1)
    obs_size = env.observation_spec["observation"].shape[-1]
    if algorithm == "ppo":
        actor, critic = make_ppo_actor_critic(obs_size, env.action_spec, cfg["hidden"])
        loss = PaperPPOLoss(actor, critic)
    else:
        actor, qvalue, value = make_sac_networks(obs_size, env.action_spec, cfg["hidden"])
        loss = PaperSACLoss(actor, qvalue, value)
    loss.load_state_dict(state["loss"])
    env.transform.load_state_dict(state["env_transform"])
    policy = Policy.from_training_env(algorithm, actor, env)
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
        raise FileNotFoundError(
            f"{run_dir} is not a run directory: no config.yaml in it nor in a seed<k>/ under it"
        )
    return [_load_run(p) for p in seeds]
