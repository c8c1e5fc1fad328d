"""Environment throughput: policy steps per second against the physics-only limit.

    python benchmarks/env_throughput.py [--repeats 5] [--steps 60] [--envs 1,16,64]
        [--threads 1,2]

For each task x controller x num_envs, times `env.step` of make_env (10 substeps of
control per policy step, one TensorDict round trip) with each `physics_threads` setting
and, in the same process on the same MjModel with the same number of physics steps, two
physics-only baselines: a raw single-thread `mj_step` loop, and `mujoco.rollout` with
one thread per core. Prints medians over repeats (policy steps/s summed over envs) and
the ratios ours / raw loop.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import numpy as np
import torch
from mujoco import rollout
from tensordict import TensorDict

from torchrl_actionspaces import CONTROLLERS, TASKS, make_env

SUBSTEPS = 10


def time_env(task: str, controller: str, num_envs: int, steps: int, threads: int) -> float:
    """Policy steps/s of make_env stepping small random actions (a reset every episode)."""
    env = make_env(task, controller, num_envs=num_envs, seed=0, physics_threads=threads)
    env.reset()
    bound = torch.as_tensor(env.transform.bound, dtype=torch.float32)
    generator = torch.Generator().manual_seed(0)
    actions = [
        0.1 * bound * (2 * torch.rand(num_envs, bound.numel(), generator=generator) - 1)
        for _ in range(steps)
    ]
    episode = env.base_env.episode_substeps // SUBSTEPS
    start = time.perf_counter()
    for k, action in enumerate(actions):
        if k % episode == 0:
            env.reset()
        env.step(TensorDict({"action": action}, batch_size=[num_envs]))
    return steps * num_envs / (time.perf_counter() - start)


def physics_model(task: str) -> tuple[mujoco.MjModel, list[mujoco.MjData]]:
    base = make_env(task, "torque", num_envs=1, seed=0).base_env
    base.reset()
    return base.model, base.data(0)


def time_raw_loop(task: str, num_envs: int, steps: int) -> float:
    """Policy-step equivalents/s of a bare mj_step loop (one thread, zero torque)."""
    model, start_data = physics_model(task)
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    for d in datas:
        mujoco.mj_copyData(d, model, start_data)
    start = time.perf_counter()
    for _ in range(steps):
        for d in datas:
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, d)
    return steps * num_envs / (time.perf_counter() - start)


def time_rollout(task: str, num_envs: int, steps: int, threads: int) -> float:
    """Policy-step equivalents/s of mujoco.rollout over all envs with `threads` threads."""
    model, start_data = physics_model(task)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty(state_size)
    mujoco.mj_getState(model, start_data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    initial = np.tile(state, (num_envs, 1))
    control = np.zeros((num_envs, steps * SUBSTEPS, model.nu))
    with rollout.Rollout(nthread=threads) as runner:
        start = time.perf_counter()
        runner.rollout(model, datas, initial, control, nstep=steps * SUBSTEPS)
        return steps * num_envs / (time.perf_counter() - start)


def median_of(repeats: int, fn, *args) -> float:
    return statistics.median(fn(*args) for _ in range(repeats))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=60, help="policy steps per timing")
    parser.add_argument("--envs", default="1,16,64")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--threads", default="1,2", help="physics_threads settings of ours")
    args = parser.parse_args()
    thread_settings = [int(t) for t in args.threads.split(",")]
    torch.set_num_threads(1)
    threads = os.cpu_count() or 1
    print(
        f"medians of {args.repeats} runs; policy steps/s summed over envs; "
        f"rollout with {threads} threads"
    )
    ours_columns = " | ".join(f"ours x{t}" for t in thread_settings)
    ratio_columns = " | ".join(f"ours x{t} / raw" for t in thread_settings)
    print(f"| task | controller | envs | {ours_columns} | raw mj_step | rollout x{threads} | "
          f"{ratio_columns} |")  # fmt: skip
    print("|" + "---|" * (5 + 2 * len(thread_settings)))
    for task in args.tasks.split(","):
        for num_envs in (int(n) for n in args.envs.split(",")):
            raw = median_of(args.repeats, time_raw_loop, task, num_envs, args.steps)
            threaded = median_of(args.repeats, time_rollout, task, num_envs, args.steps, threads)
            for controller in args.controllers.split(","):
                ours = [
                    median_of(args.repeats, time_env, task, controller, num_envs, args.steps, t)
                    for t in thread_settings
                ]
                print(
                    f"| {task} | {controller} | {num_envs} | "
                    + " | ".join(f"{o:,.0f}" for o in ours)
                    + f" | {raw:,.0f} | {threaded:,.0f} | "
                    + " | ".join(f"{o / raw:.2f}" for o in ours)
                    + " |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
