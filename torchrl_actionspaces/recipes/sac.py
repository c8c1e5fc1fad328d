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

import time
from functools import partial
from pathlib import Path

import torch

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.sac import (
    AgentReplayBuffer,
    CompiledSACUpdate,
    SACAgents,
    SACAgentsPolicy,
    make_sac_networks,
    sac_update,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.config import (
    check_positive,
    config_seeds,
    recipe_config,
    recipe_help,
)
from torchrl_actionspaces.defaults import default_reward_scale
from torchrl_actionspaces.make import make_collector, make_training_env
from torchrl_actionspaces.portable import enter_portable
from torchrl_actionspaces.runs import AgentRuns, EnvState, seed_everything, stable_mask
from torchrl_actionspaces.video import TrainingVideo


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

    # --- collector; resume (after the collector's first reset), checkpoints ------------
    collector = make_collector(
        cfg,
        "sac",
        env,
        policy,
        cfg["total_frames"],
        num_agents=num_agents,
        # in-process: no trajectory ids, and no copy of each batch (used before the next)
        **({} if cfg["num_collectors"] else {"track_traj_ids": False, "return_same_td": True}),
    )
    components = {
        "agents": agents,
        "optim": optim,
        "generators": generators,
        "buffer": buffer,
        "env": EnvState(env, None if cfg["num_collectors"] else collector),
    }
    if cfg["resume"]:
        run.resume(components)
    # one gradient step of every agent; compiled: one graph over views of the state above
    settings = {"gamma": cfg["gamma"], "tau": cfg["tau"]}
    if cfg["compile"]:
        update = CompiledSACUpdate(agents, optim, **settings)
    else:
        update = partial(sac_update, agents, optim, **settings)

    # --- training loop: one step of every agent's world, then one update of each -------
    video = TrainingVideo(cfg, "sac", run, agents, env)  # every video_interval steps
    run.install_signal_handlers()
    run.progress()
    policy.warmup = run.frames < cfg["learning_starts"]  # uniform random actions until then
    tic = time.monotonic()
    losses = None
    for batch in collector if not run.done else []:
        fps = batch.numel() / num_agents / (time.monotonic() - tic)
        reached = run.record_batch(batch, fps)
        # per step and env of its block, one transition per agent: [K, ...] tensors
        finished = batch["next", "done" if cfg["timeout_terminal"] else "terminated"]
        columns = {
            "observation": batch["observation"],
            "action": batch["action_unit"],
            "reward": batch["next", "reward"] * reward_scale,
            "terminated": finished.float(),
            "next_observation": batch["next", "observation"],
        }
        columns = {k: v.reshape(num_agents, -1, *v.shape[2:]) for k, v in columns.items()}
        unstable = batch["next", "unstable"].reshape(num_agents, -1)
        for i in range(unstable.shape[1]):  # env-major within each agent's block: (env, t)
            transition = {k: v[:, i].reshape(num_agents, -1) for k, v in columns.items()}
            transition["reward"] = transition["reward"].squeeze(-1)
            transition["terminated"] = transition["terminated"].squeeze(-1)
            buffer.extend(transition, stable_mask(unstable[:, i], transition))
        if run.frames >= cfg["learning_starts"]:
            for _ in range(cfg["frames_per_batch"] * cfg["utd_ratio"]):
                sample = buffer.sample(cfg["batch_size"], generators)
                noise = generators.normal((cfg["batch_size"], action_dim))
                losses = update(sample, noise)
        last = run.stop_requested or run.done or bool(reached)
        if losses is not None and (
            run.frames % cfg["log_interval"] < cfg["frames_per_batch"] or last
        ):
            run.log({key: value.detach() for key, value in losses.items()})
        video.maybe_record(run.frames)
        if reached:  # these agents stop here: their last checkpoint and summary
            run.save_checkpoint(components, agents=reached)
            run.finish(reached, reason="criterion")
        if run.checkpoint_due() or run.stop_requested or run.done:
            run.save_checkpoint(components)
        if run.stop_requested or run.done:
            break
        policy.warmup = run.frames < cfg["learning_starts"]
        tic = time.monotonic()
    collector.shutdown()
    video.close()
    run.finish()
    return run.summaries


if __name__ == "__main__":
    run_cli(main)
