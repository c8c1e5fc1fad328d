"""A short rollout of the hammering env with random joint torques; prints the metric.

python -m torchrl_actionspaces.demo
"""

from __future__ import annotations

import torch

from torchrl_actionspaces.envs import HammerEnv


def main(num_envs: int = 4, seed: int = 0) -> None:
    """Roll out one 3 s hammering episode (300 substeps) with uniform random torques."""
    env = HammerEnv(num_envs=num_envs, seed=seed)
    torch.manual_seed(seed)
    rollout = env.rollout(env.episode_substeps, break_when_any_done=False)
    metric = rollout["next", "metric"][:, -1, 0]
    reward = rollout["next", "reward"].sum(dim=(1, 2))
    print(f"hammering, {num_envs} envs, random torques for {env.episode_substeps} substeps")
    for i in range(num_envs):
        print(f"  env {i}: return {reward[i]:+.4f}  final nail depth metric {metric[i]:.3f}")


if __name__ == "__main__":
    main()
