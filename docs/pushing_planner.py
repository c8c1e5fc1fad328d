"""What the pushing reward pays for: open-loop plans that maximise the return or the score.

    python docs/pushing_planner.py [--controller impedance] [key=value ...]

Pushing starts every episode from the same state, so a fixed sequence of 20 actions is a
complete policy. The cross-entropy method (CEM) searches those sequences on a batch of
worlds: each iteration samples `--population` sequences from a Gaussian per step and
action number, keeps the `--elites` best by the objective, and moves the Gaussian
towards them (smoothing 0.7). Three plans per configuration, each from the same seed:

- `return`: the return, from a zero-mean start (what a learner that starts from an
  untrained policy would climb);
- `metric`: the score (the block's normalised progress), from a zero-mean start;
- `metric_then_return`: the return, started from the `metric` plan's Gaussian, for three
  times the iterations (is there a better return at a high score?).

The env is the PPO recipe's training env for the cell (`profile=released` and its action
bounds by default; extra `key=value` overrides as for the recipe). Writes
`docs/results/pushing/plans_<controller><suffix>.json` (each plan's actions, score,
return and where it leaves the block: dp = p_block - p_target, |dtheta|) and prints one
line per plan. CPU: about 45 s per 80 iterations of 128 worlds
on one core.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from torchrl_actionspaces.recipes import config_path
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import make_training_env

RECIPE = config_path("ppo")
OUT = Path(__file__).parent / "results" / "pushing"
STEPS = 20  # a 2 s episode
INITIAL_STD = {"impedance": 1.0, "inverse_dynamics": 0.5, "joint_pd": 1.0, "torque": 20.0}


def episode(env, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(return, final score) of each world for `actions` (worlds, STEPS, action size),
    clipped to the action bound."""
    low, high = env.action_spec.space.low.numpy(), env.action_spec.space.high.numpy()
    td = env.reset()
    total = np.zeros(actions.shape[0])
    for t in range(STEPS):
        td["action"] = torch.as_tensor(np.clip(actions[:, t], low, high), dtype=torch.float32)
        td = env.step(td)
        total += td["next", "reward"].numpy().reshape(-1)
        td = td["next"]
    return total, td["metric"].numpy().reshape(-1).astype(np.float64)


def cem(
    env,
    objective: str,
    mean: np.ndarray,
    std: np.ndarray,
    iterations: int,
    elites: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CEM on `objective` ("return" or "metric"); returns the best plan found, and the
    final Gaussian (mean, std). Row 0 of every population is the current mean."""
    worlds = env.batch_size[0]
    best, best_value = mean.copy(), -np.inf
    for _ in range(iterations):
        actions = mean + std * rng.standard_normal((worlds, *mean.shape))
        actions[0] = mean
        total, score = episode(env, actions)
        value = total if objective == "return" else score
        top = np.argsort(value)[-elites:]
        if value[top[-1]] > best_value:
            best, best_value = actions[top[-1]].copy(), value[top[-1]]
        mean = 0.7 * actions[top].mean(0) + 0.3 * mean
        std = 0.7 * actions[top].std(0) + 0.3 * std
    return best, mean, std


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="impedance", choices=sorted(INITIAL_STD))
    parser.add_argument("--population", type=int, default=128)
    parser.add_argument("--elites", type=int, default=16)
    parser.add_argument("--iterations", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--suffix", default="", help="appended to the output file name")
    parser.add_argument(
        "--return-only", action="store_true", help="only the plan for the return (from zero)"
    )
    parser.add_argument("overrides", nargs="*", help="recipe key=value (default profile=released)")
    args = parser.parse_args()
    overrides = [
        "task=pushing",
        f"controller={args.controller}",
        "profile=released",
        f"num_envs={args.population}",
        *args.overrides,
    ]
    cfg = load_config(RECIPE, overrides, algorithm="ppo")
    env = make_training_env(cfg, "ppo")
    size = env.action_spec.shape[-1]
    start = np.zeros((STEPS, size)), np.full((STEPS, size), INITIAL_STD[args.controller])
    plans = {}
    objectives = (
        (("return", "return"),)
        if args.return_only
        else (
            ("return", "return"),
            ("metric", "metric"),
        )
    )
    for name, objective in objectives:
        rng = np.random.default_rng(args.seed)
        plans[name], *gaussian = cem(env, objective, *start, args.iterations, args.elites, rng)
        if name == "metric":
            rng = np.random.default_rng(args.seed)
            mean, std = gaussian[0], np.maximum(gaussian[1], 0.3 * INITIAL_STD[args.controller])
            plans["metric_then_return"], *_ = cem(
                env, "return", mean, std, 3 * args.iterations, args.elites, rng
            )
    record = {"overrides": overrides, "iterations": args.iterations, "plans": {}}
    for name, actions in plans.items():
        actions = np.round(actions, 5)  # as written, so the file replays to these numbers
        batch = np.repeat(actions[None], env.batch_size[0], axis=0)
        total, score = episode(env, batch)
        dp, dtheta = env.base_env.block_error()
        record["plans"][name] = {
            "return": round(float(total[0]), 4),
            "score": round(float(score[0]), 4),
            "final_dp_cm": np.round(100 * dp[0], 2).tolist(),
            "final_dtheta_deg": round(float(np.degrees(np.linalg.norm(dtheta[0]))), 1),
            "actions": actions.tolist(),
        }
        plan = record["plans"][name]
        print(
            f"{args.controller} {name:>18}: return {plan['return']:.3f}, score "
            f"{plan['score']:.3f}, dp {plan['final_dp_cm']} cm, |dtheta| "
            f"{plan['final_dtheta_deg']} deg"
        )
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"plans_{args.controller}{args.suffix}.json"
    path.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
