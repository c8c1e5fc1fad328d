"""A second study's cells beside the first study's: per cell, what changed (the rows of
`profile=reproduction` that apply to it, and the budget), the first study's steps to
criterion, and the second's over 100 and over 500 episodes, with the seeds that reached;
and their learning curves beside the first study's (beside.png, beside.pdf next to --out).

    python -m torchrl_actionspaces.analysis.beside docs/results/reproduction \
        --first docs/results/study --out docs/results/reproduction/analysis/beside.md

Cells as in `analysis` (median over seeds [95% bootstrap interval] (seeds counted), a run
short of the criterion counting as +infinity). A cell "reaches" when its median does: at
least three of its five seeds within the budget. Only the second study's cells are shown.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
from matplotlib import pyplot as plt
from matplotlib.lines import Line2D

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.curves import GRID_POINTS, curve_band, save_figure
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import Cell, Table, make_table, row_label
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import controller_color, controller_label
from torchrl_actionspaces.study import SECOND_STUDY
from torchrl_actionspaces.training.profiles import CORRECTIONS

WINDOWS = (100, 500)
EVERY_CELL = ("window_500",)  # corrections that change the measurement, not the cell
RUN_NAME = re.compile(r"(\w+)/(\w+)/(\w+)/seed\d+")


def in_second_study(note: str) -> bool:
    """Whether a table note ("missing: sac/pushing/torque/seed0", ...) names a run of a
    cell of `SECOND_STUDY`; the table spans every algorithm x task x controller it holds."""
    match = RUN_NAME.search(note)
    if match is None:
        return False
    algorithm, task, controller = match.groups()
    return controller in SECOND_STUDY.get((algorithm, task), ())


def reached(cell: Cell) -> str:
    """Seeds at the criterion, of those counted: "2/5"."""
    return f"{sum(np.isfinite(v) for v in cell.values)}/{len(cell.values)}" if cell.values else "-"


def changes(algorithm: str, task: str, controller: str, first: Cell, second: Cell) -> str:
    """The corrections that apply to the cell, and its budget if it differs."""
    names = [
        name
        for name, correction in CORRECTIONS.items()
        if name not in EVERY_CELL and correction.values(task, controller, algorithm)
    ]
    if first.budget and second.budget and first.budget != second.budget:
        names.append(f"budget {first.budget / 1e6:g}M -> {second.budget / 1e6:g}M")
    return ", ".join(f"`{n}`" if n in CORRECTIONS else n for n in names) or "-"


def beside_markdown(first: Table, second: dict[int, Table]) -> str:
    """One row per cell of `second` (by window) that has runs: the first study's cell
    and the second's per window, each with its seeds at the criterion."""
    main = second[WINDOWS[0]]
    header = ["cell", "what changed", "first study (`released`)", "reached"]
    for window in WINDOWS:
        header += [f"second study (`reproduction`), {window} episodes", "reached"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    shown = reaching = 0
    for (algorithm, task, controller), cell in main.cells.items():
        if not cell.values:
            continue
        old = first.cells.get((algorithm, task, controller), Cell())
        label = f"{row_label(algorithm, task)}, {controller_label(controller)}"
        row = [label, changes(algorithm, task, controller, old, cell), old.text(), reached(old)]
        for window in WINDOWS:
            new = second[window].cells[algorithm, task, controller]
            row += [new.text(), reached(new)]
        lines.append("| " + " | ".join(row) + " |")
        shown += 1
        reaching += bool(np.isfinite(cell.median))
    lines += [
        "",
        f"{reaching} of these {shown} cells reach the criterion over 100 episodes (median "
        "over seeds). Median over seeds [95% bootstrap interval of the median] (seeds "
        "counted); 'reached': seeds at the criterion within the budget. "
        "`window_500` applies to every cell of the second study.",
    ]
    missing = [note for note in main.notes if in_second_study(note)]
    if missing:
        lines += ["", "Missing or incomplete runs of the second study:", ""]
        lines += [f"- {note}" for note in missing]
    return "\n".join(lines) + "\n"


def grid_markdown(table: Table) -> str:
    """The second study as Table I: a row per algorithm x task it holds, its cells'
    medians over 100 episodes; "running" for a cell with no seed yet, "" for a cell
    outside it (the first study's stands)."""
    header = [""] + [controller_label(c) for c in registry.study_controllers()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (algorithm, task), controllers in SECOND_STUDY.items():
        row = [row_label(algorithm, task)]
        for controller in registry.study_controllers():
            cell = table.cells.get((algorithm, task, controller), Cell())
            row.append(
                cell.text() if cell.values else "running" if controller in controllers else ""
            )
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def plot_beside(first: Table, second: Table, out: Path) -> list[Path]:
    """`out`.png and `out`.pdf: a panel per algorithm x task of `SECOND_STUDY`, the rolling
    score (median over seeds, interquartile band) of each of its controllers in `second`
    (solid, with band) and in `first` (dashed); each panel's steps run to its largest budget."""
    fig, axes = plt.subplots(2, 2, figsize=(10.5, 6.8), squeeze=False, sharey=True)
    for ax, ((algorithm, task), controllers) in zip(axes.flat, SECOND_STUDY.items(), strict=True):
        runs = {
            study: [r for r in table.runs if (r.algorithm, r.task) == (algorithm, task)]
            for study, table in (("first", first), ("second", second))
        }
        every = runs["first"] + runs["second"]
        end = max((max(r.frames, r.budget) for r in every), default=1_000_000)
        grid = np.linspace(0, end, GRID_POINTS)
        ax.set(ylim=(0, 1.05), xlim=(0, end / 1e6), title=row_label(algorithm, task))
        ax.set_xlabel("environment steps (millions)")
        ax.grid(alpha=0.3)
        ax.axhline(every[0].criterion if every else 0.8, color="k", ls=":", lw=1)
        for controller in controllers:
            color = controller_color(controller)
            for study, style in (("first", "--"), ("second", "-")):
                group = [r for r in runs[study] if r.controller == controller]
                if not group:
                    continue
                median, low, high = curve_band(group, grid)
                ax.plot(
                    grid / 1e6, median, color=color, ls=style, lw=1.2 if study == "first" else 1.8
                )
                if study == "second":
                    ax.fill_between(grid / 1e6, low, high, color=color, alpha=0.2, lw=0)
    for ax in axes[:, 0]:
        ax.set_ylabel("rolling task score (100 episodes)")
    handles = [
        Line2D([], [], color=controller_color(c), label=controller_label(c))
        for c in registry.study_controllers()
    ]
    handles += [
        Line2D([], [], color="gray", ls="-", label="second study (reproduction)"),
        Line2D([], [], color="gray", ls="--", label="first study (released)"),
        Line2D([], [], color="k", ls=":", label="criterion"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=4)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    return save_figure(fig, [out.with_suffix(".png"), out.with_suffix(".pdf")])


def beside_tables(
    second: Path, first: Path, seeds: list[int] | None = None
) -> tuple[Table, dict[int, Table]]:
    """The first study's table over the second's cells, and the second's per window."""
    tables = {window: make_table(find_runs([second], window)[0], seeds=seeds) for window in WINDOWS}
    main = tables[WINDOWS[0]]
    reference = make_table(
        find_runs([first])[0], main.algorithms, main.tasks, main.controllers, main.seeds
    )
    return reference, tables


def beside(second: Path, first: Path, seeds: list[int] | None = None) -> str:
    """`grid_markdown` of the runs under `second`, then `beside_markdown` against the
    same cells under `first`."""
    return beside_text(*beside_tables(second, first, seeds))


def beside_text(reference: Table, tables: dict[int, Table]) -> str:
    """`grid_markdown` of the second study's main window, then `beside_markdown`."""
    return grid_markdown(tables[WINDOWS[0]]) + "\n" + beside_markdown(reference, tables)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis.beside", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("second", type=Path, help="the second study's runs")
    parser.add_argument("--first", type=Path, required=True, help="the first study's runs")
    parser.add_argument("--out", type=Path, required=True, help="the markdown file to write")
    parser.add_argument("--no-figures", action="store_true", help="write the markdown only")
    args = parser.parse_args(argv)
    try:
        reference, tables = beside_tables(args.second, args.first, seeds=[0, 1, 2, 3, 4])
    except InputError as error:
        parser.error(str(error))
    text = beside_text(reference, tables)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text, end="")
    print(f"wrote {args.out}")
    if not args.no_figures:
        for path in plot_beside(reference, tables[WINDOWS[0]], args.out.with_suffix("")):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_cli(main)
