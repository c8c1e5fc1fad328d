"""Collector workers against several seeds per process: training steps/s of one recipe
with one seed and 0, 2 or 4 collector worker processes (`num_collectors`), and with
several seeds in one process (no workers, as the sweep runs), in this process.

    python benchmarks/collector_throughput.py [--algorithm ppo] [--workers 0,2,4] \
        [--seeds 5] [--batches 6] [--repeats 3]

Each run trains `--batches` batches; the rate is the environment steps (summed over
seeds) of the batches after the first over the time between the first batch's arrival
in the training loop and the last's, so start-up (worker processes importing torch and
building their envs) is left out and training between batches is counted. Prints the
median over repeats (the settings alternate within each repeat) and its ratio to the
one-seed, 0-worker median of the same session.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import tempfile
import time
from collections.abc import Iterator

import torch

from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.training import make

BUILD_COLLECTOR = make.make_collector


class TimedCollector:
    """A recipe's collector, recording when each batch reaches the training loop."""

    def __init__(self, collector, arrivals: list[float]) -> None:
        self.collector, self.arrivals = collector, arrivals

    def __iter__(self) -> Iterator:
        for batch in self.collector:
            self.arrivals.append(time.perf_counter())
            yield batch

    def __getattr__(self, name: str):
        return getattr(self.collector, name)


def rate(algorithm: str, workers: int, seeds: int, batches: int, task: str) -> float:
    """Environment steps/s summed over `seeds` of recipes/<algorithm>.py with `workers`
    collector processes, between its first and last of `batches` batches."""
    spec = importlib.util.spec_from_file_location(algorithm, RECIPES / f"{algorithm}.py")
    recipe = importlib.util.module_from_spec(spec)
    arrivals: list[float] = []
    make.make_collector = lambda *a, **k: TimedCollector(BUILD_COLLECTOR(*a, **k), arrivals)
    try:
        spec.loader.exec_module(recipe)  # takes the timed make_collector
    finally:
        make.make_collector = BUILD_COLLECTOR
    per_batch = {"ppo": 2048, "sac": 1}[algorithm]
    with tempfile.TemporaryDirectory() as out:
        recipe.main(
            [
                f"task={task}",
                f"total_frames={per_batch * batches}",
                f"seeds=0-{seeds - 1}",
                f"num_collectors={workers}",
                f"output_dir={out}",
                "checkpoint_interval=100000000",
                "logger.backend=none",
                "progress=false",
            ]
        )
    return seeds * per_batch * (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="ppo", choices=["ppo", "sac"])
    parser.add_argument("--task", default="hammer")
    parser.add_argument("--workers", default="0,2,4", help="collector workers for one seed")
    parser.add_argument("--seeds", type=int, default=5, help="seeds in one process, 0 workers")
    parser.add_argument("--batches", type=int, default=6, help="batches per run (ppo: 2048 steps)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    settings = [(int(k), 1) for k in args.workers.split(",")] + [(0, args.seeds)]
    if (0, 1) not in settings:
        settings.insert(0, (0, 1))
    timed: dict[tuple[int, int], list[float]] = {s: [] for s in settings}
    for _ in range(args.repeats):
        for workers, seeds in settings:
            timed[workers, seeds].append(
                rate(args.algorithm, workers, seeds, args.batches, args.task)
            )
            torch.set_num_threads(1)
    base = statistics.median(timed[0, 1])
    print(f"{args.algorithm}, {args.task} x impedance; medians of {args.repeats}; steps/s summed")
    print("| seeds | collector workers | steps/s | / one seed, 0 workers | repeats |")
    print("|---|---|---|---|---|")
    for (workers, seeds), rates in timed.items():
        median = statistics.median(rates)
        each = ", ".join(f"{r:,.0f}" for r in rates)
        print(f"| {seeds} | {workers} | {median:,.0f} | {median / base:.2f} | {each} |")


if __name__ == "__main__":
    main()
