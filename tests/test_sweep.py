"""The sweep: planning, idempotency, the local launcher and the submitit (Slurm) launcher
with real tiny recipe runs."""

import dataclasses
import json
import os
import signal
import time
from pathlib import Path

import pytest
import submitit

from torchrl_actionspaces import sweep
from torchrl_actionspaces.analysis import find_runs, make_table

TINY = ["num_envs=2", "frames_per_batch=256", "logger.backend=none"]


def specs_for(root: Path, seeds: list[int], frames: int, *extra: str) -> list[sweep.RunSpec]:
    return sweep.plan(
        root, ["hammer"], ["torque"], ["ppo"], seeds, {"ppo": frames}, [*TINY, *extra]
    )


def children(pid: int) -> list[int]:
    """Child process ids of `pid` (Linux /proc)."""
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(child) for child in text.split()]


def test_default_controllers_are_the_papers_four_and_extras_run_when_asked(tmp_path, capsys):
    """The sweep's default set is the paper's four; OSC and variable impedance are valid
    --controllers and plan their own run directories."""
    assert sweep.main(["--root", str(tmp_path), "--tasks", "hammer", "--algorithms", "ppo",
                       "--seeds", "0", "--dry-run"]) == 0  # fmt: skip
    planned = capsys.readouterr().out
    for controller in sweep.CONTROLLER_ORDER:
        assert f"ppo/hammer/{controller}/seed0" in planned
    assert "controller=osc" not in planned and "controller=variable_impedance" not in planned
    specs = sweep.plan(
        tmp_path, ["hammer"], list(sweep.EXTRA_CONTROLLERS), ["ppo", "sac"], [0], {}, TINY
    )
    assert [s.name for s in specs] == [
        "ppo/hammer/osc/seed0",
        "ppo/hammer/variable_impedance/seed0",
        "sac/hammer/osc/seed0",
        "sac/hammer/variable_impedance/seed0",
    ]


def test_plan_layout_budgets_and_bad_overrides(tmp_path):
    """Run directories are ROOT/<algorithm>/<task>/<controller>/seed<k>; budgets come from
    --total-frames (one number or per algorithm) or else the recipe's config; overrides
    reach every run ("sac:" ones only SAC's); unknown or reserved keys fail before any run."""
    specs = sweep.plan(
        tmp_path,
        ["hammer", "pushing"],
        ["impedance", "torque"],
        ["ppo", "sac"],
        sweep.parse_seeds("0-2"),
        sweep.parse_frames("ppo=300000", ["ppo", "sac"]),
        ["logger.backend=none", "sac:utd_ratio=2"],
    )
    assert len(specs) == 2 * 2 * 2 * 3
    ppo, sac = specs[0], specs[-1]
    assert ppo.run_dir == tmp_path.resolve() / "ppo" / "hammer" / "impedance" / "seed0"
    assert (ppo.total_frames, sac.total_frames) == (300_000, 250_000)  # sac: sac.yaml's
    assert sac.name == "sac/pushing/torque/seed2"
    command = sac.command(resume=True)
    assert command[-1] == "resume=true" and "utd_ratio=2" in command
    assert "progress=false" in command and "utd_ratio=2" not in ppo.command(resume=False)
    assert sweep.parse_frames("1e6", ["ppo", "sac"]) == {"ppo": 1_000_000, "sac": 1_000_000}
    with pytest.raises(ValueError, match="unknown config key 'lr2'"):
        specs_for(tmp_path, [0], 512, "lr2=1")
    with pytest.raises(ValueError, match="set by the sweep"):
        specs_for(tmp_path, [0], 512, "seed=3")
    with pytest.raises(ValueError, match="valid: peg_insertion, hammer, pushing"):
        sweep.parse_list("hammer,screwing", ("peg_insertion", "hammer", "pushing"), "task")


def test_idempotent_states(tmp_path, capsys):
    """A run whose summary says complete (for at least the requested budget) is skipped,
    one with a checkpoint resumes, any other starts fresh; --dry-run launches nothing."""
    complete, short, checkpointed, fresh = specs_for(tmp_path, [0, 1, 2, 3], 512)
    for spec in (complete, short):
        spec.run_dir.mkdir(parents=True)
        summary = {"complete": True, "total_frames": 512 if spec is complete else 256}
        (spec.run_dir / "summary.json").write_text(json.dumps(summary))
    for spec in (short, checkpointed):
        (spec.run_dir / "checkpoints").mkdir(parents=True)
        (spec.run_dir / "checkpoints" / "ckpt_000000000256.pt").write_bytes(b"")
    assert [s.state() for s in (complete, short, checkpointed, fresh)] == [
        "complete",
        "resume",  # complete for a smaller budget: extended from its checkpoint
        "resume",
        "fresh",
    ]
    assert sweep.pending([complete, short, checkpointed, fresh]) == [short, checkpointed, fresh]
    root = str(tmp_path)
    argv = ["--root", root, "--tasks", "hammer", "--controllers", "torque", "--algorithms", "ppo"]
    assert sweep.main([*argv, "--seeds", "0-4", "--frames", "512", "--dry-run", *TINY]) == 0
    out = capsys.readouterr().out
    assert "skip    ppo/hammer/torque/seed0: complete" in out
    assert "resume  ppo/hammer/torque/seed2 (512 steps)" in out
    assert "fresh   ppo/hammer/torque/seed4 (512 steps)" in out
    assert "4 to launch, 1 complete" in out
    assert not (tmp_path / "ppo" / "hammer" / "torque" / "seed4").exists()


def test_local_sweep_runs_then_relaunches_only_what_is_missing(tmp_path, capsys):
    """Real runs through the local launcher (two at once, logs in each run dir); a second
    invocation launches nothing; after deleting one run and one summary, a third launches
    exactly those two: the one with checkpoints resumes, the other starts fresh."""
    argv = ["--root", str(tmp_path), "--tasks", "hammer", "--controllers", "torque"]
    argv += ["--algorithms", "ppo", "--seeds", "0,1", "--frames", "512", "--jobs", "2", *TINY]
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("started  ") == 2 and out.count("finished ") == 2
    assert "complete: criterion not reached" in out
    seed0, seed1 = (tmp_path / "ppo" / "hammer" / "torque" / f"seed{k}" for k in (0, 1))
    for run_dir in (seed0, seed1):
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["complete"] and summary["frames"] == 512
        assert "resume=false" in (run_dir / "run.log").read_text()

    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert "0 to launch, 2 complete" in out and "started" not in out

    (seed0 / "summary.json").unlink()
    for path in sorted(seed1.rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert "started  ppo/hammer/torque/seed0 (resume)" in out
    assert "started  ppo/hammer/torque/seed1\n" in out
    assert (seed0 / "run.log").read_text().count("resume=true") == 1
    assert json.loads((seed0 / "summary.json").read_text())["complete"]
    assert json.loads((seed1 / "summary.json").read_text())["complete"]


def test_submitit_array_requeues_a_preempted_run_from_its_checkpoint(tmp_path):
    """Two real runs as one submitit job array (submitit's local executor). The first is
    preempted (the preemption signal, USR2, sent to its job) after its first checkpoint:
    the job stops the recipe, which checkpoints and exits, and is requeued; the requeued
    attempt continues with resume=true and ends at total_frames. The analysis finds both."""
    total = 2048
    specs = specs_for(tmp_path / "runs", [0, 1], total, "checkpoint_interval=256")
    specs[1] = dataclasses.replace(specs[1], total_frames=512)
    executor = submitit.LocalExecutor(tmp_path / "submitit")
    executor.update_parameters(timeout_min=60)  # no timeout: a preemption
    jobs = sweep.launch_submitit(specs, executor)
    try:
        checkpoints = specs[0].run_dir / "checkpoints"
        deadline = time.monotonic() + 120
        while not list(checkpoints.glob("ckpt_*.pt")):
            assert time.monotonic() < deadline and not jobs[0].done(), jobs[0].stderr()
            time.sleep(0.1)
        job_process = children(jobs[0]._process.pid)[0]  # the controller's task process
        os.kill(job_process, signal.SIGUSR2)
        summaries = [job.result() for job in jobs]
    finally:
        for job in jobs:
            if not job.done():
                job._process.kill()
    assert summaries[0]["complete"] and summaries[0]["frames"] == total
    assert summaries[1]["complete"] and summaries[1]["frames"] == 512
    log = (specs[0].run_dir / "run.log").read_text()
    headers = [line for line in log.splitlines() if line.startswith("# ")]
    assert len(headers) == 2 and headers[0].endswith("resume=false")
    assert headers[1].endswith("resume=true")
    first_attempt = log.split(headers[1])[0]
    assert "signal SIGTERM: checkpointing, then stopping" in first_attempt
    assert "requeued, will resume" in jobs[0].stdout()
    runs, _ = find_runs([tmp_path / "runs"])
    table = make_table(runs)
    assert {run.seed for run in runs} == {0, 1} and all(run.complete for run in runs)
    assert table.notes == []
