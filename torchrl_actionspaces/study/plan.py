"""The sweep's plan: one recipe process per cell (algorithm x task x controller) and
group of seeds, and the state of each seed.

Seed k of a cell lives in ROOT/<algorithm>/<task>/<controller>/seed<k>; the cell's
process is a plain recipe run (the algorithm's registry entry's recipe, with
`seeds=...`, output_dir the cell's directory) logging to run_seeds<...>.log there. A
seed whose summary.json says "complete" (for at least the requested budget, or stopped
at the criterion) is skipped, seeds with checkpoints continue together with
resume=true, the others start fresh together (overwrite=true: what a run stopped before
its first checkpoint left is replaced).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torchrl_actionspaces import registry
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import ALGORITHMS
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.runs import checkpoint_frame_counts, run_dir_holder

INTERRUPTED = (130, 143)  # a recipe's exit after SIGINT or SIGTERM: checkpointed
FRESH = ("overwrite=true", "resume=false")  # a seed that starts afresh: from step 0
# Keys the sweep sets itself; an override of one of them would break the layout.
RESERVED_KEYS = (
    "task", "controller", "seed", "seeds", "total_frames", "output_dir", "resume", "overwrite"
)  # fmt: skip


def seed_state(run_dir: Path, total_frames: int) -> str:
    """One seed's state: "complete" (its summary says complete, for at least
    `total_frames` steps or stopped at the criterion), "resume" (a checkpoint to go on
    from) or "fresh"."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = None
    if summary and summary.get("complete"):
        if summary.get("stop_reason") == "criterion" or summary["total_frames"] >= total_frames:
            return "complete"
    if any((run_dir / "checkpoints").glob("ckpt_*.pt")):
        return "resume"
    return "fresh"


def checkpoint_frames(run_dir: Path) -> int | None:
    """The newest checkpoint's frame count of a seed directory, or None."""
    return max(checkpoint_frame_counts(run_dir), default=None)


@dataclass(frozen=True)
class RunSpec:
    """One recipe process of the sweep: one cell (algorithm x task x controller), the
    seeds it trains (one agent each), where, for how many steps per seed."""

    algorithm: str
    task: str
    controller: str
    seeds: tuple[int, ...]
    root: Path
    total_frames: int
    overrides: tuple[str, ...] = ()
    published: Path | None = None  # a tree of published seeds (publish_seed) that count too

    @property
    def cell(self) -> str:
        return f"{self.algorithm}/{self.task}/{self.controller}"

    @property
    def name(self) -> str:
        return f"{self.cell}/seeds {','.join(map(str, self.seeds))}"

    @property
    def cell_dir(self) -> Path:
        return self.root / self.cell

    def run_dir(self, seed: int) -> Path:
        return self.cell_dir / f"seed{seed}"

    def seed_state(self, seed: int) -> str:
        """`seed_state` of the seed's run directory, "complete" when it is published."""
        if self.published is not None:
            published = self.published / self.cell / f"seed{seed}"
            if seed_state(published, self.total_frames) == "complete":
                return "complete"
        return seed_state(self.run_dir(seed), self.total_frames)

    @property
    def config_path(self) -> Path:
        """The recipe's YAML settings."""
        return registry.algorithm(self.algorithm).config

    @property
    def log_path(self) -> Path:
        return self.cell_dir / f"run_seeds{'_'.join(map(str, self.seeds))}.log"

    def command(self, resume: bool | None) -> list[str]:
        """The recipe command line (progress bar off; `overrides` may turn it back on),
        ending with resume=true, or overwrite=true resume=false (a fresh start replaces
        what its seeds' directories hold), unless `resume` is None."""
        return [
            sys.executable,
            str(registry.algorithm(self.algorithm).recipe),
            f"task={self.task}",
            f"controller={self.controller}",
            f"seeds={','.join(map(str, self.seeds))}",
            f"total_frames={self.total_frames}",
            f"output_dir={self.cell_dir}",
            "progress=false",
            *self.overrides,
            *([] if resume is None else ["resume=true"] if resume else FRESH),
        ]

    def summary(self, seed: int) -> dict[str, Any] | None:
        """A seed's summary.json, or None when there is none (or it is unreadable)."""
        try:
            return json.loads((self.run_dir(seed) / "summary.json").read_text())
        except (OSError, ValueError):
            return None

    def busy(self) -> str | None:
        """Who is training one of the seeds now (its `run.lock` held: another sweep on
        the same root, say), or None."""
        for seed in self.seeds:
            holder = run_dir_holder(self.run_dir(seed))
            if holder is not None:
                return f"seed {seed} is being trained by {holder}"
        return None

    def state(self) -> str:
        """ "complete" when every seed is, "resume" when they all have checkpoints, else
        "fresh" (`plan` groups seeds so that a spec is one of these)."""
        states = {self.seed_state(seed) for seed in self.seeds}
        return states.pop() if len(states) == 1 else "fresh"

    def start(self, **popen: Any) -> subprocess.Popen:
        """Start the recipe (resuming when there are checkpoints), output appended to its log."""
        command = self.command(self.state() == "resume")
        self.cell_dir.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "a") as log:
            log.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {shlex.join(command)}\n")
            log.flush()
            return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, **popen)

    def rest(self) -> RunSpec | None:
        """The seeds a finished process left to go on from their checkpoints, as one
        smaller process, when it exited to regroup (`exit_on_agent_stop`: some seeds
        stopped at the criterion); None when there are none or nothing was regrouped."""
        left = tuple(seed for seed in self.seeds if self.seed_state(seed) != "complete")
        regrouped = all((self.summary(seed) or {}).get("stop_reason") == "regroup" for seed in left)
        if not left or len(left) == len(self.seeds) or not regrouped:
            return None
        return dataclasses.replace(self, seeds=left)

    def outcome(self, returncode: int) -> str:
        """One line on how a finished process left its seeds: a recipe a signal stopped
        (exit 130 or 143, after its checkpoint) is interrupted, any other non-zero exit
        failed."""
        if returncode in INTERRUPTED:
            return f"interrupted (exit code {returncode}): checkpointed, the sweep resumes it"
        if returncode != 0:
            return f"failed (exit code {returncode}), see {self.log_path}"
        parts = []
        for seed in self.seeds:
            summary = self.summary(seed)
            if summary is None:
                parts.append(f"seed {seed} no summary")
            elif summary.get("stop_reason") == "regroup":
                parts.append(f"seed {seed} goes on from {summary['frames']}")
            elif not summary["complete"]:
                parts.append(f"seed {seed} stopped at {summary['frames']}")
            else:
                reached = summary["steps_to_criterion"]
                parts.append(f"seed {seed} {'not reached' if reached is None else reached}")
        return "complete: criterion " + ", ".join(parts)


def split_overrides(overrides: Sequence[str], algorithms: list[str]) -> dict[str, tuple[str, ...]]:
    """Per-algorithm `key=value` overrides: plain ones go to every run, "sac:key=value"
    only to that algorithm's runs."""
    split: dict[str, list[str]] = {algorithm: [] for algorithm in algorithms}
    for item in overrides:
        prefix, sep, rest = item.partition(":")
        targets = [prefix] if sep and prefix in ALGORITHMS else algorithms
        override = rest if sep and prefix in ALGORITHMS else item
        key = override.partition("=")[0]
        if key in RESERVED_KEYS:
            option = "--total-frames" if key == "total_frames" else "the sweep's options"
            raise InputError(f"{key} is set by the sweep; use {option}")
        for algorithm in targets:
            if algorithm in split:
                split[algorithm].append(override)
    return {algorithm: tuple(items) for algorithm, items in split.items()}


def plan(
    root: Path,
    tasks: list[str],
    controllers: list[str],
    algorithms: list[str],
    seeds: list[int],
    frames: dict[str, int | None] | None = None,
    overrides: Sequence[str] = (),
    published: Path | None = None,
) -> list[RunSpec]:
    """The sweep's recipe processes: one per cell for the seeds that are not complete
    (seeds with checkpoints of the same frame count resume together, the others start
    fresh together). A seed complete in `published` (a tree `publish_seed` writes) is
    complete. Overrides are checked against each recipe's config (an unknown key raises
    ValueError before anything starts); a budget of None is the recipe's default."""
    frames = frames or {}
    per_algorithm = split_overrides(overrides, algorithms)
    specs = []
    for algorithm in algorithms:
        for task in tasks:
            for controller in controllers:
                cfg = load_config(  # the cell's config: its profile's budget, for one
                    registry.algorithm(algorithm).config,
                    [*per_algorithm[algorithm], f"task={task}", f"controller={controller}"],
                    algorithm=algorithm,
                )
                total = cfg["total_frames"] if frames.get(algorithm) is None else frames[algorithm]
                if total <= 0:
                    raise InputError(f"total frames must be positive, got {total}")
                cell = RunSpec(
                    algorithm,
                    task,
                    controller,
                    (),
                    root.resolve(),
                    total,
                    per_algorithm[algorithm],
                    None if published is None else published.resolve(),
                )
                groups: dict[object, list[int]] = {}
                for seed in seeds:
                    state = cell.seed_state(seed)
                    if state == "complete":
                        groups.setdefault("complete", []).append(seed)
                    elif state == "resume":
                        groups.setdefault(checkpoint_frames(cell.run_dir(seed)), []).append(seed)
                    else:
                        groups.setdefault("fresh", []).append(seed)
                complete = groups.pop("complete", [])
                if complete:
                    specs.append(dataclasses.replace(cell, seeds=tuple(complete)))
                for group in groups.values():
                    specs.append(dataclasses.replace(cell, seeds=tuple(group)))
    return specs


def pending(specs: list[RunSpec]) -> list[RunSpec]:
    """Print what will be launched (fresh or resumed) and what is skipped; return the
    processes to launch."""
    todo, busy_seeds = [], 0
    for spec in specs:
        state, busy = spec.state(), spec.busy()
        if state == "complete":
            print(f"skip    {spec.name}: complete")
        elif busy is not None:
            print(f"busy    {spec.name}: {busy}; skipped")
            busy_seeds += len(spec.seeds)
        else:
            print(f"{state:<7} {spec.name} ({spec.total_frames} steps each)")
            todo.append(spec)
    seeds = sum(len(spec.seeds) for spec in specs)
    launched = sum(len(spec.seeds) for spec in todo)
    print(
        f"{len(todo)} processes to launch ({launched} seeds), "
        f"{seeds - launched - busy_seeds} seeds complete"
        + (f", {busy_seeds} being trained elsewhere" if busy_seeds else "")
    )
    return todo
