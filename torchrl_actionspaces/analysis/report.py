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
from pathlib import Path

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.aggregate import aggregate_markdown, plot_profiles
from torchrl_actionspaces.analysis.curves import plot_curves
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.analysis.tables import (
    Table,
    comparison_markdown,
    make_table,
    table_latex,
    table_markdown,
)
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import ALGORITHMS
from torchrl_actionspaces.training.config import parse_list, parse_seeds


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
