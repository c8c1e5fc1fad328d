"""The comparison as a sweep: tasks x controllers x algorithms x seeds, one recipe process
per cell training all of that cell's seeds side by side.

    python -m torchrl_actionspaces.sweep --study --root runs/study          # the study
    python -m torchrl_actionspaces.sweep --tasks hammer --algorithms ppo --seeds 0 \
        --total-frames 300000 --jobs 4 --root runs/demo
    python -m torchrl_actionspaces.sweep --launcher slurm --partition cpu --root runs/study

Seed k of a cell lives in ROOT/<algorithm>/<task>/<controller>/seed<k>; the cell's
process is a plain recipe run (`recipes/ppo.py` or `recipes/sac.py` with `seeds=...`,
output_dir the cell's directory) logging to run_seeds<...>.log there. The sweep is
idempotent per seed: a seed whose summary.json says "complete" (for at least the
requested budget, or stopped at the criterion) is skipped, seeds with checkpoints
continue together with resume=true, the others start fresh together. `--study` is the
study: every cell, seeds 0-4, `profile=released` (unless `profile=...` is given), PPO 1M
and SAC 500k steps, each seed stopping once it reaches the criterion
(`stop_at_criterion=true`); when one does, its process
checkpoints the others and exits (`exit_on_agent_stop=true`), and the sweep resumes
them at once as a smaller process, so that stopped agents cost nothing.
`--publish DIR` copies each seed that completes into DIR without its checkpoints
(the committed tree, docs/results/study) and counts seeds complete there as complete.

Launchers: `local` runs `--jobs` processes at a time; `slurm` submits one job array
through submitit, each job requeued from its checkpoints when preempted or timed out;
`--write-commands FILE` writes one command per line for `slurm/sweep.sbatch`.
"""

from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import submitit

from torchrl_actionspaces import episodes, registry
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.compact import compact_published
from torchrl_actionspaces.config import load_config, parse_seeds, parse_value
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import ALGORITHMS
from torchrl_actionspaces.runs import checkpoint_frame_counts, run_dir_holder

RECIPES = Path(__file__).resolve().parents[1] / "recipes"
# The paper's controllers in its order (its table's columns); the sweep starts the
# costliest first. The others (registry.later_controllers) run when asked for.
CONTROLLER_ORDER = registry.study_controllers()
# Keys the sweep sets itself; an override of one of them would break the layout.
RESERVED_KEYS = ("task", "controller", "seed", "seeds", "total_frames", "output_dir", "resume")
STOP_GRACE_S = 60.0  # how long a stopped run may take to checkpoint before it is killed
STUDY_FRAMES = {"ppo": 1_000_000, "sac": 500_000}  # the study's budgets per seed
# The study's rule (docs/results/README.md, "How it was run"): its headline profile, and
# SAC's two passes to its budget: every cell to this many steps per seed, then the cells
# with a seed short of the criterion on to 500k.
STUDY_PROFILE = "released"
STUDY_FIRST_PASS = {"sac": 150_000}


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
    def log_path(self) -> Path:
        return self.cell_dir / f"run_seeds{'_'.join(map(str, self.seeds))}.log"

    def command(self, resume: bool | None) -> list[str]:
        """The recipe command line (progress bar off; `overrides` may turn it back on),
        ending with resume=true/false unless `resume` is None."""
        return [
            sys.executable,
            str(RECIPES / f"{self.algorithm}.py"),
            f"task={self.task}",
            f"controller={self.controller}",
            f"seeds={','.join(map(str, self.seeds))}",
            f"total_frames={self.total_frames}",
            f"output_dir={self.cell_dir}",
            "progress=false",
            *self.overrides,
            *([] if resume is None else [f"resume={str(resume).lower()}"]),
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
        """One line on how a finished process left its seeds."""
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


# --- publishing ----------------------------------------------------------------------------
LOG_BIN_STEPS = 10_000  # a published CSV log keeps one row per this many steps


def publish_seed(spec: RunSpec, seed: int, dest: Path, compact: bool = False) -> Path | None:
    """Copy a complete seed's small files into `dest` (same layout as the root): its
    config.yaml, summary.json, CSV logs and episodes.csv, then `pack_published` them;
    no checkpoints, no replay buffer; with `compact`, then its compact record
    (`compact.compact_published`: summary, config and a thinned curve). Returns the
    published directory, or None when the seed is not complete."""
    source = spec.run_dir(seed)
    if seed_state(source, spec.total_frames) != "complete":  # not run here, or not done
        return None
    target = dest / spec.cell / f"seed{seed}"
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for name in ("config.yaml", "summary.json", "episodes.csv"):
        shutil.copy2(source / name, target / name)
    for scalars in source.glob("*/scalars"):  # the CSV logger's <exp_name>/scalars/*.csv
        shutil.copytree(scalars, target / scalars.relative_to(source))
    pack_published(target)
    if compact:
        compact_published(target)
    return target


def pack_published(seed_dir: Path) -> None:
    """Make a published seed directory small, in place: its episodes.csv (or the
    episodes.csv.gz an earlier sweep published) becomes episodes.npz
    (`episodes.write_npz`: end steps and scores), and each CSV log keeps one row per
    `LOG_BIN_STEPS` steps (`thin_log`). Episodes that do not parse raise before anything
    is written; each file is replaced atomically, and the CSV is deleted last, so a
    directory that still holds it has not been packed completely (packing it again
    finishes the job)."""
    sources = [seed_dir / n for n in ("episodes.csv", episodes.PUBLISHED_BEFORE)]
    sources = [path for path in sources if path.exists()]
    for path in sources:
        data = path.read_bytes()
        text = (gzip.decompress(data) if path.suffix == ".gz" else data).decode()
        episodes.write_npz(text, seed_dir / episodes.PUBLISHED)
    for log in seed_dir.glob("*/scalars/*.csv"):
        text = log.read_text()
        thinned = thin_log(text)
        if thinned != text:
            episodes.write_atomic(log, thinned.encode())
    for path in sources:
        path.unlink()


def thin_log(text: str, bin_steps: int = LOG_BIN_STEPS) -> str:
    """A CSV log (`step,value` rows, no header) keeping, of each run of consecutive rows
    in the same `bin_steps`-step bin (step // bin_steps), its last row, as written. A log
    with a row per episode (SAC: every 20-31 steps) keeps a row per `bin_steps` steps;
    one logged every `bin_steps` steps or less often (PPO's per-update rows) is kept
    whole. A resumed run's rows stay in their order."""
    lines = text.splitlines()
    bins = [int(line.split(",", 1)[0]) // bin_steps for line in lines]
    kept = [line for i, line in enumerate(lines) if i + 1 == len(lines) or bins[i + 1] != bins[i]]
    return "".join(f"{line}\n" for line in kept)


# --- planning ----------------------------------------------------------------------------
def parse_list(text: str, valid: tuple[str, ...], what: str) -> list[str]:
    """A comma-separated list of names, each one of `valid`."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    unknown = [item for item in items if item not in valid]
    if unknown or not items:
        raise InputError(
            f"unknown {what} {', '.join(unknown) or '(none)'}; valid: {', '.join(valid)}"
        )
    return items


def parse_frames(text: str | None, algorithms: list[str]) -> dict[str, int | None]:
    """`--total-frames`: one number for every algorithm, or "ppo=1000000,sac=250000"."""
    frames: dict[str, int | None] = dict.fromkeys(algorithms)
    if text is None:
        return frames
    if "=" not in text:
        return dict.fromkeys(algorithms, _frame_count(text))
    for item in text.split(","):
        algorithm, _, value = item.partition("=")
        parse_list(algorithm, ALGORITHMS, "algorithm")
        frames[algorithm.strip()] = _frame_count(value)
    return frames


def _frame_count(text: str) -> int:
    """A step count written as an int or an integral float ("500000", "5e5", "1_000_000")."""
    value = parse_value(text)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise InputError(f"total frames must be an integer, got {text!r}")
    return value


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
                    RECIPES / f"{algorithm}.yaml",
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


# --- local launcher ------------------------------------------------------------------------
def stop(processes: list[subprocess.Popen], grace_s: float = STOP_GRACE_S) -> None:
    """SIGTERM each live process (a run checkpoints and exits), kill any left after `grace_s`."""
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for process in processes:
        try:
            process.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def launch_local(
    specs: list[RunSpec],
    jobs: int,
    poll_s: float = 0.5,
    publish: Path | None = None,
    compact: bool = False,
) -> dict[str, int]:
    """Run `specs` as subprocesses, `jobs` at a time; return each run's exit code by name.
    A process that exits to regroup is followed at once by one for the seeds it left;
    seeds that complete are copied into `publish` (see `publish_seed`, `compact`) when
    given.

    Each run gets its own session, so a Ctrl-C reaches only this launcher, which then
    stops every running run (checkpoint and exit, resumable by the next sweep)."""
    if jobs < 1:
        raise InputError(f"jobs must be positive, got {jobs}")
    queue = list(specs)
    running: dict[str, tuple[RunSpec, subprocess.Popen, float]] = {}
    codes: dict[str, int] = {}
    try:
        while queue or running:
            while queue and len(running) < jobs:
                spec = queue.pop(0)
                busy = spec.busy()  # started by another sweep since the plan
                if busy is not None:
                    print(f"busy     {spec.name}: {busy}; skipped", flush=True)
                    continue
                resume = spec.state() == "resume"
                running[spec.name] = (spec, spec.start(start_new_session=True), time.monotonic())
                print(f"started  {spec.name}{' (resume)' if resume else ''}", flush=True)
            time.sleep(poll_s)
            for name, (spec, process, tic) in list(running.items()):
                if process.poll() is not None:
                    del running[name]
                    codes[name] = process.returncode
                    outcome = spec.outcome(process.returncode)
                    elapsed = time.monotonic() - tic
                    print(f"finished {name} after {elapsed:.0f} s: {outcome}", flush=True)
                    rest = spec.rest() if process.returncode == 0 else None
                    if rest is not None:
                        queue.insert(0, rest)
                    if publish is not None:
                        for seed in spec.seeds:
                            try:  # one seed that cannot be copied must not stop the others
                                publish_seed(spec, seed, publish, compact)
                            except (OSError, ValueError) as error:
                                print(f"could not publish {name} seed {seed}: {error}", flush=True)
    finally:
        if running:
            print(f"stopping {len(running)} runs (they checkpoint; run the sweep again to resume)")
            stop([process for _, process, _ in running.values()])
    return codes


# --- slurm launcher (submitit) -------------------------------------------------------------
class RunJob(submitit.helpers.Checkpointable):
    """A submitit job running one recipe run as a subprocess.

    On preemption or timeout submitit calls `checkpoint`: the run is told to stop (SIGTERM:
    it writes a checkpoint and exits), and the same run is requeued; the requeued job
    finds the checkpoint and continues with resume=true. A Slurm SIGTERM reaches every
    process of the job, the recipe included, so the job does not send a second one."""

    def __init__(self) -> None:
        self._process: subprocess.Popen | None = None
        self._signalled = False

    def __call__(self, spec: RunSpec) -> dict[str, Any]:
        todo: RunSpec | None = spec if spec.state() != "complete" else None
        while todo is not None:  # a process that regroups is followed by one for the rest

            def note_sigterm(signum, frame):
                self._signalled = True

            signal.signal(signal.SIGTERM, note_sigterm)
            # submitit's preemption signal (USR2) is for this process, not for the recipe.
            self._process = todo.start(
                preexec_fn=lambda: signal.signal(signal.SIGUSR2, signal.SIG_IGN)
            )
            while self._process.poll() is None:  # polling: a signal handler may wait too
                time.sleep(1.0)
            print(f"{todo.name}: {todo.outcome(self._process.returncode)}", flush=True)
            todo = todo.rest() if self._process.returncode == 0 and not self._signalled else None
        if spec.state() != "complete":
            raise RuntimeError(f"{spec.name} did not complete, see {spec.log_path}")
        return [spec.summary(seed) for seed in spec.seeds]

    def checkpoint(self, spec: RunSpec) -> submitit.helpers.DelayedSubmission:
        process = self._process
        if process is not None and process.poll() is None:
            if not self._signalled:
                process.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_GRACE_S
            while process.poll() is None and time.monotonic() < deadline:
                time.sleep(0.2)
            if process.poll() is None:
                process.kill()
        print(f"{spec.name}: requeued, will resume from its checkpoints", flush=True)
        return submitit.helpers.DelayedSubmission(RunJob(), spec)


def slurm_executor(
    folder: Path,
    *,
    partition: str | None = None,
    time_min: int = 360,
    cpus: int = 1,
    mem_gb: float = 4.0,
    array_parallelism: int = 256,
    max_requeues: int = 10,
    extra: dict[str, str] | None = None,
) -> submitit.AutoExecutor:
    """A submitit executor for the Slurm cluster this runs on (submitit's logs in `folder`);
    `extra` are further `#SBATCH --key=value` lines (account, qos, constraint, ...)."""
    executor = submitit.AutoExecutor(
        folder=folder, cluster="slurm", slurm_max_num_timeout=max_requeues
    )
    executor.update_parameters(
        name="actionspaces",
        timeout_min=time_min,
        cpus_per_task=cpus,
        mem_gb=mem_gb,
        slurm_partition=partition,
        slurm_array_parallelism=array_parallelism,
        slurm_additional_parameters=dict(extra or {}),
    )
    return executor


def parse_slurm_extra(texts: Sequence[str]) -> dict[str, str]:
    """`--slurm-extra` values ("account=proj,qos=low", repeatable) as sbatch parameters."""
    extra = {}
    for item in ",".join(texts).split(","):
        key, sep, value = item.strip().partition("=")
        if not (sep and key.strip() and value.strip()):
            raise InputError(
                f"--slurm-extra takes key=value items, e.g. account=proj, got {item!r}"
            )
        extra[key.strip().removeprefix("--")] = value.strip()
    return extra


def launch_submitit(specs: list[RunSpec], executor: submitit.Executor) -> list[submitit.Job]:
    """Submit `specs` as one job array; return its jobs."""
    jobs = executor.map_array(RunJob(), specs)
    for spec, job in zip(specs, jobs, strict=True):
        print(f"submitted {spec.name}: job {job.job_id}")
    return jobs


# --- command line ------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.sweep",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="passed to every run")
    parser.add_argument("--root", type=Path, default=Path("runs/study"), help="run directories")
    parser.add_argument("--tasks", default=",".join(registry.TASKS))
    parser.add_argument(
        "--controllers",
        default=",".join(CONTROLLER_ORDER),
        help=f"the paper's four by default; also {', '.join(registry.later_controllers())}",
    )
    parser.add_argument("--algorithms", default=",".join(ALGORITHMS))
    parser.add_argument("--seeds", default="0-4", help='"0,1,2" or "0-4"')
    parser.add_argument(
        "--total-frames",
        "--frames",
        help='steps per run: N, or per algorithm "ppo=1000000,sac=250000" '
        "(default: each recipe's config)",
    )
    parser.add_argument(
        "--study",
        action="store_true",
        help="the study's budgets (ppo=1000000,sac=500000 unless --total-frames), "
        f"profile={STUDY_PROFILE} (unless profile=...), stop_at_criterion=true and "
        "exit_on_agent_stop=true",
    )
    parser.add_argument("--launcher", choices=("local", "slurm"), default="local")
    parser.add_argument("--jobs", type=int, default=os.cpu_count(), help="local: runs at once")
    parser.add_argument(
        "--publish",
        type=Path,
        metavar="DIR",
        help="copy each seed that completes into DIR (no checkpoints; episodes.csv "
        "as episodes.npz), and count seeds complete there as complete",
    )
    parser.add_argument(
        "--compact",
        action="store_true",
        help="publish compact records (summary, config, a thinned curve: a few KB per "
        "seed; the episodes stay under --root)",
    )
    parser.add_argument("--dry-run", action="store_true", help="only print the plan")
    parser.add_argument(
        "--write-commands", type=Path, metavar="FILE", help="write the commands, launch nothing"
    )
    slurm = parser.add_argument_group("slurm launcher")
    slurm.add_argument("--partition", help="default: the cluster's default partition")
    slurm.add_argument("--time", type=int, default=360, help="minutes per job (then requeued)")
    slurm.add_argument("--cpus", type=int, default=1, help="cpus per run")
    slurm.add_argument("--mem", type=float, default=4.0, help="GB per run")
    slurm.add_argument("--array-parallelism", type=int, default=256)
    slurm.add_argument("--max-requeues", type=int, default=10, help="timeouts before giving up")
    slurm.add_argument(
        "--slurm-extra",
        action="append",
        default=[],
        metavar="KEY=VALUE,...",
        help="further sbatch parameters, e.g. account=proj,qos=low (repeatable)",
    )
    args = parser.parse_args(argv)

    try:
        algorithms = parse_list(args.algorithms, ALGORITHMS, "algorithm")
        frames = parse_frames(args.total_frames, algorithms)
        overrides = list(args.overrides)
        if args.study:
            frames = {a: STUDY_FRAMES[a] if n is None else n for a, n in frames.items()}
            overrides[:0] = ["stop_at_criterion=true", "exit_on_agent_stop=true"]
            if not any(item.partition("=")[0] == "profile" for item in overrides):
                overrides.insert(0, f"profile={STUDY_PROFILE}")
        slurm_extra = parse_slurm_extra(args.slurm_extra) if args.slurm_extra else {}
        specs = plan(
            args.root,
            parse_list(args.tasks, tuple(registry.TASKS), "task"),
            parse_list(args.controllers, tuple(registry.CONTROLLERS), "controller"),
            algorithms,
            parse_seeds(args.seeds),
            frames,
            overrides,
            args.publish,
        )
    except InputError as error:
        parser.error(str(error))
    todo = pending(specs)
    if args.write_commands:
        lines = [shlex.join(spec.command(resume=None)) for spec in todo]
        args.write_commands.write_text("".join(f"{line}\n" for line in lines))
        print(f"wrote {len(lines)} commands to {args.write_commands}")
        return 0
    if args.dry_run:
        for spec in todo:
            profile = load_config(RECIPES / f"{spec.algorithm}.yaml", spec.overrides)["profile"]
            print(f"# {spec.name}: profile={profile}")
            print(shlex.join(spec.command(resume=spec.state() == "resume")))
        return 0
    if not todo:
        return 0
    if args.launcher == "slurm":
        try:
            executor = slurm_executor(
                args.root / "submitit" / "%j",
                partition=args.partition,
                time_min=args.time,
                cpus=args.cpus,
                mem_gb=args.mem,
                array_parallelism=args.array_parallelism,
                max_requeues=args.max_requeues,
                extra=slurm_extra,
            )
        except RuntimeError as error:  # submitit: no Slurm here
            print(f"error: {error}", file=sys.stderr)
            return 2
        launch_submitit(todo, executor)
        return 0

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    try:
        codes = launch_local(todo, args.jobs, publish=args.publish, compact=args.compact)
    except KeyboardInterrupt:
        return 130
    failed = [name for name, code in codes.items() if code != 0]
    if failed:
        print(f"{len(failed)} runs failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    run_cli(main)
