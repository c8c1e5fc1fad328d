"""Compact records (compact.py): a published seed reduced to its summary and a thinned
curve still gives the same table, and its curve follows the full one."""

import shutil
from pathlib import Path

import numpy as np

from torchrl_actionspaces.analysis.results import find_runs, load_run
from torchrl_actionspaces.analysis.tables import make_table, table_markdown
from torchrl_actionspaces.records import compact

STUDY = Path(__file__).resolve().parents[1] / "docs" / "results" / "study"
CELLS = ["ppo/hammer/joint_pd", "sac/pushing/impedance"]  # reached by every seed; by none


def _copy(tmp_path: Path) -> tuple[Path, Path]:
    full, small = tmp_path / "full", tmp_path / "compact"
    for cell in CELLS:
        shutil.copytree(STUDY / cell, full / cell)
        shutil.copytree(STUDY / cell, small / cell)
    for seed_dir in sorted(small.glob("*/*/*/seed*")):
        compact.compact_published(seed_dir)
    return full, small


def test_compact_records_give_the_same_table_in_a_few_kb(tmp_path):
    """Ten seeds (one cell that reached the criterion, one that did not): the table from
    the compact records equals the one from the full published runs, byte for byte, and
    each compact seed directory is under 12 KB with no episode file or log left."""
    full, small = _copy(tmp_path)
    tables = [table_markdown(make_table(find_runs([root])[0])) for root in (full, small)]
    assert tables[0] == tables[1]
    for seed_dir in sorted(small.glob("*/*/*/seed*")):
        names = sorted(p.name for p in seed_dir.rglob("*") if p.is_file())
        assert names == ["config.yaml", "curve.csv", "summary.json"], names
        assert sum((seed_dir / n).stat().st_size for n in names) < 12_000


def test_compact_curve_is_the_full_rolling_score_at_its_rows(tmp_path):
    """Every row of curve.csv is the full run's rolling score at one of the episodes that
    ended at its step (float32 precision), rows are at most one 10,000-step bin apart,
    the episode at which the criterion was first reached is kept (its value at least the
    criterion), and the last row is the run's last episode."""
    full, small = _copy(tmp_path)
    for seed_dir in sorted(small.glob("*/*/*/seed*")):
        reference = load_run(full / seed_dir.relative_to(small))
        run = load_run(seed_dir)
        steps, rolling = run.rolling()
        full_steps, full_rolling = reference.rolling()
        for step, value in zip(steps, rolling, strict=True):
            at_step = full_rolling[full_steps == step]
            assert np.isclose(at_step, value, rtol=1e-6).any(), (step, value)
        assert np.diff(steps // compact.CURVE_BIN_STEPS).max() <= 1
        assert steps[-1] == reference.end_steps[-1]
        if reference.steps_to_criterion is not None:
            crossing = rolling[steps == reference.steps_to_criterion]
            assert (crossing >= 0.8 - 1e-6).any()
            assert run.steps_to_criterion == reference.steps_to_criterion
