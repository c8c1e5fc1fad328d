"""A new learner's row beside the study's learners (`torchrl_actionspaces.analysis.learners`):
the lead and the fastest action spaces against hand counts, the second study's cell in
place of the first's, and the command's files and refusals."""

import json
from pathlib import Path

import pytest
from test_paper import record

from torchrl_actionspaces.analysis import learners

CONTROLLERS = ("impedance", "inverse_dynamics", "joint_pd", "torque")


def studies(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Hammering. The row (TD3, 250k): impedance at 10k-50k, inverse dynamics at
    200k-240k, joint PD never, torque as impedance. The first study (PPO, 1M): impedance
    at 100k, the others never; the second study has PPO's joint PD, at 300k."""
    row, first, second = tmp_path / "row", tmp_path / "first", tmp_path / "second"
    for seed in range(5):
        fast = 10_000 * (seed + 1)
        for controller, steps in zip(CONTROLLERS, (fast, 190_000 + fast, None, fast), strict=True):
            record(row, f"td3/hammer/{controller}", seed, 250_000, steps)
            record(first, f"ppo/hammer/{controller}", seed, 1_000_000,
                   100_000 if controller == "impedance" else None)  # fmt: skip
        record(second, "ppo/hammer/joint_pd", seed, 1_000_000, 300_000)
    return row, first, second


def test_the_lead_and_the_fastest_against_hand_counts(tmp_path):
    """TD3's impedance against each other action space, over the 25 seed pairs: inverse
    dynamics is slower in every pair (1), joint PD never reaches (1), torque has the same
    five values (10 pairs faster, 5 tied: 12.5 / 25 = 0.5); the lead is their mean, 2.5 / 3.
    Fastest or level: torque's interval is impedance's; inverse dynamics' (within
    200k-240k) lies above impedance's (within 10k-50k). PPO: impedance at 100k is faster
    than the second study's joint PD (300k) and the never-reaching others: lead 1."""
    table, new, from_second = learners.learners_table(*studies(tmp_path), [0, 1, 2, 3, 4])
    assert new == ["td3"] and table.algorithms == ["ppo", "td3"]
    assert from_second == {("ppo", "hammer", "joint_pd")}
    assert table.cells["ppo", "hammer", "joint_pd"].median == 300_000
    point, (low, high) = learners.lead(table, "td3", "impedance", ["hammer"])
    assert point == pytest.approx(2.5 / 3)
    assert low <= point <= high
    assert learners.lead(table, "ppo", "impedance", ["hammer"])[0] == 1.0
    assert learners.fastest(table, "td3", "hammer") == ["impedance", "torque"]
    assert learners.fastest(table, "ppo", "hammer") == ["impedance"]


def test_the_command_writes_the_table_and_the_figures(tmp_path):
    row, first, second = studies(tmp_path)
    out = tmp_path / "out"
    args = [str(row), "--first", str(first), "--second", str(second), "--out", str(out)]
    assert learners.main(args) == 0
    text = (out / "learners.md").read_text()
    assert text.startswith("# TD3 beside the study's learners")
    assert (
        "| PPO, hammering | 0.10 [0.10, 0.10] 5/5 | * (0/5 within 1) | "
        "0.30 [0.30, 0.30] 5/5† | * (0/5 within 1) | impedance |"
    ) in text
    assert "| TD3 | 0.83 [" in text and "Not yet" not in text
    summary = (out / "summary.md").read_text()
    assert summary.startswith("|  | impedance | inverse dynamics | joint PD | torque | fastest")
    assert "| TD3, hammering | 0.03 [" in summary
    assert summary.splitlines()[2].endswith(" | * (0/5 within 0.25) | 0.03 [0.01, 0.05] 5/5 | "
                                            "impedance; impedance, torque |")  # fmt: skip
    assert "over hammering): TD3 0.83 [" in summary and "PPO 1.00 [1.00, 1.00]." in summary
    assert (out / "learners.png").stat().st_size > 0 and (out / "learners.pdf").exists()


def test_the_cost_sums_each_cells_longest_seed(tmp_path):
    """Seed s of a TD3 cell trained for 100 * (s + 1) s (stopping one by one, the last
    seed's wall time covers the cell's processes): 500 s per cell, 4 cells, 2,000 s =
    0.6 hours. A run without its wall time leaves the cost out."""
    row, first, second = studies(tmp_path)
    for path in row.rglob("summary.json"):
        summary = json.loads(path.read_text())
        path.write_text(json.dumps({**summary, "wall_time_s": 100.0 * (summary["seed"] + 1)}))
    table, new, _ = learners.learners_table(row, first, second, [0, 1, 2, 3, 4])
    assert learners.cost_text(table, "td3").startswith(
        "TD3's cost: 0.6 core-hours over its 4 cells"
    )
    assert learners.cost_text(table, "ppo") is None


def test_the_command_refuses_an_unknown_action_space_and_a_row_without_a_new_learner(
    tmp_path, capsys
):
    row, first, second = studies(tmp_path)
    common = ["--first", str(first), "--second", str(second), "--out", str(tmp_path / "o")]
    with pytest.raises(SystemExit):
        learners.main([str(row), *common, "--controller", "impedence"])
    assert "unknown controller 'impedence'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        learners.main([str(first), *common])
    assert "holds no learner that the first study does not" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        learners.main([str(tmp_path / "empty"), *common])
    assert "no runs under" in capsys.readouterr().err


def test_the_committed_table_is_what_the_committed_records_give(tmp_path, monkeypatch):
    """The learners page's command gives the committed learners.md byte for byte, and the
    page shows the command and the figure."""
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    out = tmp_path / "analysis"
    row = "docs/results/learners/row"
    args = [row, "--first", "docs/results/study", "--second", "docs/results/reproduction"]
    assert learners.main([*args, "--out", str(out)]) == 0
    committed = root / "docs" / "results" / "learners" / "analysis"
    for name in ("learners.md", "summary.md"):
        assert (out / name).read_text() == (committed / name).read_text(), name
    page = (root / "docs" / "results" / "learners" / "README.md").read_text()
    assert "python -m torchrl_actionspaces.analysis.learners docs/results/learners/row \\\n" in page
    assert "](analysis/learners.png)" in page and (committed / "learners.pdf").exists()
