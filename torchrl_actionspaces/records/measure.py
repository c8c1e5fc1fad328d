"""The measurement: environment steps to the success criterion.

Steps are policy steps (10 Hz) summed over envs. An episode's score is the task metric
at its last step; the rolling score is the mean over the most recent `window` completed
episodes, defined once a full window has completed. Steps to criterion is the step count
at which the rolling score first reaches the criterion (0.8), or None if it never does.
`bootstrap_interval` is the percentile bootstrap the tables (a median over seeds) and
the evaluations (a mean score) report.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_actionspaces.errors import InputError

BOOTSTRAP_RESAMPLES = 10_000


def bootstrap_interval(
    values: np.ndarray,
    statistic=np.median,
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of `statistic` (np.median, np.mean: a reduction
    taking `axis`) of `values` (which may hold +inf): the (1-level)/2 and (1+level)/2
    quantiles of the statistic of `resamples` resamples with replacement, as order
    statistics (lower and higher), so +inf stays exact."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    stats = statistic(values[rng.integers(0, len(values), (resamples, len(values)))], axis=1)
    tail = (1 - level) / 2
    return (
        float(np.quantile(stats, tail, method="lower")),
        float(np.quantile(stats, 1 - tail, method="higher")),
    )


def steps_to_criterion(
    end_steps: list[int] | np.ndarray,
    scores: list[float] | np.ndarray,
    *,
    window: int = 100,
    criterion: float = 0.8,
) -> int | None:
    """First end step at which the mean of the last `window` scores is >= `criterion`.

    `end_steps[i]` is the environment step count when episode i (in completion order)
    ended, `scores[i]` its score. None when the criterion is never reached.
    """
    if window < 1:
        raise InputError(f"window must be positive, got {window}")
    scores = np.asarray(scores, dtype=np.float64)
    end_steps = np.asarray(end_steps)
    if len(scores) != len(end_steps):
        raise ValueError("end_steps and scores must have the same length")
    if len(scores) < window:
        return None
    cumulative = np.concatenate([[0.0], np.cumsum(scores)])
    rolling = (cumulative[window:] - cumulative[:-window]) / window
    reached = np.flatnonzero(rolling >= criterion - 1e-12)
    return int(end_steps[reached[0] + window - 1]) if reached.size else None


class EpisodeTracker:
    """Collects finished episodes from collected batches and tracks the measurement:
    steps to criterion over `window` episodes, and over each of `also_windows`."""

    def __init__(
        self, window: int = 100, criterion: float = 0.8, also_windows: tuple[int, ...] = ()
    ) -> None:
        if window < 1:
            raise InputError(f"window must be positive, got {window}")
        if any(w < 1 for w in also_windows):
            raise InputError(f"also_windows must be positive, got {list(also_windows)}")
        self.window = window
        self.criterion = criterion
        self.also_windows = tuple(int(w) for w in also_windows if int(w) != window)
        self._also_recent = {w: deque(maxlen=w) for w in self.also_windows}
        self.also_reached: dict[int, int | None] = dict.fromkeys(self.also_windows)
        self.end_steps: list[int] = []
        self.scores: list[float] = []
        self.returns: list[float] = []
        self.unstable: int = 0
        self._recent: deque[float] = deque(maxlen=window)
        self.steps_to_criterion: int | None = None

    def update(self, batch: TensorDictBase, steps_before: int) -> list[tuple[int, float, float]]:
        """Record the episodes that end in `batch` ([num_envs, T] or [T]), collected after
        `steps_before` environment steps. Returns (end step, score, return) for each."""
        if batch.ndim == 1:
            batch = batch.unsqueeze(0)
        done = batch["next", "done"][..., 0]
        num_envs = done.shape[0]
        env_index, t_index = torch.nonzero(done, as_tuple=True)
        order = torch.argsort(t_index * num_envs + env_index)
        env_index, t_index = env_index[order], t_index[order]
        scores = batch["next", "metric"][env_index, t_index, 0].tolist()
        key = ("next", "episode_reward")
        returns = (
            batch[key][env_index, t_index, 0].tolist()
            if key in batch.keys(True)
            else [float("nan")] * len(scores)
        )
        if ("next", "unstable") in batch.keys(True):
            self.unstable += int(batch["next", "unstable"][env_index, t_index].sum())
        finished = []
        for t, score, ret in zip(t_index.tolist(), scores, returns, strict=True):
            step = steps_before + (t + 1) * num_envs
            self.end_steps.append(step)
            self.scores.append(score)
            self.returns.append(ret)
            self._recent.append(score)
            if self.steps_to_criterion is None and self.rolling is not None:
                if self.rolling >= self.criterion - 1e-12:
                    self.steps_to_criterion = step
            for w, recent in self._also_recent.items():
                recent.append(score)
                if self.also_reached[w] is None and len(recent) == w:
                    if float(np.mean(recent)) >= self.criterion - 1e-12:
                        self.also_reached[w] = step
            finished.append((step, score, ret))
        return finished

    @property
    def rolling(self) -> float | None:
        """Mean score of the last `window` episodes; None before a full window."""
        if len(self._recent) < self.window:
            return None
        return float(np.mean(self._recent))

    @property
    def reached_all(self) -> bool:
        """The criterion reached over `window` and every one of `also_windows`."""
        reached = [self.steps_to_criterion, *self.also_reached.values()]
        return all(r is not None for r in reached)

    def steps_by_window(self) -> dict[str, int | None]:
        """{str(window): steps to criterion} for `window` and each of `also_windows`."""
        return {
            str(self.window): self.steps_to_criterion,
            **{str(w): r for w, r in self.also_reached.items()},
        }

    def state_dict(self) -> dict:
        return {
            "window": self.window,
            "criterion": self.criterion,
            "end_steps": list(self.end_steps),
            "scores": list(self.scores),
            "returns": list(self.returns),
            "unstable": self.unstable,
            "steps_to_criterion": self.steps_to_criterion,
            "also_reached": dict(self.also_reached),
        }

    def load_state_dict(self, state: dict) -> None:
        self.__init__(state["window"], state["criterion"], tuple(state.get("also_reached", {})))
        self.end_steps = list(state["end_steps"])
        self.scores = list(state["scores"])
        self.returns = list(state["returns"])
        self.unstable = state["unstable"]
        self.steps_to_criterion = state["steps_to_criterion"]
        self._recent.extend(self.scores[-self.window :])
        self.also_reached.update(state.get("also_reached", {}))
        for w, recent in self._also_recent.items():
            recent.extend(self.scores[-w:])
