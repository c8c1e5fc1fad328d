"""Videos during training: written and logged, and invisible to the run's random stream."""

import imageio.v2 as imageio
import pytest
import torch
from test_recipes import run


def checkpoint(out):
    (path,) = (out / "seed0" / "checkpoints").glob("ckpt_*.pt")
    return torch.load(path, weights_only=True)


@pytest.mark.parametrize(
    ("name", "args", "steps", "episode_steps", "backend"),
    [
        ("ppo", ["frames_per_batch=256", "total_frames=512"], (256, 512), 30, "csv"),
        ("sac", ["total_frames=200", "learning_starts=100"], (100, 200), 30, "wandb"),
    ],
)
def test_videos_leave_the_run_bit_identical(tmp_path, name, args, steps, episode_steps, backend):
    """A run with video_interval > 0 writes seed0/videos/step<N>.mp4 at each interval (one
    frame per policy step of one episode, plus the start; wandb gets each as a video)
    and otherwise gives the same episodes.csv and parameters as the run without."""
    common = [*args, f"logger.backend={backend}"]
    plain = run(name, tmp_path / "plain", *common)
    filmed = run(name, tmp_path / "filmed", *common, f"video_interval={steps[0]}")
    assert filmed == {**plain, "wall_time_s": filmed["wall_time_s"]}
    episodes = (tmp_path / "plain" / "seed0" / "episodes.csv").read_text()
    assert (tmp_path / "filmed" / "seed0" / "episodes.csv").read_text() == episodes
    assert len(episodes.splitlines()) > 1
    a, b = checkpoint(tmp_path / "plain"), checkpoint(tmp_path / "filmed")
    assert a["agents"].keys() == b["agents"].keys()
    for key, value in a["agents"].items():
        assert torch.equal(value, b["agents"][key]), key
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    assert torch.equal(a["generators"]["generators"], b["generators"]["generators"])

    videos = list((tmp_path / "filmed" / "seed0" / "videos").glob("*.mp4"))
    assert sorted(v.name for v in videos) == sorted(f"step{n}.mp4" for n in steps)
    for video in videos:
        with imageio.get_reader(video) as reader:
            assert reader.count_frames() == episode_steps + 1
    assert not (tmp_path / "plain" / "seed0" / "videos").exists()
    if backend == "wandb":  # one wandb run per process: the second run logs into the first
        logged = list(tmp_path.glob("*/seed0/wandb/offline-run-*/files/media/videos/*.mp4"))
        assert len(logged) == len(steps)


def test_video_interval_must_be_non_negative(tmp_path):
    with pytest.raises(ValueError, match="video_interval must be a non-negative integer"):
        run("ppo", tmp_path, "video_interval=-1")
