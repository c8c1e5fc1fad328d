"""SAC (first version, with a state-value network) on one task x controller cell, one
agent per seed in one process.

    python recipes/sac.py task=hammer controller=impedance seed=0 total_frames=20000 \
        logger.backend=csv output_dir=runs/demo
    python recipes/sac.py task=hammer controller=torque seeds=0-4 output_dir=runs/torque

(`python -m torchrl_actionspaces.recipes.sac` from the installed package.) Settings live
in sac.yaml beside this file; any key can be overridden as key=value.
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
from torchrl_actionspaces.algorithms.sac import (
    CompiledSACUpdate,
    SACAgents,
    SACAgentsPolicy,
    make_sac_networks,
    sac_update,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import check_positive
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
    cfg = recipe_config(Path(__file__).with_suffix(".yaml"), argv, algorithm="sac")
    enter_portable(cfg["portable"], argv)  # may re-execute this script: before anything else
    check_positive(cfg, "frames_per_batch", "num_envs", "batch_size", "buffer_size", "lr")
    check_positive(cfg, "hidden", "tau", "alpha_init", "log_interval")
    reward_scale = cfg["reward_scale"] or default_reward_scale(cfg["task"], "sac")
    seeds = config_seeds(cfg)
    num_agents = len(seeds)
    torch.set_num_threads(cfg["torch_threads"])

    # --- environment, networks (agent k's from its own seed), replay buffers ---------
    env = make_training_env(cfg, "sac", seeds)
    run = AgentRuns(cfg, "sac", seeds)
    generators = AgentGenerators(num_agents)
    observation_size = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    networks = []
    for k, seed in enumerate(seeds):
        seed_everything(seed)
        networks.append(make_sac_networks(observation_size, action_dim, cfg["hidden"]))
        generators.fork(k)
    agents = SACAgents(networks, alpha_init=cfg["alpha_init"])
    optim = torch.optim.Adam(agents.parameters(), lr=cfg["lr"], fused=True)
    buffer = AgentReplayBuffer(num_agents, cfg["buffer_size"])
    low, high = env.action_spec.space.low, env.action_spec.space.high
    policy = SACAgentsPolicy(agents, generators, (high + low) / 2, (high - low) / 2)

    # --- training: collect, store, one gradient step of every agent per step ----------
    # (compiled: one graph over views of the loaded state, built after any resume)
    settings = {"gamma": cfg["gamma"], "tau": cfg["tau"]}

    def make_update():
        if cfg["compile"]:
            return CompiledSACUpdate(agents, optim, **settings)
        return partial(sac_update, agents, optim, **settings)

    return train_from_replay(
        cfg,
        "sac",
        env=env,
        run=run,
        agents=agents,
        optim=optim,
        buffer=buffer,
        policy=policy,
        generators=generators,
        make_update=make_update,
        noise_shape=(cfg["batch_size"], action_dim),
        reward_scale=reward_scale,
        video=TrainingVideo(cfg, "sac", run, agents, env),  # every video_interval steps
    )

if __name__ == "__main__":
    run_cli(main)
