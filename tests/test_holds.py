"""Whether runs held the criterion after reaching it (`torchrl_actionspaces.analysis.holds`):
a hold, a fall, a floor met exactly and a seed that never crossed, on a run's episodes and
on its compact record alike."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from torchrl_actionspaces.analysis import holds
from torchrl_actionspaces.analysis.results import load_run
from torchrl_actionspaces.records import compact


def seed_dir(root: Path, seed: int, scores: np.ndarray) -> Path:
    """A finished seed with one episode every 20 steps (the peg task's 2 s at 10 Hz)."""
    path = root / f"seed{seed}"
    path.mkdir(parents=True)
    steps = 20 * np.arange(1, len(scores) + 1)
    rows = "".join(f"{s},{x},0.0\n" for s, x in zip(steps, scores, strict=True))
    (path / "episodes.csv").write_text("end_step,score,return\n" + rows)
    summary = {
        "task": "peg_insertion", "controller": "joint_pd", "algorithm": "sac", "seed": seed,
        "frames": int(steps[-1]), "total_frames": int(steps[-1]), "complete": True,
        "steps_to_criterion": None, "window": 100, "criterion": 0.8,
        "steps_to_criterion_by_window": {"100": None, "500": None},
    }  # fmt: skip
    (path / "summary.json").write_text(json.dumps(summary))
    return path


def phases(*parts: tuple[int, float]) -> np.ndarray:
    """Scores in blocks of (episodes, success rate), each block's successes spread evenly."""
    out = []
    for count, rate in parts:
        out += [float(np.floor((i + 1) * rate) > np.floor(i * rate)) for i in range(count)]
    return np.array(out)


def test_a_hold_a_fall_a_floor_met_and_no_crossing(tmp_path):
    """Seed 0 learns (1,000 episodes at 0), succeeds on 9 of 10 for 2,000 episodes, then on
    3 of 10 for 2,000 more: over 100 episodes it reaches 0.9, then settles at 0.3, the
    floor itself, so it holds. Seed 1 the same but 1 of 10 at the end: it falls to 0.1.
    Seed 2 never succeeds. Each 10,000-step bin holds 500 episodes, so the curve sees the
    settled rates."""
    cell = tmp_path / "cell"
    seed_dir(cell, 0, phases((1000, 0.0), (2000, 0.9), (2000, 0.3)))
    seed_dir(cell, 1, phases((1000, 0.0), (2000, 0.9), (2000, 0.1)))
    seed_dir(cell, 2, phases((5000, 0.0)))
    held = {s: holds.hold(load_run(cell / f"seed{s}", 100), 0.3) for s in range(3)}
    assert held[0].holds and held[0].lowest == pytest.approx(0.3)
    assert 20_000 < held[0].crossing < 22_000  # 1,000 x 20 steps, then 100 episodes' worth
    assert not held[1].holds and held[1].lowest == pytest.approx(0.1)
    assert held[1].last == pytest.approx(0.1) and held[1].frames == 100_000
    assert held[2].crossing is None and not held[2].holds
    text = holds.holds_markdown({cell: [load_run(cell / f"seed{s}", 100) for s in range(3)]}, 0.3)
    assert "| 0 | " in text and "| yes |" in text
    assert text.count("| no |") == 2
    assert "2 of 3 seeds reached the criterion, 1 held it." in text


def test_the_episodes_and_the_compact_record_read_the_same(tmp_path):
    """A run whose dip below the floor lasts 150 episodes between two curve samples: on its
    episodes and on its compact record both, only the 10,000-step samples count."""
    scores = phases((1000, 0.0), (1520, 0.9), (150, 0.0), (1330, 0.9))  # dip: 50.4k-53.4k
    run = seed_dir(tmp_path / "episodes", 0, scores)
    copy = tmp_path / "compact" / "seed0"
    shutil.copytree(run, copy)
    compact.compact_published(copy)
    assert not (copy / "episodes.csv").exists()
    a, b = (holds.hold(load_run(path, 100), 0.3) for path in (run, copy))
    assert a == b
    assert a.holds and a.lowest == pytest.approx(0.8)  # the crossing's own sample
    assert compact.rolling_mean(scores, 100)[2600] < 0.3  # the dip the samples miss


def test_the_command_refuses_a_folder_without_runs(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        holds.main([str(tmp_path / "empty"), "--floor", "0.3"])
    assert "no runs under" in capsys.readouterr().err


def test_a_running_seed_holds_so_far_and_its_fall_is_final(tmp_path):
    """A snapshot of a running row (config and episodes, no summary): seed 0 has crossed
    and not fallen, seed 1 has fallen to 0.1, seed 2 has not crossed. Seed 0's hold is
    "so far"; seed 1's "no" stands whatever follows; seed 2 has "not yet" crossed; the
    count says the runs go on."""
    cell = tmp_path / "cell"
    for seed, scores in (
        (0, phases((1000, 0.0), (2000, 0.9), (1000, 0.9))),
        (1, phases((1000, 0.0), (2000, 0.9), (1000, 0.1))),
        (2, phases((4000, 0.5))),
    ):
        path = seed_dir(cell, seed, scores)
        summary = json.loads((path / "summary.json").read_text())
        (path / "summary.json").unlink()
        keys = ("task", "controller", "algorithm", "seed", "total_frames", "criterion")
        (path / "config.yaml").write_text("".join(f"{k}: {summary[k]}\n" for k in keys))
    runs = [load_run(cell / f"seed{s}", 100) for s in range(3)]
    assert not any(run.complete for run in runs)
    text = holds.holds_markdown({cell: runs}, 0.3)
    rows = [line for line in text.splitlines() if line.startswith("| ")][1:]
    assert [row.split(" | ")[-1].removesuffix(" |") for row in rows] == ["so far", "no", "not yet"]
    assert "2 of 3 seeds reached the criterion, 1 held it (3 still running" in text


def test_the_committed_holds_are_what_the_committed_records_give(tmp_path, monkeypatch):
    """docs/results/sac_peg_fall/holds.md, byte for byte, from the cell's and the row's
    committed records (the command in sac_peg_fall/commands.sh)."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    committed = root / "docs" / "results" / "sac_peg_fall" / "holds.md"
    out = tmp_path / "holds.md"
    holds.main([
        "docs/results/reproduction/sac/peg_insertion/joint_pd",
        "docs/results/sac_peg_fall/sac_peg_bootstrap/sac/peg_insertion/joint_pd",
        "--floor", "0.3", "--out", str(out),
    ])  # fmt: skip
    assert out.read_text() == committed.read_text()
