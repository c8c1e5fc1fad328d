"""Trained agents from a run directory, and their evaluation.

`load_policies(run_dir)` is the only code that reads checkpoints for evaluation and
videos. It rebuilds each agent from its run's `config.yaml` and the newest readable
checkpoint. Every returned agent maps the env's raw "observation" [n, obs] to an
action [n, A] in the controller's units (`agent(observation)`), and builds the env it was
trained on (`agent.make_env()`: the run's task, controller and their settings). A run
trained with `obs_norm` applies its checkpointed normalisation first, frozen.
`evaluate_policy` runs an agent's episodes (`evaluation.run_episodes`) and scores them.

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

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from torchrl_actionspaces.algorithms.ensemble import stack_agents
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.records.measure import bootstrap_interval
from torchrl_actionspaces.training.config import read_yaml_file
from torchrl_actionspaces.training.evaluation import Episodes, run_episodes
from torchrl_actionspaces.training.make import evaluation_env, make_training_env
from torchrl_actionspaces.training.policy import Policy, single_agent
from torchrl_actionspaces.training.runs import CorruptCheckpointError, load_checkpoint

MAX_WORLDS = 64  # episodes run side by side in one env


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


def evaluate_policy(
    agent: LoadedPolicy,
    episodes: int,
    *,
    seed: int = 0,
    deterministic: bool = False,
    record: int = 0,
    width: int = 320,
    height: int = 240,
) -> tuple[dict, list[np.ndarray]]:
    """`episodes` episodes of `agent` (worlds side by side, MAX_WORLDS at a time), env
    and policy noise seeded by `seed`. Returns the result entry of eval.json and the
    frames of the first `record` episodes, one after another."""
    torch.manual_seed(seed)
    total = Episodes()
    env = evaluation_env(agent.cfg, agent.algorithm, min(episodes, MAX_WORLDS), seed)
    while len(total.scores) < episodes:
        if episodes - len(total.scores) < env.base_env.num_envs:
            env.close()
            env = evaluation_env(
                agent.cfg, agent.algorithm, episodes - len(total.scores), seed + len(total.scores)
            )
        batch = run_episodes(
            env,
            agent.policy,
            deterministic=deterministic,
            record=max(0, min(record - len(total.frames), env.base_env.num_envs)),
            width=width,
            height=height,
        )
        for name in ("scores", "returns", "lengths", "unstable", "frames"):
            getattr(total, name).extend(getattr(batch, name))
    env.close()
    low, high = bootstrap_interval(np.array(total.scores), np.mean, seed=seed)
    result = {
        "seed": agent.seed,
        "algorithm": agent.algorithm,
        "task": agent.cfg["task"],
        "controller": agent.cfg["controller"],
        "frames": agent.frames,
        "episodes": episodes,
        "mean_score": float(np.mean(total.scores)),
        "ci95": [low, high],
        "unstable_episodes": int(sum(total.unstable)),
        "scores": total.scores,
        "returns": total.returns,
        "lengths": total.lengths,
    }
    return result, [frame for episode in total.frames for frame in episode]
