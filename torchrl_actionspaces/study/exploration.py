"""What an untrained policy does in each action space: the exploration a run starts from.

    python -m torchrl_actionspaces.study.exploration [--tasks hammer] [--controllers ...]
        [--profiles paper,released] [--released ROWS] [--algorithms ppo,sac]
        [--bound-scales 1] [--episodes 64] [--seed 0] [--out DIR]

(controllers: the paper's four by default; osc and variable_impedance on request;
`--bound-scales 1,5`: each cell also with its action bound times 5, a row labelled
"x5": the Box, in policy units, sets how far an untrained policy moves the arm).

For each cell, the recipe's own networks for `seed`, untrained (built as
`torchrl_actionspaces/recipes/<algorithm>.py` builds agent `seed`'s), act for `episodes`
episodes in the env that recipe trains on with the profile's settings, drawing actions
as in training (PPO: the Gaussian, std 1 in the controller's units, the controller
clipping to its bound; SAC: the squashed Gaussian). Per cell it reports:

- clipped: the fraction of action components beyond the controller's bound;
- tool step: the RMS distance (mm) the tool site moves in one policy step, and its
  median distance from its start position at the episode's end (mm);
- signal: the fraction of episodes that end with a task score above 0, and the mean
  final score;
- return: the mean and standard deviation of the episode return (SAC: times its
  reward scale, as its critic sees it);
- critic lag (PPO): PPO2 clips the value prediction to within cliprange of its value
  at the rollout (past it a sample's value gradient is zero), so each update moves
  V(s) by about eps, and a fixed policy's critic needs about
  |mean return - mean V(s_0)| / eps updates, each `frames_per_batch` steps, to reach
  the start states' return (`critic_lag_steps`). An estimate, not a bound on learning
  time: a last step can overshoot, shared weights move V(s_0) through other states,
  and a learning policy's return moves.

Writes `exploration.md` (one table per algorithm x task) and `exploration.json` to DIR.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_actionspaces import registry
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import (
    ALGORITHMS,
    CONTROLLERS,
    TASKS,
    algorithm_label,
    controller_defaults,
    controller_label,
    default_reward_scale,
    task_label,
)
from torchrl_actionspaces.robot.arm import TOOL_SITES
from torchrl_actionspaces.training.config import load_config, parse_list
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.training.policy import Policy, single_agent
from torchrl_actionspaces.training.profiles import DIFFERENCES, PROFILES
from torchrl_actionspaces.training.runs import seed_everything


@dataclass
class Exploration:
    """What one cell's untrained policy did over its episodes (see the module doc)."""

    algorithm: str
    task: str
    controller: str
    profile: str  # the profile, "+" each difference switched, " x<s>" a bound scale s
    episodes: int
    clipped: float  # fraction of action components beyond the bound
    tool_step_mm: float  # RMS tool-site displacement per policy step
    tool_spread_mm: float  # median distance of the tool site from its start at the end
    signal: float  # fraction of episodes ending with a score > 0
    score: float  # mean final score
    return_mean: float
    return_std: float
    critic_lag_steps: float | None  # PPO only


def critic_lag_steps(
    returns: np.ndarray, values: np.ndarray, clip_epsilon: float, frames_per_batch: int
) -> float:
    """Environment steps before PPO2's clipped critic predicts a fixed policy's start
    states' mean return: ceil(|mean(returns) - mean(values)| / eps) updates of
    `frames_per_batch` steps each (the value moves about eps per update)."""
    updates = np.ceil(abs(float(np.mean(returns)) - float(np.mean(values))) / clip_epsilon)
    return float(updates * frames_per_batch)


def cell_config(
    algorithm: str, task: str, controller: str, profile: str, released: Sequence[str] = ()
) -> dict:
    """The recipe's config for one cell under `profile`, with the differences
    `released` (rows of `profiles.DIFFERENCES`) switched to their released value."""
    return load_config(
        registry.algorithm(algorithm).config,
        [
            f"task={task}",
            f"controller={controller}",
            f"profile={profile}",
            f"released={','.join(released)}",
        ],
        algorithm=algorithm,
    )


def explore(
    env: TransformedEnv,
    act: Callable[[torch.Tensor], torch.Tensor],
) -> dict[str, np.ndarray]:
    """One episode in each of `env`'s worlds under `act` (observation -> action in the
    controller's units). Returns per episode: "score" (final), "return" and
    "spread_m" (tool distance from its start), and over all steps "clipped" (per action
    component, whether beyond the bound) and "step_m" (tool displacement per step)."""
    base = env.base_env
    site = base.model.site(TOOL_SITES[base.tool]).id
    low, high = env.action_spec.space.low, env.action_spec.space.high
    td = env.reset()
    start = base.site_pos(site)
    position = start.copy()
    n = base.num_envs
    finished = np.zeros(n, bool)
    score, ret, spread = np.zeros(n), np.zeros(n), np.zeros(n)
    clipped, steps = [], []
    while not finished.all():
        action = act(td.get("observation"))
        live = torch.from_numpy(~finished)
        clipped.append(((action < low) | (action > high))[live].numpy().ravel())
        td.set("action", action)
        td = env.step(td)
        now = base.site_pos(site)
        steps.append(np.linalg.norm(now - position, axis=1)[~finished])
        position = now
        nxt = td.get("next")
        done = nxt.get("done").reshape(-1).numpy() & ~finished
        score[done] = nxt.get("metric").reshape(-1).numpy()[done]
        ret[done] = nxt.get("episode_reward").reshape(-1).numpy()[done]
        spread[done] = np.linalg.norm(now - start, axis=1)[done]
        finished |= done
        td = step_mdp(td)
    return {
        "score": score,
        "return": ret,
        "spread_m": spread,
        "clipped": np.concatenate(clipped),
        "step_m": np.concatenate(steps),
    }


def explore_cell(
    algorithm: str,
    task: str,
    controller: str,
    profile: str,
    episodes: int = 64,
    seed: int = 0,
    released: Sequence[str] = (),
    bound_scale: float = 1.0,
) -> Exploration:
    """The untrained agent `seed` of the cell's recipe (`cell_config`), `episodes`
    episodes side by side, with the controller's action bound times `bound_scale`."""
    if not (math.isfinite(bound_scale) and bound_scale > 0):
        raise InputError(f"a bound scale must be positive and finite, got {bound_scale}")
    cfg = cell_config(algorithm, task, controller, profile, released)
    if bound_scale != 1.0:
        settings = {**controller_defaults(controller, algorithm), **cfg["controller_settings"]}
        bound = (bound_scale * np.asarray(settings["bound"], dtype=float)).tolist()
        cfg["controller_settings"] = {**cfg["controller_settings"], "bound": bound}
    env = make_training_env({**cfg, "num_envs": episodes, "seed": seed}, algorithm)
    seed_everything(seed)
    agents = single_agent(algorithm, env, cfg)
    policy = Policy(algorithm, agents, env)
    policy.normalizer = None  # with obs_norm the training env normalises, as in training
    value = registry.algorithm(algorithm).initial_value  # an on-policy critic's V(s)
    initial_values = []

    def act(observation: torch.Tensor) -> torch.Tensor:
        if value is not None and not initial_values:
            with torch.no_grad():
                initial_values.append(value(agents, observation.unsqueeze(0)).reshape(-1))
        return policy(observation)

    result = explore(env, act)
    env.close()
    scale = cfg.get("reward_scale") or default_reward_scale(task, algorithm)
    returns = scale * result["return"]
    lag = None
    if value is not None:
        lag = critic_lag_steps(
            returns, initial_values[0].numpy(), cfg["clip_epsilon"], cfg["frames_per_batch"]
        )
    return Exploration(
        algorithm=algorithm,
        task=task,
        controller=controller,
        profile="+".join([profile, *released]) + scale_label(bound_scale),
        episodes=episodes,
        clipped=float(result["clipped"].mean()),
        tool_step_mm=1e3 * float(np.sqrt(np.mean(result["step_m"] ** 2))),
        tool_spread_mm=1e3 * float(np.median(result["spread_m"])),
        signal=float(np.mean(result["score"] > 0)),
        score=float(np.mean(result["score"])),
        return_mean=float(np.mean(returns)),
        return_std=float(np.std(returns)),
        critic_lag_steps=lag,
    )


def scale_label(scale: float) -> str:
    """The label suffix " x<scale>" of a bound scale other than 1 (short if exact)."""
    if scale == 1.0:
        return ""
    return f" x{scale:g}" if float(f"{scale:g}") == scale else f" x{scale!r}"


def markdown(rows: Sequence[Exploration]) -> str:
    """One table per algorithm x task: a row per controller and profile."""
    lines = [
        "What each cell's untrained agent (seed 0) does: `python -m "
        "torchrl_actionspaces.study.exploration` (see its docstring for each column).",
    ]
    groups: dict[tuple[str, str], list[Exploration]] = {}
    for row in rows:
        groups.setdefault((row.algorithm, row.task), []).append(row)
    for (algorithm, task), group in groups.items():
        lag = any(r.critic_lag_steps is not None for r in group)
        title = f"{algorithm_label(algorithm)}, {task_label(task)}"
        lines += [
            "",
            f"### {title} ({group[0].episodes} episodes)",
            "",
            "| controller | profile | clipped | tool step (mm) | tool spread (mm) | score > 0 "
            "| mean score | return | " + ("critic lag (M steps) |" if lag else ""),
            "|---|---|---|---|---|---|---|---|" + ("---|" if lag else ""),
        ]
        for r in group:
            cells = [
                controller_label(r.controller),
                r.profile,
                f"{r.clipped:.2f}",
                f"{r.tool_step_mm:.1f}",
                f"{r.tool_spread_mm:.0f}",
                f"{r.signal:.2f}",
                f"{r.score:.3f}",
                f"{r.return_mean:.3g} ± {r.return_std:.2g}",
            ]
            if lag:
                cells.append(f"{r.critic_lag_steps / 1e6:.2f}")
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> list[Exploration]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="hammer")
    parser.add_argument("--controllers", default=",".join(registry.study_controllers()))
    parser.add_argument("--profiles", default="paper,released")
    parser.add_argument("--algorithms", default="ppo,sac")
    parser.add_argument(
        "--released", default="", help="differences switched to their released value"
    )
    parser.add_argument(
        "--bound-scales", default="1", help="factors on each controller's action bound"
    )
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="write the table and json here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise InputError(f"--episodes must be at least 1, got {args.episodes}")
    algorithms = parse_list(args.algorithms, ALGORITHMS, "algorithm")
    tasks = parse_list(args.tasks, tuple(TASKS), "task")
    controllers = parse_list(args.controllers, tuple(CONTROLLERS), "controller")
    profiles = parse_list(args.profiles, PROFILES, "profile")
    released = parse_list(args.released, tuple(DIFFERENCES), "difference") if args.released else []
    try:
        scales = [float(s) for s in args.bound_scales.split(",")]
    except ValueError:
        raise InputError(f"--bound-scales takes numbers, got {args.bound_scales!r}") from None
    if not all(math.isfinite(s) and s > 0 for s in scales):
        raise InputError(f"--bound-scales must be positive and finite, got {args.bound_scales!r}")
    if args.seed < 0:
        raise InputError(f"--seed must be at least 0, got {args.seed}")
    rows = []
    for algorithm in algorithms:
        for task in tasks:
            for controller in controllers:
                for profile in profiles:
                    for scale in scales:
                        row = explore_cell(
                            algorithm, task, controller, profile, args.episodes, args.seed,
                            released, scale,
                        )  # fmt: skip
                        print(f"{algorithm} {task} {controller} {row.profile}: {row}", flush=True)
                        rows.append(row)
    table = markdown(rows)
    print(table)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "exploration.md").write_text(table)
        text = json.dumps([asdict(r) for r in rows], indent=1)
        (args.out / "exploration.json").write_text(text + "\n")
    return rows


if __name__ == "__main__":
    run_cli(main)
