"""Resume: a run checkpointed at step N and resumed equals the same run done in one go."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from test_recipes import SMALL, read_episodes, recipe

# N, the checkpoint's frame count: not a multiple of the 30-step episode, so episodes
# are under way in every world when the run stops
CHECKPOINT = {"ppo": 1024, "sac": 165}


def train(name: str, out: Path, seeds: str, frames: int, *extra: str) -> None:
    recipe(name).main(
        [
            *SMALL[name],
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
    return torch.load(path, weights_only=False)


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
    payload = torch.load(path, weights_only=False)
    env = {key: payload["env"][key] for key in ("rng", "transform")}
    torch.save({**payload, "env": env}, path)
    train("ppo", tmp_path, "0", 2 * n, "resume=true")
    ends = [int(e["end_step"]) for e in read_episodes(tmp_path / "seed0")]
    # fresh worlds: the first episodes after N take a whole 30 steps of 4 envs
    assert n + 30 * 4 in ends and not [e for e in ends if n < e < n + 30 * 4]
