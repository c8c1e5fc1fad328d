"""A new learner's row of the comparison beside the study's learners: per task, each
learner's steps to the criterion per action space, the action spaces fastest or level
with the fastest, and one action space's lead; the learning curves side by side
(learners.png, learners.pdf); and a summary for the results page (summary.md).

    python -m torchrl_actionspaces.analysis.learners docs/results/learners/row \
        --first docs/results/study --second docs/results/reproduction \
        --out docs/results/learners/analysis

The study's learners are the first study's algorithms, each cell as the paper's table
beside ours gives it (`analysis.paper.current`: the second study's where it has the
cell, else the first's); the row's are the algorithms under the row's directory. All
over 100 episodes, a run short of the criterion +inf, each learner at its own budget.

- Fastest or level: the action spaces whose median reaches and whose 95% bootstrap
  interval overlaps the interval of the lowest median; none where no median reaches.
- Lead of action space A: P(a run of A needs fewer steps than a run of B), over all
  seed pairs (ties, both +inf among them, count a half), mean over the other action
  spaces B and the tasks where the learner has every cell; its 95% interval a
  stratified percentile bootstrap (seeds resampled within each task x action space,
  `aggregate.PI_RESAMPLES` resamples), as `aggregate.probability_of_improvement`.
- Cost of a new learner: the sum over its cells of the longest seed's wall time (its
  summary's `wall_time_s`, which a resumed seed carries on), in core-hours.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np
from matplotlib import pyplot as plt

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.aggregate import PI_RESAMPLES, improvement_probability
from torchrl_actionspaces.analysis.beside import reached
from torchrl_actionspaces.analysis.curves import GRID_POINTS, curve_band, save_figure
from torchrl_actionspaces.analysis.paper import SECOND_MARK, current
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import Cell, Table, make_table, row_label
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import algorithm_label, controller_color, controller_label

WINDOW = 100
FIGURE = "learners"
SUMMARY = "summary.md"  # the results page's block


def learners_table(
    row: Path, first: Path, second: Path, seeds: list[int] | None = None
) -> tuple[Table, list[str], set[tuple[str, str, str]]]:
    """One table of the study's learners (current cells) and the row's; the row's
    algorithms; and the cells taken from the second study."""
    row_runs = find_runs([row], WINDOW)[0]
    if not row_runs:
        raise InputError(f"no runs under {row}")
    controllers = list(registry.study_controllers())
    first_runs = find_runs([first], WINDOW)[0]
    found = {r.task for r in first_runs} | {r.task for r in row_runs}
    tasks = [t for t in registry.task_order() if t in found]
    row_table = make_table(row_runs, None, tasks, controllers, seeds)
    first_table = make_table(first_runs, None, tasks, controllers, seeds)
    study = first_table.algorithms
    second_table = make_table(find_runs([second], WINDOW)[0], study, tasks, controllers, seeds)
    new = [a for a in row_table.algorithms if a not in study]
    cells, from_second, runs = {}, set(), []
    for algorithm, task, controller in itertools.product(study + new, tasks, controllers):
        key = (algorithm, task, controller)
        if algorithm in new:
            cell, source = row_table.cells[key], row_table
        else:
            cell, is_second = current(first_table, second_table, key)
            source = second_table if is_second else first_table
            if is_second:
                from_second.add(key)
        cells[key] = cell
        runs += [r for r in source.runs if (r.algorithm, r.task, r.controller) == key]
    table = Table(study + new, tasks, controllers, row_table.seeds, cells, row_table.notes, runs)
    return table, new, from_second


def fastest(table: Table, algorithm: str, task: str) -> list[str]:
    """The action spaces whose median reaches and whose interval overlaps that of the
    lowest median (in table order); [] where no median reaches."""
    cells = {c: table.cells[algorithm, task, c] for c in table.controllers}
    cells = {c: cell for c, cell in cells.items() if cell.values and np.isfinite(cell.median)}
    if not cells:
        return []
    best = min(cells.values(), key=lambda cell: cell.median)
    return [c for c, cell in cells.items() if cell.interval[0] <= best.interval[1]]


def complete_tasks(table: Table, algorithm: str) -> list[str]:
    """The tasks where `algorithm` has runs in every action space."""
    return [
        t
        for t in table.tasks
        if all(table.cells[algorithm, t, c].values for c in table.controllers)
    ]


def common_tasks(table: Table) -> list[str]:
    """The tasks where every learner has runs in every action space: the lead's tasks."""
    return [t for t in table.tasks if all(t in complete_tasks(table, a) for a in table.algorithms)]


def lead_text(table: Table, algorithm: str, controller: str) -> str:
    """ "0.83 [0.70, 0.93]": the lead over `common_tasks`; "-" without them."""
    result = lead(table, algorithm, controller, common_tasks(table))
    return "-" if result is None else f"{result[0]:.2f} [{result[1][0]:.2f}, {result[1][1]:.2f}]"


def missing_text(table: Table) -> str:
    """The row's cells not complete, by task: "hammering: impedance (2 of 5 seeds
    missing), torque"; a cell without a seed named alone."""
    missing: dict[tuple[str, str], int] = {}
    for note in table.notes:
        _, task, controller = note.split(": ", 1)[-1].rsplit("/seed", 1)[0].split("/")[-3:]
        missing[task, controller] = missing.get((task, controller), 0) + 1
    seeds = len(table.seeds)
    parts = []
    for task in table.tasks:
        cells = [
            controller_label(c) + ("" if n == seeds else f" ({n} of {seeds} seeds missing)")
            for c in table.controllers
            if (n := missing.get((task, c)))
        ]
        if cells:
            parts.append(f"{registry.task_label(task)}: {', '.join(cells)}")
    return "; ".join(parts)


def cost_text(table: Table, algorithm: str) -> str | None:
    """The learner's cost: the sum over its cells of the cell's longest seed wall time,
    in core-hours (a cell's processes run one after another, one core each); None when a run
    does not record its wall time."""
    runs = [r for r in table.runs if r.algorithm == algorithm]
    if not runs or any(r.wall_time_s is None for r in runs):
        return None
    longest: dict[tuple[str, str], float] = {}
    for r in runs:
        cell = r.task, r.controller
        longest[cell] = max(longest.get(cell, 0.0), float(r.wall_time_s))
    hours = sum(longest.values()) / 3600
    return (
        f"{algorithm_label(algorithm)}'s cost: {hours:.1f} core-hours over its "
        f"{len(longest)} cells (per cell, its longest seed's wall time: a cell's processes "
        "run one after another, each on one core)."
    )


def lead(
    table: Table, algorithm: str, controller: str, tasks: list[str], *, seed: int = 0
) -> tuple[float, tuple[float, float]] | None:
    """P(a `controller` run is faster than a run of another action space), mean over the
    others and `tasks`, and its stratified bootstrap 95% interval; None without tasks."""
    if not tasks:
        return None
    others = [c for c in table.controllers if c != controller]
    rng = np.random.default_rng(seed)
    point, resampled = [], np.zeros(PI_RESAMPLES)
    for task in tasks:
        values = {c: np.array(table.cells[algorithm, task, c].values) for c in table.controllers}
        drawn = {c: v[rng.integers(0, len(v), (PI_RESAMPLES, len(v)))] for c, v in values.items()}
        for other in others:
            point.append(improvement_probability(values[controller], values[other]))
            resampled += improvement_probability(drawn[controller], drawn[other])
    resampled /= len(point)
    low, high = np.quantile(resampled, [0.025, 0.975])
    return float(np.mean(point)), (float(low), float(high))


def cell_text(cell: Cell) -> str:
    """ "0.05 [0.03, 0.07] 5/5": median and interval (millions), seeds at the criterion;
    "* (0/5 within 0.25)" where the median does not reach."""
    if not cell.values:
        return "-"
    if np.isinf(cell.median):
        return f"* ({reached(cell)} within {cell.budget / 1e6:g})"
    low, high = ("∞" if np.isinf(v) else f"{v / 1e6:.2f}" for v in cell.interval)
    return f"{cell.median / 1e6:.2f} [{low}, {high}] {reached(cell)}"


def learners_markdown(
    table: Table, new: list[str], from_second: set[tuple[str, str, str]], controller: str
) -> str:
    """learners.md: the table per task and learner, and the lead of `controller`."""
    header = ["", *(controller_label(c) for c in table.controllers), "fastest or level"]
    lines = [
        f"# {', '.join(map(algorithm_label, new))} beside the study's learners",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for task, algorithm in itertools.product(table.tasks, table.algorithms):
        cells = []
        for c in table.controllers:
            mark = SECOND_MARK if (algorithm, task, c) in from_second else ""
            cells.append(cell_text(table.cells[algorithm, task, c]) + mark)
        best = ", ".join(map(controller_label, fastest(table, algorithm, task))) or "none"
        lines.append(f"| {row_label(algorithm, task)} | " + " | ".join(cells) + f" | {best} |")
    lines += [
        "",
        "Millions of environment steps to the criterion over 100 episodes: median over seeds "
        "[95% bootstrap interval], seeds at the criterion; '*': the median not reached "
        f"within the budget; {SECOND_MARK}: the second study's cell (else the first's). "
        "Method: the docstring of `torchrl_actionspaces/analysis/learners.py`.",
        "",
        f"The lead of {controller_label(controller)}: P(one of its runs needs fewer steps "
        "than a run of another action space), mean over the other three and the tasks "
        "every learner has finished [95% stratified bootstrap]; per task:",
        "",
        "| learner | lead | " + " | ".join(map(registry.task_label, table.tasks)) + " |",
        "|" + "---|" * (len(table.tasks) + 2),
    ]
    for algorithm in table.algorithms:
        tasks = complete_tasks(table, algorithm)
        per_task = [
            f"{lead(table, algorithm, controller, [t])[0]:.2f}" if t in tasks else "-"
            for t in table.tasks
        ]
        text = lead_text(table, algorithm, controller)
        lines.append(f"| {algorithm_label(algorithm)} | {text} | " + " | ".join(per_task) + " |")
    costs = [text for text in (cost_text(table, a) for a in new) if text]
    if costs:
        lines += ["", *costs]
    if table.notes:
        lines += ["", f"Not yet in the row: {missing_text(table)}."]
    return "\n".join(lines) + "\n"


def page_markdown(
    table: Table, new: list[str], from_second: set[tuple[str, str, str]], controller: str
) -> str:
    """summary.md, for the results page: the new learners' rows, the action spaces fastest
    or level for every learner per task, and each learner's lead."""
    study = [a for a in table.algorithms if a not in new]
    who = "; ".join(map(algorithm_label, table.algorithms))
    header = ["", *(controller_label(c) for c in table.controllers), f"fastest or level ({who})"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for algorithm, task in itertools.product(new, table.tasks):
        cells = [cell_text(table.cells[algorithm, task, c]) for c in table.controllers]
        best = "; ".join(
            ", ".join(map(controller_label, fastest(table, a, task))) or "none"
            for a in table.algorithms
        )
        lines.append(f"| {row_label(algorithm, task)} | " + " | ".join(cells) + f" | {best} |")
    tasks = ", ".join(map(registry.task_label, common_tasks(table))) or "no task yet"
    leads = ", ".join(
        f"{algorithm_label(a)} {lead_text(table, a, controller)}" for a in [*new, *study]
    )
    lines += [
        "",
        f"The lead of {controller_label(controller)} (P(one of its runs needs fewer steps than "
        f"a run of another action space), over {tasks}): {leads}.",
    ]
    if table.notes:
        lines.append(f"Not yet in the row: {missing_text(table)}.")
    return "\n".join(lines) + "\n"


def plot_learners(table: Table, out: Path) -> list[Path]:
    """`out`.png and `out`.pdf: a row of panels per task, a column per learner, the
    rolling score (median over seeds, interquartile band) of each action space; each
    panel's steps run to its runs' largest budget."""
    rows, cols = len(table.tasks), len(table.algorithms)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.7 * rows), squeeze=False)
    for (i, task), (j, algorithm) in itertools.product(
        enumerate(table.tasks), enumerate(table.algorithms)
    ):
        ax = axes[i, j]
        panel = [r for r in table.runs if (r.algorithm, r.task) == (algorithm, task)]
        ax.set(ylim=(0, 1.05), title=row_label(algorithm, task))
        ax.grid(alpha=0.3)
        if j == 0:
            ax.set_ylabel("rolling score (100)")
        if i == rows - 1:
            ax.set_xlabel("environment steps (millions)")
        if not panel:
            ax.text(0.5, 0.5, "no runs yet", ha="center", va="center", transform=ax.transAxes)
            continue
        end = max(max(r.frames, r.budget) for r in panel)
        grid = np.linspace(0, end, GRID_POINTS)
        ax.set_xlim(0, end / 1e6)
        ax.axhline(panel[0].criterion, color="k", ls=":", lw=1)
        for controller in table.controllers:
            group = [r for r in panel if r.controller == controller]
            if group:
                median, low, high = curve_band(group, grid)
                color = controller_color(controller)
                ax.plot(grid / 1e6, median, color=color, lw=1.5, label=controller_label(controller))
                ax.fill_between(grid / 1e6, low, high, color=color, alpha=0.2, lw=0)
    handles = [
        plt.Line2D([], [], color=controller_color(c), label=controller_label(c))
        for c in table.controllers
    ]
    handles.append(plt.Line2D([], [], color="k", ls=":", label="criterion"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles))
    fig.tight_layout(rect=(0, 0.4 / (2.7 * rows), 1, 1))
    return save_figure(fig, [out / f"{FIGURE}.png", out / f"{FIGURE}.pdf"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis.learners",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("row", type=Path, help="the new learner's runs")
    parser.add_argument("--first", type=Path, required=True, help="the first study's runs")
    parser.add_argument("--second", type=Path, required=True, help="the second study's runs")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write into")
    parser.add_argument(
        "--controller", default="impedance", help="the action space whose lead is measured"
    )
    args = parser.parse_args(argv)
    try:
        registry.controller(args.controller)
        table, new, from_second = learners_table(args.row, args.first, args.second, [0, 1, 2, 3, 4])
    except InputError as error:
        parser.error(str(error))
    if not new:
        parser.error(f"{args.row} holds no learner that the first study does not")
    text = learners_markdown(table, new, from_second, args.controller)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{FIGURE}.md").write_text(text)
    (args.out / SUMMARY).write_text(page_markdown(table, new, from_second, args.controller))
    figures = plot_learners(table, args.out)
    print(text, end="")
    written = [args.out / f"{FIGURE}.md", args.out / SUMMARY, *figures]
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    run_cli(main)
