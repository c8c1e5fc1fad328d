"""Rerun a committed cell of a study in the study's own environment, and compare.

    python -m torchrl_actionspaces.tools.rerun sac peg_insertion impedance --frames 5000
    python -m torchrl_actionspaces.tools.rerun ppo hammer torque --study docs/results/study \
        --root runs/rerun --seeds 0-4 --frames 20000

One command: builds the environment the study's `requirements.lock` pins in a fresh
virtual environment (`--python`, default python3.11; torch first, as `torch==<version>`
without its local label, so that pip takes the CPU wheel; then every locked line with
--no-deps, so that pip resolves nothing; then `pip freeze` must equal the lock), checks
out the commit the cell's summary.json files record (`"code"`) as a git worktree, and
runs the cell there through that commit's sweep, as the study did: its seeds in one
process, the study's `profile` and stop settings, from step 0, for `--frames` steps per
seed, into `--out` (default `ROOT/runs-<commit>`; a cell already there is an error).
Then it compares each seed's episodes (end step, score) with the committed ones up to
the rerun's last step: how many agree bit for bit before the first that does not
(`comparison.json` beside the seeds). The venv (`ROOT/venv-<lock hash>`) and the
worktree (`ROOT/src-<commit>`) are kept and reused by later reruns. The environment
passes through to the runs, so a library's code path can be forced from the command
line (`OPENBLAS_CORETYPE=Haswell python -m torchrl_actionspaces.tools.rerun ...`).

A rerun reproduces the committed episodes only where every library takes the code path
it took for the study (docs/reproducibility.md): elsewhere it is a new draw of the same
experiment.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.records.episodes import read_episodes
from torchrl_actionspaces.training.config import parse_seeds

LOCK = "requirements.lock"
REPO = Path(__file__).resolve().parents[1]
# the settings a sweep gives a study's cells, read back from a seed's config.yaml (those a
# commit's recipes have: `portable` is newer than the first study)
CELL_KEYS = ("profile", "released", "paper", "stop_at_criterion", "exit_on_agent_stop", "portable")


def read_lock(path: Path) -> tuple[str, dict[str, str]]:
    """The Python version (`# python: X.Y.Z`) and the `name==version` pins of a lock."""
    if not path.exists():
        raise MissingInputError(f"no environment lock at {path}")
    python, pins = None, {}
    for line in path.read_text().splitlines():
        found = re.match(r"#\s*python:\s*([0-9.]+)", line)
        if found:
            python = found.group(1)
        requirement = line.split("#")[0].strip()
        if requirement:
            name, sep, version = requirement.partition("==")
            if not sep:
                raise InputError(f"{path}: {requirement!r} is not an exact pin (name==version)")
            pins[normalise(name)] = version.strip()
    if python is None:
        raise InputError(f"{path} states no Python version (a '# python: X.Y.Z' line)")
    return python, pins


def normalise(name: str) -> str:
    """A distribution name as pip compares them."""
    return re.sub(r"[-_.]+", "-", name).lower()


def cell_record(cell_dir: Path) -> tuple[str, list[int], list[str]]:
    """A committed cell's commit (the newest of those its summaries record: a cell resumed
    across commits records both, which the study checked to compute alike), its seeds
    and the settings the sweep gave it (CELL_KEYS, from its seeds' config.yaml)."""
    import yaml

    seed_dirs = sorted(cell_dir.glob("seed*"), key=lambda d: int(d.name.removeprefix("seed")))
    if not seed_dirs:
        raise MissingInputError(f"no committed seed in {cell_dir}")
    commits, settings = set(), None
    for seed_dir in seed_dirs:
        summary = json.loads((seed_dir / "summary.json").read_text())
        if summary["code"].endswith("+dirty"):
            raise InputError(f"{seed_dir} ran on uncommitted code ({summary['code']})")
        commits.add(summary["code"])
        config = yaml.safe_load((seed_dir / "config.yaml").read_text())
        mine = [f"{key}={_value(config[key])}" for key in CELL_KEYS if config.get(key, "") != ""]
        if settings not in (None, mine):
            raise InputError(f"{cell_dir}'s seeds ran with different settings")
        settings = mine
    seeds = [int(d.name.removeprefix("seed")) for d in seed_dirs]
    return newest(commits), seeds, settings


def _value(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def newest(commits: set[str]) -> str:
    """The commit of `commits` that all the others are ancestors of."""
    for commit in commits:
        if all(_is_ancestor(other, commit) for other in commits - {commit}):
            return commit
    raise InputError(f"the commits {sorted(commits)} are not on one line of history")


def _is_ancestor(ancestor: str, commit: str) -> bool:
    done = subprocess.run(["git", "-C", str(REPO), "merge-base", "--is-ancestor", ancestor, commit])
    return done.returncode == 0


def build_venv(lock: Path, root: Path, python: str) -> Path:
    """The locked environment under `root` (built on first use); its python."""
    version, pins = read_lock(lock)
    venv = root / f"venv-{hashlib.sha256(lock.read_bytes()).hexdigest()[:10]}"
    exe = venv / "bin" / "python"
    stamp = venv / ".locked"
    if stamp.exists():
        return exe
    shutil.rmtree(venv, ignore_errors=True)
    subprocess.run([python, "-m", "venv", str(venv)], check=True)
    found = subprocess.run(
        [str(exe), "-c", "import platform; print(platform.python_version())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if found != version:
        raise InputError(f"{python} is Python {found}; the lock is for {version} (--python)")
    pip = [str(exe), "-m", "pip", "install", "--quiet"]
    subprocess.run([*pip, f"torch=={pins['torch'].split('+')[0]}"], check=True)
    subprocess.run([*pip, "--no-deps", "-r", str(lock)], check=True)
    subprocess.run([str(exe), "-m", "pip", "check"], check=True)
    frozen = subprocess.run(
        [str(exe), "-m", "pip", "freeze", "--all", "--exclude", "pip"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    installed = {
        normalise(name): pinned
        for name, _, pinned in (line.partition("==") for line in frozen.split())
    }
    if installed != pins:
        extra = sorted(set(installed.items()) ^ set(pins.items()))
        raise InputError(f"{venv} does not hold exactly the lock: {extra}")
    stamp.write_text(lock.read_text())
    return exe


def worktree(commit: str, root: Path) -> Path:
    """A checkout of `commit` under `root` (a git worktree of this repository)."""
    path = root / f"src-{commit[:12]}"
    if not path.exists():
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", str(path.resolve()), commit],
            check=True,
        )
    return path


def compare_episodes(
    committed: tuple[np.ndarray, np.ndarray], rerun: tuple[np.ndarray, np.ndarray]
) -> dict:
    """How a rerun's episodes (end steps, scores) match the committed run's up to the
    rerun's last one: how many, the leading count equal bit for bit, the first that is
    not (index, end step, both scores) and the largest score difference among episodes
    ending at the same step."""
    (steps, scores), (re_steps, re_scores) = committed, rerun
    keep = steps <= (re_steps[-1] if len(re_steps) else -1)
    steps, scores = steps[keep], scores[keep]
    n = min(len(steps), len(re_steps))
    same = (steps[:n] == re_steps[:n]) & (scores[:n] == re_scores[:n])
    leading = n if same.all() else int(np.argmin(same))
    result = {"episodes": len(re_steps), "committed": len(steps), "identical_leading": leading}
    if leading < max(len(steps), len(re_steps)):
        k = leading
        result["first_difference"] = {
            "episode": k,
            "committed": [int(steps[k]), float(scores[k])] if k < len(steps) else None,
            "rerun": [int(re_steps[k]), float(re_scores[k])] if k < len(re_steps) else None,
        }
    common, i, j = np.intersect1d(steps, re_steps, return_indices=True)
    if len(common):
        result["max_score_difference"] = float(np.abs(scores[i] - re_scores[j]).max())
    return result


def sweep_module(source: Path) -> str:
    """The sweep's module in the source tree `source` of a commit: the package root's
    `sweep` where that commit has one, else `study.sweep`."""
    if (source / "torchrl_actionspaces" / "sweep.py").is_file():
        return "torchrl_actionspaces.sweep"
    return "torchrl_actionspaces.study.sweep"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.rerun", description=__doc__.split("\n")[0]
    )
    parser.add_argument("algorithm")
    parser.add_argument("task")
    parser.add_argument("controller")
    parser.add_argument("--frames", type=int, required=True, help="steps per seed")
    parser.add_argument("--study", type=Path, default=REPO / "docs/results/study")
    parser.add_argument("--root", type=Path, default=Path("runs/rerun"))
    parser.add_argument("--seeds", help="default: the cell's committed seeds, as the study ran")
    parser.add_argument("--out", type=Path, help="the rerun's root (default ROOT/runs-<commit>)")
    parser.add_argument("--python", default="python3.11", help="makes the fresh venv")
    args = parser.parse_args(argv)
    if args.frames <= 0:
        raise InputError(f"--frames must be positive, got {args.frames}")
    cell = f"{args.algorithm}/{args.task}/{args.controller}"
    commit, seeds, settings = cell_record(args.study / cell)
    seeds = parse_seeds(args.seeds) if args.seeds else seeds
    root = args.root.resolve()
    runs = (args.out or root / f"runs-{commit[:12]}").resolve()
    if (runs / cell).exists():  # the sweep would skip its complete seeds
        raise InputError(f"{runs / cell} exists: delete it, or rerun into another --out")
    root.mkdir(parents=True, exist_ok=True)
    python = build_venv(args.study / LOCK, root, args.python)
    source = worktree(commit, root)
    print(f"{cell}: seeds {seeds} at {commit[:12]} with {' '.join(settings)} into {runs}")
    subprocess.run(
        [
            str(python), "-m", sweep_module(source), "--root", str(runs),
            "--algorithms", args.algorithm, "--tasks", args.task,
            "--controllers", args.controller, "--seeds", ",".join(map(str, seeds)),
            "--total-frames", str(args.frames), "--jobs", "1", *settings,
        ],
        cwd=source,
        env={**os.environ, "PYTHONPATH": str(source.resolve())},
        check=True,
    )  # fmt: skip
    report = {}
    for seed in seeds:
        committed = read_episodes(args.study / cell / f"seed{seed}")
        report[seed] = compare_episodes(committed, read_episodes(runs / cell / f"seed{seed}"))
        print(f"seed {seed}: {json.dumps(report[seed])}")
    (runs / cell / "comparison.json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    run_cli(main, prog="python -m torchrl_actionspaces.tools.rerun")
