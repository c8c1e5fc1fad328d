"""The comparison's results: the steps-to-criterion table and the learning curves.

    python -m torchrl_actionspaces.analysis runs/study --out runs/study/analysis

Finds run directories (summary.json and/or the episodes: `episodes.NAMES`) anywhere under
the given paths and writes `table.md` and `table.tex` (rows algorithm x task, columns
the paper's four controllers, then OSC and variable impedance if found or asked for; millions of
environment steps to criterion: median over seeds, a 95% bootstrap interval of the
median, the number of seeds) and `curves.png` / `curves.pdf`
(rolling task score against environment steps; median over seeds with an interquartile
band; one legend for all panels). A run that never reached the criterion counts as
+infinity; a cell whose median is infinite reads "not reached within N" (N: its smallest
budget, millions of steps), the paper's '*'. Expected runs that are missing or
incomplete are listed, not dropped.
"""

from __future__ import annotations

import argparse
import io
import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
import yaml
from PIL import Image

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_actionspaces import compact, episodes, registry  # noqa: E402
from torchrl_actionspaces.cli import run_cli  # noqa: E402
from torchrl_actionspaces.config import parse_seeds  # noqa: E402
from torchrl_actionspaces.errors import InputError, MissingInputError  # noqa: E402
from torchrl_actionspaces.measure import steps_to_criterion  # noqa: E402
from torchrl_actionspaces.registry import (  # noqa: E402
    ALGORITHMS,
    controller_color,
    controller_label,
    task_label,
)
from torchrl_actionspaces.sweep import parse_list  # noqa: E402

BOOTSTRAP_RESAMPLES = 10_000
GRID_POINTS = 300


@dataclass
class RunResult:
    """One run directory as the analysis sees it."""

    path: Path
    algorithm: str
    task: str
    controller: str
    seed: int
    budget: int  # total_frames asked for
    frames: int  # steps done (at least)
    complete: bool
    window: int
    criterion: float
    end_steps: np.ndarray
    scores: np.ndarray
    steps_to_criterion: int | None
    wall_time_s: float | None = None  # of the processes that trained it (from its summary)
    unstable_episodes: int | None = None  # episodes ended by a MuJoCo divergence
    stop_reason: str | None = None  # "criterion", "budget", ... (from its summary)
    curves: dict = field(default_factory=dict)  # compact record: {window: curve}

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.algorithm, self.task, self.controller, self.seed)

    @property
    def name(self) -> str:
        return f"{self.algorithm}/{self.task}/{self.controller}/seed{self.seed}"

    def rolling(self) -> tuple[np.ndarray, np.ndarray]:
        """(end step, mean score of the last `window` episodes), from the first full window
        (a compact record's thinned curve when the run has no episodes here)."""
        if not len(self.scores) and self.window in self.curves:
            return self.curves[self.window]
        if len(self.scores) < self.window:
            return np.empty(0), np.empty(0)
        cumulative = np.concatenate([[0.0], np.cumsum(self.scores)])
        rolling = (cumulative[self.window :] - cumulative[: -self.window]) / self.window
        return self.end_steps[self.window - 1 :], rolling


def load_run(run_dir: Path, window: int | None = None) -> RunResult:
    """A run from its summary.json, or (still running or killed) config.yaml + its episodes;
    a compact record (`compact.py`) from its summary and curve. `window`: measure over that
    many episodes instead of the run's own window (from the episodes, or the summary's
    `steps_to_criterion_by_window`)."""
    end_steps, scores = episodes.read_episodes(run_dir)
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        info = json.loads(summary_path.read_text())
        if len(end_steps):  # a relaunched run has moved on since its last summary
            info["frames"] = max(int(info["frames"]), int(end_steps[-1]))
    else:
        with open(run_dir / "config.yaml") as f:
            info = yaml.safe_load(f)
        info.update(
            frames=int(end_steps[-1]) if len(end_steps) else 0,
            complete=False,
            steps_to_criterion=None,
        )
    criterion = float(info.get("criterion", 0.8))
    own = int(info.get("window", 100))
    window = own if window is None else window
    by_window = info.get("steps_to_criterion_by_window") or {str(own): info["steps_to_criterion"]}
    if len(scores):
        reached = steps_to_criterion(end_steps, scores, window=window, criterion=criterion)
    elif str(window) in by_window:
        reached = by_window[str(window)]
    else:
        raise ValueError(f"{shown(run_dir)} has no episodes and no measurement over {window}")
    return RunResult(
        path=run_dir,
        algorithm=info["algorithm"],
        task=info["task"],
        controller=info["controller"],
        seed=int(info["seed"]),
        budget=int(info["total_frames"]),
        frames=int(info["frames"]),
        complete=bool(info["complete"]),
        window=window,
        criterion=criterion,
        end_steps=end_steps,
        scores=scores,
        steps_to_criterion=reached,
        wall_time_s=info.get("wall_time_s"),
        unstable_episodes=info.get("unstable_episodes"),
        stop_reason=info.get("stop_reason"),
        curves=compact.read_curve(run_dir),
    )


def shown(path: Path) -> str:
    """`path` as the notes print it: relative to the working directory when inside it
    (so a table made in a fresh clone reads the same), else absolute."""
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def find_runs(paths: list[Path], window: int | None = None) -> tuple[list[RunResult], list[str]]:
    """Every run directory (one holding summary.json or episodes.csv) under `paths`, and a
    note for each that could not be read; `window` as for `load_run`."""
    dirs: set[Path] = set()
    for path in paths:
        if not path.exists():
            raise MissingInputError(f"{path} does not exist")
        for name in ("summary.json", *episodes.NAMES):  # path included
            dirs.update(p.parent.resolve() for p in path.rglob(name))
    runs, unreadable = [], []
    for run_dir in sorted(dirs):
        try:
            runs.append(load_run(run_dir, window))
        except (OSError, KeyError, ValueError, yaml.YAMLError) as error:
            unreadable.append(
                f"unreadable, ignored: {shown(run_dir)} ({type(error).__name__}: {error})"
            )
    return runs, unreadable


# --- the table ---------------------------------------------------------------------------
def bootstrap_interval(
    values: np.ndarray,
    statistic=np.median,
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of `statistic` (np.median, np.mean: a reduction
    taking `axis`) of `values` (which may hold +inf): the (1-level)/2 and (1+level)/2
    quantiles of the statistic of `resamples` resamples with replacement, as order
    statistics (lower and higher), so +inf stays exact."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    stats = statistic(values[rng.integers(0, len(values), (resamples, len(values)))], axis=1)
    tail = (1 - level) / 2
    return (
        float(np.quantile(stats, tail, method="lower")),
        float(np.quantile(stats, 1 - tail, method="higher")),
    )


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
    return f"{algorithm.upper()}, {task_label(task)}"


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


# --- the curves --------------------------------------------------------------------------
def save_figure(fig, paths: list[Path], dpi: int = 120) -> list[Path]:
    """Write `fig` to each of `paths` (PNG, PDF), the PDF without its creation date, so
    the same data gives the same bytes (and a regenerated figure no new commit). A PNG
    is stored with a 256-colour palette, about a third of the bytes of full colour, as
    committed figures are rewritten with every new run."""
    for path in paths:
        if path.suffix == ".png":
            buffer = io.BytesIO()
            fig.savefig(buffer, dpi=dpi, format="png")
            image = Image.open(buffer).convert("RGB")
            image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
        else:
            metadata = {"CreationDate": None} if path.suffix == ".pdf" else {}
            fig.savefig(path, dpi=dpi, metadata=metadata)
    plt.close(fig)
    return paths


def curve_band(
    runs: list[RunResult], grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median, 25th and 75th percentile over `runs` of the rolling score on `grid` (NaN
    where no run has a value: before its first full window or past its last episode). A
    complete run that reached the criterion holds a value to the end of the grid, so that
    the median is not over the slower seeds only: one that stopped there holds the rolling
    score at its crossing from then on (the rest of its last batch may have dipped below
    the criterion again), one that went on holds its last value."""
    curves = np.full((len(runs), len(grid)), np.nan)
    for i, run in enumerate(runs):
        steps, rolling = run.rolling()
        held = run.complete and run.steps_to_criterion is not None
        if held and run.stop_reason == "criterion" and len(steps):
            crossing = np.flatnonzero(rolling >= run.criterion - 1e-12)[0]  # as measure's
            steps, rolling = steps[: crossing + 1], rolling[: crossing + 1]
        if len(steps):
            last = np.r_[steps[1:] != steps[:-1], True]  # the value after each step's episodes
            right = rolling[-1] if held else np.nan
            curves[i] = np.interp(grid, steps[last], rolling[last], left=np.nan, right=right)
    covered = ~np.isnan(curves).all(axis=0)
    median, low, high = (np.full(len(grid), np.nan) for _ in range(3))
    if covered.any():
        median[covered] = np.nanmedian(curves[:, covered], axis=0)
        low[covered], high[covered] = np.nanpercentile(curves[:, covered], [25, 75], axis=0)
    return median, low, high


def plot_curves(table: Table, out: Path) -> list[Path]:
    """curves.png and curves.pdf of the table's runs: one panel per algorithm x task, one
    colour per controller; each panel's steps run to its runs' largest budget (or steps
    done), which its title says."""
    rows, cols = len(table.algorithms), len(table.tasks)
    fig, axes = plt.subplots(
        rows, cols, figsize=(max(4.2 * cols, 7.5), 3.2 * rows), squeeze=False, sharey=True
    )
    for (i, algorithm), (j, task) in itertools.product(
        enumerate(table.algorithms), enumerate(table.tasks)
    ):
        ax = axes[i, j]
        panel = [run for run in table.runs if run.algorithm == algorithm and run.task == task]
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.set_xlabel("environment steps (millions)")
        if j == 0:
            ax.set_ylabel("rolling task score")
        if not panel:
            ax.set_title(row_label(algorithm, task))
            ax.text(0.5, 0.5, "no runs", ha="center", va="center", transform=ax.transAxes)
            continue
        ax.axhline(panel[0].criterion, color="k", ls="--", lw=1, label="criterion")
        grid = np.linspace(0, max(max(run.frames, run.budget) for run in panel), GRID_POINTS)
        ax.set_xlim(0, grid[-1] / 1e6)
        ax.set_title(f"{row_label(algorithm, task)}: 0-{grid[-1] / 1e6:g}M steps")
        for controller in table.controllers:
            group = [run for run in panel if run.controller == controller]
            if not group:
                continue
            median, low, high = curve_band(group, grid)
            color = controller_color(controller)
            label = controller_label(controller)
            ax.plot(grid / 1e6, median, color=color, label=label)
            ax.fill_between(grid / 1e6, low, high, color=color, alpha=0.25, lw=0)
    legend = {}  # label -> line, over all panels
    for ax in axes.flat:
        legend.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
    fig.legend(legend.values(), legend.keys(), loc="lower center", ncol=len(legend))
    fig.tight_layout(rect=(0, 0.12 / rows, 1, 1))
    return save_figure(fig, [out / "curves.png", out / "curves.pdf"])


# --- command line ------------------------------------------------------------------------
def analyze(
    paths: list[Path],
    out: Path,
    algorithms: list[str] | None = None,
    tasks: list[str] | None = None,
    controllers: list[str] | None = None,
    seeds: list[int] | None = None,
    bootstrap_seed: int = 0,
    figures: bool = True,
    window: int | None = None,
) -> Table:
    """Find the runs under `paths`, write table.md, table.tex, curves.png, curves.pdf,
    and the view across tasks: aggregate.md, profiles.png, profiles.pdf (the figures
    only with `figures`); `window`: the criterion over that many episodes instead of
    each run's own window."""
    from torchrl_actionspaces.aggregate import aggregate_markdown, plot_profiles

    runs, unreadable = find_runs(paths, window)
    table = make_table(
        runs, algorithms, tasks, controllers, seeds, bootstrap_seed=bootstrap_seed, notes=unreadable
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table_markdown(table))
    (out / "table.tex").write_text(table_latex(table))
    if figures:
        plot_curves(table, out)
    (out / "aggregate.md").write_text(aggregate_markdown(table))
    if figures:
        plot_profiles(table, out)
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR")
    parser.add_argument("--out", type=Path, required=True, help="where the files go")
    expected = parser.add_argument_group(
        "expected runs (as the sweep's options; default: what was found)"
    )
    expected.add_argument("--tasks")
    expected.add_argument("--controllers")
    expected.add_argument("--algorithms")
    expected.add_argument("--seeds", help='"0,1,2" or "0-4"')
    parser.add_argument("--bootstrap-seed", type=int, default=0)
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")
    parser.add_argument(
        "--window",
        type=int,
        help="the criterion over this many episodes (default: each run's own window; a "
        "compact record must have measured it: the recipes' also_windows)",
    )
    parser.add_argument(
        "--compare",
        type=Path,
        metavar="DIR",
        help="also print these cells beside the same cells of the runs in DIR "
        "(e.g. the committed study, docs/results/study)",
    )
    args = parser.parse_args(argv)
    try:
        table = analyze(
            args.run_dirs,
            args.out,
            args.algorithms and parse_list(args.algorithms, ALGORITHMS, "algorithm"),
            args.tasks and parse_list(args.tasks, tuple(registry.TASKS), "task"),
            args.controllers
            and parse_list(args.controllers, tuple(registry.CONTROLLERS), "controller"),
            parse_seeds(args.seeds) if args.seeds else None,
            args.bootstrap_seed,
            figures=not args.no_figures,
            window=args.window,
        )
        reference = args.compare and make_table(  # the same cells, where they are committed
            find_runs([args.compare])[0], table.algorithms, table.tasks, table.controllers
        )
    except InputError as error:
        parser.error(str(error))
    print(table_markdown(table))
    if reference:
        print(comparison_markdown(table, reference, args.compare))
    names = ["table.md", "table.tex", "aggregate.md"]
    names += [] if args.no_figures else ["curves.png", "curves.pdf", "profiles.png", "profiles.pdf"]
    for name in names:
        print(f"wrote {args.out / name}")
    return 0


if __name__ == "__main__":
    run_cli(main)
