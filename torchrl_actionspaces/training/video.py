"""Videos during training: every `video_interval` environment steps, one evaluation
episode of each training seed's current policy, written to
`output_dir/seed<k>/videos/step<N>.mp4` and logged to that seed's wandb logger (offline)
as a video.

The episode runs on an env of its own (1 world, seeded with the agent's seed) with the
policy's mean action. The Python, numpy and torch RNG states are saved before and
restored after (each agent's training draws come from its own generator anyway), so a
run with videos takes the same random draws as one without.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl.envs import TransformedEnv

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.training.evaluation import run_episodes, write_video
from torchrl_actionspaces.training.make import evaluation_env
from torchrl_actionspaces.training.policy import Policy
from torchrl_actionspaces.training.runs import AgentRuns, rng_state, set_rng_state

VIDEO_WIDTH, VIDEO_HEIGHT = 320, 240


class TrainingVideo:
    """Records an episode per active seed each time the step count passes a multiple of
    the interval.

    Args:
        cfg: the recipe config (`video_interval`: environment steps, 0 = off; task,
            controller, hidden and settings of the episode's env).
        algorithm: a registered algorithm's name.
        run: the process's AgentRuns (its seeds, their directories and loggers, which of
            them are still training, the step count it starts at after a resume).
        agents: the stacked agents being trained.
        env: the training env (its action bound and observation normalisation).
    """

    def __init__(
        self, cfg: dict, algorithm: str, run: AgentRuns, agents: Any, env: TransformedEnv
    ) -> None:
        self.interval = cfg.get("video_interval", 0)
        if not isinstance(self.interval, int) or self.interval < 0:
            raise InputError(f"video_interval must be a non-negative integer, got {self.interval}")
        self.cfg, self.algorithm, self.run, self.agents, self.env = cfg, algorithm, run, agents, env
        self._envs: dict[int, TransformedEnv] = {}
        self.start()

    def start(self) -> None:
        """Count the intervals from the run's step count now: after a resume, none of
        those it passed before (a loop that resumes after building this calls it)."""
        self._recorded = self.run.frames // self.interval if self.interval else 0

    def maybe_record(self, frames: int) -> list[Path]:
        """At `frames` steps, if an interval boundary was passed since the last videos,
        record each active seed's policy; return the files written."""
        if not self.interval or frames // self.interval <= self._recorded:
            return []
        self._recorded = frames // self.interval
        saved = rng_state()
        paths = []
        try:
            for k in self.run.active:
                seed = self.run.seeds[k]
                policy = Policy.of_agent(self.algorithm, self.agents, k, self.env, self.cfg)
                if seed not in self._envs:
                    self._envs[seed] = evaluation_env(self.cfg, self.algorithm, 1, seed)
                episode = run_episodes(
                    self._envs[seed],
                    policy,
                    deterministic=True,
                    record=1,
                    width=VIDEO_WIDTH,
                    height=VIDEO_HEIGHT,
                )
                path = self.run.seed_dirs[k] / "videos" / f"step{frames}.mp4"
                paths.append(write_video(path, episode.frames[0]))
                self._log(self.run.loggers[k], path, frames)
        finally:
            set_rng_state(saved)
        return paths

    @staticmethod
    def _log(logger: Any, path: Path, frames: int) -> None:
        from torchrl.record.loggers import WandbLogger

        if isinstance(logger, WandbLogger):
            import wandb

            # from the file (log_video encodes arrays through moviepy), stepped as
            # log_scalar steps the scalars
            logger._log_payload({"video": wandb.Video(str(path), format="mp4")}, step=frames)

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
