"""A run's per-episode log, as the recipe writes it and as it is published.

A recipe writes `episodes.csv`: one row per finished episode, `end_step` (environment
steps of its agent when it ended), `score` (the task metric) and `return`. The scores
and returns are float32 values (the env's), written as float64 decimals.

A published run (`study.publish.publish_seed`) holds `episodes.npz` instead: what the analysis
measures, per episode, as arrays, losslessly, each LZMA-compressed: `score` (float32)
and `end_step_delta` (int64: end_step minus the previous episode's, the first one's
own), whose cumulative sum is `end_step` (an end step itself costs LZMA about a byte per
episode, its increments, mostly one episode length, almost nothing). The return stays
in the run directory under the sweep's root (the published CSV log `episode_reward.csv`
has its curve): it is most of the bytes (a score of 0 or 1 compresses to almost nothing,
a return never does) and no result reads it. Every committed run is in one of these
two formats. Any numpy reads the published file:

    columns = np.load("episodes.npz")
    end_step, score = np.cumsum(columns["end_step_delta"]), columns["score"]
"""

from __future__ import annotations

import io
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

COLUMNS = ("end_step", "score", "return")  # of episodes.csv
PUBLISHED_COLUMNS = ("end_step_delta", "score")
PUBLISHED = "episodes.npz"
NAMES = ("episodes.csv", PUBLISHED)  # the files that hold a run's episodes


def parse_csv(text: str) -> dict[str, np.ndarray]:
    """The columns of an episodes.csv text. Lossless: a score or return must be a float32
    value, written as its exact decimal (a float64 repr) or its shortest one; anything
    else, or a row without 3 fields, raises ValueError rather than being rounded."""
    header, *lines = text.splitlines()
    if header.split(",") != list(COLUMNS):
        raise ValueError(f"episodes.csv header is {header!r}, not {','.join(COLUMNS)!r}")
    rows = [line.split(",") for line in lines if line]
    ragged = [i for i, row in enumerate(rows) if len(row) != 3]
    if ragged:
        raise ValueError(f"episodes.csv row {ragged[0] + 1} has not 3 fields: {lines[ragged[0]]!r}")
    fields = np.array(rows, dtype=str).reshape(len(rows), 3)
    values = fields[:, 1:]
    numbers = values.astype(np.float32)
    exact = numbers.astype(np.float64) == values.astype(np.float64)
    short = np.array([[str(v) for v in row] for row in numbers], dtype=str).reshape(values.shape)
    if not np.all(exact | (short == values)):
        raise ValueError("episodes.csv holds a score or return that is not a float32 value")
    return {
        "end_step": fields[:, 0].astype(np.int64),
        "score": numbers[:, 0].copy(),
        "return": numbers[:, 1].copy(),
    }


def write_npz(text: str, path: Path) -> None:
    """An episodes.csv text as `episodes.npz` at `path` (`parse_csv`'s end_step as its
    increments, end_step_delta, and score; each a .npy member, LZMA-compressed).
    Deterministic (the same bytes for the same run: no timestamps) and atomic (a reader
    sees the old file or the new one; a text that does not parse raises before `path` is
    touched)."""
    columns = parse_csv(text)
    columns["end_step_delta"] = np.diff(columns["end_step"], prepend=0)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name in PUBLISHED_COLUMNS:
            array = columns[name]
            member = io.BytesIO()
            np.lib.format.write_array(member, array)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            archive.writestr(info, member.getvalue(), compress_type=zipfile.ZIP_LZMA)
    write_atomic(path, buffer.getvalue())


def write_atomic(path: Path, data: bytes) -> None:
    """`data` as the file `path`, atomically: written and synced beside it, then
    renamed over it, so a reader sees the old file or the new one."""
    with tempfile.NamedTemporaryFile(
        dir=path.parent, prefix=path.name + ".", suffix=".tmp", delete=False
    ) as tmp:
        tmp.write(data)
        tmp.flush()
        os.fsync(tmp.fileno())
    try:
        os.replace(tmp.name, path)
    finally:
        if os.path.exists(tmp.name):
            os.unlink(tmp.name)


def read_episodes(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(end_step, score) of a run directory: from its episodes.csv, or its published
    episodes.npz; empty arrays when there is none. Scores are read as float32 and then
    widened, so both formats give the same float64 numbers. A directory with both is
    ambiguous and raises ValueError."""
    present = [name for name in NAMES if (run_dir / name).exists()]
    if len(present) > 1:
        raise ValueError(f"{run_dir} holds {' and '.join(present)}: which is the run's?")
    if not present:
        return np.empty(0, dtype=np.int64), np.empty(0)
    path = run_dir / present[0]
    if path.name == PUBLISHED:
        with np.load(path) as columns:
            end_step, score = np.cumsum(columns["end_step_delta"]), columns["score"]
    else:
        with open(path) as f:
            header = f.readline().strip().split(",")
            rows = [line.split(",") for line in f if line.strip()]
        step, column = header.index("end_step"), header.index("score")
        end_step = np.array([int(row[step]) for row in rows], dtype=np.int64)
        score = np.array([row[column] for row in rows], dtype=np.float32)
    return end_step.astype(np.int64), score.astype(np.float32).astype(np.float64)
