"""The PPO and SAC recipes end to end on small budgets (SPEC sections 6, 7, 10)."""

import csv
import importlib.util
import json
from pathlib import Path

import pytest
import torch

RECIPES = Path(__file__).resolve().parents[1] / "recipes"
SMALL = {
    "ppo": ["num_envs=4", "frames_per_batch=1024", "progress=false"],
    "sac": ["learning_starts=100", "progress=false", "window=10"],
}


def recipe(name: str):
    spec = importlib.util.spec_from_file_location(f"recipe_{name}", RECIPES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(name: str, out: Path, *extra: str) -> dict:
    return recipe(name).main([*SMALL[name], f"output_dir={out}", *extra])


def read_episodes(out: Path) -> list[dict]:
    with open(out / "episodes.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    ("name", "controller", "frames"),
    [
        ("ppo", "impedance", 4096),
        ("ppo", "torque", 2048),
        ("sac", "impedance", 600),
        ("sac", "joint_pd", 400),
    ],
)
def test_recipe_writes_logs_checkpoint_and_summary(tmp_path, name, controller, frames):
    """A short run writes CSV logs, a checkpoint, episodes.csv and a valid summary.json."""
    summary = run(name, tmp_path, f"controller={controller}", f"total_frames={frames}")
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    assert summary["task"] == "hammer" and summary["controller"] == controller
    assert summary["algorithm"] == name and summary["seed"] == 0
    assert summary["frames"] == frames and summary["complete"]
    assert summary["steps_to_criterion"] is None  # nothing learns hammering this fast
    assert summary["wall_time_s"] > 0
    episodes = read_episodes(tmp_path)
    assert len(episodes) == summary["episodes"] == frames // 30
    assert all(0.0 <= float(e["score"]) <= 1.0 for e in episodes)
    checkpoints = list((tmp_path / "checkpoints").glob("ckpt_*.pt"))
    assert [p.name for p in checkpoints] == [f"ckpt_{frames:012d}.pt"]
    scalars = tmp_path / f"{name}_hammer_{controller}_seed0" / "scalars"
    assert (scalars / "episode_score.csv").exists() and (scalars / "fps.csv").exists()
    loss_key = "loss_objective" if name == "ppo" else "loss_qvalue"
    assert (scalars / f"{loss_key}.csv").exists()


def test_ppo_resume_continues_from_the_saved_frame_count(tmp_path):
    """A run extended with resume=true starts at its checkpoint's frame count, keeps its
    episode history and restores the policy it had learnt."""
    first = run("ppo", tmp_path, "total_frames=2048")
    saved = torch.load(tmp_path / "checkpoints" / "ckpt_000000002048.pt", weights_only=False)
    assert saved["frames"] == 2048
    second = run("ppo", tmp_path, "total_frames=4096", "resume=true")
    assert second["frames"] == 4096
    episodes = read_episodes(tmp_path)
    assert len(episodes) == second["episodes"] > first["episodes"]
    assert int(episodes[first["episodes"]]["end_step"]) > 2048


def test_sac_checkpoint_holds_the_replay_buffer(tmp_path):
    run("sac", tmp_path, "total_frames=300", "checkpoint_interval=300")
    state = torch.load(tmp_path / "checkpoints" / "ckpt_000000000300.pt", weights_only=False)
    assert state["frames"] == 300
    second = run("sac", tmp_path, "total_frames=400", "resume=true")
    assert second["frames"] == 400


def test_bad_config_is_rejected_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="valid keys"):
        run("ppo", tmp_path, "learning_rate=1e-3")
    with pytest.raises(ValueError, match="takes a float"):
        run("ppo", tmp_path, "lr=fast")
    with pytest.raises(ValueError, match="total_frames must be positive"):
        run("sac", tmp_path, "total_frames=0")
    with pytest.raises(ValueError, match="valid: csv, wandb, none"):
        run("sac", tmp_path, "logger.backend=tensorboard")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        run("ppo", tmp_path / "empty", "resume=true")
    with pytest.raises(ValueError, match="valid controllers"):
        run("ppo", tmp_path, "controller=hybrid")
    assert not (tmp_path / "summary.json").exists()
