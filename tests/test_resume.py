"""Resume: a run checkpointed at step N and resumed equals the same run done in one go."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tensordict import TensorDictBase
from test_cli import cli_error
from test_recipes import RECIPES, SMALL, read_episodes, recipe

from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.training.config import config_seeds, load_config, recipe_config

# N, the checkpoint's frame count: not a multiple of the 30-step episode, so episodes
# are under way in every world when the run stops
CHECKPOINT = {"ppo": 1024, "sac": 165, "td3": 165, "crossq": 165}


def train(name: str, out: Path, seeds: str, frames: int, *extra: str) -> None:
    recipe(name).main(
        [
            *(arg for arg in SMALL[name] if not arg.startswith("compile=")),  # from extra
            f"output_dir={out}",
            f"seeds={seeds}",
            f"total_frames={frames}",
            f"checkpoint_interval={CHECKPOINT[name]}",
            "logger.backend=none",
            *extra,
        ]
    )


def checkpoint(out: Path, seed: int, frames: int) -> dict:
    path = out / f"seed{seed}" / "checkpoints" / f"ckpt_{frames:012d}.pt"
    return torch.load(path, weights_only=True)


def assert_identical(a, b, where: str = "") -> None:
    """Equal bit for bit: tensors, arrays, TensorDicts, and the containers around them."""
    if isinstance(a, TensorDictBase):
        assert isinstance(b, TensorDictBase) and set(a.keys(True, True)) == set(
            b.keys(True, True)
        ), where
        for key in a.keys(True, True):
            assert_identical(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_identical(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize(
    ("name", "seeds", "task", "extra"),
    [  # two agents each (one agent is the same code, a stack of one)
        ("sac", "0,1", "hammer", ["compile=false"]),
        ("sac", "0,1", "hammer", ["compile=true"]),  # compiles once: about 20 s cached
        ("td3", "0,1", "hammer", ["compile=false"]),  # compiled == eager: tests/test_td3.py
        ("crossq", "0,1", "hammer", ["compile=false"]),  # and tests/test_crossq.py
        ("ppo", "0,1", "peg_insertion", []),  # random hole poses: the generators and records
    ],
)
def test_resumed_run_is_bit_identical_to_one_run(tmp_path, name, seeds, task, extra):
    """Stopped at N and resumed to 2N, a run has the same episodes and the same
    parameters, optimiser, generators, replay buffer and env state at 2N, bit for bit,
    as one run to 2N, for each of its seeds (SAC with the eager and the compiled update)."""
    n = CHECKPOINT[name]
    train(name, tmp_path / "whole", seeds, 2 * n, f"task={task}", *extra)
    train(name, tmp_path / "split", seeds, n, f"task={task}", *extra)
    train(name, tmp_path / "split", seeds, 2 * n, f"task={task}", *extra, "resume=true")
    for seed in map(int, seeds.split(",")):
        whole = read_episodes(tmp_path / "whole" / f"seed{seed}")
        split = read_episodes(tmp_path / "split" / f"seed{seed}")
        assert split == whole
        assert any(int(e["end_step"]) > n for e in whole)
        one_go, resumed = (
            checkpoint(tmp_path / "whole", seed, 2 * n),
            checkpoint(tmp_path / "split", seed, 2 * n),
        )
        for key in one_go.keys() - {"wall_time_s"}:
            assert_identical(resumed[key], one_go[key], key)


def test_a_subset_of_the_seeds_resumes_where_the_process_left_them(tmp_path):
    """Seeds 0 and 1 trained in one process to N, then seed 1 resumed alone (as the sweep
    regroups): its batch after N is the one it had in the two-seed run, episode for
    episode (a policy's actions do not depend on how many agents are stacked, and the
    update after the batch comes after its episodes)."""
    n = CHECKPOINT["ppo"]
    train("ppo", tmp_path / "whole", "0,1", 2 * n)
    train("ppo", tmp_path / "pair", "0,1", n)
    shutil.copytree(tmp_path / "pair" / "seed1", tmp_path / "alone" / "seed1")
    train("ppo", tmp_path / "alone", "1", 2 * n, "resume=true")
    whole = read_episodes(tmp_path / "whole" / "seed1")
    assert read_episodes(tmp_path / "alone" / "seed1") == whole
    assert any(int(e["end_step"]) > n for e in whole)


def test_a_checkpoint_without_the_worlds_resumes_with_fresh_worlds(tmp_path):
    """A checkpoint written before the env's worlds were saved (no "worlds", "carried")
    still resumes: the run goes on to its budget from fresh start states."""
    n = CHECKPOINT["ppo"]
    train("ppo", tmp_path, "0", n)
    path = tmp_path / "seed0" / "checkpoints" / f"ckpt_{n:012d}.pt"
    payload = torch.load(path, weights_only=True)
    env = {key: payload["env"][key] for key in ("rng", "transform")}
    torch.save({**payload, "env": env}, path)
    train("ppo", tmp_path, "0", 2 * n, "resume=true")
    ends = [int(e["end_step"]) for e in read_episodes(tmp_path / "seed0")]
    # fresh worlds: the first episodes after N take a whole 30 steps of 4 envs
    assert n + 30 * 4 in ends and not [e for e in ends if n < e < n + 30 * 4]


def files(root: Path) -> dict[str, bytes]:
    """Every file under `root`, by relative path: its bytes."""
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_a_resume_takes_the_runs_settings_and_refuses_conflicting_ones(tmp_path, capsys, name):
    """A two-seed peg insertion + joint PD run (not the yaml's hammer + impedance): resumed
    naming another task, the recipe exits 2 with one error line and leaves every file of
    the run byte for byte as it was; resumed with output_dir, total_frames and resume
    alone, it continues from its checkpoints with its own settings."""
    n = CHECKPOINT[name]
    train(name, tmp_path, "0,1", n, "task=peg_insertion", "controller=joint_pd")
    before = files(tmp_path)
    resume = [f"output_dir={tmp_path}", f"total_frames={2 * n}", "resume=true"]
    error = cli_error(capsys, recipe(name).main, [*resume, "task=hammer"], f"{name}.py")
    assert error.startswith(
        "resume=true but task=hammer conflicts with the run's task=peg_insertion"
    ), error
    assert files(tmp_path) == before
    summaries = recipe(name).main(resume)
    assert [(s["seed"], s["task"], s["controller"]) for s in summaries] == [
        (0, "peg_insertion", "joint_pd"),
        (1, "peg_insertion", "joint_pd"),
    ]
    assert all(s["frames"] == 2 * n and s["complete"] for s in summaries)
    for seed in (0, 1):
        episodes = read_episodes(tmp_path / f"seed{seed}")
        first = [line for line in before[f"seed{seed}/episodes.csv"].decode().splitlines()[1:]]
        assert [",".join(e.values()) for e in episodes[: len(first)]] == first
        assert int(episodes[-1]["end_step"]) > n
        config = yaml.safe_load((tmp_path / f"seed{seed}" / "config.yaml").read_text())
        assert config["total_frames"] == 2 * n and config["controller"] == "joint_pd"


def test_resume_settings_come_from_each_seeds_config(tmp_path):
    """recipe_config with resume=true, on config.yaml files alone: the run's settings
    (here lr 1e-3 and a controller bound), its seeds when none are given; a new budget
    or logger is taken, an explicit setting equal to the run's is accepted, a different
    one (also in controller_settings) is refused, and so are seeds the run lacks."""
    path = RECIPES / "ppo.yaml"
    trained = load_config(path, ["lr=1e-3", "controller_settings.bound=0.5"], algorithm="ppo")
    for seed in (2, 5):
        (tmp_path / f"seed{seed}").mkdir()
        config = {"algorithm": "ppo", **trained, "seed": seed, "seeds": [2, 5]}
        (tmp_path / f"seed{seed}" / "config.yaml").write_text(yaml.safe_dump(config))
    common = [f"output_dir={tmp_path}", "resume=true"]
    cfg = recipe_config(path, [*common, "total_frames=5e3", "logger.backend=none"], "ppo")
    assert cfg["lr"] == 1e-3 and cfg["controller_settings"] == {"bound": 0.5}
    assert config_seeds(cfg) == [2, 5] and cfg["total_frames"] == 5000
    assert cfg["logger"]["backend"] == "none"
    assert recipe_config(path, [*common, "lr=0.001", "seeds=5"], "ppo")["seeds"] == 5
    with pytest.raises(InputError, match="lr=2.5e-4 conflicts with the run's lr=0.001"):
        recipe_config(path, [*common, "lr=2.5e-4"], "ppo")
    with pytest.raises(InputError, match=r"controller_settings.bound=1.0 conflicts"):
        recipe_config(path, [*common, "controller_settings.bound=1.0"], "ppo")
    with pytest.raises(InputError, match="is a ppo run, not sac"):
        recipe_config(RECIPES / "sac.yaml", common, "sac")
    with pytest.raises(MissingInputError, match="seed3/config.yaml is missing"):
        recipe_config(path, [*common, "seeds=2,3"], "ppo")


def test_a_new_run_into_a_directory_holding_one_is_refused_unless_overwritten(tmp_path, capsys):
    """A second run into a seed directory that holds a run (without resume=true) exits
    2 with one error line and leaves every file as it was; overwrite=true replaces the
    run: none of the old checkpoints, episodes or logs are left beside the new ones.
    resume=true with overwrite=true is refused as contradictory."""
    train("ppo", tmp_path, "0", 2 * CHECKPOINT["ppo"])
    before = files(tmp_path)
    again = [*SMALL["ppo"], f"output_dir={tmp_path}", f"total_frames={CHECKPOINT['ppo']}"]
    error = cli_error(capsys, recipe("ppo").main, again)
    assert error.startswith(f"{tmp_path / 'seed0'} holds a run"), error
    assert "resume=true" in error and "overwrite=true" in error
    assert files(tmp_path) == before
    error = cli_error(capsys, recipe("ppo").main, [*again, "resume=true", "overwrite=true"])
    assert "resume=true" in error and "overwrite=true" in error
    assert files(tmp_path) == before
    (summary,) = recipe("ppo").main([*again, "overwrite=true", "logger.backend=none"])
    assert summary["frames"] == CHECKPOINT["ppo"]
    seed_dir = tmp_path / "seed0"
    assert sorted(p.name for p in (seed_dir / "checkpoints").iterdir()) == [
        f"ckpt_{CHECKPOINT['ppo']:012d}.pt"
    ]
    assert all(int(e["end_step"]) <= CHECKPOINT["ppo"] for e in read_episodes(seed_dir))
    assert sorted(p.name for p in seed_dir.iterdir()) == [
        "checkpoints", "config.yaml", "episodes.csv", "run.lock", "summary.json"
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("algorithm", "overrides", "expected"),
    [
        ("ppo", [], "runs/ppo_hammer_impedance_paper"),
        ("sac", ["task=hammer", "controller=torque"], "runs/sac_hammer_torque_paper"),
        ("ppo", ["task=pushing", "profile=released"], "runs/ppo_pushing_impedance_released"),
        (
            "ppo",
            ["controller=joint_pd", "released=ppo_lr,hammer_episode"],
            "runs/ppo_hammer_joint_pd_paper+released=ppo_lr,hammer_episode",
        ),
        (
            "sac",
            ["profile=released", "paper=budget"],
            "runs/sac_hammer_impedance_released+paper=budget",
        ),
        ("td3", ["task=pushing"], "runs/td3_pushing_impedance_paper"),
        ("crossq", ["controller=torque"], "runs/crossq_hammer_torque_paper"),
        ("ppo", ["output_dir=runs/mine"], "runs/mine"),
    ],
)
def test_the_default_output_dir_names_the_algorithm_task_controller_and_profile(
    algorithm, overrides, expected
):
    """Two runs of different cells or profiles never share a default directory."""
    cfg = recipe_config(RECIPES / f"{algorithm}.yaml", overrides, algorithm)
    assert cfg["output_dir"] == expected
