"""Whether runs that reached the criterion held it: per seed, the first crossing of the
criterion over a window, the lowest rolling score from there to the run's end, and
whether that stays at or above a floor.

    python -m torchrl_actionspaces.analysis.holds \
        docs/results/reproduction/sac/peg_insertion/joint_pd \
        docs/results/sac_peg_fall/sac_peg_bootstrap/sac/peg_insertion/joint_pd \
        --floor 0.3 --out docs/results/sac_peg_fall/holds.md

Read on the compact record's curve (`records.compact`: the rolling score at the last
episode of every 10,000 steps, at each window's first crossing and at the last episode),
so a run with its episodes and its compact record read the same. A seed holds when it
reached the criterion and its rolling score never falls below the floor after its first
crossing, to the end of its run. A run still going (no complete summary: a snapshot of
a running seed) is read to its last episode: a fall is final, a hold or a crossing not
yet made only so far.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_actionspaces.analysis.results import RunResult, find_runs, shown
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.records.compact import curve_rows


@dataclass
class Hold:
    """One seed after its first crossing (steps; None where it never crossed)."""

    seed: int
    crossing: int | None
    lowest: float | None  # the lowest rolling score from the crossing on
    lowest_at: int | None
    last: float  # the rolling score at the run's last episode
    frames: int
    holds: bool
    complete: bool  # False: the run goes on, so a hold is a hold so far


def curve(run: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """The compact curve of `run` over its window: (end steps, rolling score)."""
    if len(run.scores):
        steps, rolling = run.rolling()
        offset = run.window - 1  # rolling() starts at the first full window
        rows = [
            i - offset for i in curve_rows(run.end_steps, run.scores, [run.window], run.criterion)
        ]
        rows = [i for i in rows if i >= 0]
        return steps[rows], rolling[rows].astype(np.float32).astype(np.float64)  # as stored
    if run.window not in run.curves:
        raise InputError(f"{shown(run.path)} has no curve over {run.window} episodes")
    return run.curves[run.window]


def hold(run: RunResult, floor: float) -> Hold:
    """Whether `run` held the criterion above `floor` after its first crossing."""
    steps, rolling = curve(run)
    crossed = np.flatnonzero(rolling >= run.criterion - 1e-12)
    last = float(rolling[-1]) if len(rolling) else float("nan")
    if not crossed.size:
        return Hold(run.seed, None, None, None, last, run.frames, False, run.complete)
    after = rolling[crossed[0] :]
    low = int(np.argmin(after))
    return Hold(
        run.seed,
        int(steps[crossed[0]]),
        float(after[low]),
        int(steps[crossed[0] + low]),
        last,
        run.frames,
        bool(after[low] >= floor),
        run.complete,
    )


def holds_markdown(runs: dict[Path, list[RunResult]], floor: float) -> str:
    """A table per run folder: each seed's crossing, lowest score after it and whether it
    holds, then the count."""
    lines = []
    for folder, group in runs.items():
        window = group[0].window
        lines += [
            f"`{shown(folder)}`, over {window} episodes, floor {floor:g}:",
            "",
            "| seed | first crossing | lowest after it (at) | last (at) | holds |",
            "|---|---|---|---|---|",
        ]
        held = [hold(run, floor) for run in sorted(group, key=lambda r: r.seed)]
        for h in held:
            crossing = "-" if h.crossing is None else f"{h.crossing:,}"
            lowest = "-" if h.lowest is None else f"{h.lowest:.2f} ({h.lowest_at:,})"
            if h.holds:
                yes = "yes" if h.complete else "so far"
            else:  # a fall is final; a running seed that has not crossed may yet
                yes = "not yet" if h.crossing is None and not h.complete else "no"
            lines.append(
                f"| {h.seed} | {crossing} | {lowest} | {h.last:.2f} ({h.frames:,}) | {yes} |"
            )
        count = sum(h.crossing is not None for h in held)
        going = [h for h in held if not h.complete]
        lines += [
            "",
            f"{count} of {len(held)} seeds reached the criterion, "
            f"{sum(h.holds for h in held)} held it"
            + (
                f" ({len(going)} still running, read to their last episode: a fall is "
                "final, a crossing or a hold so far only)."
                if going
                else "."
            ),
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis.holds", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("folders", type=Path, nargs="+", help="one cell's seeds each")
    parser.add_argument("--floor", type=float, required=True, help="the score a hold stays at")
    parser.add_argument("--window", type=int, default=100, help="episodes in the rolling score")
    parser.add_argument("--out", type=Path, help="the markdown file to write")
    args = parser.parse_args(argv)
    try:
        runs = {}
        for folder in args.folders:
            found, unreadable = find_runs([folder], args.window)
            if unreadable or not found:
                raise InputError("; ".join(unreadable) or f"no runs under {folder}")
            runs[folder] = found
        text = holds_markdown(runs, args.floor)
    except InputError as error:
        parser.error(str(error))
    print(text, end="")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
