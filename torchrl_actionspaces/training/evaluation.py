"""Episodes of a policy: one in each world of an env side by side, with their scores
(the task metric at each episode's end), returns and lengths and the frames of the
recorded ones; and the mp4 and GIF writers of those frames. The training videos
(`training.video`), the evaluation of trained agents (`trained.evaluate_policy`) and the
experiments all run policies through these; the env comes from `make.evaluation_env`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

VIDEO_FPS = 10  # one frame per 10 Hz policy step: real time


@dataclass
class Episodes:
    """Finished episodes, in order: score (the task metric at the end), return, length
    in policy steps, unstable flag, and the frames of the recorded ones."""

    scores: list[float] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    unstable: list[bool] = field(default_factory=list)
    frames: list[list[np.ndarray]] = field(default_factory=list)


def run_episodes(
    env: TransformedEnv,
    policy: Callable[..., torch.Tensor],
    *,
    deterministic: bool = False,
    record: int = 0,
    width: int = 320,
    height: int = 240,
) -> Episodes:
    """One episode in each of `env`'s worlds, from a reset; the first `record` worlds
    are rendered at the start and after every policy step until their episode ends."""
    base = env.base_env
    td = env.reset()
    frames = [[base.render(i, width=width, height=height)] for i in range(record)]
    finished = torch.zeros(base.num_envs, dtype=torch.bool)
    out = Episodes(frames=frames)
    ends = {}
    step = 0
    while not finished.all():
        td.set("action", policy(td.get("observation"), deterministic))
        td = env.step(td)
        step += 1
        nxt = td.get("next")
        done = nxt.get("done").reshape(-1)
        for i in torch.nonzero(done & ~finished).reshape(-1).tolist():
            ends[i] = (
                float(nxt.get("metric")[i, 0]),
                float(nxt.get("episode_reward")[i, 0]),
                step,
                bool(nxt.get("unstable")[i, 0]),
            )
        for i in range(record):
            if not finished[i]:
                frames[i].append(base.render(i, width=width, height=height))
        finished |= done
        td = step_mdp(td)
    for i in range(base.num_envs):
        score, ret, length, unstable = ends[i]
        out.scores.append(score)
        out.returns.append(ret)
        out.lengths.append(length)
        out.unstable.append(unstable)
    return out


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: float = VIDEO_FPS) -> Path:
    """Write uint8 RGB `frames` as an mp4 (H.264 through imageio-ffmpeg's own ffmpeg);
    width and height should be multiples of 16. Returns the path."""
    try:
        import imageio.v2 as imageio
    except ImportError as error:
        raise ImportError(
            "writing videos needs imageio and imageio-ffmpeg: "
            "pip install 'torchrl-actionspaces[render]'"
        ) from error
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(path, fps=fps, codec="libx264", quality=6) as writer:
        for frame in frames:
            writer.append_data(frame)
    return path


def write_gif(path: str | Path, frames: Sequence[np.ndarray], fps: float = VIDEO_FPS) -> Path:
    """Write uint8 RGB `frames` as a looping GIF. Returns the path."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, list(frames), duration=1000 / fps, loop=0)
    return path
