"""The PPO and SAC recipes end to end on small budgets."""

import csv
import importlib
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import make_table
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.study.plan import seed_state
from torchrl_actionspaces.training import runs as runs_module
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.portable import portable_in_force
from torchrl_actionspaces.training.runs import AgentRuns, cpu_info

SCRIPTS = Path(__file__).resolve().parents[1] / "recipes"  # the wrappers users run
SMALL = {
    "ppo": ["num_envs=4", "frames_per_batch=1024", "progress=false"],
    "sac": ["learning_starts=100", "progress=false", "window=10", "compile=false"],
    "td3": ["learning_starts=100", "progress=false", "window=10", "compile=false"],
    "crossq": ["learning_starts=100", "progress=false", "window=10", "compile=false"],
}


def recipe(name: str):
    """The recipe module (its `main(argv)`)."""
    return importlib.import_module(f"torchrl_actionspaces.recipes.{name}")


def run(name: str, out: Path, *extra: str) -> dict:
    """One seed's run (seed 0 unless given); its summary."""
    (summary,) = recipe(name).main([*SMALL[name], f"output_dir={out}", *extra])
    return summary


def read_episodes(seed_dir: Path) -> list[dict]:
    with open(seed_dir / "episodes.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(
    ("name", "controller", "frames"),
    [
        ("ppo", "impedance", 4096),
        ("ppo", "torque", 2048),
        ("sac", "impedance", 600),
        ("sac", "joint_pd", 400),
        ("td3", "impedance", 300),
        ("crossq", "torque", 300),
    ],
)
def test_recipe_writes_logs_checkpoint_and_summary(tmp_path, name, controller, frames):
    """A short run writes CSV logs, a checkpoint, episodes.csv and a valid summary.json."""
    summary = run(name, tmp_path, f"controller={controller}", f"total_frames={frames}")
    tmp_path = tmp_path / "seed0"
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == summary
    assert summary["task"] == "hammer" and summary["controller"] == controller
    assert summary["algorithm"] == name and summary["seed"] == 0
    assert summary["frames"] == frames and summary["complete"]
    assert summary["stop_reason"] == "budget"
    assert summary["steps_to_criterion"] is None  # nothing learns hammering this fast
    assert summary["wall_time_s"] > 0
    assert summary["cpu"] == cpu_info() and summary["portable"] == portable_in_force()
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
    seed_dir = tmp_path / "seed0"
    saved = torch.load(seed_dir / "checkpoints" / "ckpt_000000002048.pt", weights_only=True)
    assert saved["frames"] == 2048
    second = run("ppo", tmp_path, "total_frames=4096", "resume=true")
    assert second["frames"] == 4096
    episodes = read_episodes(seed_dir)
    assert len(episodes) == second["episodes"] > first["episodes"]
    assert int(episodes[first["episodes"]]["end_step"]) > 2048


def test_sac_checkpoint_holds_the_replay_buffer(tmp_path):
    """Each seed's checkpoint holds its own replay buffer; after resume the buffer holds,
    element by element, what was stored before the interruption, then the new steps."""

    def checkpoint(seed: int, frames: int) -> dict:
        path = tmp_path / f"seed{seed}" / "checkpoints" / f"ckpt_{frames:012d}.pt"
        return torch.load(path, weights_only=True)["buffer"]

    common = [*SMALL["sac"], f"output_dir={tmp_path}", "seeds=0,1", "checkpoint_interval=300"]
    recipe("sac").main([*common, "total_frames=300"])
    before = [checkpoint(seed, 300) for seed in (0, 1)]
    assert [int(b["size"]) for b in before] == [300, 300]
    assert not torch.equal(before[0]["storage"]["action"], before[1]["storage"]["action"])
    recipe("sac").main([*common, "total_frames=400", "resume=true"])
    for seed, old in zip((0, 1), before, strict=True):
        new = checkpoint(seed, 400)
        assert int(new["size"]) == 400
        for key, value in old["storage"].items():
            assert torch.equal(new["storage"][key][:300], value[:300]), key
        assert new["storage"]["observation"][300:400].abs().sum(-1).gt(0).all()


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
    with pytest.raises(ValueError, match="seeds must look like"):
        run("ppo", tmp_path, "seeds=zero")
    assert not list(tmp_path.glob("**/summary.json"))


def test_stop_at_criterion_ends_each_seed_where_it_reached_it(tmp_path):
    """With stop_at_criterion, a seed stops in the batch in which its rolling score first
    reaches the criterion: its summary says complete, stopped at the criterion, with
    fewer frames than the budget, and the analysis counts it as a complete run. Here a
    criterion of 0 is reached by both seeds once 8 episodes have finished."""
    summaries = recipe("ppo").main(
        [
            *SMALL["ppo"],
            f"output_dir={tmp_path}",
            "seeds=3,4",
            "total_frames=100000",
            "stop_at_criterion=true",
            "criterion=0.0",
            "window=8",
        ]
    )
    for summary in summaries:
        assert summary["complete"] and summary["stop_reason"] == "criterion"
        assert summary["frames"] == 1024 < summary["total_frames"]  # the first batch
        assert summary["steps_to_criterion"] == 2 * 4 * 30  # 8 episodes of 4 envs x 30
    runs, _ = find_runs([tmp_path])
    assert sorted(r.seed for r in runs) == [3, 4] and all(r.complete for r in runs)
    assert make_table(runs).notes == []


def test_agent_runs_stops_one_agent_and_goes_on_with_the_other(tmp_path):
    """AgentRuns on hand-made batches: agent 0 finishes episodes of score 1, agent 1 of
    score 0; with criterion 0.5 only agent 0 is reported, finished and written, and agent 1
    keeps being tracked until the budget."""
    cfg = load_config(
        RECIPES / "ppo.yaml",
        [
            f"output_dir={tmp_path}",
            "stop_at_criterion=true",
            "window=2",
            "criterion=0.5",
            "total_frames=60",
            "logger.backend=none",
            "progress=false",
        ],
    )
    runs = AgentRuns(cfg, "ppo", [0, 1])

    def batch():  # 2 agents x 1 env, 30 steps, episode ends at the last step
        done = torch.zeros(2, 30, 1, dtype=torch.bool)
        done[:, -1] = True
        metric = torch.tensor([1.0, 0.0]).reshape(2, 1, 1).expand(2, 30, 1).clone()
        return TensorDict(
            {"next": {"done": done, "metric": metric, "unstable": torch.zeros_like(done)}},
            [2, 30],
        )

    assert runs.record_batch(batch(), fps=1.0) == []  # one episode each: no full window
    assert runs.record_batch(batch(), fps=1.0) == [0]
    runs.finish([0], reason="criterion")
    assert runs.active == [1] and runs.done  # 60 frames: the budget is spent
    runs.finish()
    first, second = (
        json.loads((tmp_path / f"seed{k}" / "summary.json").read_text()) for k in (0, 1)
    )
    assert first["stop_reason"] == "criterion" and first["steps_to_criterion"] == 60
    assert second["stop_reason"] == "budget" and second["steps_to_criterion"] is None
    assert second["final_rolling_metric"] == 0.0


def test_exit_on_agent_stop_asks_the_loop_to_stop_and_leaves_the_others_resumable(tmp_path):
    """With exit_on_agent_stop, the agent reaching the criterion finishes (complete) and
    the runs ask the loop to stop; the agent still training is then written as
    "regroup": incomplete, with its checkpoint, so that the sweep resumes it alone."""
    cfg = load_config(
        RECIPES / "ppo.yaml",
        [
            f"output_dir={tmp_path}",
            "stop_at_criterion=true",
            "exit_on_agent_stop=true",
            "window=1",
            "criterion=0.5",
            "total_frames=600",
            "logger.backend=none",
            "progress=false",
        ],
    )
    runs = AgentRuns(cfg, "ppo", [0, 1])
    done = torch.zeros(2, 30, 1, dtype=torch.bool)
    done[:, -1] = True
    metric = torch.tensor([1.0, 0.0]).reshape(2, 1, 1).expand(2, 30, 1).clone()
    batch = TensorDict(
        {"next": {"done": done, "metric": metric, "unstable": torch.zeros_like(done)}}, [2, 30]
    )
    assert runs.record_batch(batch, fps=1.0) == [0]
    runs.finish([0], reason="criterion")
    assert runs.stop_requested and runs.active == [1] and not runs.done
    runs.save_checkpoint({})
    runs.finish()
    first, second = (
        json.loads((tmp_path / f"seed{k}" / "summary.json").read_text()) for k in (0, 1)
    )
    assert first["complete"] and first["stop_reason"] == "criterion"
    assert not second["complete"] and second["stop_reason"] == "regroup"
    assert seed_state(tmp_path / "seed1", 600) == "resume"
    assert seed_state(tmp_path / "seed0", 600) == "complete"


def wandb_records(path: Path) -> list:
    """The records of an offline wandb run file (run-<id>.wandb: a LevelDB-style log of
    32 KiB blocks after a 7-byte header, each record a protobuf, possibly in pieces)."""
    from wandb.proto import wandb_internal_pb2

    data, block, pos, pieces, out = path.read_bytes(), 32768, 7, b"", []
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        length, kind = struct.unpack("<HB", data[pos + 4 : pos + 7])
        chunk, pos = data[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind == 0:
            break
        pieces = chunk if kind in (1, 2) else pieces + chunk  # full, first | middle, last
        if kind in (1, 4):
            out.append(wandb_internal_pb2.Record.FromString(pieces))
    return out


@pytest.mark.parametrize(("name", "frames", "batch"), [("ppo", 2048, 1024), ("sac", 200, 1)])
def test_wandb_gives_each_seed_its_own_offline_run(tmp_path, monkeypatch, name, frames, batch):
    """With two seeds in one process, each seed directory holds one finished offline
    wandb run named after its seed, grouped by its cell, with the resolved settings as
    its config, and its own episodes' scores in its history (one mean per batch). No
    run captures the console (output.log): the process's lines are every seed's."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    recipe(name).main(
        [*SMALL[name], f"output_dir={tmp_path}", "seeds=0-1", f"total_frames={frames}"]
        + ["logger.backend=wandb", "lr=1e-3"]
    )
    for seed in (0, 1):
        (run_file,) = (tmp_path / f"seed{seed}" / "wandb").glob("offline-run-*/run-*.wandb")
        records = wandb_records(run_file)
        (run,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
        assert run.display_name == f"seed{seed}" and run.run_group == f"{name}/hammer/impedance"
        config = {item.key: json.loads(item.value_json) for item in run.config.update}
        assert config["lr"] == 1e-3 and config["seed"] == seed and config["algorithm"] == name
        assert any(r.WhichOneof("record_type") == "exit" for r in records)
        assert not list(run_file.parent.glob("files/output.log"))
        logged = {}
        for record in records:
            items = {i.nested_key[0]: json.loads(i.value_json) for i in record.history.item}
            if "episode_score" in items:
                logged[items["step"]] = items["episode_score"]
        by_batch: dict[int, list[float]] = {}
        for episode in read_episodes(tmp_path / f"seed{seed}"):
            end = -(-int(episode["end_step"]) // batch) * batch
            by_batch.setdefault(end, []).append(float(episode["score"]))
        assert logged and logged == pytest.approx({s: np.mean(v) for s, v in by_batch.items()})


def test_the_progress_bar_shows_each_seeds_rolling_score_at_most_twice_a_second(
    tmp_path, monkeypatch
):
    """With progress on, the bar's postfix gives each seed's rolling score and is
    rewritten at most every POSTFIX_INTERVAL_S; with progress off it is never formatted."""
    clock = [100.0]
    monkeypatch.setattr(runs_module.time, "monotonic", lambda: clock[0])
    for progress in ("true", "false"):
        cfg = load_config(
            RECIPES / "ppo.yaml",
            [f"output_dir={tmp_path / progress}", "window=1", "criterion=0.5",
             "total_frames=90", "logger.backend=none", f"progress={progress}"],
        )  # fmt: skip
        runs = AgentRuns(cfg, "ppo", [0, 1])
        done = torch.zeros(2, 30, 1, dtype=torch.bool)
        done[:, -1] = True
        metric = torch.tensor([1.0, 0.25]).reshape(2, 1, 1).expand(2, 30, 1).clone()
        batch = TensorDict(
            {"next": {"done": done, "metric": metric, "unstable": torch.zeros_like(done)}},
            [2, 30],
        )
        runs.record_batch(batch, fps=10.0)
        bar = runs.progress()
        if progress == "false":
            assert getattr(bar, "postfix", None) is None
            continue
        assert bar.postfix == "fps=20 score 0:1.00 1:0.25"
        metric[0] = 0.0
        runs.record_batch(batch, fps=10.0)  # within the interval: not rewritten
        assert bar.postfix == "fps=20 score 0:1.00 1:0.25"
        clock[0] += runs_module.POSTFIX_INTERVAL_S
        runs.record_batch(batch, fps=10.0)
        assert bar.postfix == "fps=20 score 0:0.00 1:0.25"
        bar.close()
