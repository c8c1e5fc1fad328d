"""The compensation trade: per task, what each action space costs in steps to learn and
keeps of its score when the world's joint damping differs from the controllers' model,
with the model-based action spaces built both ways (`compensation=full`, the released
choice, and `rigid_body`).

    python -m torchrl_actionspaces.analysis.compensation STUDY --out DIR

STUDY is the robustness study's folder: `nominal/` and `rigid_body/` (run records),
`evaluations/` (the grid of the nominal actors, for joint damping x2),
`evaluations_damping/` (the nominal actors at joint damping x0.5 and x0.75) and
`evaluations_rigid_body/` (the rigid-body actors on every column). Writes, per task,
`compensation_<task>.md`: a row per action space and compensation with steps to the
criterion (median over seeds [95% bootstrap interval of the median]), the median's
ratio to the same action space's `full` median, the score kept at each damping (mean
over seeds of score / nominal score [95% bootstrap interval of the mean]) and the
episodes unstable at x0.5; and the recommendation its rule gives (compensation.md):
the fastest action space that survives (is not hurt by) joint damping x0.5 and x0.75,
with every survivor whose steps interval overlaps its own. Also
`robustness_rigid_body_<task>.md`, the rigid-body actors' zero-shot table.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_actionspaces.analysis.beside import reached
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.robustness import (
    Relative,
    ratio_text,
    read_evaluations,
    relative_markdown,
    relative_scores,
)
from torchrl_actionspaces.analysis.tables import Cell, make_table
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import MissingInputError
from torchrl_actionspaces.registry import CONTROLLERS, controller_label

DAMPINGS = ("joint damping x0.5", "joint damping x0.75", "joint damping x2")
SURVIVE = DAMPINGS[:2]  # the recommendation's rule: not hurt at either
COMPENSATIONS = {"full": ("nominal", "evaluations", "evaluations_damping"),
                 "rigid_body": ("rigid_body", "evaluations_rigid_body")}  # fmt: skip


@dataclass
class Row:
    """One action space built one way: its steps and what it keeps at each damping."""

    controller: str
    compensation: str
    steps: Cell
    kept: dict[str, tuple[float, float, float, int]]  # mean, low, high, seeds
    unstable: tuple[int, int]  # episodes unstable at x0.5, episodes evaluated

    def survives(self) -> bool:
        """Not hurt (interval below 1) at any of SURVIVE, and evaluated at each."""
        return all(name in self.kept and not self.kept[name][2] < 1 for name in SURVIVE)


def steps_cells(folder: Path) -> dict[tuple[str, str], Cell]:
    """{(task, controller): steps-to-criterion cell} of the run records under `folder`."""
    runs, notes = find_runs([folder])
    if not runs:
        raise MissingInputError(f"no run records under {folder}")
    table = make_table(runs, notes=notes)
    return {(task, controller): cell for (_, task, controller), cell in table.cells.items()}


def load_study(study: Path) -> dict[str, tuple[dict[tuple[str, str], Cell], list[dict]]]:
    """Each compensation present in `study`: its steps-to-criterion cells and every
    evaluation entry of its actors, read once."""
    loaded = {}
    for compensation, (runs, *evaluations) in COMPENSATIONS.items():
        if compensation != "full" and not (study / runs).is_dir():
            continue
        entries = [
            entry
            for folder in evaluations
            if (study / folder).is_dir()
            for entry in read_evaluations(study / folder)
        ]
        loaded[compensation] = (steps_cells(study / runs), entries)
    return loaded


def damping_scores(entries: list[dict], task: str) -> tuple[Relative, dict[str, tuple[int, int]]]:
    """Score kept per (controller, perturbation) of `task` over the evaluation `entries`
    (each relative to its own nominal), and x0.5's unstable episodes per controller:
    (unstable, evaluated)."""
    entries = [e for e in entries if e["task"] == task]
    kept = {k: v for k, v in relative_scores(entries, task).items() if k[1] in DAMPINGS}
    unstable: dict[str, tuple[int, int]] = {}
    for entry in entries:
        result = entry["perturbations"].get(DAMPINGS[0])
        if result is not None:
            count, total = unstable.get(entry["controller"], (0, 0))
            unstable[entry["controller"]] = (
                count + result["unstable_episodes"],
                total + len(result["scores"]),
            )
    return kept, unstable


def trade_rows(loaded: dict[str, tuple[dict, list[dict]]], task: str) -> list[Row]:
    """The task's rows: each action space of the nominal runs with `full`, each of the
    rigid-body runs after it with `rigid_body` (`loaded`: `load_study`'s)."""
    rows = []
    for compensation, (cells, entries) in loaded.items():
        kept, unstable = damping_scores(entries, task)
        for controller in CONTROLLERS:
            if (task, controller) in cells:
                rows.append(
                    Row(
                        controller,
                        compensation,
                        cells[(task, controller)],
                        {n: v for (c, n), v in kept.items() if c == controller},
                        unstable.get(controller, (0, 0)),
                    )
                )
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    return sorted(rows, key=lambda r: (order[r.controller], r.compensation != "full"))


def kept_text(value: tuple[float, float, float, int] | None) -> str:
    """'0.42 [0.38, 0.47]', bold where the damping hurts; '-' where not evaluated."""
    if value is None or np.isnan(value[0]):
        return "-"
    mean, low, high, _ = value
    text = f"{mean:.2f} [{low:.2f}, {high:.2f}]"
    return f"**{text}**" if high < 1 else text


def overlaps(a: Cell, b: Cell) -> bool:
    """Whether the two cells' median intervals share a point."""
    return a.interval[0] <= b.interval[1] and b.interval[0] <= a.interval[1]


def recommendation(rows: list[Row]) -> str:
    """The rule's answer: the fastest survivor and the survivors not told apart from it."""
    both = {r.controller for r in rows if r.compensation != "full"}
    survivors = [r for r in rows if r.survives() and r.steps.values]
    survivors = [r for r in survivors if np.isfinite(r.steps.median)]
    if not survivors:
        return "No action space reaches the criterion and survives joint damping x0.5 and x0.75."
    best = min(survivors, key=lambda r: r.steps.median)
    close = [r for r in survivors if r is not best and overlaps(r.steps, best.steps)]
    text = "Recommended (the fastest that survives joint damping x0.5 and x0.75): "
    text += name(best, both)
    text += f", {best.steps.median / 1e6:.2f}M steps"
    if close:
        text += "; not told apart from it: " + ", ".join(name(r, both) for r in close)
    return text + "."


def name(row: Row, both: set[str]) -> str:
    """'impedance (rigid body)'; an action space built one way only (`both`: those built
    both ways) by its label alone."""
    label = controller_label(row.controller)
    return f"{label} ({row.compensation.replace('_', ' ')})" if row.controller in both else label


def trade_markdown(rows: list[Row], task: str) -> str:
    """The trade table of one task and the recommendation below it."""
    full = {r.controller: r.steps for r in rows if r.compensation == "full"}
    both = {r.controller for r in rows if r.compensation != "full"}  # "-": cancels nothing
    head = ["action space", "compensation", "steps to criterion", "reached"]
    head += [f"kept, {n.removeprefix('joint ')}" for n in DAMPINGS[:1]] + ["unstable at x0.5"]
    head += [f"kept, {n.removeprefix('joint ')}" for n in DAMPINGS[1:]]
    lines = [f"| {task}: " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        ratio = ratio_text(row.steps, full[row.controller]) if row.compensation != "full" else ""
        bad, total = row.unstable
        cells = [
            controller_label(row.controller),
            row.compensation.replace("_", " ") if row.controller in both else "-",
            row.steps.text() + ratio,
            reached(row.steps),
            kept_text(row.kept.get(DAMPINGS[0])),
            f"{bad}/{total}" if total else "-",
            *(kept_text(row.kept.get(n)) for n in DAMPINGS[1:]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Steps: millions to the criterion, median over seeds [95% bootstrap interval of the "
        "median] (seeds), and for rigid body the median's ratio to full's. Kept: score "
        "under the damping / nominal score, mean over seeds [95% bootstrap interval of the "
        "mean]; **bold**: the damping hurts (the interval lies below 1). Unstable: "
        "episodes that diverged at x0.5, of those evaluated (seeds pooled). Compensation "
        "'-': the action space cancels no modelled damping.",
        "",
        recommendation(rows),
    ]
    return "\n".join(lines) + "\n"


def write_results(study: Path, out: Path) -> list[Path]:
    """compensation_<task>.md for every task of the nominal runs, and
    robustness_rigid_body_<task>.md for every task the rigid-body actors were evaluated on."""
    out.mkdir(parents=True, exist_ok=True)
    loaded = load_study(study)
    written = []
    for task in sorted({task for task, _ in loaded["full"][0]}):
        path = out / f"compensation_{task}.md"
        path.write_text(trade_markdown(trade_rows(loaded, task), task))
        written.append(path)
    if "rigid_body" in loaded:
        entries = loaded["rigid_body"][1]
        for task in sorted({entry["task"] for entry in entries}):
            path = out / f"robustness_rigid_body_{task}.md"
            path.write_text(relative_markdown(relative_scores(entries, task), task))
            written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis.compensation",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("study", type=Path, help="the robustness study's folder")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    for path in write_results(args.study, args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_cli(main)
