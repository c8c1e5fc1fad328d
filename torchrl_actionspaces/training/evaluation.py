"""Episodes of a trained policy: its evaluation env, episodes side by side with their
scores (the task metric at each episode's end), returns and lengths, a 95% bootstrap
interval of the mean score, and the mp4 and GIF writers of their frames. The evaluation
command (`tools.evaluate`), the training videos (`training.video`) and the studies'
evaluations all run policies through these.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_actionspaces.records.measure import bootstrap_interval
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.training.policy import LoadedPolicy, Policy

MAX_WORLDS = 64  # episodes run side by side in one env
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


def evaluation_env(cfg: dict, algorithm: str, num_envs: int, seed: int) -> TransformedEnv:
    """The run's task and controller with its training settings, raw observations (the
    policy normalises), its own `seed`, and the episode return."""
    return make_training_env(
        {**cfg, "obs_norm": False, "seed": seed, "num_envs": num_envs}, algorithm, seeds=[seed]
    )


def run_episodes(
    env: TransformedEnv,
    policy: Policy,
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


def evaluate_policy(
    agent: LoadedPolicy,
    episodes: int,
    *,
    seed: int = 0,
    deterministic: bool = False,
    record: int = 0,
    width: int = 320,
    height: int = 240,
) -> tuple[dict, list[np.ndarray]]:
    """`episodes` episodes of `agent` (worlds side by side, MAX_WORLDS at a time), env
    and policy noise seeded by `seed`. Returns the result entry of eval.json and the
    frames of the first `record` episodes, one after another."""
    torch.manual_seed(seed)
    total = Episodes()
    env = evaluation_env(agent.cfg, agent.algorithm, min(episodes, MAX_WORLDS), seed)
    while len(total.scores) < episodes:
        if episodes - len(total.scores) < env.base_env.num_envs:
            env.close()
            env = evaluation_env(
                agent.cfg, agent.algorithm, episodes - len(total.scores), seed + len(total.scores)
            )
        batch = run_episodes(
            env,
            agent.policy,
            deterministic=deterministic,
            record=max(0, min(record - len(total.frames), env.base_env.num_envs)),
            width=width,
            height=height,
        )
        for name in ("scores", "returns", "lengths", "unstable", "frames"):
            getattr(total, name).extend(getattr(batch, name))
    env.close()
    low, high = bootstrap_interval(np.array(total.scores), np.mean, seed=seed)
    result = {
        "seed": agent.seed,
        "algorithm": agent.algorithm,
        "task": agent.cfg["task"],
        "controller": agent.cfg["controller"],
        "frames": agent.frames,
        "episodes": episodes,
        "mean_score": float(np.mean(total.scores)),
        "ci95": [low, high],
        "unstable_episodes": int(sum(total.unstable)),
        "scores": total.scores,
        "returns": total.returns,
        "lengths": total.lengths,
    }
    return result, [frame for episode in total.frames for frame in episode]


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
