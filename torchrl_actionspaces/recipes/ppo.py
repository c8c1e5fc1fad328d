"""PPO on one task x controller cell, as in the paper, one agent per seed in one process.

    python recipes/ppo.py task=hammer controller=impedance seed=0 total_frames=20000 \
        logger.backend=csv output_dir=runs/demo
    python recipes/ppo.py task=hammer controller=joint_pd seeds=0-4 output_dir=runs/pd

(`python -m torchrl_actionspaces.recipes.ppo` from the installed package.) Settings live
in ppo.yaml beside this file; any key can be overridden as key=value.
Each seed k trains its own agent on its own block of worlds and writes logs,
checkpoints, episodes.csv and summary.json into output_dir/seed<k>.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators, clip_grad_norm_per_agent
from torchrl_actionspaces.algorithms.ppo import (
    PPOAgents,
    PPOAgentsPolicy,
    agents_advantages,
    make_ppo_actor_critic,
    ppo_agents_loss,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError, check_positive
from torchrl_actionspaces.training.config import config_seeds, recipe_config, recipe_help
from torchrl_actionspaces.training.make import make_collector, make_training_env
from torchrl_actionspaces.training.portable import enter_portable
from torchrl_actionspaces.training.runs import AgentRuns, EnvState, seed_everything, stable_mask
from torchrl_actionspaces.training.video import TrainingVideo

LOSS_TERMS = ("loss_objective", "loss_entropy", "loss_critic")


def main(argv: list[str]) -> list[dict] | int:
    """Train one agent per seed; return each seed's summary (--help: the settings)."""
    # --- settings ---------------------------------------------------------------------
    if {"-h", "--help"} & set(argv):
        print(recipe_help(__file__, __doc__))
        return 0
    cfg = recipe_config(Path(__file__).with_suffix(".yaml"), argv, algorithm="ppo")
    enter_portable(cfg["portable"], argv)  # may re-execute this script: before anything else
    check_positive(cfg, "frames_per_batch", "num_envs", "epochs", "num_minibatches", "lr")
    check_positive(cfg, "hidden", "clip_epsilon", "max_grad_norm")
    if cfg["frames_per_batch"] % cfg["num_envs"]:
        raise InputError("frames_per_batch must be a multiple of num_envs")
    seeds = config_seeds(cfg)
    torch.set_num_threads(cfg["torch_threads"])

    # --- environment and networks: agent k's built from its own seed ------------------
    env = make_training_env(cfg, "ppo", seeds)
    run = AgentRuns(cfg, "ppo", seeds)
    generators = AgentGenerators(len(seeds))
    actors, critics = [], []
    for k, seed in enumerate(seeds):
        seed_everything(seed)
        actor, critic = make_ppo_actor_critic(
            env.observation_spec["observation"].shape[-1], env.action_spec, cfg["hidden"]
        )
        actors.append(actor)
        critics.append(critic)
        generators.fork(k)  # agent k's later draws continue its own stream
    agents = PPOAgents(actors, critics)
    optim = torch.optim.Adam(agents.parameters(), lr=cfg["lr"], eps=1e-5)

    # --- collector; resume (after the collector's first reset), checkpoints ------------
    collector = make_collector(
        cfg, "ppo", env, PPOAgentsPolicy(agents, generators), cfg["total_frames"], len(seeds)
    )
    components = {
        "agents": agents,
        "optim": optim,
        "generators": generators,
        "env": EnvState(env, None if cfg["num_collectors"] else collector),
    }
    if cfg["resume"]:
        run.resume(components)

    # --- training loop -------------------------------------------------------------------
    num_agents = len(seeds)
    video = TrainingVideo(cfg, "ppo", run, agents, env)  # every video_interval steps
    run.install_signal_handlers()
    run.progress()
    tic = time.monotonic()
    for batch in collector if not run.done else []:
        fps = batch.numel() / num_agents / (time.monotonic() - tic)
        reached = run.record_batch(batch, fps)
        # GAE per env row with V from each agent's own value network: [K, n T] per agent;
        # unstable transitions are masked out of the loss
        flat = agents_advantages(
            agents,
            batch,
            gamma=cfg["gamma"],
            lmbda=cfg["gae_lambda"],
            timeout_terminal=cfg["timeout_terminal"],
        )
        stable = stable_mask(batch["next", "unstable"].reshape(num_agents, -1), flat)
        rows = stable.shape[1]
        for _ in range(cfg["epochs"]):
            order = torch.stack([torch.randperm(rows, generator=g) for g in generators.generators])
            for index in order.chunk(cfg["num_minibatches"], dim=1):
                minibatch = {k: v.gather(1, _expand(index, v)) for k, v in flat.items()}
                mask = stable.gather(1, index)
                minibatch["mask"] = None if mask.all() else mask
                losses = ppo_agents_loss(
                    agents,
                    minibatch,
                    clip_epsilon=cfg["clip_epsilon"],
                    ent_coef=cfg["ent_coef"],
                    vf_coef=cfg["vf_coef"],
                )
                optim.zero_grad()
                sum(losses[term] for term in LOSS_TERMS).sum().backward()
                clip_grad_norm_per_agent(list(agents.parameters()), cfg["max_grad_norm"])
                optim.step()
        run.log({key: value.detach() for key, value in losses.items()})
        video.maybe_record(run.frames)
        if run.close_batch(components, reached):
            break
        tic = time.monotonic()
    collector.shutdown()
    video.close()
    run.finish()
    return run.summaries


def _expand(index: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """index [K, M] broadcast to gather rows of value [K, N, ...]."""
    return index.reshape(*index.shape, *[1] * (value.ndim - 2)).expand(
        *index.shape, *value.shape[2:]
    )


if __name__ == "__main__":
    run_cli(main)
