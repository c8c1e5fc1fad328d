"""The committed study (docs/results/study): its table is what the analysis makes of the
committed runs, the results page shows that table, and every one of the 120 runs is
accounted for: reached the criterion, used its whole budget, or listed as missing."""

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis import report, results, tables
from torchrl_actionspaces.study import STUDY_FIRST_PASS
from torchrl_actionspaces.training import profiles

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
STUDY = RESULTS / "study"
# the study's expected runs, as the results page's command gives them
EXPECTED = [
    "--algorithms",
    "ppo,sac",
    "--tasks",
    "peg_insertion,hammer,pushing",
    "--controllers",
    "impedance,inverse_dynamics,joint_pd,torque",
    "--seeds",
    "0-4",
]
COMMAND = (
    "python -m torchrl_actionspaces.analysis docs/results/study --out docs/results/study/analysis"
)


def test_the_committed_tables_are_what_the_committed_runs_give(tmp_path, monkeypatch):
    """The page's regeneration command, run here, writes the committed table.md,
    table.tex and aggregate.md byte for byte."""
    monkeypatch.chdir(ROOT)
    assert report.main(["docs/results/study", "--out", str(tmp_path), *EXPECTED]) == 0
    for name in ("table.md", "table.tex", "aggregate.md"):
        assert (tmp_path / name).read_text() == (STUDY / "analysis" / name).read_text(), name
    settings = profiles.profile_markdown(
        "released",
        ["ppo", "sac"],
        ["peg_insertion", "hammer", "pushing"],
        ["impedance", "inverse_dynamics", "joint_pd", "torque"],
    )
    assert settings == (STUDY / "settings.md").read_text()


def test_the_results_page_shows_the_committed_table_and_its_command():
    """The page shows table.md and aggregate.md but aggregate.md's rank tables and per-cell
    cost, which it links to, and the third learner's summary (docs/results/update_page.py)."""
    page = (RESULTS / "README.md").read_text()
    assert COMMAND in page and " ".join(EXPECTED[:2]) in page
    cost = "## Runs: cost and unstable episodes"
    assert "(study/analysis/aggregate.md#runs-cost-and-unstable-episodes)" in page
    for name in ("table.md", "aggregate.md"):
        text = (STUDY / "analysis" / name).read_text()
        rows = [
            line
            for line in text.split(cost)[0].splitlines()
            if line.startswith("|") or line.startswith("- ")
        ]
        ranks = []
        if name == "aggregate.md":  # each rank table: from its header to the blank line
            tables = text.split(cost)[0].split("\n\n")
            ranks = [r for t in tables if t.startswith("| controller |") for r in t.splitlines()]
            assert len(ranks) == 12 and not any(row in page for row in ranks[2::6])
        missing = [
            row
            for row in rows
            if row not in page and not row.startswith("- missing") and row not in ranks
        ]
        assert rows and not missing, missing[:3]
    summary = (RESULTS / "learners" / "analysis" / "summary.md").read_text().strip()
    assert f"<!-- learners -->\n{summary}\n<!-- /learners -->" in page
    for figure in ("curves.png", "curves.pdf", "profiles.png", "profiles.pdf"):
        assert (STUDY / "analysis" / figure).stat().st_size > 10_000, figure


def test_every_run_is_accounted_for():
    """Each of the 120 runs is committed and reached the criterion or used its whole
    budget (PPO 1M, SAC 500k or its first pass's 150k, profile=released), or is listed
    as missing in the table's notes; nothing but small text files (the environment lock
    among them), figures and the policies' short clips is committed."""
    runs, unreadable = results.find_runs([STUDY])
    assert not unreadable
    table = tables.make_table(
        runs,
        ["ppo", "sac"],
        ["peg_insertion", "hammer", "pushing"],
        ["impedance", "inverse_dynamics", "joint_pd", "torque"],
        [0, 1, 2, 3, 4],
    )
    committed = {run.key: run for run in table.runs}
    for run in committed.values():
        summary = json.loads((run.path / "summary.json").read_text())
        assert summary["stop_reason"] in ("criterion", "budget"), run.name
        # SAC's first pass (the results page's "How it was run") ends at 150k, the second at 500k
        frames = registry.algorithm(run.algorithm).study_frames
        budgets = {frames, STUDY_FIRST_PASS.get(run.algorithm)} - {None}
        assert summary["total_frames"] in budgets, run.name
        if summary["stop_reason"] == "budget":
            assert run.frames >= summary["total_frames"], run.name
        else:
            assert run.steps_to_criterion == summary["steps_to_criterion"] is not None
        config = (run.path / "config.yaml").read_text()
        assert "profile: released" in config and "stop_at_criterion: true" in config
    missing = {note.removeprefix("missing: ") for note in table.notes if note.startswith("missing")}
    assert len(committed) + len(missing) == 120
    assert all(note.startswith("missing: ") for note in table.notes), table.notes
    files = [path for path in STUDY.rglob("*") if path.is_file()]
    small = {".yaml", ".json", ".gz", ".npz", ".csv", ".md", ".tex", ".png", ".pdf", ".lock"}
    videos = [path for path in files if path.suffix in (".gif", ".mp4")]
    assert {path.suffix for path in files} - {".gif", ".mp4"} <= small
    # the policies' pictures (docs/make_images.py --study): short clips, under 1 MB each
    assert all(p.parent == STUDY / "videos" and p.stat().st_size < 2**20 for p in videos)


def test_a_study_root_without_the_checkpoints_keeps_the_committed_video_rows(tmp_path):
    """docs/make_images.py --study rebuilds only the rows whose seed-0 checkpoints are
    under its root; the others (their checkpoints went with another machine) keep their
    committed lines, so a root holding none rewrites policies.md as it is."""
    spec = importlib.util.spec_from_file_location("make_images", ROOT / "docs" / "make_images.py")
    make_images = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_images)
    committed = (STUDY / "videos" / "policies.md").read_text()
    make_images.VIDEOS = tmp_path / "videos"
    make_images.VIDEOS.mkdir()
    (make_images.VIDEOS / "policies.md").write_text(committed)
    assert make_images.study_videos(tmp_path / "empty_root") == [make_images.VIDEOS / "policies.md"]
    assert (make_images.VIDEOS / "policies.md").read_text() == committed
    rows = make_images.committed_rows(STUDY / "videos" / "policies.md")
    assert rows["PPO, hammering"].startswith("| PPO, hammering | 1.00 ")
    assert len(rows) == committed.count("\n| ") - 1  # the table's rows, not its header


def test_the_repository_stays_under_64_mb():
    """The limit on the whole history (64 MB: the first study's 49.6 MB plus a budget of
    5 MB per further study), measured as the pack a clone receives: every
    object reachable from a ref, delta-compressed once. How a checkout happens to store
    them does not count: fetched objects can sit loose, each version a full copy (CI's
    checkout once counted 92 MB for a history that packed to 45.6 MB; with the study
    complete it packs to 49.6 MB). Results commits are what grow it."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    pack = subprocess.run(
        ["git", "-C", str(ROOT), "pack-objects", "--revs", "--all", "--stdout", "-q"],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        check=True,
    ).stdout
    size_mb = len(pack) / 1e6
    assert 0 < size_mb < 64, f"{size_mb:.1f} MB"


@pytest.mark.parametrize("study", ["study", "reproduction"])
def test_a_study_folder_holds_only_its_own_cells(study):
    """The tables read a study's folder recursively (`results.find_runs`), and a
    duplicate seed is resolved silently in favour of one of them: a labelled row
    published inside a study's folder would stand in for the study's own cell. Every
    run record under the folder sits at <algorithm>/<task>/<controller>/seed<N>."""
    root = RESULTS / study
    for name in ("summary.json", "episodes.csv", "episodes.npz", "episodes.csv.gz"):
        for path in root.rglob(name):
            algorithm, task, controller, seed = path.parent.relative_to(root).parts
            assert registry.algorithm(algorithm) and registry.task(task)
            assert registry.controller(controller) and seed.startswith("seed"), path
