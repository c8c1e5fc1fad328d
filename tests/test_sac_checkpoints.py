"""`tools.sac_checkpoints`: a hand-made buffer with known episodes, and a short SAC
peg-insertion run's checkpoints measured end to end."""

import csv
import shutil
from dataclasses import fields

import numpy as np
import pytest
import torch
import yaml
from test_recipes import run

from torchrl_actionspaces.algorithms.ensemble import stack_agents
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.tools import sac_checkpoints
from torchrl_actionspaces.tools.sac_checkpoints import (
    MARKDOWN_COLUMNS,
    CheckpointMeasure,
    CheckpointRow,
    buffer_contents,
    evaluation_episodes,
    tip_distance_m,
)
from torchrl_actionspaces.training.runs import load_checkpoint
from torchrl_actionspaces.training.trained import LoadedPolicy, evaluate_policy

EPISODE = 4  # steps per episode in the hand-made buffer


def state(episode: int, step: int, distance_m: float) -> torch.Tensor:
    """A 29-number observation, told apart by (episode, step), its tip `distance_m` from
    the hole bottom along the hole's axis."""
    obs = torch.zeros(29)
    obs[0], obs[16] = 10 * episode + step, distance_m
    return obs


def test_the_buffer_is_read_oldest_first_and_cut_into_its_episodes():
    """13 transitions of 4-step episodes into a buffer of 10: it holds the last one of
    episode 0, episodes 1 and 2 and the first of episode 3, oldest at the cursor. Episode
    2's end is not terminal (a time limit bootstrapped): the reset that follows cuts it.
    Episodes 0 and 1 end with the tip within 1 cm (successes), episode 2 at 2 cm."""
    final = {0: 0.003, 1: 0.005, 2: 0.02, 3: 0.05}
    rows = []
    for t in range(13):
        episode, step = divmod(t, EPISODE)
        distance = [0.06, 0.04, 0.03, 0.02, final[episode]]
        rows.append(
            {
                "observation": state(episode, step, distance[step]),
                "action": torch.full((7,), t / 13),
                "reward": torch.tensor(-0.1 * (step + 1)),
                "terminated": torch.tensor(float(step == EPISODE - 1 and episode != 2)),
                "next_observation": state(episode, step + 1, distance[step + 1]),
            }
        )
    storage = {key: torch.zeros(10, *rows[0][key].shape) for key in rows[0]}
    for t, row in enumerate(rows):
        for key, value in row.items():
            storage[key][t % 10] = value
    buffer = buffer_contents(
        {"storage": storage, "cursor": torch.tensor(3), "size": torch.tensor(10)}, gamma=0.5
    )

    assert buffer.observation[:, 0].tolist() == [3, 10, 11, 12, 13, 20, 21, 22, 23, 30]
    assert buffer.action[:, 0].tolist() == pytest.approx([t / 13 for t in range(3, 13)])
    assert buffer.age.tolist() == list(range(10, 0, -1))
    assert buffer.last.tolist() == [True, False, False, False, True] + [False] * 3 + [True, False]
    success = buffer.episode_success
    assert success[:9].tolist() == [1.0] * 5 + [0.0] * 4 and np.isnan(success[9])
    assert buffer.episode_end_m[:9] == pytest.approx([0.003] + [0.005] * 4 + [0.02] * 4)
    # G within episode 1: rewards -0.1, -0.2, -0.3, -0.4 discounted by 0.5
    g3 = -0.4
    g2 = -0.3 + 0.5 * g3
    g1 = -0.2 + 0.5 * g2
    assert buffer.discounted_return[1:5] == pytest.approx([-0.1 + 0.5 * g1, g1, g2, g3])
    assert buffer.discounted_return[0] == pytest.approx(-0.4)
    assert np.isnan(buffer.discounted_return[9])
    inserted = tip_distance_m(buffer.observation) < 0.01
    assert buffer.inserted.tolist() == inserted.tolist() == [False] * 10


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A SAC peg-insertion run of 250 steps, a buffer of 130 (wrapped), checkpoints at
    110, 220 and 250 steps, each copied to an archive as the recipe keeps the last two."""
    out = tmp_path_factory.mktemp("sac_peg")
    archive = out / "archive"
    archive.mkdir()
    settings = ["task=peg_insertion", "controller=joint_pd", "buffer_size=130", "hidden=16"]
    for frames in (110, 220, 250):
        resume = ["resume=true"] if frames > 110 else []
        run("sac", out, *settings, f"total_frames={frames}", "checkpoint_interval=110", *resume)
        for path in (out / "seed0" / "checkpoints").glob("ckpt_*.pt"):
            shutil.copy(path, archive / path.name)
    return out / "seed0", archive


def test_the_buffer_of_a_run_holds_its_last_episodes_in_order(short_run):
    """At 250 steps the buffer holds the last 130 transitions: the newest is the step
    the env carries on from (mid-episode), and the outcomes of the episodes that end in
    it are the tracker's scores of the same episodes."""
    _, archive = short_run
    checkpoint = load_checkpoint(archive / "ckpt_000000000250.pt")
    buffer = buffer_contents(checkpoint["buffer"], gamma=0.99)
    carried = checkpoint["env"]["carried"]["observation"][0]
    assert torch.equal(buffer.next_observation[-1], carried)
    assert buffer.age.tolist() == list(range(130, 0, -1))
    assert np.isnan(buffer.episode_success[-10:]).all()  # 250 = 12 episodes of 20 + 10
    ends = np.flatnonzero(buffer.last)
    scores = checkpoint["tracker"]["scores"]
    assert len(ends) == 6 and buffer.episode_success[ends].tolist() == scores[-6:]
    assert buffer.last[:-1].tolist() == (buffer.terminated[:-1] == 1).tolist()  # both cuts


def test_the_evaluation_episodes_are_those_evaluate_runs(short_run):
    """The measured episodes are `trained.evaluate_policy`'s with the same seed: the
    same scores, and with gamma 1 the same returns; the probes start there."""
    run_dir, archive = short_run
    measure = CheckpointMeasure(run_dir, episodes=3, eval_seed=7)
    checkpoint = load_checkpoint(archive / "ckpt_000000000250.pt")
    agents = measure.agents
    agents.load_state_dict(stack_agents([checkpoint["agents"]], agents.state_dict()))
    agent = LoadedPolicy(0, measure.cfg, "sac", measure.policy, 250, run_dir)
    for deterministic in (True, False):
        ours = evaluation_episodes(
            measure.env, measure.policy, deterministic=deterministic, seed=7, gamma=1.0
        )
        theirs, _ = evaluate_policy(agent, 3, seed=7, deterministic=deterministic)
        assert ours.score.tolist() == theirs["scores"]
        assert ours.discounted_return == pytest.approx(theirs["returns"], rel=1e-5)
        assert torch.equal(ours.start, measure.probes["start"])
        assert (ours.deepest_m <= tip_distance_m(ours.start).numpy() + 1e-9).all()
    for name, height in sac_checkpoints.PROBE_HEIGHTS_M.items():
        probe = measure.probes[name]
        assert tip_distance_m(probe).numpy() == pytest.approx(height, abs=1e-5)
        assert probe[:, 7:14].abs().max() == 0  # 10 qdot: at rest
    measure.close()


def test_the_command_writes_one_row_per_checkpoint(short_run, tmp_path):
    run_dir, archive = short_run
    argv = [str(run_dir), str(archive), "--out", str(tmp_path), "--episodes", "3"]
    assert sac_checkpoints.main(argv) == 0

    with open(tmp_path / "sac_checkpoints.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(row["frames"]) for row in rows] == [110, 220, 250]
    assert list(rows[0]) == [field.name for field in fields(CheckpointRow)]
    first, second = rows[0], rows[1]
    assert first["lost"] == first["gained"] == first["action_change"] == "nan"
    assert float(second["action_change"]) > 0
    assert 0 <= float(second["deterministic"]) <= 1 and 0 <= float(second["success"]) <= 1
    assert float(second["age_oldest"]) == 130 and float(first["age_oldest"]) == 110
    table = (tmp_path / "sac_checkpoints.md").read_text().splitlines()
    assert table[0] == "| " + " | ".join(MARKDOWN_COLUMNS.values()) + " |"
    assert len(table) == 2 + 3 and table[2].startswith("| 110 |")
    assert (tmp_path / "sac_checkpoints.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("change", "message"),
    [({"task": "hammer"}, "not sac on peg_insertion"), ({"num_envs": 2}, "num_envs=1")],
)
def test_other_runs_are_refused(short_run, tmp_path, change, message):
    run_dir, _ = short_run
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text()) | change
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(InputError, match=message):
        CheckpointMeasure(tmp_path, episodes=3, eval_seed=0)
