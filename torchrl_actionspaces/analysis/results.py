"""Run directories as the analysis reads them: a recipe's (summary.json and/or its
episodes: `episodes.NAMES`), a published one, or a compact record (`compact.py`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from torchrl_actionspaces.errors import MissingInputError
from torchrl_actionspaces.records import compact, episodes
from torchrl_actionspaces.records.measure import steps_to_criterion
from torchrl_actionspaces.training.config import read_yaml_file


@dataclass
class RunResult:
    """One run directory as the analysis sees it."""

    path: Path
    algorithm: str
    task: str
    controller: str
    seed: int
    budget: int  # total_frames asked for
    frames: int  # steps done (at least)
    complete: bool
    window: int
    criterion: float
    end_steps: np.ndarray
    scores: np.ndarray
    steps_to_criterion: int | None
    wall_time_s: float | None = None  # of the processes that trained it (from its summary)
    unstable_episodes: int | None = None  # episodes ended by a MuJoCo divergence
    stop_reason: str | None = None  # "criterion", "budget", ... (from its summary)
    curves: dict = field(default_factory=dict)  # compact record: {window: curve}

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.algorithm, self.task, self.controller, self.seed)

    @property
    def name(self) -> str:
        return f"{self.algorithm}/{self.task}/{self.controller}/seed{self.seed}"

    def rolling(self) -> tuple[np.ndarray, np.ndarray]:
        """(end step, mean score of the last `window` episodes), from the first full window
        (a compact record's thinned curve when the run has no episodes here)."""
        if not len(self.scores) and self.window in self.curves:
            return self.curves[self.window]
        if len(self.scores) < self.window:
            return np.empty(0), np.empty(0)
        cumulative = np.concatenate([[0.0], np.cumsum(self.scores)])
        rolling = (cumulative[self.window :] - cumulative[: -self.window]) / self.window
        return self.end_steps[self.window - 1 :], rolling


def load_run(run_dir: Path, window: int | None = None) -> RunResult:
    """A run from its summary.json, or (still running or killed) config.yaml + its episodes;
    a compact record (`compact.py`) from its summary and curve. `window`: measure over that
    many episodes instead of the run's own window (from the episodes, or the summary's
    `steps_to_criterion_by_window`)."""
    end_steps, scores = episodes.read_episodes(run_dir)
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        info = json.loads(summary_path.read_text())
        if len(end_steps):  # a relaunched run has moved on since its last summary
            info["frames"] = max(int(info["frames"]), int(end_steps[-1]))
    else:
        info = read_yaml_file(run_dir / "config.yaml")
        info.update(
            frames=int(end_steps[-1]) if len(end_steps) else 0,
            complete=False,
            steps_to_criterion=None,
        )
    criterion = float(info.get("criterion", 0.8))
    own = int(info.get("window", 100))
    window = own if window is None else window
    by_window = info.get("steps_to_criterion_by_window") or {str(own): info["steps_to_criterion"]}
    if len(scores):
        reached = steps_to_criterion(end_steps, scores, window=window, criterion=criterion)
    elif str(window) in by_window:
        reached = by_window[str(window)]
    else:
        raise ValueError(f"{shown(run_dir)} has no episodes and no measurement over {window}")
    return RunResult(
        path=run_dir,
        algorithm=info["algorithm"],
        task=info["task"],
        controller=info["controller"],
        seed=int(info["seed"]),
        budget=int(info["total_frames"]),
        frames=int(info["frames"]),
        complete=bool(info["complete"]),
        window=window,
        criterion=criterion,
        end_steps=end_steps,
        scores=scores,
        steps_to_criterion=reached,
        wall_time_s=info.get("wall_time_s"),
        unstable_episodes=info.get("unstable_episodes"),
        stop_reason=info.get("stop_reason"),
        curves=compact.read_curve(run_dir),
    )


def shown(path: Path) -> str:
    """`path` as the notes print it: relative to the working directory when inside it
    (so a table made in a fresh clone reads the same), else absolute."""
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def find_runs(paths: list[Path], window: int | None = None) -> tuple[list[RunResult], list[str]]:
    """Every run directory (one holding summary.json or episodes.csv) under `paths`, and a
    note for each that could not be read; `window` as for `load_run`."""
    dirs: set[Path] = set()
    for path in paths:
        if not path.exists():
            raise MissingInputError(f"{path} does not exist")
        for name in ("summary.json", *episodes.NAMES):  # path included
            dirs.update(p.parent.resolve() for p in path.rglob(name))
    runs, unreadable = [], []
    for run_dir in sorted(dirs):
        try:
            runs.append(load_run(run_dir, window))
        except (OSError, KeyError, ValueError, yaml.YAMLError) as error:
            unreadable.append(
                f"unreadable, ignored: {shown(run_dir)} ({type(error).__name__}: {error})"
            )
    return runs, unreadable
