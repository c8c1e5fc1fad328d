"""What every recipe run shares: its directory, logger, checkpoints, summary, stop signal.

A run directory holds `config.yaml`, the logger's files, `checkpoints/` (the last two,
written atomically), `episodes.csv` (end step, score, return of every finished
episode: the learning curve) and, when the run ends, `summary.json`.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from tensordict import TensorDictBase
from tqdm import tqdm

from torchrl_actionspaces.config import check_positive
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.measure import EpisodeTracker

LOGGER_BACKENDS = ("csv", "wandb", "none")
KEEP_CHECKPOINTS = 2


def make_logger(backend: str, output_dir: Path, exp_name: str, project: str):
    """A TorchRL logger writing into `output_dir` (wandb strictly offline), or None."""
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name, log_dir=str(output_dir))
    if backend == "wandb":
        os.environ["WANDB_MODE"] = "offline"
        os.environ.setdefault("WANDB_SILENT", "true")
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name, offline=True, save_dir=str(output_dir), project=project)
    raise InputError(f"unknown logger.backend {backend!r}; valid: {', '.join(LOGGER_BACKENDS)}")


def rng_state() -> dict[str, Any]:
    """Python, numpy and torch global RNG states."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def stable_transitions(batch: TensorDictBase) -> TensorDictBase:
    """The transitions of a flat `batch` that may enter a loss or a replay buffer: not
    flagged unstable by the env (MuJoCo divergence), and with every value finite."""
    keep = ~batch["next", "unstable"].reshape(-1)
    for value in batch.values(include_nested=True, leaves_only=True):
        if torch.is_floating_point(value):
            keep &= torch.isfinite(value).reshape(batch.numel(), -1).all(1)
    return batch[keep]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Run:
    """One training run's directory and bookkeeping.

    Args:
        cfg: the full recipe config (task, controller, seed, total_frames, output_dir,
            resume, checkpoint_interval, progress, logger.backend, logger.project).
        algorithm: "ppo" or "sac".
    """

    def __init__(self, cfg: dict[str, Any], algorithm: str) -> None:
        if cfg["logger"]["backend"] not in LOGGER_BACKENDS:
            raise InputError(
                f"unknown logger.backend {cfg['logger']['backend']!r}; "
                f"valid: {', '.join(LOGGER_BACKENDS)}"
            )
        check_positive(cfg, "total_frames", "checkpoint_interval")
        self.cfg = cfg
        self.algorithm = algorithm
        self.dir = Path(cfg["output_dir"])
        self.checkpoint_dir = self.dir / "checkpoints"
        if cfg["resume"] and not self.checkpoints():
            raise MissingInputError(
                f"resume=true but {self.checkpoint_dir} holds no checkpoint to resume from"
            )
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        with open(self.dir / "config.yaml", "w") as f:
            yaml.safe_dump({"algorithm": algorithm, **cfg}, f, sort_keys=False)
        self.exp_name = f"{algorithm}_{cfg['task']}_{cfg['controller']}_seed{cfg['seed']}"
        self.logger = make_logger(
            cfg["logger"]["backend"], self.dir, self.exp_name, cfg["logger"]["project"]
        )
        self.tracker = EpisodeTracker(cfg["window"], cfg["criterion"])
        self.frames = 0
        self.wall_time_s = 0.0
        self._start = time.monotonic()
        self._last_checkpoint = 0
        self.stop_requested = False
        self._progress: tqdm | None = None

    # --- interruption ------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        """SIGINT / SIGTERM ask the loop to checkpoint and stop at the next batch."""

        def handler(signum, frame):
            if self.stop_requested:
                raise KeyboardInterrupt
            self.stop_requested = True
            tqdm.write(f"signal {signal.Signals(signum).name}: checkpointing, then stopping")

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)

    # --- checkpoints -------------------------------------------------------------------
    def checkpoints(self) -> list[Path]:
        """Checkpoint files, oldest first."""
        return sorted(self.checkpoint_dir.glob("ckpt_*.pt"))

    def save_checkpoint(self, components: dict[str, Any]) -> Path:
        """Write the state_dict of each component (loss module, optimiser, replay buffer,
        env transforms) plus counters and RNG states atomically; keep the last two."""
        self.wall_time_s += time.monotonic() - self._start
        self._start = time.monotonic()
        payload = {
            **{name: component.state_dict() for name, component in components.items()},
            "frames": self.frames,
            "wall_time_s": self.wall_time_s,
            "tracker": self.tracker.state_dict(),
            "rng": rng_state(),
        }
        path = self.checkpoint_dir / f"ckpt_{self.frames:012d}.pt"
        tmp = path.with_suffix(".pt.tmp")
        with open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        for old in self.checkpoints()[:-KEEP_CHECKPOINTS]:
            old.unlink()
        self._last_checkpoint = self.frames
        self.write_episodes()
        return path

    def resume(self, components: dict[str, Any]) -> None:
        """Load the newest readable checkpoint into `components` and the run's counters."""
        state = self.load_checkpoint()
        if state is None:
            raise MissingInputError(f"no readable checkpoint in {self.checkpoint_dir}")
        for name, component in components.items():
            component.load_state_dict(state[name])

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The newest readable checkpoint (a corrupt one is skipped with a warning)."""
        for path in reversed(self.checkpoints()):
            try:
                state = torch.load(path, weights_only=False)
            except Exception as error:  # a truncated or corrupt file: try the previous one
                warnings.warn(
                    f"checkpoint {path} is unreadable ({error}); trying an older one",
                    stacklevel=2,
                )
                continue
            self.frames = state["frames"]
            self.wall_time_s = state["wall_time_s"]
            self.tracker.load_state_dict(state["tracker"])
            set_rng_state(state["rng"])
            self._last_checkpoint = self.frames
            return state
        return None

    def checkpoint_due(self) -> bool:
        return self.frames - self._last_checkpoint >= self.cfg["checkpoint_interval"]

    # --- logging -------------------------------------------------------------------------
    def progress(self) -> tqdm:
        if self._progress is None:
            self._progress = tqdm(
                total=self.cfg["total_frames"],
                initial=self.frames,
                unit="step",
                desc=self.exp_name,
                disable=not self.cfg["progress"],
                dynamic_ncols=True,
            )
        return self._progress

    def record_batch(self, batch, fps: float) -> None:
        """Track finished episodes of `batch`, advance the frame count, log, update the bar."""
        finished = self.tracker.update(batch, self.frames)
        self.frames += batch.numel()
        rolling = self.tracker.rolling
        if finished:  # log once per batch that ends episodes, not every (SAC: 1-step) batch
            scalars = {
                "fps": fps,
                "unstable_episodes": self.tracker.unstable,
                "episode_score": float(np.mean([s for _, s, _ in finished])),
                "episode_reward": float(np.mean([r for _, _, r in finished])),
            }
            if rolling is not None:
                scalars["rolling_score"] = rolling
            self.log(scalars)
        bar = self.progress()
        bar.n = self.frames
        bar.set_postfix(
            fps=f"{fps:.0f}",
            score="-" if rolling is None else f"{rolling:.3f}",
            episodes=len(self.tracker.scores),
        )

    def log(self, scalars: dict[str, float]) -> None:
        if self.logger is None:
            return
        for name, value in scalars.items():
            self.logger.log_scalar(name, float(value), step=self.frames)

    def write_episodes(self) -> None:
        tmp = self.dir / "episodes.csv.tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["end_step", "score", "return"])
            writer.writerows(
                zip(self.tracker.end_steps, self.tracker.scores, self.tracker.returns, strict=True)
            )
        os.replace(tmp, self.dir / "episodes.csv")

    def finish(self) -> dict[str, Any]:
        """Write episodes.csv and summary.json; return the summary."""
        if self._progress is not None:
            self._progress.close()
        self.wall_time_s += time.monotonic() - self._start
        self._start = time.monotonic()
        self.write_episodes()
        summary = {
            "task": self.cfg["task"],
            "controller": self.cfg["controller"],
            "algorithm": self.algorithm,
            "seed": self.cfg["seed"],
            "frames": self.frames,
            "total_frames": self.cfg["total_frames"],
            "complete": self.frames >= self.cfg["total_frames"],
            "steps_to_criterion": self.tracker.steps_to_criterion,
            "final_rolling_metric": self.tracker.rolling,
            "window": self.tracker.window,
            "criterion": self.tracker.criterion,
            "episodes": len(self.tracker.scores),
            "unstable_episodes": self.tracker.unstable,
            "wall_time_s": round(self.wall_time_s, 2),
        }
        tmp = self.dir / "summary.json.tmp"
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=2)
        os.replace(tmp, self.dir / "summary.json")
        print(f"logs, checkpoints and summary.json in {self.dir}")
        print(
            f"steps to criterion: {summary['steps_to_criterion']}, "
            f"final rolling score: {summary['final_rolling_metric']}"
        )
        return summary
