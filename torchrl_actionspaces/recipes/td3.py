"""TD3 on one task x controller cell, one agent per seed in one process.

    python recipes/td3.py task=hammer controller=impedance seed=0 total_frames=20000 \
        logger.backend=csv output_dir=runs/demo
    python recipes/td3.py task=peg_insertion controller=joint_pd seeds=0-4 profile=reproduction

(`python -m torchrl_actionspaces.recipes.td3` from the installed package.) Settings live
in td3.yaml beside this file; any key can be overridden as key=value.
Each seed k trains its own agent on its own world with its own replay buffer and writes
logs, checkpoints (with its replay buffer), episodes.csv and summary.json into
output_dir/seed<k>.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import torch

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.offpolicy import AgentReplayBuffer
from torchrl_actionspaces.algorithms.td3 import (
    CompiledTD3Update,
    TD3Agents,
    TD3AgentsPolicy,
    make_td3_networks,
    td3_update,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError, check_positive
from torchrl_actionspaces.registry import default_reward_scale
from torchrl_actionspaces.training.config import config_seeds, recipe_config, recipe_help
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.training.portable import enter_portable
from torchrl_actionspaces.training.replay_loop import train_from_replay
from torchrl_actionspaces.training.runs import AgentRuns, seed_everything
from torchrl_actionspaces.training.video import TrainingVideo


def main(argv: list[str]) -> list[dict] | int:
    """Train one agent per seed; return each seed's summary (--help: the settings)."""
    # --- settings ---------------------------------------------------------------------
    if {"-h", "--help"} & set(argv):
        print(recipe_help(__file__, __doc__))
        return 0
    cfg = recipe_config(Path(__file__).with_suffix(".yaml"), argv, algorithm="td3")
    enter_portable(cfg["portable"], argv)  # may re-execute this script: before anything else
    check_positive(cfg, "frames_per_batch", "num_envs", "batch_size", "buffer_size", "lr")
    check_positive(cfg, "hidden", "tau", "policy_delay", "log_interval")
    for key in ("exploration_noise", "target_noise", "noise_clip"):
        if not cfg[key] >= 0:
            raise InputError(f"{key} must be >= 0, got {cfg[key]!r}")
    reward_scale = cfg["reward_scale"] or default_reward_scale(cfg["task"], "td3")
    seeds = config_seeds(cfg)
    num_agents = len(seeds)
    torch.set_num_threads(cfg["torch_threads"])

    # --- environment, networks (agent k's from its own seed), replay buffers ---------
    env = make_training_env(cfg, "td3", seeds)
    run = AgentRuns(cfg, "td3", seeds)
    generators = AgentGenerators(num_agents)
    observation_size = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    networks = []
    for k, seed in enumerate(seeds):
        seed_everything(seed)
        networks.append(make_td3_networks(observation_size, action_dim, cfg["hidden"]))
        generators.fork(k)
    agents = TD3Agents(networks, exploration_noise=cfg["exploration_noise"])
    optim = torch.optim.Adam(agents.parameters(), lr=cfg["lr"])
    buffer = AgentReplayBuffer(num_agents, cfg["buffer_size"])
    low, high = env.action_spec.space.low, env.action_spec.space.high
    policy = TD3AgentsPolicy(agents, generators, (high + low) / 2, (high - low) / 2)

    # --- training: collect, store, one critic step of every agent per step ------------
    # (the actor and the targets every policy_delay steps; compiled: after any resume)
    settings = {
        "gamma": cfg["gamma"],
        "tau": cfg["tau"],
        "policy_delay": cfg["policy_delay"],
        "target_noise": cfg["target_noise"],
        "noise_clip": cfg["noise_clip"],
    }

    def make_update():
        if cfg["compile"]:
            return CompiledTD3Update(agents, optim, **settings)
        return partial(td3_update, agents, optim, **settings)

    return train_from_replay(
        cfg,
        "td3",
        env=env,
        run=run,
        agents=agents,
        optim=optim,
        buffer=buffer,
        policy=policy,
        generators=generators,
        make_update=make_update,
        noise_shape=(cfg["batch_size"], action_dim),  # the target policy smoothing noise
        reward_scale=reward_scale,
        video=TrainingVideo(cfg, "td3", run, agents, env),  # every video_interval steps
    )


if __name__ == "__main__":
    run_cli(main)
