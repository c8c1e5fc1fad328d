"""PPO on one task x controller cell, as in the paper.

    python recipes/ppo.py task=hammer controller=impedance seed=0 total_frames=20000 \
        logger.backend=csv output_dir=runs/demo

Settings live in ppo.yaml beside this file; any key can be overridden as key=value.
Writes logs, checkpoints, episodes.csv and summary.json into output_dir.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from torchrl.objectives.value import GAE

from torchrl_actionspaces.algorithms.ppo import GaussianPolicy, PaperPPOLoss, make_ppo_actor_critic
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.config import load_config
from torchrl_actionspaces.make import make_collector, make_training_env
from torchrl_actionspaces.runs import Run, seed_everything, stable_transitions


def main(argv: list[str]) -> dict:
    # --- settings ---------------------------------------------------------------------
    cfg = load_config(Path(__file__).with_suffix(".yaml"), argv)
    for key in ("frames_per_batch", "num_envs", "epochs", "num_minibatches"):
        if cfg[key] <= 0:
            raise ValueError(f"{key} must be positive, got {cfg[key]}")
    if cfg["frames_per_batch"] % cfg["num_envs"]:
        raise ValueError("frames_per_batch must be a multiple of num_envs")
    seed_everything(cfg["seed"])
    torch.set_num_threads(cfg["torch_threads"])

    # --- environment and networks --------------------------------------------------------
    env = make_training_env(cfg, "ppo")
    run = Run(cfg, "ppo")
    actor, critic = make_ppo_actor_critic(
        env.observation_spec["observation"].shape[-1], env.action_spec, cfg["hidden"]
    )
    loss = PaperPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg["clip_epsilon"],
        ent_coef=cfg["ent_coef"],
        vf_coef=cfg["vf_coef"],
    )
    gae = GAE(gamma=cfg["gamma"], lmbda=cfg["gae_lambda"], value_network=critic)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg["lr"], eps=1e-5)

    # --- resume, checkpoints ---------------------------------------------------------
    components = {"loss": loss, "optim": optim, "env_transform": env.transform}
    if cfg["resume"]:
        run.resume(components)

    # --- training loop -------------------------------------------------------------------
    collector = make_collector(
        cfg,
        "ppo",
        env,
        GaussianPolicy(actor),  # the actor's draws, without the distribution objects
        cfg["total_frames"] - run.frames,
    )
    run.install_signal_handlers()
    run.progress()
    tic = time.monotonic()
    for batch in collector if run.frames < cfg["total_frames"] else []:
        fps = batch.numel() / (time.monotonic() - tic)
        run.record_batch(batch, fps)
        if cfg["timeout_terminal"]:
            batch["next", "terminated"] = batch["next", "done"].clone()
        with torch.no_grad():
            gae(batch)
        flat = stable_transitions(batch.reshape(-1))
        for _ in range(cfg["epochs"]):
            for index in torch.randperm(flat.shape[0]).chunk(cfg["num_minibatches"]):
                losses = loss(flat[index])
                optim.zero_grad()
                PaperPPOLoss.total(losses).backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg["max_grad_norm"])
                optim.step()
        collector.update_policy_weights_()
        run.log({k: v.item() for k, v in losses.items() if v.numel() == 1})
        if run.checkpoint_due() or run.stop_requested or run.frames >= cfg["total_frames"]:
            run.save_checkpoint(components)
        if run.stop_requested or run.frames >= cfg["total_frames"]:
            break
        tic = time.monotonic()
    collector.shutdown()
    return run.finish()


if __name__ == "__main__":
    run_cli(main)
