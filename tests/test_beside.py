"""The second study's table beside the first (`torchrl_actionspaces.analysis.beside`): per cell the
corrections that apply, both studies' medians and the seeds at the criterion, and the
committed table is what the committed records give."""

import json
from pathlib import Path

from torchrl_actionspaces.analysis import beside

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
COMMITTED = RESULTS / "reproduction" / "analysis" / "beside.md"


def record(root: Path, cell: str, seed: int, budget: int, **reached: int | None) -> None:
    """A compact seed record: summary.json with steps to criterion per window."""
    algorithm, task, controller = cell.split("/")
    path = root / cell / f"seed{seed}"
    path.mkdir(parents=True)
    by_window = {window.removeprefix("w"): steps for window, steps in reached.items()}
    summary = {
        "task": task,
        "controller": controller,
        "algorithm": algorithm,
        "seed": seed,
        "frames": budget,
        "total_frames": budget,
        "complete": True,
        "steps_to_criterion": by_window["100"],
        "window": 100,
        "criterion": 0.8,
        "steps_to_criterion_by_window": by_window,
    }
    (path / "summary.json").write_text(json.dumps(summary))


def test_each_cell_shows_what_changed_and_both_studies(tmp_path):
    """Three of five seeds at the criterion make a finite median; the 500-episode column
    reads the summaries' own measurement; the budget change and the cell's corrections
    are named, and the measurement-only window_500 is not."""
    first, second = tmp_path / "first", tmp_path / "second"
    for seed in range(5):
        record(first, "sac/hammer/joint_pd", seed, 500_000, w100=None)
        steps = [100_000, 200_000, 300_000, None, None][seed]
        late = None if steps is None or seed == 2 else steps + 50_000
        record(second, "sac/hammer/joint_pd", seed, 1_000_000, w100=steps, w500=late)
    grid, text = beside.beside(second, first).split("\n\n", 1)
    (row,) = [line for line in text.splitlines() if line.startswith("| SAC, hammering")]
    grid_rows = {line.split(" | ")[0]: line.split(" | ")[1:] for line in grid.splitlines()}
    assert grid_rows["| SAC, hammering"][2].startswith("0.30 [")  # joint PD
    assert grid_rows["| SAC, pushing"] == ["running"] * 3 + ["running |"]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "`sac_hammer_joint_pd_bound`, budget 0.5M -> 1M"
    assert cells[2:4] == ["not reached within 0.5 (5)", "0/5"]
    assert cells[4].startswith("0.30 [") and cells[5] == "3/5"
    assert cells[6] == "not reached within 1 (5)" and cells[7] == "2/5"
    assert "1 of these 1 cells reach" in text


def test_only_the_second_studys_own_runs_are_listed_as_missing(tmp_path):
    """The table spans every algorithm x task x controller its runs hold; a seed of a
    cell outside the study (PPO hammering) is not one of its missing runs."""
    first, second = tmp_path / "first", tmp_path / "second"
    for seed in range(4):
        record(second, "sac/pushing/torque", seed, 1_000_000, w100=None, w500=None)
    record(second, "ppo/hammer/impedance", 0, 1_000_000, w100=None, w500=None)
    record(first, "sac/pushing/torque", 0, 500_000, w100=None)
    text = beside.beside(second, first, seeds=[0, 1, 2, 3, 4])
    prefix = "- missing: "
    missing = {line[len(prefix) :] for line in text.splitlines() if line.startswith(prefix)}
    assert "sac/pushing/torque/seed4" in missing
    assert {"ppo/pushing/torque/seed0", "sac/pushing/impedance/seed3"} <= missing
    assert not any(name.startswith(("ppo/hammer/", "sac/hammer/impedance")) for name in missing)


def test_the_command_writes_the_curves_beside_the_table_unless_told_not_to(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    for seed in range(5):
        record(first, "sac/hammer/joint_pd", seed, 500_000, w100=None)
        record(second, "sac/hammer/joint_pd", seed, 1_000_000, w100=90_000, w500=None)
    out = tmp_path / "out" / "beside.md"
    args = [str(second), "--first", str(first), "--out", str(out)]
    assert beside.main([*args, "--no-figures"]) == 0
    assert out.exists() and not out.with_suffix(".png").exists()
    assert beside.main(args) == 0
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert out.with_suffix(".pdf").read_bytes().startswith(b"%PDF")


def test_a_pushing_cell_names_its_two_corrections():
    assert beside.changes("ppo", "pushing", "torque", beside.Cell(), beside.Cell()) == (
        "`pushing_observation`, `pushing_ppo_entropy`"
    )
    assert beside.changes("sac", "pushing", "torque", beside.Cell(), beside.Cell()) == (
        "`pushing_observation`"
    )


def test_the_committed_table_is_what_the_committed_records_give(monkeypatch):
    """The reproduction page's command gives the committed beside.md byte for byte, and
    the page shows it (the results page shows the second study's cells beside the paper's:
    tests/test_paper.py)."""
    monkeypatch.chdir(ROOT)
    text = beside.beside(
        Path("docs/results/reproduction"), Path("docs/results/study"), [0, 1, 2, 3, 4]
    )
    assert text == COMMITTED.read_text()
    page = (RESULTS / "reproduction" / "README.md").read_text()
    assert all(line in page for line in text.splitlines() if line.startswith("|"))
    grid = text.split("\n\n")[0]
    assert grid.startswith("|  | impedance") and grid in page
    assert "![learning curves beside the first study](analysis/beside.png)" in page
    for figure in ("beside.png", "beside.pdf"):
        assert (COMMITTED.parent / figure).stat().st_size > 10_000, figure
