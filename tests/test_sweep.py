"""The sweep: planning, idempotency, the local launcher and the submitit (Slurm) launcher
with real tiny recipe runs."""

import dataclasses
import errno
import fcntl
import gzip
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import submitit

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import make_table, table_markdown
from torchrl_actionspaces.records import episodes
from torchrl_actionspaces.study import CONTROLLER_ORDER, launchers, plan, publish, sweep
from torchrl_actionspaces.training.config import load_config, parse_frames, parse_list, parse_seeds
from torchrl_actionspaces.training.runs import (
    AgentRuns,
    RunInUseError,
    lock_run_dir,
    run_dir_holder,
)

TINY = ["num_envs=2", "frames_per_batch=256", "logger.backend=none"]


def specs_for(root: Path, seeds: list[int], frames: int, *extra: str) -> list[plan.RunSpec]:
    return plan.plan(root, ["hammer"], ["torque"], ["ppo"], seeds, {"ppo": frames}, [*TINY, *extra])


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
    for controller in CONTROLLER_ORDER:
        assert f"ppo/hammer/{controller}/seeds 0 " in planned
    assert "controller=osc" not in planned and "controller=variable_impedance" not in planned
    specs = plan.plan(
        tmp_path, ["hammer"], list(registry.later_controllers()), ["ppo", "sac"], [0], {}, TINY
    )
    assert [s.name for s in specs] == [
        "ppo/hammer/osc/seeds 0",
        "ppo/hammer/variable_impedance/seeds 0",
        "sac/hammer/osc/seeds 0",
        "sac/hammer/variable_impedance/seeds 0",
    ]


def test_plan_layout_budgets_and_bad_overrides(tmp_path):
    """One process per cell trains its seeds; seed k of a cell lives in
    ROOT/<algorithm>/<task>/<controller>/seed<k>; budgets come from --total-frames (one
    number or per algorithm) or else the recipe's config; overrides reach every run
    ("sac:" ones only SAC's); unknown or reserved keys fail before any run."""
    specs = plan.plan(
        tmp_path,
        ["hammer", "pushing"],
        ["impedance", "torque"],
        ["ppo", "sac"],
        parse_seeds("0-2"),
        parse_frames("ppo=300000", ["ppo", "sac"]),
        ["logger.backend=none", "sac:utd_ratio=2"],
    )
    assert len(specs) == 2 * 2 * 2 and all(spec.seeds == (0, 1, 2) for spec in specs)
    ppo, sac = specs[0], specs[-1]
    cell = tmp_path.resolve() / "ppo" / "hammer" / "impedance"
    assert ppo.cell_dir == cell and ppo.run_dir(1) == cell / "seed1"
    assert (ppo.total_frames, sac.total_frames) == (300_000, 250_000)  # sac: sac.yaml's
    assert sac.name == "sac/pushing/torque/seeds 0,1,2"
    command = sac.command(resume=True)
    assert command[-1] == "resume=true" and "utd_ratio=2" in command
    assert "seeds=0,1,2" in command and f"output_dir={sac.cell_dir}" in command
    assert "progress=false" in command and "utd_ratio=2" not in ppo.command(resume=False)
    assert parse_frames("1e6", ["ppo", "sac"]) == {"ppo": 1_000_000, "sac": 1_000_000}
    with pytest.raises(ValueError, match="unknown config key 'lr2'"):
        specs_for(tmp_path, [0], 512, "lr2=1")
    for key in ("seed", "seeds"):
        with pytest.raises(ValueError, match="set by the sweep"):
            specs_for(tmp_path, [0], 512, f"{key}=3")
    with pytest.raises(ValueError, match="valid: peg_insertion, hammer, pushing"):
        parse_list("hammer,screwing", ("peg_insertion", "hammer", "pushing"), "task")


def write_seed(cell: Path, seed: int, summary: dict | None, checkpoint: int | None) -> None:
    run_dir = cell / f"seed{seed}"
    (run_dir / "checkpoints").mkdir(parents=True)
    if summary is not None:
        (run_dir / "summary.json").write_text(json.dumps(summary))
    if checkpoint is not None:
        (run_dir / "checkpoints" / f"ckpt_{checkpoint:012d}.pt").write_bytes(b"")


def test_idempotent_per_seed(tmp_path, capsys):
    """Per seed: complete (for at least the requested budget, or stopped at the
    criterion) is skipped; seeds with checkpoints of the same frame count resume together
    in one process; the others start fresh together; --dry-run launches nothing."""
    cell = tmp_path.resolve() / "ppo" / "hammer" / "torque"
    write_seed(cell, 0, {"complete": True, "total_frames": 512}, None)
    write_seed(cell, 1, {"complete": True, "total_frames": 256, "stop_reason": "budget"}, 256)
    write_seed(cell, 2, None, 256)
    write_seed(cell, 3, {"complete": True, "total_frames": 4096, "stop_reason": "criterion"}, 1)
    specs = specs_for(tmp_path, [0, 1, 2, 3, 4, 5], 512)
    assert [(spec.seeds, spec.state()) for spec in specs] == [
        ((0, 3), "complete"),
        ((1, 2), "resume"),  # seed 1: complete for a smaller budget, so extended
        ((4, 5), "fresh"),
    ]
    assert plan.pending(specs) == specs[1:]
    root = str(tmp_path)
    argv = ["--root", root, "--tasks", "hammer", "--controllers", "torque", "--algorithms", "ppo"]
    assert sweep.main([*argv, "--seeds", "0-5", "--frames", "512", "--dry-run", *TINY]) == 0
    out = capsys.readouterr().out
    assert "skip    ppo/hammer/torque/seeds 0,3: complete" in out
    assert "resume  ppo/hammer/torque/seeds 1,2 (512 steps each)" in out
    assert "fresh   ppo/hammer/torque/seeds 4,5 (512 steps each)" in out
    assert "2 processes to launch (4 seeds), 2 seeds complete" in out
    assert not (cell / "seed4").exists()


def test_local_sweep_runs_then_relaunches_only_what_is_missing(tmp_path, capsys):
    """Real runs through the local launcher: one process trains both seeds of the cell
    (its log in the cell's directory); a second invocation launches nothing; after
    deleting one seed's summary and another's summary and checkpoints (what a run killed
    before its first checkpoint leaves: its config and episodes), a third launches
    exactly two processes: the seed with checkpoints resumes, the other starts fresh,
    replacing the episodes it had."""
    argv = ["--root", str(tmp_path), "--tasks", "hammer", "--controllers", "torque"]
    argv += ["--algorithms", "ppo", "--seeds", "0,1", "--frames", "512", "--jobs", "2", *TINY]
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("started  ") == 1 and out.count("finished ") == 1
    assert "complete: criterion seed 0 not reached, seed 1 not reached" in out
    cell = tmp_path / "ppo" / "hammer" / "torque"
    seed0, seed1 = (cell / f"seed{k}" for k in (0, 1))
    for run_dir in (seed0, seed1):
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["complete"] and summary["frames"] == 512
        assert summary["agents_in_process"] == 2
    assert "seeds=0,1" in (cell / "run_seeds0_1.log").read_text()

    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert "0 processes to launch (0 seeds), 2 seeds complete" in out and "started" not in out

    (seed0 / "summary.json").unlink()
    (seed1 / "summary.json").unlink()
    for path in (seed1 / "checkpoints").iterdir():
        path.unlink()
    (seed1 / "episodes.csv").write_text("end_step,score,return\n999999,1.0,1.0\n")
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert "started  ppo/hammer/torque/seeds 0 (resume)" in out
    assert "started  ppo/hammer/torque/seeds 1\n" in out
    assert (cell / "run_seeds0.log").read_text().count("resume=true") == 1
    assert json.loads((seed0 / "summary.json").read_text())["complete"]
    assert json.loads((seed1 / "summary.json").read_text())["complete"]
    assert "overwrite=true resume=false" in (cell / "run_seeds1.log").read_text()
    assert max(end for end, _ in read_rows(seed1)) <= 512


def read_rows(run_dir: Path) -> list[tuple[int, float]]:
    """(end step, score) of each episode in a run directory's episodes.csv."""
    lines = (run_dir / "episodes.csv").read_text().splitlines()[1:]
    return [(int(line.split(",")[0]), float(line.split(",")[1])) for line in lines]


def recipe_and_its_parent(pid: int) -> tuple[int, int]:
    """The process running a recipe script among the descendants of `pid`, and its parent
    (a job's task process; a process's children may include multiprocessing helpers)."""
    for child in children(pid):
        if b"recipes/" in Path(f"/proc/{child}/cmdline").read_bytes():
            return child, pid
        try:
            return recipe_and_its_parent(child)
        except LookupError:
            continue
    raise LookupError(f"no recipe process under {pid}")


def stopped(pid: int) -> bool:
    """Every thread of process `pid` is stopped (a signal sent before that may be taken
    by a thread still running, and so never show as pending)."""
    threads = Path(f"/proc/{pid}/task").iterdir()
    return all((t / "stat").read_text().rpartition(") ")[2][0] == "T" for t in threads)


def pending_signals(pid: int) -> int:
    """The signals pending for process `pid`, as a bit mask (bit n - 1 for signal n)."""
    status = Path(f"/proc/{pid}/status").read_text().splitlines()
    fields = dict(line.split(":\t", 1) for line in status if ":\t" in line)
    return int(fields["SigPnd"], 16) | int(fields["ShdPnd"], 16)


def test_submitit_array_requeues_a_preempted_run_from_its_checkpoint(tmp_path):
    """Two real runs as one submitit job array (submitit's local executor). The first is
    preempted (the preemption signal, USR2, sent to its job) after its first checkpoint:
    the job stops the recipe, which checkpoints and exits, and is requeued; the requeued
    attempt continues with resume=true and ends at total_frames. The analysis finds both.

    Deterministic: the recipe is frozen (SIGSTOP, every thread stopped) from its first
    checkpoint until the job's SIGTERM is pending for it, so it cannot finish first; it
    then stops within the batch it was collecting, at most 2 x 256 steps after the
    checkpoint it froze at."""
    total, batch = 2048, 256
    specs = specs_for(tmp_path / "runs", [0], total, f"checkpoint_interval={batch}")
    specs += specs_for(tmp_path / "runs", [1], 512)
    executor = submitit.LocalExecutor(tmp_path / "submitit")
    executor.update_parameters(timeout_min=60)  # no timeout: a preemption
    jobs = launchers.launch_submitit(specs, executor)
    try:
        checkpoints = specs[0].run_dir(0) / "checkpoints"
        deadline = time.monotonic() + 120
        while not list(checkpoints.glob("ckpt_*.pt")):
            assert time.monotonic() < deadline and not jobs[0].done(), jobs[0].stderr()
            time.sleep(0.01)
        recipe_process, job_process = recipe_and_its_parent(jobs[0]._process.pid)
        os.kill(recipe_process, signal.SIGSTOP)
        while not stopped(recipe_process):
            time.sleep(0.01)
        frozen_at = max(int(p.stem.split("_")[1]) for p in checkpoints.glob("ckpt_*.pt"))
        assert frozen_at + 2 * batch < total, f"froze too late, at {frozen_at} steps"
        os.kill(job_process, signal.SIGUSR2)
        deadline = time.monotonic() + 60
        while not pending_signals(recipe_process) & (1 << (signal.SIGTERM - 1)):
            assert time.monotonic() < deadline, (
                f"the job did not signal the recipe {recipe_process}: "
                f"{Path(f'/proc/{recipe_process}/status').read_text()}\n{jobs[0].stderr()}"
            )
            time.sleep(0.01)
        os.kill(recipe_process, signal.SIGCONT)
        deadline = time.monotonic() + 600
        while not all(job.done() for job in jobs):
            assert time.monotonic() < deadline, "the jobs did not finish in 10 minutes"
            time.sleep(0.5)
        summaries = [job.result() for job in jobs]
    finally:
        for job in jobs:
            if not job.done():
                job._process.kill()
    (first,), (second,) = summaries
    assert first["complete"] and first["frames"] == total
    assert second["complete"] and second["frames"] == 512
    log = specs[0].log_path.read_text()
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


# A stand-in recipe (the sweep's RECIPES points at it): of the seeds it is given, the
# first stops at the criterion and the others exit to regroup, with a checkpoint, unless
# one seed is left, which runs to its budget. Each writes what a recipe writes.
FAKE_RECIPE = """
import json, sys
from pathlib import Path
args = dict(arg.split("=", 1) for arg in sys.argv[1:])
seeds = [int(seed) for seed in args["seeds"].split(",")]
for i, seed in enumerate(seeds):
    run_dir = Path(args["output_dir"]) / f"seed{seed}"
    (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    (run_dir / "checkpoints" / f"ckpt_{100 * len(seeds):012d}.pt").write_bytes(b"")
    (run_dir / "config.yaml").write_text(f"algorithm: ppo\\nseed: {seed}\\n")
    (run_dir / "fake" / "scalars").mkdir(parents=True, exist_ok=True)
    (run_dir / "fake" / "scalars" / "fps.csv").write_text("100,1.0\\n")
    (run_dir / "episodes.csv").write_text("end_step,score,return\\n" + "30,1.0,2.0\\n" * 50)
    reason = "budget" if len(seeds) == 1 else "criterion" if i == 0 else "regroup"
    summary = {"complete": reason != "regroup", "stop_reason": reason, "frames": 100,
               "total_frames": int(args["total_frames"]), "steps_to_criterion": None}
    (run_dir / "summary.json").write_text(json.dumps(summary))
"""


def test_a_regrouping_process_is_followed_by_one_for_the_rest_and_seeds_publish(
    tmp_path, monkeypatch, capsys
):
    """With exit_on_agent_stop a process exits once a seed stops at the criterion; the
    local launcher then starts one process for the seeds left (resuming them), until none
    is left: 3 seeds, 3 processes of 3, 2 and 1 seeds. Each seed that completes is
    published without its checkpoints, episodes.csv's end steps and scores in episodes.npz;
    a second sweep
    over an empty root with the published tree launches nothing."""
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    (recipes / "ppo.py").write_text(FAKE_RECIPE)
    ppo = registry.algorithm("ppo")
    (recipes / "ppo.yaml").write_text(ppo.config.read_text())
    monkeypatch.setitem(
        registry._ALGORITHMS, "ppo", dataclasses.replace(ppo, recipe=recipes / "ppo.py")
    )
    published = tmp_path / "published"
    spec = plan.RunSpec("ppo", "hammer", "torque", (0, 1, 2), tmp_path / "root", 1000)
    codes = launchers.launch_local([spec], jobs=1, poll_s=0.05, publish=published)
    out = capsys.readouterr().out
    assert list(codes) == [
        "ppo/hammer/torque/seeds 0,1,2",
        "ppo/hammer/torque/seeds 1,2",
        "ppo/hammer/torque/seeds 2",
    ]
    assert set(codes.values()) == {0} and out.count("started  ") == 3
    assert "started  ppo/hammer/torque/seeds 1,2 (resume)" in out
    assert "criterion seed 0 not reached, seed 1 goes on from 100, seed 2 goes on" in out
    assert "resume=true" in (spec.cell_dir / "run_seeds2.log").read_text()
    reasons = [json.loads((spec.run_dir(k) / "summary.json").read_text()) for k in range(3)]
    assert [r["stop_reason"] for r in reasons] == ["criterion", "criterion", "budget"]
    for seed in range(3):
        target = published / "ppo" / "hammer" / "torque" / f"seed{seed}"
        files = sorted(str(p.relative_to(target)) for p in target.rglob("*") if p.is_file())
        assert files == ["config.yaml", "episodes.npz", "fake/scalars/fps.csv", "summary.json"]
        own = episodes.parse_csv((spec.run_dir(seed) / "episodes.csv").read_text())
        assert all(
            np.array_equal(mine, theirs)
            for mine, theirs in zip(
                (own["end_step"], own["score"]), episodes.read_episodes(target), strict=True
            )
        )
    again = dataclasses.replace(spec, root=tmp_path / "elsewhere", published=published)
    assert again.state() == "complete"
    assert (
        sweep.main(
            [
                "--root",
                str(tmp_path / "elsewhere"),
                "--publish",
                str(published),
                "--tasks",
                "hammer",
                "--controllers",
                "torque",
                "--algorithms",
                "ppo",
                "--seeds",
                "0-2",
                "--frames",
                "1000",
                "--dry-run",
            ]
        )
        == 0
    )
    assert "0 processes to launch (0 seeds), 3 seeds complete" in capsys.readouterr().out


def test_published_runs_give_the_same_table_as_the_run_directories(tmp_path):
    """A real tiny cell run, then published: the analysis reads the published episodes.npz and
    makes the same table and the same curves' data from either tree."""
    published = tmp_path / "published"
    specs = specs_for(tmp_path / "root", [0, 1], 512, "criterion=0.0", "window=4")
    launchers.launch_local(specs, jobs=1, publish=published)
    (from_root, _), (from_published, _) = find_runs([tmp_path / "root"]), find_runs([published])
    assert len(from_published) == 2
    for a, b in zip(from_root, from_published, strict=True):
        assert (a.seed, a.steps_to_criterion, a.frames) == (b.seed, b.steps_to_criterion, b.frames)
        assert a.steps_to_criterion is not None
        assert np.array_equal(a.scores, b.scores) and np.array_equal(a.end_steps, b.end_steps)
    assert table_markdown(make_table(from_root)) == table_markdown(make_table(from_published))
    assert not list(published.rglob("*.pt"))


def test_published_logs_keep_one_row_per_bin_and_every_sparse_row():
    """A per-episode log (SAC: a row every 31 steps) keeps the last row of each
    2,000-step bin, as written; PPO's per-update rows (every 2,048 steps) stay whole; a
    resumed run's repeated steps keep their order. Published logs use 10,000-step bins."""
    per_episode = "".join(f"{31 * k},{k / 10}\n" for k in range(1, 200))  # to step 6169
    thinned = publish.thin_log(per_episode, 2000).splitlines()
    assert thinned == ["1984,6.4", "3999,12.9", "5983,19.3", "6169,19.9"]
    assert set(thinned) <= set(per_episode.splitlines())
    per_update = "".join(f"{2048 * k},{k}\n" for k in range(1, 50))
    assert publish.thin_log(per_update, 2000) == per_update
    resumed = "1000,a\n1900,b\n2100,c\n1500,d\n1999,e\n2500,f\n"
    assert publish.thin_log(resumed, 2000) == "1900,b\n2100,c\n1999,e\n2500,f\n"
    assert publish.thin_log("", 2000) == ""
    assert publish.thin_log(per_episode).splitlines() == ["6169,19.9"]
    assert publish.LOG_BIN_STEPS == 10_000


def test_a_seed_published_by_the_earlier_sweep_is_packed_in_place(tmp_path):
    """A published directory with episodes.csv.gz and whole logs (the study's frozen
    sweep writes them) becomes episodes.npz and thinned logs, reading the same
    episodes; packing it again changes nothing."""
    rows = [(31 * k, float(np.float32(k / 7)), -1.5) for k in range(1, 101)]
    text = "end_step,score,return\n" + "".join(f"{s},{c!r},{r}\n" for s, c, r in rows)
    seed_dir = tmp_path / "seed0"
    (seed_dir / "run" / "scalars").mkdir(parents=True)
    (seed_dir / publish.FROZEN_SWEEP_EPISODES).write_bytes(gzip.compress(text.encode()))
    log = "".join(f"{s},{c}\n" for s, c, _ in rows)
    (seed_dir / "run" / "scalars" / "episode_score.csv").write_text(log)
    columns = episodes.parse_csv(text)
    before = columns["end_step"], columns["score"].astype(np.float64)
    publish.pack_published(seed_dir)
    assert sorted(p.name for p in seed_dir.iterdir()) == ["episodes.npz", "run"]
    after = episodes.read_episodes(seed_dir)
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    packed = (seed_dir / "run" / "scalars" / "episode_score.csv").read_text()
    assert packed == publish.thin_log(log) and packed.splitlines() == [log.splitlines()[-1]]
    files = {p: p.read_bytes() for p in seed_dir.rglob("*") if p.is_file()}
    publish.pack_published(seed_dir)
    assert files == {p: p.read_bytes() for p in seed_dir.rglob("*") if p.is_file()}


def test_a_seed_whose_episodes_do_not_parse_is_left_as_it_is(tmp_path):
    """Packing a directory whose episodes.csv.gz is cut short (a sweep still writing it)
    raises, and leaves its episodes and its whole logs untouched: nothing is lost."""
    text = "end_step,score,return\n" + "".join(f"{31 * k},0.5,-1.0\n" for k in range(1, 90))
    seed_dir = tmp_path / "seed0"
    (seed_dir / "run" / "scalars").mkdir(parents=True)
    (seed_dir / "episodes.csv.gz").write_bytes(gzip.compress(text.encode())[:-12])
    (seed_dir / "run" / "scalars" / "score.csv").write_text(
        "".join(f"{31 * k},0.5\n" for k in range(1, 90))
    )
    files = {p: p.read_bytes() for p in seed_dir.rglob("*") if p.is_file()}
    with pytest.raises((EOFError, ValueError)):
        publish.pack_published(seed_dir)
    assert files == {p: p.read_bytes() for p in seed_dir.rglob("*") if p.is_file()}


def test_a_seed_being_trained_is_locked_against_a_second_run(tmp_path, capsys):
    """Two sweeps on one root must not train one seed: the process training a seed holds
    its run.lock, a second run of it stops with an error naming the holder, the sweep
    reports the cell busy and launches nothing for it, and the lock goes with the
    holder however it ends (SIGKILL here), so no stale lock blocks the resume."""
    cell = tmp_path / "ppo" / "hammer" / "torque"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(cell / "seed0")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        who = f"pid {holder.pid} on {socket.gethostname()}"
        assert run_dir_holder(cell / "seed0") == who
        cfg = load_config(
            registry.algorithm("ppo").config,
            [f"output_dir={cell}", "total_frames=60", "logger.backend=none", "progress=false"],
        )
        with pytest.raises(RunInUseError, match=f"seed0 is being trained by {who}"):
            AgentRuns(cfg, "ppo", [0])
        argv = ["--root", str(tmp_path), "--tasks", "hammer", "--controllers", "torque"]
        argv += ["--algorithms", "ppo", "--seeds", "0", "--frames", "512", "--dry-run", *TINY]
        assert sweep.main(argv) == 0
        out = capsys.readouterr().out
        assert f"busy    ppo/hammer/torque/seeds 0: seed 0 is being trained by {who}" in out
        assert "0 processes to launch (0 seeds), 0 seeds complete, 1 being trained" in out
    finally:
        holder.kill()
        holder.wait()
    assert run_dir_holder(cell / "seed0") is None
    assert sweep.main(argv) == 0
    assert "fresh   ppo/hammer/torque/seeds 0 (512 steps each)" in capsys.readouterr().out
    runs = AgentRuns(cfg, "ppo", [0])  # this process now; free again once the seed finishes
    assert run_dir_holder(cell / "seed0") == f"pid {os.getpid()} on {socket.gethostname()}"
    runs.finish()
    assert run_dir_holder(cell / "seed0") is None


HOLD_LOCK = """
import sys, time
from pathlib import Path
from torchrl_actionspaces.training.runs import lock_run_dir
handle = lock_run_dir(Path(sys.argv[1]))
print("locked", flush=True)
time.sleep(600)
"""


def test_a_file_system_without_flock_warns_and_trains_unlocked(tmp_path, monkeypatch):
    """Where flock fails (ENOLCK: Lustre mounted without flock, say) a run warns that
    nothing guards the seed and goes on, rather than refusing to train."""

    def no_flock(handle, operation):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    with pytest.warns(UserWarning, match="nothing stops a second run"):
        handle = lock_run_dir(tmp_path / "seed0")
    assert handle.closed is False and run_dir_holder(tmp_path / "seed0") is None
    handle.close()


def test_study_runs_the_released_profile_and_the_dry_run_says_each_cells_profile(tmp_path, capsys):
    """--study plans profile=released (the study's headline profile) unless a profile is
    given; --dry-run names each cell's profile above its command."""
    cell = ["--root", str(tmp_path), "--tasks", "hammer", "--controllers", "torque"]
    cell += ["--seeds", "0", "--dry-run"]

    def planned(*argv: str) -> list[str]:
        assert sweep.main([*cell, *argv]) == 0
        return [line for line in capsys.readouterr().out.splitlines() if "/hammer/" in line]

    lines = planned("--study")
    commands = [line for line in lines if "recipes/" in line]
    assert len(commands) == 2 and all("profile=released" in line for line in commands)
    assert "# ppo/hammer/torque/seeds 0: profile=released" in lines
    assert "# sac/hammer/torque/seeds 0: profile=released" in lines
    lines = planned("--study", "profile=paper", "sac:profile=released")
    assert "# ppo/hammer/torque/seeds 0: profile=paper" in lines
    assert "# sac/hammer/torque/seeds 0: profile=released" in lines
    assert "# ppo/hammer/torque/seeds 0: profile=paper" in planned()


def test_slurm_extra_parameters_reach_the_executor(tmp_path, monkeypatch, capsys):
    """--slurm-extra account=...,qos=... (repeatable) become #SBATCH lines of the job
    array's script, through submitit's slurm_additional_parameters; nothing is
    submitted (a stub srun makes submitit take this machine for a Slurm host)."""
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\nexit 1\n")
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    submitted = []
    monkeypatch.setattr(sweep, "launch_submitit", lambda specs, ex: submitted.append(ex))
    argv = ["--launcher", "slurm", "--root", str(tmp_path / "runs"), "--tasks", "hammer"]
    argv += ["--controllers", "torque", "--algorithms", "ppo", "--seeds", "0"]
    extra = ["--slurm-extra", "account=proj7,qos=low", "--slurm-extra", "constraint=avx2"]
    assert sweep.main([*argv, *extra]) == 0
    (executor,) = submitted
    script = executor._executor._make_submission_file_text("true", "uid")
    for line in ("#SBATCH --account=proj7", "#SBATCH --qos=low", "#SBATCH --constraint=avx2"):
        assert line in script.splitlines(), script
    with pytest.raises(SystemExit) as exit_info:
        sweep.main([*argv, "--slurm-extra", "account"])
    assert exit_info.value.code == 2
    assert "--slurm-extra takes key=value items" in capsys.readouterr().err


def test_write_commands_makes_the_folder_of_its_file(tmp_path, capsys):
    """--write-commands FILE in a folder that does not exist yet (the Slurm page's
    runs/study/commands.txt before the first sweep) makes it, and writes one line per
    process."""
    commands = tmp_path / "runs" / "study" / "commands.txt"
    argv = ["--root", str(tmp_path / "runs" / "study"), "--tasks", "hammer", "--controllers"]
    argv += ["torque", "--algorithms", "ppo", "--seeds", "0", "--write-commands", str(commands)]
    assert sweep.main(argv) == 0
    (line,) = commands.read_text().splitlines()
    assert "controller=torque" in line and "seeds=0" in line
    assert f"wrote 1 commands to {commands}" in capsys.readouterr().out


def test_an_interrupted_process_is_told_from_a_failed_one(tmp_path):
    """A recipe stopped by a signal exits 130 or 143 after its checkpoint: the sweep
    reports it as interrupted, to resume; any other non-zero exit as failed."""
    (spec,) = specs_for(tmp_path, [0], 512)
    for code in (130, 143):
        outcome = spec.outcome(code)
        assert outcome.startswith("interrupted") and "resume" in outcome, outcome
    assert spec.outcome(1).startswith("failed (exit code 1)")
    assert spec.outcome(2).startswith("failed (exit code 2)")


def test_the_sweeps_help_gives_each_default_once(capsys):
    """--help appends a default only where the option has one to show and its help does
    not already say it: no "(default: None)", "(default: False)" or a second default."""
    with pytest.raises(SystemExit) as exit_info:
        sweep.main(["--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for empty in ("(default: None)", "(default: False)", "(default: [])"):
        assert empty not in text
    assert "(default: each recipe's config) --study" in text  # and no second default
    assert "(default: runs/study)" in text and "(default: 0-4)" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jobs", "x"], "argument --jobs: invalid int value: 'x'"),
        (["--bogus"], "unrecognized arguments: --bogus"),
        (["--tasks", "screwing"], "unknown task screwing; valid: peg_insertion, hammer"),
        (["--seeds", "zero"], 'seeds must look like "0-4" or "0,3,7"'),
    ],
)
def test_a_bad_sweep_argument_is_one_error_line(capsys, argv, message):
    """A bad option or value is one line, `<prog>: error: <message>`, without the usage
    (--help gives it), and exit status 2."""
    with pytest.raises(SystemExit) as exit_info:
        sweep.main([*argv, "--dry-run"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("python -m torchrl_actionspaces.study.sweep: error: ")
    assert message in err, err


def test_a_snapshot_copies_a_running_seed_so_far_and_its_publish_replaces_it(tmp_path, capsys):
    """Seed 0 is training (its lock held, its config and the episodes of its last
    checkpoint, no summary), seed 1 has not started, seed 2 is complete in the publish
    tree: --snapshot copies seed 0's config and episodes (as episodes.npz), leaves seed
    2's record alone, launches nothing, and the copy reads as a run still going that the
    sweep does not count complete; the seed's publish, once complete, replaces it."""
    root, published = tmp_path / "root", tmp_path / "published"
    (spec,) = plan.plan(root, ["hammer"], ["torque"], ["ppo"], [0, 1, 2], {"ppo": 1000},
                        TINY, published)  # fmt: skip
    running = spec.run_dir(0)
    running.mkdir(parents=True)
    lock = lock_run_dir(running)
    done = published / spec.cell / "seed2"
    done.mkdir(parents=True)
    summary = {"complete": True, "stop_reason": "budget", "total_frames": 1000, "frames": 1000}
    (done / "summary.json").write_text(json.dumps(summary))
    (running / "config.yaml").write_text(
        "task: hammer\ncontroller: torque\nalgorithm: ppo\nseed: 0\ntotal_frames: 1000\n"
    )
    (running / "episodes.csv").write_text("end_step,score,return\n100,0.5,-1.0\n200,0.25,-2.0\n")
    args = ["--root", str(root), "--publish", str(published), "--tasks", "hammer",
            "--controllers", "torque", "--algorithms", "ppo", "--seeds", "0-2",
            "--frames", "1000", "--snapshot", *TINY]  # fmt: skip
    assert sweep.main(args) == 0
    out = capsys.readouterr().out
    target = published / "ppo" / "hammer" / "torque" / "seed0"
    assert f"snapshot ppo/hammer/torque/seed0 at 200 steps: {target}" in out
    assert "1 seeds copied so far" in out
    assert sorted(p.name for p in target.iterdir()) == ["config.yaml", "episodes.npz"]
    assert not (published / "ppo" / "hammer" / "torque" / "seed1").exists()
    assert sorted(p.name for p in done.iterdir()) == ["summary.json"]
    run = next(r for r in find_runs([published])[0] if r.seed == 0)
    assert not run.complete and run.frames == 200 and list(run.scores) == [0.5, 0.25]
    assert spec.seed_state(0) != "complete" and not list(root.rglob("*.log"))
    lock.close()
    (running / "summary.json").write_text(json.dumps(summary))
    assert publish.publish_seed(spec, 0, published) == target
    assert sorted(p.name for p in target.iterdir()) == [
        "config.yaml", "episodes.npz", "summary.json"
    ]  # fmt: skip
    with pytest.raises(SystemExit):
        sweep.main([a for a in args if a not in ("--publish", str(published))])
    assert "--snapshot needs --publish" in capsys.readouterr().err
