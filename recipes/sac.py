"""SAC (first version, with a state-value network) on one task x controller cell.

    python recipes/sac.py task=hammer controller=impedance seed=0 total_frames=20000 \
        logger.backend=csv output_dir=runs/demo

Settings live in sac.yaml beside this file; any key can be overridden as key=value.
Writes logs, checkpoints (with the replay buffer), episodes.csv and summary.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_actionspaces.algorithms.sac import (
    PaperSACLoss,
    PolyakUpdate,
    SquashedGaussianPolicy,
    make_sac_networks,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.config import load_config
from torchrl_actionspaces.defaults import default_reward_scale
from torchrl_actionspaces.make import make_collector, make_training_env
from torchrl_actionspaces.runs import Run, seed_everything, stable_transitions


def main(argv: list[str]) -> dict:
    # --- settings ---------------------------------------------------------------------
    cfg = load_config(Path(__file__).with_suffix(".yaml"), argv)
    for key in ("frames_per_batch", "num_envs", "batch_size", "buffer_size"):
        if cfg[key] <= 0:
            raise ValueError(f"{key} must be positive, got {cfg[key]}")
    reward_scale = cfg["reward_scale"] or default_reward_scale(cfg["task"], "sac")
    seed_everything(cfg["seed"])
    torch.set_num_threads(cfg["torch_threads"])

    # --- environment, networks, replay buffer ------------------------------------------
    env = make_training_env(cfg, "sac")
    run = Run(cfg, "sac")
    actor, qvalue, value = make_sac_networks(
        env.observation_spec["observation"].shape[-1], env.action_spec, cfg["hidden"]
    )
    loss = PaperSACLoss(actor, qvalue, value, gamma=cfg["gamma"], alpha_init=cfg["alpha_init"])
    target_update = PolyakUpdate(loss, tau=cfg["tau"])
    optim = torch.optim.Adam(loss.parameters(), lr=cfg["lr"], fused=True)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg["buffer_size"]), batch_size=cfg["batch_size"]
    )
    # what a transition keeps: what the loss reads, plus the flags the reliability checks read
    stored_keys = [
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "unstable"),
    ]

    # --- resume, checkpoints ---------------------------------------------------------
    components = {"loss": loss, "optim": optim, "buffer": buffer, "env_transform": env.transform}
    if cfg["resume"]:
        run.resume(components)
        if len(buffer):  # a buffer written with other keys keeps its own
            stored_keys = [k for k in buffer.storage[0].keys(True, True) if k != "index"]

    # --- training loop -------------------------------------------------------------------
    collector = make_collector(
        cfg,
        "sac",
        env,
        SquashedGaussianPolicy(actor),  # the actor's draws on plain tensors
        cfg["total_frames"] - run.frames,
        init_random_frames=max(cfg["learning_starts"] - run.frames, 0),
        # in-process: no trajectory ids (unless a resumed buffer holds them), and no copy
        # of each batch, which is used before the next is collected
        **(
            {}
            if cfg["num_collectors"]
            else {
                "track_traj_ids": ("collector", "traj_ids") in stored_keys,
                "return_same_td": True,
            }
        ),
    )
    run.install_signal_handlers()
    run.progress()
    tic = time.monotonic()
    losses = None
    for batch in collector if run.frames < cfg["total_frames"] else []:
        fps = batch.numel() / (time.monotonic() - tic)
        run.record_batch(batch, fps)
        batch = batch.select(*stored_keys).reshape(-1)
        if cfg["timeout_terminal"]:
            batch["next", "terminated"] = batch["next", "done"].clone()
        batch["next", "reward"] = batch["next", "reward"] * reward_scale
        transitions = stable_transitions(batch)
        if transitions.shape[0]:
            buffer.extend(transitions)
        if run.frames >= cfg["learning_starts"]:
            for _ in range(batch.numel() * cfg["utd_ratio"]):
                losses = loss(buffer.sample())
                optim.zero_grad()
                sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
                optim.step()
                target_update.step()
            if cfg["num_collectors"]:  # in-process, the collector's policy is the actor
                collector.update_policy_weights_()
        last = run.stop_requested or run.frames >= cfg["total_frames"]
        if losses is not None and (run.frames % cfg["log_interval"] < batch.numel() or last):
            run.log({k: v.item() for k, v in losses.items() if v.numel() == 1})
        if run.checkpoint_due() or last:
            run.save_checkpoint(components)
        if last:
            break
        tic = time.monotonic()
    collector.shutdown()
    return run.finish()


if __name__ == "__main__":
    run_cli(main)
