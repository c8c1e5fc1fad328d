"""Videos during training: every `video_interval` environment steps, one evaluation
episode of the current policy, written to `output_dir/videos/step<N>.mp4` and logged to
the run's wandb logger (offline) as a video.

The episode runs on an env of its own (1 world, seeded with the run's seed) with the
policy's mean action. The Python, numpy and torch RNG states are saved before and
restored after, so a run with videos takes the same random draws as one without.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl.envs import TransformedEnv

from torchrl_actionspaces.evaluate import evaluation_env, run_episodes, write_video
from torchrl_actionspaces.policy import Policy
from torchrl_actionspaces.runs import rng_state, set_rng_state

VIDEO_WIDTH, VIDEO_HEIGHT = 320, 240


class TrainingVideo:
    """Records an episode each time the step count passes a multiple of the interval.

    Args:
        cfg: the recipe config (`video_interval`: environment steps, 0 = off; task,
            controller, seed and settings of the episode's env).
        algorithm: "ppo" or "sac".
        output_dir: the run directory; videos go to its `videos/`.
        logger: the run's TorchRL logger; a WandbLogger also gets each video.
        frames: the step count the run starts at (after a resume).
    """

    def __init__(
        self, cfg: dict, algorithm: str, output_dir: str | Path, logger: Any, frames: int = 0
    ) -> None:
        self.interval = cfg.get("video_interval", 0)
        if not isinstance(self.interval, int) or self.interval < 0:
            raise ValueError(f"video_interval must be a non-negative integer, got {self.interval}")
        self.cfg, self.algorithm, self.logger = cfg, algorithm, logger
        self.dir = Path(output_dir) / "videos"
        self._recorded = frames // self.interval if self.interval else 0
        self._env: TransformedEnv | None = None

    def maybe_record(self, frames: int, actor: Any, env: TransformedEnv) -> Path | None:
        """At `frames` steps, if an interval boundary was passed since the last video,
        record the policy of `actor` (with `env`'s observation normalisation); return
        the file written, or None."""
        if not self.interval or frames // self.interval <= self._recorded:
            return None
        self._recorded = frames // self.interval
        saved = rng_state()
        try:
            policy = Policy.from_training_env(self.algorithm, actor, env)
            if self._env is None:
                self._env = evaluation_env(self.cfg, self.algorithm, 1, self.cfg["seed"])
            episode = run_episodes(
                self._env,
                policy,
                deterministic=True,
                record=1,
                width=VIDEO_WIDTH,
                height=VIDEO_HEIGHT,
            )
            path = write_video(self.dir / f"step{frames}.mp4", episode.frames[0])
            self._log(path, frames)
        finally:
            set_rng_state(saved)
        return path

    def _log(self, path: Path, frames: int) -> None:
        from torchrl.record.loggers import WandbLogger

        if isinstance(self.logger, WandbLogger):
            import wandb

            # from the file (log_video encodes arrays through moviepy), stepped as
            # log_scalar steps the scalars
            self.logger._log_payload({"video": wandb.Video(str(path), format="mp4")}, step=frames)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
