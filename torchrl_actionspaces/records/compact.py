"""The compact record of a published run: what the tables and curves read, a few KB.

A run directory under the sweep's root holds every episode (`episodes.csv`); the
published copy of a seed from the second study on holds instead:

- `config.yaml` and `summary.json` as the recipe wrote them, the summary with
  `steps_to_criterion_by_window` ({"100": steps or null, "500": ...}): the tables;
- `curve.csv`: the rolling score over each window of the summary, thinned to one row per
  `CURVE_BIN_STEPS` environment steps (the last episode ending in each bin), plus the
  rows of the episodes at which a window first reached the criterion and the last
  episode: the curves. Columns `end_step,rolling_<window>...`; a cell is empty before
  that window is full.

Episode logs and CSV training logs stay under the root; nothing here is needed to
regenerate a table.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from torchrl_actionspaces.records import episodes

CURVE = "curve.csv"
CURVE_BIN_STEPS = 10_000


def rolling_mean(scores: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` scores at each episode; NaN before the first full one."""
    out = np.full(len(scores), np.nan)
    if len(scores) >= window:
        cumulative = np.concatenate([[0.0], np.cumsum(scores)])
        out[window - 1 :] = (cumulative[window:] - cumulative[:-window]) / window
    return out


def curve_rows(
    end_steps: np.ndarray, scores: np.ndarray, windows: list[int], criterion: float
) -> list[int]:
    """Indices of the episodes `curve.csv` keeps: the last in each `CURVE_BIN_STEPS` bin,
    the episode at which each window's rolling score first reached the criterion (the
    measurement's own episode: others may end at the same step), and the last episode."""
    if not len(end_steps):
        return []
    bins = end_steps // CURVE_BIN_STEPS
    keep = set(np.flatnonzero(np.append(bins[1:] != bins[:-1], True)).tolist())
    for window in windows:
        reached = np.flatnonzero(rolling_mean(scores, window) >= criterion - 1e-12)
        if reached.size:
            keep.add(int(reached[0]))
    return sorted(keep)


def write_curve(
    seed_dir: Path, end_steps: np.ndarray, scores: np.ndarray, windows: list[int], criterion: float
) -> None:
    """Write `seed_dir/curve.csv` from a run's episodes (rolling scores as float32
    decimals: the precision of the scores themselves)."""
    rolling = [rolling_mean(scores, w) for w in windows]
    lines = [",".join(["end_step", *(f"rolling_{w}" for w in windows)])]
    for i in curve_rows(end_steps, scores, windows, criterion):
        cells = ["" if np.isnan(r[i]) else repr(float(np.float32(r[i]))) for r in rolling]
        lines.append(",".join([str(int(end_steps[i])), *cells]))
    episodes.write_atomic(seed_dir / CURVE, ("\n".join(lines) + "\n").encode())


def read_curve(seed_dir: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{window: (end steps, rolling score)} of a compact record, rows before a full
    window left out; empty when there is no curve.csv."""
    path = seed_dir / CURVE
    if not path.exists():
        return {}
    header, *rows = path.read_text().split()
    columns = header.split(",")
    cells = [row.split(",") for row in rows]
    out = {}
    for j, name in enumerate(columns[1:], start=1):
        kept = [(int(c[0]), float(c[j])) for c in cells if c[j]]
        steps, values = (np.array(v) for v in zip(*kept, strict=True)) if kept else ([], [])
        out[int(name.removeprefix("rolling_"))] = (
            np.asarray(steps, dtype=np.int64),
            np.asarray(values, dtype=np.float64),
        )
    return out


def compact_published(seed_dir: Path) -> None:
    """Turn a published seed directory (any earlier format) into its compact record, in
    place: `curve.csv` over the summary's windows, the summary's
    `steps_to_criterion_by_window` filled in from the episodes where it is missing, then
    the episode file and the CSV logs removed. The episodes are read before anything is
    written; a directory without them is left as it is."""
    end_steps, scores = episodes.read_episodes(seed_dir)
    if not len(end_steps):
        return
    summary_path = seed_dir / "summary.json"
    summary = json.loads(summary_path.read_text())
    by_window = summary.get("steps_to_criterion_by_window") or {
        str(summary["window"]): summary["steps_to_criterion"]
    }
    windows = [int(w) for w in by_window]
    write_curve(seed_dir, end_steps, scores, windows, float(summary["criterion"]))
    if "steps_to_criterion_by_window" not in summary:
        summary["steps_to_criterion_by_window"] = by_window
        episodes.write_atomic(summary_path, (json.dumps(summary, indent=2)).encode())
    for path in [seed_dir / name for name in episodes.NAMES]:
        path.unlink(missing_ok=True)
    for log in sorted(seed_dir.glob("*/scalars/*.csv")):
        log.unlink()
    for folder in sorted(seed_dir.glob("*/scalars")):
        folder.rmdir()
        if not any(folder.parent.iterdir()):
            folder.parent.rmdir()

