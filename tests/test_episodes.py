"""The per-episode log's formats: a run's episodes.csv and the published episodes.npz
read back to the same numbers."""

from __future__ import annotations

import gzip
import io
import zipfile

import numpy as np
import pytest

from torchrl_actionspaces.records import episodes
from torchrl_actionspaces.records.episodes import read_episodes

VALUES = np.float32([0.1, 1 / 3, -2.5e-7, 0.8, np.nan]).astype(np.float64)


def csv_text(values: np.ndarray = VALUES) -> str:
    """An episodes.csv as a recipe writes it: float32 values as float64 reprs."""
    rows = (f"{10 * (i + 1)},{v!r},{-v!r}\n" for i, v in enumerate(values.tolist()))
    return "end_step,score,return\n" + "".join(rows)


def test_published_npz_reads_back_exactly_and_is_deterministic(tmp_path):
    """The published end_step and score are the run's values bit for bit (0.1f, not
    0.1), a NaN included, and read_episodes gives the run's own float64 numbers from
    either; writing again gives the same bytes (no timestamps in the archive)."""
    text = csv_text()
    assert "0.10000000149011612" in text
    run, published = tmp_path / "run", tmp_path / "published"
    run.mkdir(), published.mkdir()
    (run / "episodes.csv").write_text(text)
    episodes.write_npz(text, published / "episodes.npz")
    with np.load(published / "episodes.npz") as columns:
        assert sorted(columns) == ["end_step_delta", "score"]
        assert columns["score"].dtype == np.float32
        assert columns["end_step_delta"].dtype == np.int64
        assert columns["end_step_delta"].tolist() == [10, 10, 10, 10, 10]
        assert np.array_equal(columns["score"], VALUES.astype(np.float32), equal_nan=True)
    for own, copy in zip(read_episodes(run), read_episodes(published), strict=True):
        assert np.array_equal(own, copy, equal_nan=True)
    assert np.array_equal(read_episodes(published)[1], VALUES, equal_nan=True)
    assert read_episodes(published)[0].tolist() == [10, 20, 30, 40, 50]
    before = (published / "episodes.npz").read_bytes()
    episodes.write_npz(text, published / "episodes.npz")
    assert (published / "episodes.npz").read_bytes() == before


def test_npz_is_smaller_than_the_gzipped_csv_it_replaces(tmp_path):
    """The reason for the format: a PPO run's 30k episodes of noisy scores take under
    40% of the bytes of the shortest-decimal CSV (with returns) gzipped at level 9."""
    rng = np.random.default_rng(0)
    n = 30_000
    steps = np.repeat(np.arange(1, n // 16 + 1) * 480, 16)[:n]
    scores = np.clip(rng.normal(0.3, 0.2, n), 0, 1).astype(np.float32)
    returns = rng.normal(-2, 1, n).astype(np.float32)
    text = "end_step,score,return\n" + "".join(
        f"{s},{c},{r}\n" for s, c, r in zip(steps, scores, returns, strict=True)
    )
    episodes.write_npz(text, tmp_path / "episodes.npz")
    gz = gzip.compress(text.encode(), compresslevel=9)
    assert (tmp_path / "episodes.npz").stat().st_size < 0.4 * len(gz)


def test_the_end_steps_stored_as_increments_cost_almost_nothing(tmp_path):
    """A SAC run's 25k episodes (20 steps each, 1 env) of noisy float32 scores: stored as
    increments (a constant 20), the end steps add under 1 kB to the scores' own bytes;
    stored as themselves they would add over 15 kB (on the study's runs, 17 of SAC
    hammering joint PD seed 0's 62 kB)."""
    rng = np.random.default_rng(0)
    n = 25_000
    steps = np.arange(1, n + 1) * 20
    scores = np.clip(rng.normal(0.1, 0.1, n), 0, 1).astype(np.float32)
    text = "end_step,score,return\n" + "".join(
        f"{s},{c},0.0\n" for s, c in zip(steps, scores, strict=True)
    )
    episodes.write_npz(text, tmp_path / "episodes.npz")

    def archive(path, members):  # an npz as write_npz makes it, of the given members
        with zipfile.ZipFile(path, "w") as zipped:
            for name, array in members:
                member = io.BytesIO()
                np.lib.format.write_array(member, array)
                zipped.writestr(f"{name}.npy", member.getvalue(), compress_type=zipfile.ZIP_LZMA)
        return path.stat().st_size

    scores_alone = archive(tmp_path / "scores.npz", [("score", scores)])
    as_end_steps = archive(
        tmp_path / "end_steps.npz", [("end_step", steps.astype(np.int64)), ("score", scores)]
    )
    assert (tmp_path / "episodes.npz").stat().st_size - scores_alone < 1_000
    assert as_end_steps - scores_alone > 15_000
    assert read_episodes(tmp_path)[0].tolist() == steps.tolist()


def test_bad_episode_logs_are_refused_not_rounded(tmp_path):
    """A value that is not a float32 number, a ragged row, a wrong header or two formats
    in one directory raise, and a refused text leaves the published file as it was."""
    episodes.write_npz(csv_text(), tmp_path / "episodes.npz")
    before = (tmp_path / "episodes.npz").read_bytes()
    not_float32 = "end_step,score,return\n10,0.123456789012345,0.0\n"  # 15 digits, float64
    with pytest.raises(ValueError, match="not a float32"):
        episodes.write_npz(not_float32, tmp_path / "episodes.npz")
    assert (tmp_path / "episodes.npz").read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["episodes.npz"]  # no temporary left
    with pytest.raises(ValueError, match="row 2 has not 3 fields"):
        episodes.parse_csv("end_step,score,return\n10,0.5,0.0\n20,0.5\n")
    with pytest.raises(ValueError, match="header"):
        episodes.parse_csv("step,score,return\n10,0.5,0.0\n")
    (tmp_path / "episodes.csv").write_text(csv_text())
    with pytest.raises(ValueError, match="episodes.csv and episodes.npz"):
        read_episodes(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert [len(a) for a in read_episodes(empty)] == [0, 0]
    episodes.write_npz("end_step,score,return\n", empty / "episodes.npz")
    assert [len(a) for a in read_episodes(empty)] == [0, 0]
