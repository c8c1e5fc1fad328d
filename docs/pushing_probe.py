"""Where the trained pushing policies leave the block: its final position and rotation
error against the target, for each seed of each pushing cell of one algorithm.

    python docs/pushing_probe.py --study /work/runs/study [--ablation /work/runs/ablation]
    python docs/pushing_probe.py --reproduction /work/runs/reproduction [--algorithm sac]

Reads the final checkpoints under the sweep's --root (not committed) and writes
`docs/results/study/pushing_final_pose.md` (`--study`, PPO) or
`docs/results/reproduction/pushing_final_pose[_sac].md` (`--reproduction`, the second
study; the cells of `--algorithm` present under the root).
Per seed: the episode with the mean action (pushing's start is fixed, so one episode
says it all) and 32 episodes sampled from the policy (evaluation seed 0): the score
(1 - |dp| / 10 cm), dp = p_block - p_target (cm) and |dtheta| = |rotvec(R_target
R_block^T)| (degrees; 45 at the start). `--ablation` adds the `push_observation` row's
seeds (the released profile with the paper's 26-number observation).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from torchrl_actionspaces.registry import controller_label
from torchrl_actionspaces.study import CONTROLLER_ORDER
from torchrl_actionspaces.training.evaluation import run_episodes
from torchrl_actionspaces.training.make import evaluation_env
from torchrl_actionspaces.training.trained import LoadedPolicy, load_policies

RESULTS = Path(__file__).parent / "results"
SAMPLED = 32


def final_errors(agent: LoadedPolicy, episodes: int, deterministic: bool) -> dict:
    """Score, dp (m, (episodes, 3)) and |dtheta| (rad) at the end of `episodes` episodes."""
    torch.manual_seed(0)  # the policy's draws (evaluation seed 0), as evaluate_policy
    env = evaluation_env(agent.cfg, agent.algorithm, episodes, 0)
    score = np.array(run_episodes(env, agent.policy, deterministic=deterministic).scores)
    dp, dtheta = env.base_env.block_error()  # finished worlds hold their last state
    env.close()
    return {"score": score, "dp": dp, "dtheta": np.linalg.norm(dtheta, axis=1)}


def rows(label: str, run_dir: Path) -> list[str]:
    lines = []
    for agent in load_policies(run_dir):
        mean = final_errors(agent, 1, deterministic=True)
        sampled = final_errors(agent, SAMPLED, deterministic=False)
        dx, dy, _ = 100 * mean["dp"][0]
        lines.append(
            f"| {label} | {agent.seed} | {agent.frames / 1e6:.2f} | {mean['score'][0]:.2f} "
            f"| {dx:+.1f} | {dy:+.1f} | {np.degrees(mean['dtheta'][0]):.0f} "
            f"| {sampled['score'].mean():.2f} "
            f"| {100 * np.linalg.norm(sampled['dp'], axis=1).mean():.1f} "
            f"| {np.degrees(sampled['dtheta']).mean():.0f} |"
        )
    return lines


def write(out: Path, command: str, blocks: list[tuple[str, Path]], algorithm: str = "ppo") -> None:
    """The table of every (label, cell directory) in `blocks` into `out`."""
    lines = [
        f"Where the trained {algorithm.upper()} pushing policies leave the block "
        f"(`python docs/pushing_probe.py"
        f" {command}`, from the final checkpoints). Start: dp = (0, -10, 0) cm, |dtheta| = "
        "45 deg.",
        "",
        "| cell | seed | trained (M steps) | mean action: score | dp_x (cm) | dp_y (cm) "
        f"| dtheta (deg) | {SAMPLED} sampled: score | abs dp (cm) | dtheta (deg) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, run_dir in blocks:
        lines += rows(label, run_dir)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, help="the first study's sweep --root")
    parser.add_argument("--ablation", type=Path, help="the ablation's ROOT (with --study)")
    parser.add_argument("--reproduction", type=Path, help="the second study's sweep --root")
    parser.add_argument(
        "--algorithm", choices=("ppo", "sac"), default="ppo", help="--reproduction's"
    )
    args = parser.parse_args()
    if args.study is None and args.reproduction is None:
        parser.error("give --study, --reproduction or both")
    torch.set_num_threads(1)
    if args.study is not None:
        blocks = [
            (controller_label(c), args.study / "ppo" / "pushing" / c) for c in CONTROLLER_ORDER
        ]
        command = "--study ROOT"
        if args.ablation is not None:
            command += " --ablation ROOT"
            for controller in ("impedance", "inverse_dynamics"):
                label = f"{controller_label(controller)}, `push_observation`"
                cell = args.ablation / "push_observation" / "ppo" / "pushing" / controller
                blocks.append((label, cell))
        write(RESULTS / "study" / "pushing_final_pose.md", command, blocks)
    if args.reproduction is not None:
        root = args.reproduction / args.algorithm / "pushing"
        blocks = [(controller_label(c), root / c) for c in CONTROLLER_ORDER if (root / c).is_dir()]
        if not blocks:
            parser.error(f"no {args.algorithm} pushing cell under {root}")
        name, command = "pushing_final_pose.md", "--reproduction ROOT"
        if args.algorithm == "sac":
            name, command = "pushing_final_pose_sac.md", command + " --algorithm sac"
        write(RESULTS / "reproduction" / name, command, blocks, args.algorithm)


if __name__ == "__main__":
    main()
