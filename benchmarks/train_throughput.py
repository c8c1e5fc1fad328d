"""Training throughput: our PPO and SAC recipes with K agents (seeds) per process, against
one single-seed process and stable-baselines3, on one core; and the whole machine.

    pip install -e ".[bench]"
    python benchmarks/train_throughput.py [--task hammer] [--controller impedance] \
        [--agents 1,2,5,10] [--sac-updates eager,compiled] [--machine]

Every side trains on the same task and controller (stable-baselines3 through the
gymnasium interface, which runs the same env and controller code), with the paper's
hyperparameters, one torch thread, in this process, alternating; prints the median over
repeats of the environment steps per second summed over agents, and its ratio to our
single-seed recipe and to stable-baselines3. stable-baselines3's SAC is the second
version (twin target Q networks, no V network): the closest it has to the paper's
first version. SAC runs with each of `--sac-updates` (`compile=false` / `compile=true`
in sac.yaml) and prints compiled / eager at each K; the compiled update's first call,
which compiles, is timed on its own and left out of the rate. `--machine` runs 10 seeds
on all cores as two 5-agent processes and as 10 single-seed processes (with sac.yaml's
default update, compilation included), and compares their total steps per second.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from unittest import mock

import gymnasium
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

import torchrl_actionspaces.gymnasium_envs as gym_envs
from torchrl_actionspaces.algorithms.sac import CompiledSACUpdate
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.training.runs import code_version


class TimedCompiledUpdate(CompiledSACUpdate):
    """CompiledSACUpdate that adds the seconds of its construction (the first one imports
    dynamo) and of its first call (the compilation) to `spent`."""

    spent: list[float] = []

    def __init__(self, *args, **kwargs) -> None:
        start = time.perf_counter()
        super().__init__(*args, **kwargs)
        self.spent.append(time.perf_counter() - start)

    def __call__(self, batch: dict[str, torch.Tensor], noise: torch.Tensor) -> dict:
        if self.compiled:
            return super().__call__(batch, noise)
        start = time.perf_counter()
        out = super().__call__(batch, noise)
        self.spent.append(time.perf_counter() - start)
        return out


def ours(
    algorithm: str, task: str, controller: str, frames: int, agents: int = 1, *extra: str
) -> tuple[float, float]:
    """Environment steps/s summed over `agents` agents of recipes/<algorithm>.py in the
    second half of a run of `frames` steps per agent (the clock read at each batch, so
    that set-up, SAC's random-action warm-up and a compiled update's compilation are
    left out), and the seconds the compilation took (0 when eager)."""
    spec = importlib.util.spec_from_file_location(algorithm, RECIPES / f"{algorithm}.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    recipe.CompiledSACUpdate = TimedCompiledUpdate
    TimedCompiledUpdate.spent = []
    marks: list[tuple[float, int]] = []  # (clock, frames per agent) after each batch
    record_batch = recipe.AgentRuns.record_batch

    def timed(run: recipe.AgentRuns, batch, fps: float) -> list[int]:
        reached = record_batch(run, batch, fps)
        marks.append((time.perf_counter(), run.frames))
        return reached

    with (
        tempfile.TemporaryDirectory() as out,
        mock.patch.object(recipe.AgentRuns, "record_batch", timed),
    ):
        recipe.main(
            [
                f"task={task}",
                f"controller={controller}",
                f"total_frames={frames}",
                f"seeds=0-{agents - 1}",
                f"output_dir={out}",
                "logger.backend=none",
                "progress=false",
                *extra,
            ]
        )
    (start, first), (end, last) = next(m for m in marks if m[1] >= frames // 2), marks[-1]
    return agents * (last - first) / (end - start), sum(TimedCompiledUpdate.spent)


def machine(algorithm: str, task: str, controller: str, frames: int) -> tuple[float, float]:
    """Total environment steps/s of 10 seeds on all cores: two 5-agent processes at once,
    then 10 single-seed processes at once (each `frames` steps per seed, start-up
    included)."""

    def total(groups: list[str]) -> float:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            procs = [
                subprocess.Popen(
                    [
                        sys.executable,
                        str(RECIPES / f"{algorithm}.py"),
                        f"task={task}",
                        f"controller={controller}",
                        f"total_frames={frames}",
                        f"seeds={seeds}",
                        f"output_dir={out}/{i}",
                        "logger.backend=none",
                        "progress=false",
                    ],
                    stdout=subprocess.DEVNULL,
                )
                for i, seeds in enumerate(groups)
            ]
            for proc in procs:
                proc.wait()
            return 10 * frames / (time.perf_counter() - start)

    return total(["0-4", "5-9"]), total([str(seed) for seed in range(10)])


def sb3(algorithm: str, task: str, controller: str, frames: int) -> float:
    """Environment steps/s of stable-baselines3 with the paper's hyperparameters."""
    env_id = gym_envs.env_id(task, controller)
    if algorithm == "ppo":
        env = make_vec_env(env_id, n_envs=8, env_kwargs={"algorithm": "ppo"})
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=256,
            batch_size=512,
            n_epochs=4,
            learning_rate=2.5e-4,
            gamma=1.0,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.01,
            vf_coef=0.5,
            max_grad_norm=0.5,
            device="cpu",
            policy_kwargs={
                "net_arch": {"pi": [64, 64], "vf": [64, 64]},
                "activation_fn": nn.Tanh,
                "log_std_init": 0.0,
            },
        )
    else:
        env = gymnasium.make(env_id, algorithm="sac")
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=3e-4,
            buffer_size=50_000,
            learning_starts=100,
            batch_size=64,
            tau=0.005,
            gamma=0.99,
            train_freq=1,
            gradient_steps=1,
            ent_coef="auto",
            device="cpu",
            policy_kwargs={"net_arch": [64, 64]},
        )
    start = time.perf_counter()
    model.learn(total_timesteps=frames // 2)
    half = time.perf_counter() - start
    model.learn(total_timesteps=frames - frames // 2, reset_num_timesteps=False)
    return (frames - frames // 2) / (time.perf_counter() - start - half)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="hammer")
    parser.add_argument("--controller", default="impedance")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--algorithms", default="ppo,sac", help="comma-separated: ppo, sac")
    parser.add_argument("--agents", default="1,2,5,10", help="agents per process to time")
    parser.add_argument("--ppo-frames", type=int, default=16384)
    parser.add_argument("--sac-frames", type=int, default=3000)
    parser.add_argument(
        "--sac-updates", default="eager,compiled", help="comma-separated: eager, compiled"
    )
    parser.add_argument("--machine", action="store_true", help="also time 10 seeds on all cores")
    args = parser.parse_args()
    torch.set_num_threads(1)
    counts = [int(k) for k in args.agents.split(",")]
    print(f"{args.task} x {args.controller}; commit {code_version()}")
    print(
        f"medians of {args.repeats}; env steps/s summed; compile: s of the update's first call, "
        "the longest (the first, later ones hit this process's cache)"
    )
    print(
        "| algorithm | update | agents | ours | ours / single-seed | compiled / eager "
        "| compile (s) | stable-baselines3 | ours / sb3 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    budgets = {"ppo": args.ppo_frames, "sac": args.sac_frames}
    for algorithm in args.algorithms.split(","):
        frames = budgets[algorithm]
        updates = args.sac_updates.split(",") if algorithm == "sac" else ["eager"]
        timed = {(u, k): [] for u in updates for k in {1, *counts}}
        baseline = []
        for _ in range(args.repeats):  # interleaved, so that load drifts evenly
            for update, k in timed:
                extra = [f"compile={update == 'compiled'}"] if algorithm == "sac" else []
                timed[update, k].append(
                    ours(algorithm, args.task, args.controller, frames, k, *extra)
                )
            baseline.append(sb3(algorithm, args.task, args.controller, frames))
            torch.set_num_threads(1)
        theirs = statistics.median(baseline)
        for update in updates:
            single = statistics.median(rate for rate, _ in timed[update, 1])
            for k in counts:
                mine = statistics.median(rate for rate, _ in timed[update, k])
                compiling = max(s for _, s in timed[update, k])  # later ones: cached
                eager = [rate for rate, _ in timed.get(("eager", k), [])]
                versus = f"{mine / statistics.median(eager):.2f}" if eager else "-"
                print(
                    f"| {algorithm} | {update} | {k} | {mine:,.0f} | {mine / single:.2f} | "
                    f"{versus} | {compiling:.0f} | {theirs:,.0f} | {mine / theirs:.2f} |",
                    flush=True,
                )
    if args.machine:
        print("\n| algorithm | 2 processes x 5 agents | 10 single-seed processes | ratio |")
        print("|---|---|---|---|")
        for algorithm in args.algorithms.split(","):
            grouped, single = machine(algorithm, args.task, args.controller, budgets[algorithm])
            print(
                f"| {algorithm} | {grouped:,.0f} | {single:,.0f} | {grouped / single:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
