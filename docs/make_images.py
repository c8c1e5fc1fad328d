"""The README's pictures: each task's start state, and a GIF of a trained policy.

    python docs/make_images.py                       # docs/images/<task>.png
    python docs/make_images.py --run runs/my_run     # also docs/images/<task>_<controller>.gif

Needs offscreen OpenGL and the `render` extra (see the README's set-up).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import imageio.v3 as iio

from torchrl_actionspaces import TASKS, make_env
from torchrl_actionspaces.evaluate import evaluate_policy, write_gif
from torchrl_actionspaces.policy import load_policies

IMAGES = Path(__file__).parent / "images"


def stills(width: int = 400, height: int = 300) -> list[Path]:
    """docs/images/<task>.png: world 0 of each task after a reset (env seed 0)."""
    paths = []
    for task in TASKS:
        env = make_env(task, "torque", seed=0)
        env.reset()
        paths.append(IMAGES / f"{task}.png")
        iio.imwrite(paths[-1], env.render(0, width=width, height=height), optimize=True)
        env.close()
    return paths


def policy_gif(run_dir: Path, width: int = 240, height: int = 176) -> Path:
    """docs/images/<task>_<controller>.gif: one episode of the run's first agent, its
    mean action, evaluation seed 0."""
    agent = load_policies(run_dir)[0]
    _, frames = evaluate_policy(agent, 1, deterministic=True, record=1, width=width, height=height)
    return write_gif(IMAGES / f"{agent.cfg['task']}_{agent.cfg['controller']}.gif", frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="a trained run directory for the GIF")
    args = parser.parse_args()
    IMAGES.mkdir(parents=True, exist_ok=True)
    for path in [*stills(), *([policy_gif(args.run)] if args.run else [])]:
        print(f"{path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
