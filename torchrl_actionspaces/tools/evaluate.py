"""Evaluation of trained policies: episodes, scores with a bootstrap interval, videos.

    python -m torchrl_actionspaces.tools.evaluate RUN_DIR [--episodes 20] [--deterministic] \
        [--video FILE.mp4] [--seed S] [--out FILE.json]

Loads each agent of RUN_DIR (`trained.load_policies`: the run, or each `seed<k>/` run
under it; or RUN_DIR is an exported actor's .json, `torchrl_actionspaces.tools.export`), runs
`--episodes` episodes of its task and controller in a fresh env seeded with `--seed`,
prints the mean score (the task metric at each episode's end) with a 95% bootstrap
interval, and writes `eval.json` into RUN_DIR (an actor's: <name>.eval.json beside it;
`--out`: to that file instead, so that evaluating a committed actor writes nothing beside
it).
With `--video`, the first `--video-episodes` episodes are written one after another as
an mp4 (10 frames per second, one per policy step, real time) and a GIF beside it. Video
needs the `render` extra (imageio, imageio-ffmpeg) and offscreen OpenGL (see
`torchrl_actionspaces.envs.render`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.training.actors import loaded_actor
from torchrl_actionspaces.training.evaluation import write_gif, write_video
from torchrl_actionspaces.training.trained import evaluate_policy, load_policies


def evaluate(
    run_dir: str | Path,
    episodes: int = 20,
    *,
    deterministic: bool = False,
    seed: int = 0,
    video: str | Path | None = None,
    video_episodes: int = 3,
    width: int = 320,
    height: int = 240,
    out: str | Path | None = None,
) -> dict:
    """Evaluate every agent of `run_dir` (or the exported actor `run_dir`, a .json: the
    report goes to <name>.eval.json beside it), write `run_dir/eval.json` (or `out`) and,
    if `video` (an .mp4 path), the videos: `video` and its .gif, or with several seeds
    `<stem>_seed<k>.mp4` / `.gif`. Returns what eval.json holds."""
    if episodes < 1:
        raise InputError(f"episodes must be positive, got {episodes}")
    if video is not None and Path(video).suffix != ".mp4":
        raise InputError(f"video must be an .mp4 path, got {video}")
    if video_episodes < 1:
        raise InputError(f"video_episodes must be positive, got {video_episodes}")
    run_dir = Path(run_dir)
    if run_dir.suffix == ".json":  # an exported actor: its report beside it
        agents, report_path = [loaded_actor(run_dir)], run_dir.with_suffix(".eval.json")
    else:
        agents, report_path = load_policies(run_dir), run_dir / "eval.json"
    if out is not None:
        report_path = Path(out)
    results = []
    for agent in agents:
        result, frames = evaluate_policy(
            agent,
            episodes,
            seed=seed,
            deterministic=deterministic,
            record=0 if video is None else min(video_episodes, episodes),
            width=width,
            height=height,
        )
        if video is not None:
            mp4 = Path(video)
            if len(agents) > 1:
                mp4 = mp4.with_name(f"{mp4.stem}_seed{agent.seed}.mp4")
            result["video"] = str(write_video(mp4, frames))
            result["gif"] = str(write_gif(mp4.with_suffix(".gif"), frames))
            result["video_frames"] = len(frames)
        results.append(result)
        low, high = result["ci95"]
        print(
            f"{agent.algorithm} {result['task']} {result['controller']} seed {agent.seed} "
            f"({agent.frames} steps): mean score {result['mean_score']:.3f} "
            f"[{low:.3f}, {high:.3f}] over {episodes} episodes"
        )
    report = {
        "run_dir": str(run_dir),
        "episodes": episodes,
        "deterministic": deterministic,
        "eval_seed": seed,
        "policies": results,
    }
    report_path.parent.mkdir(parents=True, exist_ok=True)
    with open(report_path, "w") as f:
        json.dump(report, f, indent=2)
    print(f"wrote {report_path}")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.evaluate", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "run_dir", type=Path, help="a run directory, one holding seed<k>/, or an actor's .json"
    )
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--deterministic", action="store_true", help="act with the mean")
    parser.add_argument("--seed", type=int, default=0, help="env and policy-noise seed")
    parser.add_argument("--video", type=Path, help="write the first episodes to FILE.mp4")
    parser.add_argument("--video-episodes", type=int, default=3)
    parser.add_argument("--width", type=int, default=320, help="video width (pixels)")
    parser.add_argument("--height", type=int, default=240, help="video height (pixels)")
    parser.add_argument(
        "--out", type=Path, help="write the report here (default: eval.json in RUN_DIR)"
    )
    args = parser.parse_args(argv)
    evaluate(
        args.run_dir,
        args.episodes,
        deterministic=args.deterministic,
        seed=args.seed,
        video=args.video,
        video_episodes=args.video_episodes,
        width=args.width,
        height=args.height,
        out=args.out,
    )
    return 0


if __name__ == "__main__":
    run_cli(main)
