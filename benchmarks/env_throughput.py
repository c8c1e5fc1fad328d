"""Environment throughput: policy steps per second against the physics-only limit.

    python benchmarks/env_throughput.py [--repeats 5] [--steps 60] [--envs 1,16,64]
        [--threads 1,2] [--fused 0,1] [--tasks ...] [--controllers ...] [--parts]

For each task x controller x num_envs, times `env.step` of make_env (10 substeps of
control per policy step, one TensorDict round trip, a reset every episode) with each
`physics_threads` setting. The physics-only baselines replay, in the same process on
the same MjModel, the joint torques that run applied, from the same start states: a raw
single-thread loop of `ctrl = u; mj_step` over the worlds, and `mujoco.rollout` with one
thread per core. So both sides do the same physics steps on the same trajectory (a
moving arm costs more to simulate than one at rest). Prints medians over repeats (policy
steps/s summed over envs) and the ratios ours / raw loop; `--fused 0,1` also times
ours with the controllers' fused substep kernels off (`fuse_substeps = False`: the same
numbers from a chain of calls). With --parts, prints instead what each part of a policy
step costs (us per policy step, medians over repeats).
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
from torchrl_actionspaces.robot.arm import NUM_JOINTS

SUBSTEPS = 10
# one recorded episode: the worlds' start data and the torques of each substep (T, N, 7)
Segment = tuple[list[mujoco.MjData], np.ndarray]
# what a replay needs: the model, physics steps per substep, the episodes
Recording = tuple[mujoco.MjModel, int, list[Segment]]


def run_env(
    task: str,
    controller: str,
    num_envs: int,
    steps: int,
    threads: int,
    record: bool = False,
    fused: bool = True,
) -> tuple[float, Recording]:
    """Policy steps/s of make_env stepping small random actions (seeded), and with
    `record` the episodes' start data and applied torques (then the time is not used)."""
    env = make_env(
        task, controller, num_envs=num_envs, seed=0, env_settings={"physics_threads": threads}
    )
    env.transform.fuse_substeps = fused
    base = env.base_env
    bound = torch.as_tensor(env.transform.bound, dtype=torch.float32)
    generator = torch.Generator().manual_seed(0)
    actions = [
        0.1 * bound * (2 * torch.rand(num_envs, bound.numel(), generator=generator) - 1)
        for _ in range(steps)
    ]
    segments: list[Segment] = []
    if record:  # every substep ends with `advance`, its clipped torque in ctrl
        advance, ctrl = base.advance, base.torque_arrays()[1]

        def recording_advance(any_finished: bool) -> None:
            segments[-1][1].append(ctrl[:, :NUM_JOINTS].copy())
            advance(any_finished)

        base.advance = recording_advance
    episode = base.episode_substeps // SUBSTEPS
    start = time.perf_counter()
    for k, action in enumerate(actions):
        if k % episode == 0:
            env.reset()
            if record:
                segments.append(([base.data(i) for i in range(num_envs)], []))
        env.step(TensorDict({"action": action}, batch_size=[num_envs]))
    rate = steps * num_envs / (time.perf_counter() - start)
    episodes = [(starts, np.stack(torques)) for starts, torques in segments]
    return rate, (base.model, base.physics_steps_per_substep, episodes)


def time_env(
    task: str, controller: str, num_envs: int, steps: int, threads: int, fused: bool
) -> float:
    return run_env(task, controller, num_envs, steps, threads, fused=fused)[0]


def time_raw_loop(recording: Recording) -> float:
    """Policy-step equivalents/s of replaying the torques with a bare mj_step loop."""
    model, physics_steps, segments = recording
    num_envs = len(segments[0][0])
    datas = [mujoco.MjData(model) for _ in range(num_envs)]
    elapsed, substeps = 0.0, 0
    for starts, torques in segments:
        for d, s in zip(datas, starts, strict=True):
            mujoco.mj_copyData(d, model, s)
        start = time.perf_counter()
        for u in torques:
            for i, d in enumerate(datas):
                d.ctrl[:7] = u[i]
                mujoco.mj_step(model, d, physics_steps)
        elapsed += time.perf_counter() - start
        substeps += len(torques)
    return substeps / SUBSTEPS * num_envs / elapsed


def time_rollout(recording: Recording, threads: int) -> float:
    """Policy-step equivalents/s of replaying the torques with mujoco.rollout."""
    model, physics_steps, segments = recording
    num_envs = len(segments[0][0])
    datas = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    elapsed, substeps = 0.0, 0
    with rollout.Rollout(nthread=threads) as runner:
        for starts, torques in segments:
            initial = np.empty((num_envs, mujoco.mj_stateSize(model, spec)))
            for row, s in zip(initial, starts, strict=True):
                mujoco.mj_getState(model, s, row, spec)
            nstep = len(torques) * physics_steps
            control = np.zeros((num_envs, nstep, model.nu))
            control[:, :, :7] = np.repeat(torques.transpose(1, 0, 2), physics_steps, axis=1)
            start = time.perf_counter()
            runner.rollout(model, datas, initial, control, nstep=nstep)
            elapsed += time.perf_counter() - start
            substeps += len(torques)
    return substeps / SUBSTEPS * num_envs / elapsed


PARTS = (
    ("physics", "the batched MuJoCo step of the worlds (`batch.step`)"),
    ("model quantities", "H, C + G, G, J, pose (`current_state`)"),
    ("setpoint", "the setpoint at t_k (`setpoint`)"),
    ("control law", "the controller's law and inverse dynamics (`control`)"),
    ("fused substep", "quantities, law and clip in one compiled call (`fused_torque`)"),
    ("bookkeeping", "divergence check, reward (`advance` without the physics)"),
    ("output", "observation, metric and the TensorDict (`_output`)"),
    ("TorchRL and glue", "the rest of `env.step`: TorchRL's step, action conversion"),
)


def time_parts(task: str, controller: str, num_envs: int, steps: int) -> dict[str, float]:
    """Microseconds per policy step spent in each of PARTS and in all of `env.step`
    ("total"), timed by wrapping the calls (a wrapper costs well under a microsecond);
    a first pass of `steps` warms up, the second is timed."""
    env = make_env(task, controller, num_envs=num_envs, seed=0)
    base, ctrl = env.base_env, env.transform
    spent: dict[str, float] = {}

    def timed(function, part: str):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            result = function(*args, **kwargs)
            spent[part] += time.perf_counter() - start
            return result

        return wrapper

    base.batch.step = timed(base.batch.step, "physics")
    base.advance = timed(base.advance, "bookkeeping")
    base._output = timed(base._output, "output")
    ctrl.current_state = timed(ctrl.current_state, "model quantities")
    ctrl.setpoint = timed(ctrl.setpoint, "setpoint")
    ctrl.control = timed(ctrl.control, "control law")
    if ctrl.fused:
        ctrl.fused_torque = timed(ctrl.fused_torque, "fused substep")
    bound = torch.as_tensor(ctrl.bound, dtype=torch.float32)
    generator = torch.Generator().manual_seed(0)
    episode = base.episode_substeps // SUBSTEPS
    for _ in range(2):
        spent.update(dict.fromkeys([name for name, _ in PARTS] + ["total"], 0.0))
        for k in range(steps):
            if k % episode == 0:
                env.reset()
            action = (
                0.1 * bound * (2 * torch.rand(num_envs, bound.numel(), generator=generator) - 1)
            )
            start = time.perf_counter()
            env.step(TensorDict({"action": action}, batch_size=[num_envs]))
            spent["total"] += time.perf_counter() - start
    spent["bookkeeping"] -= spent["physics"]  # advance() wraps the physics step
    spent["TorchRL and glue"] = spent["total"] - sum(spent[name] for name, _ in PARTS[:-1])
    return {name: 1e6 * value / steps for name, value in spent.items()}


def print_parts(cells: list[tuple[str, str]], sizes: list[int], steps: int, repeats: int) -> None:
    """Median us per policy step of each part, one column per cell and size."""
    rows = [name for name, _ in PARTS] + ["total"]
    columns, medians = [], []
    for task, controller in cells:
        for num_envs in sizes:
            runs = [time_parts(task, controller, num_envs, steps) for _ in range(repeats)]
            columns.append(f"{task} {controller} x{num_envs}")
            medians.append({row: statistics.median(r[row] for r in runs) for row in rows})
    print("| part | " + " | ".join(columns) + " |")
    print("|---|" + "---|" * len(columns))
    for name, what in PARTS + (("total", "`env.step`"),):
        print(f"| {name}: {what} | " + " | ".join(f"{m[name]:,.0f}" for m in medians) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=60, help="policy steps per timing")
    parser.add_argument("--envs", default="1,16,64")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--threads", default="1,2", help="physics_threads settings of ours")
    parser.add_argument(
        "--fused", default="1", help="fuse_substeps settings of ours (0: the chain of calls)"
    )
    parser.add_argument(
        "--parts", action="store_true", help="instead: us per policy step of each part"
    )
    args = parser.parse_args()
    variants = [
        (int(t), bool(int(f))) for t in args.threads.split(",") for f in args.fused.split(",")
    ]
    torch.set_num_threads(1)
    if args.parts:
        cells = [(t, c) for t in args.tasks.split(",") for c in args.controllers.split(",")]
        sizes = [int(n) for n in args.envs.split(",")]
        print(f"medians of {args.repeats} runs of {args.steps} policy steps; us per policy step")
        print_parts(cells, sizes, args.steps, args.repeats)
        return
    threads = os.cpu_count() or 1
    print(
        f"medians of {args.repeats} runs; policy steps/s summed over envs; baselines replay "
        f"the same torques; rollout with {threads} threads"
    )
    names = [f"ours x{t}" + ("" if f else " unfused") for t, f in variants]
    ours_columns = " | ".join(names)
    ratio_columns = " | ".join(f"{name} / raw" for name in names)
    print(f"| task | controller | envs | {ours_columns} | raw mj_step | rollout x{threads} | "
          f"{ratio_columns} |")  # fmt: skip
    print("|" + "---|" * (5 + 2 * len(variants)))
    for task in args.tasks.split(","):
        for num_envs in (int(n) for n in args.envs.split(",")):
            for controller in args.controllers.split(","):
                _, recording = run_env(task, controller, num_envs, args.steps, 1, record=True)
                raw, threaded, ours = [], [], {v: [] for v in variants}
                for _ in range(args.repeats):  # interleaved, so that load drifts evenly
                    raw.append(time_raw_loop(recording))
                    threaded.append(time_rollout(recording, threads))
                    for t, f in variants:
                        ours[t, f].append(time_env(task, controller, num_envs, args.steps, t, f))
                raw_rate = statistics.median(raw)
                ours_rates = [statistics.median(ours[v]) for v in variants]
                print(
                    f"| {task} | {controller} | {num_envs} | "
                    + " | ".join(f"{o:,.0f}" for o in ours_rates)
                    + f" | {raw_rate:,.0f} | {statistics.median(threaded):,.0f} | "
                    + " | ".join(f"{o / raw_rate:.2f}" for o in ours_rates)
                    + " |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
