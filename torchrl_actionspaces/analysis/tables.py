"""The steps-to-criterion table: rows algorithm x task, a column per controller; each
cell the median over seeds, a 95% bootstrap interval of the median, the number of
seeds. A run that never reached the criterion counts as +infinity; a cell whose median
is infinite reads "not reached within N" (N: its smallest budget, millions of steps),
the paper's '*'. Expected runs that are missing or incomplete are listed, not dropped."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.results import RunResult, shown
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.records.measure import BOOTSTRAP_RESAMPLES, bootstrap_interval
from torchrl_actionspaces.registry import ALGORITHMS, algorithm_label, controller_label, task_label


def bootstrap_median_interval(
    values: np.ndarray, *, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median of `values` (see bootstrap_interval)."""
    return bootstrap_interval(values, np.median, resamples=resamples, seed=seed, level=level)


@dataclass
class Cell:
    """Steps to criterion of one algorithm x task x controller over its seeds."""

    values: list[float] = field(default_factory=list)  # one per seed counted; +inf: not reached
    budget: int | None = None  # smallest budget of the runs counted
    median: float | None = None
    interval: tuple[float, float] | None = None

    def text(self, infinity: str = "∞") -> str:
        if not self.values:
            return "-"
        n = len(self.values)
        if np.isinf(self.median):
            return f"not reached within {self.budget / 1e6:g} ({n})"
        low, high = (infinity if np.isinf(v) else f"{v / 1e6:.2f}" for v in self.interval)
        return f"{self.median / 1e6:.2f} [{low}, {high}] ({n})"


@dataclass
class Table:
    """The results table and what the data lacked."""

    algorithms: list[str]
    tasks: list[str]
    controllers: list[str]
    seeds: list[int]
    cells: dict[tuple[str, str, str], Cell]
    notes: list[str]  # missing / incomplete / duplicate / ignored runs
    runs: list[RunResult]  # the expected runs found, one per seed (for the curves)


def make_table(
    runs: list[RunResult],
    algorithms: list[str] | None = None,
    tasks: list[str] | None = None,
    controllers: list[str] | None = None,
    seeds: list[int] | None = None,
    *,
    bootstrap_seed: int = 0,
    resamples: int = BOOTSTRAP_RESAMPLES,
    notes: Sequence[str] = (),
) -> Table:
    """Aggregate `runs` over the expected algorithms x tasks x controllers x seeds (each
    default: what was found). A complete run counts (+inf if it never reached); an
    incomplete one counts only once it has reached the criterion (that value is final)."""

    def found(attribute: str, order: tuple) -> list:
        values = {getattr(run, attribute) for run in runs}
        return [v for v in order if v in values] + sorted(values - set(order))

    algorithms = algorithms or found("algorithm", ALGORITHMS)
    tasks = tasks or found("task", registry.task_order())
    controllers = controllers or found("controller", registry.controller_order())
    seeds = seeds if seeds is not None else sorted({run.seed for run in runs})
    if not (algorithms and tasks and controllers):
        raise InputError("no runs found and none expected")
    by_key: dict[tuple[str, str, str, int], RunResult] = {}
    notes = list(notes)
    for run in runs:
        expected = (
            run.algorithm in algorithms
            and run.task in tasks
            and run.controller in controllers
            and run.seed in seeds
        )
        if not expected:
            notes.append(f"not expected, ignored: {run.name} ({shown(run.path)})")
        elif run.key in by_key:
            kept = max(run, by_key[run.key], key=lambda r: r.frames)
            other = run if kept is by_key[run.key] else by_key[run.key]
            notes.append(
                f"duplicate: {run.name} in {shown(run.path)} and {shown(other.path)}; "
                f"kept {shown(kept.path)}"
            )
            by_key[run.key] = kept
        else:
            by_key[run.key] = run
    cells = {}
    for algorithm in algorithms:
        for task in tasks:
            for controller in controllers:
                cell = Cell()
                for seed in seeds:
                    run = by_key.get((algorithm, task, controller, seed))
                    name = f"{algorithm}/{task}/{controller}/seed{seed}"
                    if run is None:
                        notes.append(f"missing: {name}")
                        continue
                    reached = run.steps_to_criterion
                    if not run.complete:
                        status = (
                            f"counted, reached at {reached / 1e6:.3g}M"
                            if reached is not None
                            else "not counted"
                        )
                        notes.append(
                            f"incomplete ({status}): {name} at {run.frames / 1e6:.3g}M of "
                            f"{run.budget / 1e6:.3g}M steps ({shown(run.path)})"
                        )
                        if reached is None:
                            continue
                    cell.values.append(np.inf if reached is None else float(reached))
                    cell.budget = min(run.budget, cell.budget or run.budget)
                if cell.values:
                    cell.median = float(np.median(cell.values))
                    cell.interval = bootstrap_median_interval(
                        np.array(cell.values), resamples=resamples, seed=bootstrap_seed
                    )
                cells[algorithm, task, controller] = cell
    return Table(algorithms, tasks, controllers, seeds, cells, notes, list(by_key.values()))


def row_label(algorithm: str, task: str) -> str:
    return f"{algorithm_label(algorithm)}, {task_label(task)}"


def table_markdown(table: Table) -> str:
    """table.md: the table, how to read it, and the missing or incomplete runs."""
    header = [""] + [controller_label(c) for c in table.controllers]
    lines = [
        "# Steps to success criterion (millions of environment steps)",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for algorithm in table.algorithms:
        for task in table.tasks:
            cells = [table.cells[algorithm, task, c].text() for c in table.controllers]
            lines.append(f"| {row_label(algorithm, task)} | " + " | ".join(cells) + " |")
    seeds = ", ".join(map(str, table.seeds))
    lines += [
        "",
        f"Median over seeds ({seeds}) [95% bootstrap interval of the median, "
        f"{BOOTSTRAP_RESAMPLES} resamples] (number of seeds counted). A run that did not "
        "reach the criterion (rolling score >= 0.8) counts as +infinity; 'not reached "
        "within N': the median did not reach it within N million steps (the paper's '*'); "
        "'-': no run.",
        "",
        "## Missing or incomplete runs",
        "",
    ]
    lines += [f"- {note}" for note in table.notes] or ["None: every expected run is complete."]
    return "\n".join(lines) + "\n"


def table_latex(table: Table) -> str:
    """table.tex: a tabular of the same table (needs only the LaTeX core)."""

    def escape(text: str) -> str:
        return text.replace("_", r"\_").replace("∞", r"$\infty$")

    columns = "l" + "c" * len(table.controllers)
    header = " & ".join(["", *(controller_label(c) for c in table.controllers)])
    lines = [
        "% Steps to success criterion (millions of environment steps): median over seeds",
        "% [95% bootstrap interval of the median] (number of seeds).",
        f"\\begin{{tabular}}{{{columns}}}",
        r"\hline",
        header + r" \\",
        r"\hline",
    ]
    for algorithm in table.algorithms:
        for task in table.tasks:
            cells = [escape(table.cells[algorithm, task, c].text()) for c in table.controllers]
            lines.append(" & ".join([row_label(algorithm, task), *cells]) + r" \\")
    lines += [r"\hline", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def comparison_markdown(table: Table, reference: Table, where: Path) -> str:
    """This table's cells beside the same cells of `reference` (the committed study in
    `where`): each cell's values per seed here, the reference's median [interval] (seeds),
    and whether every value here lies within the range of the reference's seeds."""
    lines = [
        f"# These runs against the committed results ({where})",
        "",
        "| cell | here (per seed) | committed | within the committed seeds' range |",
        "|---|---|---|---|",
    ]
    for key, cell in table.cells.items():
        ours = reference.cells.get(key)
        if not cell.values:
            continue
        here = ", ".join("*" if np.isinf(v) else f"{v / 1e6:.2f}" for v in cell.values)
        if ours is None or not ours.values:
            lines.append(f"| {'/'.join(key)} | {here} | not committed yet | - |")
            continue
        low, high = min(ours.values), max(ours.values)
        inside = all(low <= v <= high for v in cell.values)
        lines.append(f"| {'/'.join(key)} | {here} | {ours.text()} | {'yes' if inside else 'no'} |")
    return "\n".join(lines) + "\n"
