"""The robustness study's results: per task, each action space's score under each
perturbation relative to its nominal score, over seeds; and steps to the criterion when
the controller's model is wrong from the start, beside the nominal runs.

    python -m torchrl_actionspaces.analysis.robustness STUDY --out DIR

STUDY holds `evaluations/` (the JSONs `torchrl_actionspaces.study.zero_shot` writes, one per
actor), `nominal/` and `mass_<scale>/` (run records). Writes, per task evaluated,
`robustness_<task>.md` (action space x perturbation: the mean over seeds of
r = score(perturbed) / score(nominal), each seed's mean score over its episodes, with a
95% percentile-bootstrap interval of that mean over seeds) and `robustness_<task>.png`
(the same as a heatmap); and `model_error.md` (steps to the criterion per model mass
scale, the median's ratio to nominal).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_actionspaces.analysis.beside import reached  # noqa: E402
from torchrl_actionspaces.analysis.curves import save_figure  # noqa: E402
from torchrl_actionspaces.analysis.results import find_runs  # noqa: E402
from torchrl_actionspaces.analysis.tables import Cell, Table, make_table  # noqa: E402
from torchrl_actionspaces.cli import run_cli  # noqa: E402
from torchrl_actionspaces.errors import MissingInputError  # noqa: E402
from torchrl_actionspaces.records.measure import bootstrap_interval  # noqa: E402
from torchrl_actionspaces.registry import CONTROLLERS, controller_label  # noqa: E402
from torchrl_actionspaces.study import ROBUSTNESS_DAMPING, ROBUSTNESS_GRID  # noqa: E402

Relative = dict[tuple[str, str], tuple[float, float, float, int]]  # mean, low, high, seeds


def read_evaluations(path: Path) -> list[dict]:
    """Every evaluation JSON under `path` (those with "perturbations")."""
    found = [json.loads(p.read_text()) for p in sorted(path.glob("*.json"))]
    found = [entry for entry in found if "perturbations" in entry]
    if not found:
        raise MissingInputError(f"no robustness evaluation under {path}")
    return found


def relative_scores(entries: list[dict], task: str) -> Relative:
    """{(controller, perturbation): (mean r over seeds, 95% interval, seeds)} of `task`."""
    ratios: dict[tuple[str, str], list[float]] = {}
    for entry in entries:
        if entry["task"] != task:
            continue
        scores = entry["perturbations"]
        nominal = scores["nominal"]["mean_score"]
        for name, result in scores.items():
            ratio = result["mean_score"] / nominal if nominal > 0 else np.nan
            ratios.setdefault((entry["controller"], name), []).append(ratio)
    out = {}
    for key, values in ratios.items():
        values = np.array(values)
        low, high = bootstrap_interval(values, np.mean)
        out[key] = (float(values.mean()), low, high, len(values))
    return out


def ordered(relative: Relative) -> tuple[list[str], list[str]]:
    """The controllers (registry order) and perturbations (the grid's order, then the
    damping columns beyond it) present."""
    controllers = [c for c in CONTROLLERS if any(key[0] == c for key in relative)]
    columns = [*ROBUSTNESS_GRID, *ROBUSTNESS_DAMPING]
    names = [n for n in columns if any(key[1] == n for key in relative)]
    return controllers, names


def relative_markdown(relative: Relative, task: str) -> str:
    """The table: a row per action space, a column per perturbation."""
    controllers, names = ordered(relative)
    lines = [
        f"| {task} | " + " | ".join(names) + " |",
        "|" + "---|" * (len(names) + 1),
    ]
    for controller in controllers:
        cells = []
        for name in names:
            mean, low, high, _ = relative.get((controller, name), (np.nan,) * 3 + (0,))
            text = f"{mean:.2f} [{low:.2f}, {high:.2f}]"
            cells.append("-" if np.isnan(mean) else f"**{text}**" if high < 1 else text)
        seeds = max(relative.get((controller, n), (0, 0, 0, 0))[3] for n in names)
        lines.append(f"| {controller_label(controller)} ({seeds}) | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Score under the perturbation / nominal score, mean over seeds (seeds in brackets "
        "after the action space) [95% bootstrap interval of the mean]; **bold**: the "
        "perturbation hurts (the interval lies below 1; an upper end of 0.995 or more "
        "shows as 1.00).",
    ]
    return "\n".join(lines) + "\n"


def plot_relative(relative: Relative, task: str, path: Path) -> Path:
    """The table as a heatmap (1 = as nominal)."""
    controllers, names = ordered(relative)
    grid = np.array([[relative.get((c, n), (np.nan,))[0] for n in names] for c in controllers])
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(names), 1.0 + 0.5 * len(controllers)))
    image = ax.imshow(grid, cmap="RdYlGn", vmin=0.0, vmax=1.2, aspect="auto")
    for (i, j), value in np.ndenumerate(grid):
        if not np.isnan(value):
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(controllers)), [controller_label(c) for c in controllers])
    ax.set_title(f"{task}: score / nominal score (mean over seeds)")
    fig.colorbar(image, ax=ax)
    fig.tight_layout()
    return save_figure(fig, [path])[0]


def mass_tables(study: Path) -> dict[float, Table]:
    """{model mass scale: steps-to-criterion table} of `study`'s nominal/ (1.0) and
    mass_<scale>/ run records (those present)."""
    folders = {1.0: study / "nominal"}
    folders |= {float(p.name.removeprefix("mass_")): p for p in sorted(study.glob("mass_*"))}
    tables = {}
    for scale, folder in sorted(folders.items()):
        if folder.is_dir():
            runs, unreadable = find_runs([folder])
            if runs:
                tables[scale] = make_table(runs, notes=unreadable)
    if 1.0 not in tables:
        raise MissingInputError(f"no nominal run records under {study / 'nominal'}")
    return tables


def ratio_text(cell: Cell, nominal: Cell) -> str:
    """The cell's median over the nominal median ("x1.42"), where both reached."""
    if cell.median is None or nominal.median is None:
        return ""
    if np.isinf(cell.median) or np.isinf(nominal.median):
        return ""
    return f" x{cell.median / nominal.median:.2f}"


def model_error_markdown(tables: dict[float, Table]) -> str:
    """A row per task and action space of the nominal runs; a column per model mass
    scale: median steps [interval] (seeds), seeds at the criterion, ratio to nominal."""
    nominal = tables[1.0]
    scales = [1.0] + sorted(s for s in tables if s != 1.0)
    labels = ["nominal" if s == 1.0 else f"model mass x{s:g}" for s in scales]
    lines = [
        "| task | action space | " + " | ".join(labels) + " |",
        "|" + "---|" * (2 + len(scales)),
    ]
    for algorithm in nominal.algorithms:
        for task in nominal.tasks:  # make_table's order: the registry's
            for controller in nominal.controllers:
                base = nominal.cells.get((algorithm, task, controller), Cell())
                if not base.values:
                    continue
                cells = []
                for scale in scales:
                    cell = tables[scale].cells.get((algorithm, task, controller), Cell())
                    if not cell.values:
                        cells.append("-")
                        continue
                    cells.append(
                        f"{cell.text()}, {reached(cell)} reached"
                        + (ratio_text(cell, base) if scale != 1.0 else "")
                    )
                lines.append(
                    f"| {task} | {controller_label(controller)} | " + " | ".join(cells) + " |"
                )
    lines += [
        "",
        "Millions of environment steps to the criterion (rolling score >= 0.8 over 100 "
        "episodes): median over seeds [95% bootstrap interval of the median] (seeds "
        "counted), seeds that reached it, and the median's ratio to the nominal median. "
        "'-': not run (the mass rows train the model-based action spaces only).",
    ]
    notes = [f"- {scale:g}: {note}" for scale in scales for note in tables[scale].notes]
    if notes:
        lines += ["", "Missing or incomplete runs, by model mass scale:", "", *notes]
    return "\n".join(lines) + "\n"


def write_results(study: Path, out: Path, figures: bool = True) -> list[Path]:
    """robustness_<task>.md (and .png with `figures`) for every task evaluated under
    study/evaluations, and model_error.md from study's run records."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if (study / "evaluations").is_dir():
        entries = read_evaluations(study / "evaluations")
        for task in sorted({entry["task"] for entry in entries}):
            relative = relative_scores(entries, task)
            table = out / f"robustness_{task}.md"
            table.write_text(relative_markdown(relative, task))
            written.append(table)
            if figures:
                written.append(plot_relative(relative, task, out / f"robustness_{task}.png"))
    table = out / "model_error.md"
    table.write_text(model_error_markdown(mass_tables(study)))
    return written + [table]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.analysis.robustness",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "study", type=Path, help="the study's folder: evaluations/, nominal/, mass_<scale>/"
    )
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")
    args = parser.parse_args(argv)
    for path in write_results(args.study, args.out, figures=not args.no_figures):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    run_cli(main)
