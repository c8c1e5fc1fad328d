"""The comparison as a sweep: tasks x controllers x algorithms x seeds, one recipe process
per cell training all of that cell's seeds side by side.

    python -m torchrl_actionspaces.study.sweep --study --root runs/study          # the study
    python -m torchrl_actionspaces.study.sweep --tasks hammer --algorithms ppo --seeds 0 \
        --total-frames 300000 --jobs 4 --root runs/demo
    python -m torchrl_actionspaces.study.sweep --study --launcher slurm --partition cpu \
        --root runs/study

Seed k of a cell lives in ROOT/<algorithm>/<task>/<controller>/seed<k>; the cell's
process is a plain recipe run (`torchrl_actionspaces/recipes/<algorithm>.py` with
`seeds=...`, output_dir the cell's directory) logging to run_seeds<...>.log there. The sweep is
idempotent per seed: a seed whose summary.json says "complete" (for at least the
requested budget, or stopped at the criterion) is skipped, seeds with checkpoints
continue together with resume=true, the others start fresh together. `--study` is the
study: every cell, seeds 0-4, `profile=released` (unless `profile=...` is given), PPO 1M
and SAC 500k steps, each seed stopping once it reaches the criterion
(`stop_at_criterion=true`); when one does, its process
checkpoints the others and exits (`exit_on_agent_stop=true`), and the sweep resumes
them at once as a smaller process, so that stopped agents cost nothing.
`--publish DIR` copies each seed that completes into DIR without its checkpoints
(the committed tree, docs/results/study) and counts seeds complete there as complete;
with `--snapshot` it copies instead what each seed still training has so far, so that a
long row's progress can be committed before the machine that runs it goes away.

Launchers: `local` runs `--jobs` processes at a time; `slurm` submits one job array
through submitit, each job requeued from its checkpoints when preempted or timed out;
`--write-commands FILE` writes one command per line for `slurm/sweep.sbatch`.
"""

from __future__ import annotations

import os
import shlex
import signal
import sys
from pathlib import Path

from torchrl_actionspaces import registry
from torchrl_actionspaces.cli import ArgumentParser, DefaultsHelpFormatter, run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.records import episodes
from torchrl_actionspaces.registry import ALGORITHMS
from torchrl_actionspaces.study import CONTROLLER_ORDER, STUDY_PROFILE
from torchrl_actionspaces.study.launchers import (
    launch_local,
    launch_submitit,
    parse_slurm_extra,
    slurm_executor,
)
from torchrl_actionspaces.study.plan import INTERRUPTED, pending, plan
from torchrl_actionspaces.study.publish import snapshot_seed
from torchrl_actionspaces.training.config import load_config, parse_frames, parse_list, parse_seeds


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m torchrl_actionspaces.study.sweep",
        description=__doc__.split("\n\n")[0],
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="passed to every run")
    parser.add_argument("--root", type=Path, default=Path("runs/study"), help="run directories")
    parser.add_argument("--tasks", default=",".join(registry.TASKS), help="comma-separated")
    parser.add_argument(
        "--controllers",
        default=",".join(CONTROLLER_ORDER),
        help=f"the paper's four by default; also {', '.join(registry.later_controllers())}",
    )
    parser.add_argument(
        "--algorithms",
        default=",".join(registry.study_algorithms()),
        help=f"the paper's by default; also {', '.join(registry.later_algorithms())}",
    )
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
    parser.add_argument(
        "--launcher", choices=("local", "slurm"), default="local", help="where the runs run"
    )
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
    parser.add_argument(
        "--snapshot",
        action="store_true",
        help="with --publish: copy what each seed still training has so far (config and "
        "episodes, no summary) into DIR, launch nothing; the seed's own publish replaces it",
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
    slurm.add_argument("--array-parallelism", type=int, default=256, help="jobs at once")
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
            frames = {
                a: registry.algorithm(a).study_frames if n is None else n
                for a, n in frames.items()
            }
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
    if args.snapshot:
        if args.publish is None:
            parser.error("--snapshot needs --publish DIR: where the seeds so far are copied")
        if args.dry_run or args.write_commands:
            parser.error("--snapshot launches nothing: drop --dry-run and --write-commands")
        copied = 0
        for spec in specs:  # a seed being trained holds its lock: it is the one to copy
            for seed in spec.seeds:  # complete seeds, here or published, are left alone
                target = snapshot_seed(spec, seed, args.publish)
                if target is not None:
                    frames = int(episodes.read_episodes(target)[0][-1])
                    print(f"snapshot {spec.cell}/seed{seed} at {frames} steps: {target}")
                    copied += 1
        print(f"{copied} seeds copied so far into {args.publish}")
        return 0
    todo = pending(specs)
    if args.write_commands:
        lines = [shlex.join(spec.command(resume=None)) for spec in todo]
        args.write_commands.parent.mkdir(parents=True, exist_ok=True)
        args.write_commands.write_text("".join(f"{line}\n" for line in lines))
        print(f"wrote {len(lines)} commands to {args.write_commands}")
        return 0
    if args.dry_run:
        for spec in todo:
            profile = load_config(spec.config_path, spec.overrides)["profile"]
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
    failed = [name for name, code in codes.items() if code not in (0, *INTERRUPTED)]
    stopped = [name for name, code in codes.items() if code in INTERRUPTED]
    if stopped:
        print(f"{len(stopped)} runs interrupted, to resume: {', '.join(stopped)}")
    if failed:
        print(f"{len(failed)} runs failed: {', '.join(failed)}")
    return 1 if failed or stopped else 0


if __name__ == "__main__":
    run_cli(main)
