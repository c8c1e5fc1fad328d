"""The README's pictures: each task's start state, a GIF of a trained policy, and the
study's policies side by side.

    python docs/make_images.py                       # docs/images/<task>.png
    python docs/make_images.py --run runs/my_run     # also docs/images/<task>_<controller>.gif
    python docs/make_images.py --study /work/runs/study   # docs/results/study/videos/

`--study ROOT` reads the study's checkpoints (they stay outside the work tree, under the
sweep's --root) and writes, for each algorithm x task whose four controllers are
complete for seed 0, `<algorithm>_<task>.gif` (one evaluation episode, the four action
spaces side by side, same start state) and `.mp4` (three episodes), and `policies.md`:
each policy's mean score over 20 deterministic evaluation episodes.

Needs offscreen OpenGL and the `render` extra (see the README's set-up).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw

from torchrl_actionspaces import TASKS, make_env
from torchrl_actionspaces.registry import ALGORITHMS, controller_label, task_label
from torchrl_actionspaces.study import CONTROLLER_ORDER
from torchrl_actionspaces.training.evaluation import write_gif, write_video
from torchrl_actionspaces.training.trained import evaluate_policy, load_policies

IMAGES = Path(__file__).parent / "images"
VIDEOS = Path(__file__).parent / "results" / "study" / "videos"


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


def labelled(frame: np.ndarray, text: str) -> np.ndarray:
    """`frame` with `text` in white on a dark strip along its top edge."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, image.width, 14), fill=(20, 20, 20))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def split_episodes(frames: list[np.ndarray], lengths: list[int]) -> list[list[np.ndarray]]:
    """`evaluate_policy`'s recorded frames cut into episodes (each: its reset frame and
    one frame per policy step)."""
    episodes, start = [], 0
    for length in lengths:
        episodes.append(frames[start : start + length + 1])
        start += length + 1
    return episodes


def side_by_side(panels: list[list[list[np.ndarray]]], labels: list[list[str]]) -> list:
    """Episode by episode, the panels' frames in a row; a panel whose episode ended
    holds its last frame until the longest one ends."""
    frames = []
    for e in range(len(panels[0])):
        longest = max(len(panel[e]) for panel in panels)
        for t in range(longest):
            row = [
                labelled(panel[e][min(t, len(panel[e]) - 1)], label[e])
                for panel, label in zip(panels, labels, strict=True)
            ]
            frames.append(np.concatenate(row, axis=1))
    return frames


def figure_lines(title: str, name: str) -> list[str]:
    """policies.md's lines for one row's GIF and mp4 (links relative to docs/results)."""
    return [
        f"![{title}](study/videos/{name}.gif)",
        "",
        f"{title}, three episodes: [`{name}.mp4`](study/videos/{name}.mp4)",
        "",
    ]


def committed_rows(path: Path) -> dict[str, str]:
    """policies.md's table rows by row title ("PPO, hammering"); {} if there is no file."""
    if not path.exists():
        return {}
    lines = path.read_text().splitlines()
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| algo")]
    return {row.split(" | ")[0][2:]: row for row in rows}


def study_videos(
    root: Path,
    seed: int = 0,
    episodes: int = 3,
    evaluation: int = 20,
    width: int = 240,
    height: int = 176,
) -> list[Path]:
    """For each algorithm x task whose four controllers have a complete seed `seed`
    under `root`: its final policies (mean action) on the same `episodes` evaluation
    episodes (evaluation seed 0), side by side, as a GIF (the first episode) and an mp4;
    and policies.md (pasted into the results page): the figures and each policy's mean
    score over `evaluation` such episodes. A row that `root` cannot rebuild (its
    checkpoints went with another machine) keeps its table row of the existing policies.md
    and its figures."""
    columns = " | ".join(controller_label(c) for c in CONTROLLER_ORDER)
    rows = [f"| algorithm, task | {columns} |"]
    rows.append("|---" * (len(CONTROLLER_ORDER) + 1) + "|")
    paths, figures = [], []
    kept = committed_rows(VIDEOS / "policies.md")
    for algorithm in ALGORITHMS:
        for task in TASKS:
            title, name = f"{algorithm.upper()}, {task_label(task)}", f"{algorithm}_{task}"
            runs = [root / algorithm / task / c / f"seed{seed}" for c in CONTROLLER_ORDER]
            summaries = [run / "summary.json" for run in runs]
            if not all(s.exists() and json.loads(s.read_text())["complete"] for s in summaries):
                if title in kept:
                    rows.append(kept[title])
                    figures += figure_lines(title, name)
                continue
            panels, labels, cells = [], [], []
            for controller, run in zip(CONTROLLER_ORDER, runs, strict=True):
                agent = load_policies(run)[0]
                result, frames = evaluate_policy(
                    agent,
                    evaluation,
                    deterministic=True,
                    record=episodes,
                    width=width,
                    height=height,
                )
                panels.append(split_episodes(frames, result["lengths"][:episodes]))
                scores = result["scores"][:episodes]
                labels.append([f"{controller_label(controller)}  score {s:.2f}" for s in scores])
                low, high = result["ci95"]
                cells.append(
                    f"{result['mean_score']:.2f} [{low:.2f}, {high:.2f}] "
                    f"at {agent.frames / 1e6:.2f}M"
                )
            rows.append(f"| {title} | " + " | ".join(cells) + " |")
            frames = side_by_side(panels, labels)
            first = max(len(panel[0]) for panel in panels)  # the first episode's frames
            paths.append(write_gif(VIDEOS / f"{name}.gif", frames[:first]))
            paths.append(write_video(VIDEOS / f"{name}.mp4", frames))
            figures += figure_lines(title, name)
    note = (
        f"Seed {seed}'s final policy in each cell (stopped at the criterion, or at its "
        f"budget): mean task score over {evaluation} evaluation episodes with the mean "
        "action (evaluation seed 0) [95% bootstrap interval], and the environment steps it "
        "was trained for. `python docs/make_images.py --study ROOT`."
    )
    VIDEOS.mkdir(parents=True, exist_ok=True)
    text = "\n".join([*figures, *rows, "", note])  # links relative to docs/results
    (VIDEOS / "policies.md").write_text(text + "\n")
    return [*paths, VIDEOS / "policies.md"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="a trained run directory for the GIF")
    parser.add_argument("--study", type=Path, help="the study's --root (its checkpoints)")
    args = parser.parse_args()
    IMAGES.mkdir(parents=True, exist_ok=True)
    if args.study:
        paths = study_videos(args.study)
    else:
        paths = [*stills(), *([policy_gif(args.run)] if args.run else [])]
    for path in paths:
        print(f"{path} ({path.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
