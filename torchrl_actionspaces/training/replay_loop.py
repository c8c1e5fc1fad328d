"""The training loop every replay-buffer recipe shares (SAC, TD3, CrossQ): one step of
each agent's world, its transitions into that agent's buffer, then `utd_ratio` updates
per environment step, with the bookkeeping of `runs.AgentRuns` (episodes, logs,
checkpoints, the criterion, the stop signal) and the training videos.

A recipe builds its env, run, agents, optimiser, buffer, collector policy and training
video (`video.TrainingVideo`), then calls `train_from_replay`; the algorithm enters
only through `make_update` (after any resume, so that a compiled update is built on the
loaded state) and the noise each update draws.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor, nn
from torchrl.envs import TransformedEnv

from torchrl_actionspaces.algorithms.ensemble import AgentGenerators
from torchrl_actionspaces.algorithms.offpolicy import AgentReplayBuffer, AgentsPolicy
from torchrl_actionspaces.training.make import make_collector
from torchrl_actionspaces.training.runs import AgentRuns, EnvState, stable_mask

if TYPE_CHECKING:
    from torchrl_actionspaces.training.video import TrainingVideo

Update = Callable[[dict[str, Tensor], Tensor], dict[str, Tensor]]


def store_transitions(
    buffer: AgentReplayBuffer,
    batch: Any,
    num_agents: int,
    *,
    reward_scale: float,
    timeout_terminal: bool,
) -> None:
    """The collector's batch (agent-major rows, env-major within each agent's block) into
    the agents' buffers, one transition per agent at a time, each agent's in its own
    order: reward x `reward_scale`; terminated is `done` (time limits as terminal) or the
    env's `terminated`; unstable or non-finite transitions are left out."""
    finished = batch["next", "done" if timeout_terminal else "terminated"]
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


def train_from_replay(
    cfg: dict[str, Any],
    algorithm: str,
    *,
    env: TransformedEnv,
    run: AgentRuns,
    agents: nn.Module,
    optim: torch.optim.Optimizer,
    buffer: AgentReplayBuffer,
    policy: AgentsPolicy,
    generators: AgentGenerators,
    make_update: Callable[[], Update],
    noise_shape: tuple[int, ...],
    reward_scale: float,
    video: TrainingVideo,
) -> list[dict]:
    """Train until every agent is done (budget, criterion or stop signal); each seed's
    summary. Each update samples `cfg["batch_size"]` transitions per agent and a
    standard-normal noise of `noise_shape` per agent, each from the agent's generator."""
    num_agents = len(run.seeds)
    collector = make_collector(
        cfg,
        algorithm,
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
    update = make_update()  # after resume: a compiled update views the loaded state

    video.start()  # its intervals from the resumed step count
    run.install_signal_handlers()
    run.progress()
    policy.warmup = run.frames < cfg["learning_starts"]  # uniform random actions until then
    tic = time.monotonic()
    losses = None
    for batch in collector if not run.done else []:
        fps = batch.numel() / num_agents / (time.monotonic() - tic)
        reached = run.record_batch(batch, fps)
        store_transitions(
            buffer,
            batch,
            num_agents,
            reward_scale=reward_scale,
            timeout_terminal=cfg["timeout_terminal"],
        )
        if run.frames >= cfg["learning_starts"]:
            for _ in range(cfg["frames_per_batch"] * cfg["utd_ratio"]):
                sample = buffer.sample(cfg["batch_size"], generators)
                # a delayed learner's actor loss is kept until its next delayed update
                losses = (losses or {}) | update(sample, generators.normal(noise_shape))
        last = run.stop_requested or run.done or bool(reached)
        if losses is not None and (
            run.frames % cfg["log_interval"] < cfg["frames_per_batch"] or last
        ):
            run.log({key: value.detach() for key, value in losses.items()})
        video.maybe_record(run.frames)
        if run.close_batch(components, reached):
            break
        policy.warmup = run.frames < cfg["learning_starts"]
        tic = time.monotonic()
    collector.shutdown()
    video.close()
    run.finish()
    return run.summaries
