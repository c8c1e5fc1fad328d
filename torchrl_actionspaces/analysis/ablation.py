"""The ablation's table and curves: one setting per subdirectory of a root.

    python -m torchrl_actionspaces.analysis.ablation docs/results/ablation/runs \
        --out docs/results/ablation

ROOT/<setting>/ holds a sweep's run directories (any layout the analysis finds). For each
algorithm x task found, `table.md` has a row per setting and a column per controller:
each seed's steps to criterion in millions, or, for a seed that did not reach it, "*"
with its final rolling score (and its budget, or the steps done if it is still
running); `curves.png` / `curves.pdf` plot each setting's median rolling score over
seeds against environment steps, one panel per algorithm x task x controller.
Settings are ordered as `--order` lists them (default: alphabetical).

`--also NAME=DIR` adds the runs under DIR as setting NAME (e.g. the study's
`profile=released` runs as the ablation's released row), `--seeds` and `--tasks` keep
only those seeds and tasks, and `--horizon sac=150000` reads every longer run of an
algorithm as if its budget had been that many steps (see `truncate`).
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path

import numpy as np

from torchrl_actionspaces import registry
from torchrl_actionspaces.analysis.curves import GRID_POINTS, curve_band, plt, save_figure
from torchrl_actionspaces.analysis.results import RunResult, find_runs
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.registry import ALGORITHMS, algorithm_label, controller_label, task_label
from torchrl_actionspaces.training.config import parse_frames, parse_list, parse_seeds


def load_settings(
    root: Path, order: list[str] | None = None, extra: dict[str, list[RunResult]] | None = None
) -> dict[str, list[RunResult]]:
    """{setting: its runs} for the subdirectories of `root` that hold runs, and `extra`."""
    if not root.is_dir():
        raise MissingInputError(f"{root} is not a directory")
    found = {p.name: find_runs([p])[0] for p in sorted(root.iterdir()) if p.is_dir()}
    found = {name: runs for name, runs in {**found, **(extra or {})}.items() if runs}
    if not found:
        raise MissingInputError(f"no runs under {root}")
    names = [n for n in (order or []) if n in found] + [n for n in found if n not in (order or [])]
    return {name: found[name] for name in names}


def truncate(run: RunResult, horizon: int) -> RunResult:
    """`run` as a run with budget `horizon` would read: the episodes ended by then, its
    steps to criterion if it reached it by then, complete if it ran that far."""
    if run.budget <= horizon:
        return run
    kept = run.end_steps <= horizon
    reached = run.steps_to_criterion
    return dataclasses.replace(
        run,
        budget=horizon,
        frames=min(run.frames, horizon),
        complete=run.complete or run.frames >= horizon or reached is not None,
        end_steps=run.end_steps[kept],
        scores=run.scores[kept],
        steps_to_criterion=reached if reached is not None and reached <= horizon else None,
    )


def seed_text(run: RunResult) -> str:
    """Millions of steps to criterion, or "*" with the final rolling score."""
    if run.steps_to_criterion is not None:
        return f"{run.steps_to_criterion / 1e6:.2f}"
    _, rolling = run.rolling()
    score = f"{rolling[-1]:.2f}" if len(rolling) else "-"
    where = f"{run.budget / 1e6:.2g}M" if run.complete else f"{run.frames / 1e6:.2g}M so far"
    return f"* ({score} at {where})"


def of(runs: list[RunResult], algorithm: str, task: str, controller: str) -> list[RunResult]:
    """The runs of one cell, by seed."""
    cell = (algorithm, task, controller)
    return sorted(
        (r for r in runs if (r.algorithm, r.task, r.controller) == cell), key=lambda r: r.seed
    )


def cells(settings: dict[str, list[RunResult]]) -> list[tuple[str, str, list[str]]]:
    """(algorithm, task, controllers) found, in the paper's order."""
    runs = [run for group in settings.values() for run in group]
    out = []
    for algorithm in ALGORITHMS:
        for task in registry.task_order():
            present = {r.controller for r in runs if (r.algorithm, r.task) == (algorithm, task)}
            controllers = [c for c in registry.controller_order() if c in present]
            if controllers:
                out.append((algorithm, task, controllers))
    return out


def table_markdown(settings: dict[str, list[RunResult]]) -> str:
    lines = [
        "Millions of environment steps to the criterion, one entry per seed (seed order); "
        "`*`: not reached, with the final rolling score and the budget.",
        "",
    ]
    for algorithm, task, controllers in cells(settings):
        lines += [f"### {algorithm_label(algorithm)}, {task_label(task)}", ""]
        lines.append("| setting | " + " | ".join(controller_label(c) for c in controllers) + " |")
        lines.append("|---" * (len(controllers) + 1) + "|")
        for name, runs in settings.items():
            row = []
            for controller in controllers:
                seeds = of(runs, algorithm, task, controller)
                row.append(", ".join(seed_text(r) for r in seeds) if seeds else "")
            if any(row):
                lines.append(f"| {name} | " + " | ".join(row) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(settings: dict[str, list[RunResult]], out: Path) -> list[Path]:
    """curves.png and curves.pdf: one panel per algorithm x task x controller, each
    setting's median rolling score with its interquartile band; `released` in black, the
    others in distinct colours (tab20, in table order)."""
    panels = [(a, t, c) for a, t, cs in cells(settings) for c in cs]
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
    palette = plt.get_cmap("tab20").colors
    others = [name for name in settings if name != "released"]
    colors = {name: palette[i % len(palette)] for i, name in enumerate(others)}
    colors["released"] = "black"
    for ax, (algorithm, task, controller) in zip(axes.flat, panels, strict=False):
        for name, runs in settings.items():
            group = of(runs, algorithm, task, controller)
            if not group:
                continue
            grid = np.linspace(0, max(r.frames for r in group), GRID_POINTS)
            median, low, high = curve_band(group, grid)
            ax.plot(grid / 1e6, median, color=colors[name], label=name, lw=1.2)
            ax.fill_between(grid / 1e6, low, high, color=colors[name], alpha=0.15, lw=0)
        ax.axhline(0.8, color="0.5", lw=0.6, ls="--")
        label = controller_label(controller)
        ax.set_title(f"{algorithm_label(algorithm)} {task_label(task)}, {label}", fontsize=8)
        ax.set_xlabel("environment steps (M)", fontsize=7)
        ax.set_ylim(-0.02, 1.02)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    handles = {
        h.get_label(): h for ax in axes.flat for h in ax.get_lines() if h.get_label()[0] != "_"
    }
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="lower center",
        ncol=min(6, len(handles)),
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return save_figure(fig, [out / "curves.png", out / "curves.pdf"], dpi=110)


PROG = "python -m torchrl_actionspaces.analysis.ablation"


def readme_command(readme: Path) -> list[str]:
    """The arguments of the first `python -m torchrl_actionspaces.analysis.ablation` command in
    `readme` (up to the end of its code block, lines joined at trailing backslashes)."""
    text = readme.read_text()
    start = text.index(PROG) + len(PROG)
    return shlex.split(text[start : text.index("```", start)].replace("\\\n", " "))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="one subdirectory of runs per setting")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--order", help="comma-separated settings, in table order")
    parser.add_argument(
        "--also", action="append", default=[], metavar="NAME=DIR", help="DIR's runs as NAME"
    )
    parser.add_argument("--seeds", help='only these seeds, "0,1" or "0-1"')
    parser.add_argument("--tasks", help="only these tasks, comma-separated")
    parser.add_argument(
        "--horizon", help='per algorithm "sac=150000": longer runs read as this budget'
    )
    parser.add_argument("--no-figures", action="store_true", help="write the table only")
    args = parser.parse_args(argv)
    try:
        extra = {}
        for item in args.also:
            name, sep, path = item.partition("=")
            if not sep or not name:
                raise InputError(f"--also takes NAME=DIR, got {item!r}")
            extra[name] = find_runs([Path(path)])[0]
        horizons = parse_frames(args.horizon, list(ALGORITHMS))
        seeds = parse_seeds(args.seeds) if args.seeds else None
        tasks = args.tasks and parse_list(args.tasks, registry.task_order(), "task")
    except InputError as error:
        parser.error(str(error))
    order = args.order and args.order.split(",")
    settings = load_settings(args.root, order, extra)
    for name, runs in settings.items():
        runs = [
            r for r in runs if (seeds is None or r.seed in seeds) and (not tasks or r.task in tasks)
        ]
        settings[name] = [
            r if horizons[r.algorithm] is None else truncate(r, horizons[r.algorithm]) for r in runs
        ]
    args.out.mkdir(parents=True, exist_ok=True)
    text = table_markdown(settings)
    (args.out / "table.md").write_text(text + "\n")
    print(text)
    for path in [args.out / "table.md", *([] if args.no_figures else plot(settings, args.out))]:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_cli(main)
