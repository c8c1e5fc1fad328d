"""The sweep's launchers: `launch_local` runs the recipe processes `jobs` at a time;
`launch_submitit` submits them as one Slurm job array through submitit, each job
requeued from its checkpoints when preempted or timed out. submitit (the `slurm` extra)
is imported by the Slurm launcher alone, when a sweep asks for it."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torchrl_actionspaces.errors import InputError, optional_module
from torchrl_actionspaces.study.plan import RunSpec
from torchrl_actionspaces.study.publish import publish_seed

STOP_GRACE_S = 60.0  # how long a stopped run may take to checkpoint before it is killed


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
def _submitit() -> Any:
    """The submitit module, or an InputError naming the `slurm` extra."""
    return optional_module("submitit", "slurm", "the Slurm launcher (--launcher slurm)")


class RunJob:
    """A submitit job running one recipe run as a subprocess (submitit requeues a job
    whose function has a `checkpoint` method, as `submitit.helpers.Checkpointable`'s).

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

    def checkpoint(self, spec: RunSpec) -> Any:
        """Stop the run (it checkpoints) and return its requeued submission
        (`submitit.helpers.DelayedSubmission`)."""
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
        return _submitit().helpers.DelayedSubmission(RunJob(), spec)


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
) -> Any:
    """A submitit executor (`submitit.AutoExecutor`) for the Slurm cluster this runs on
    (submitit's logs in `folder`); `extra` are further `#SBATCH --key=value` lines
    (account, qos, constraint, ...)."""
    executor = _submitit().AutoExecutor(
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


def launch_submitit(specs: list[RunSpec], executor: Any) -> list[Any]:
    """Submit `specs` as one job array on a `submitit.Executor`; return its jobs."""
    jobs = executor.map_array(RunJob(), specs)
    for spec, job in zip(specs, jobs, strict=True):
        print(f"submitted {spec.name}: job {job.job_id}")
    return jobs
