"""Regenerate the study's tables and paste them into the results page.

    python docs/results/update_page.py [--figures]

Packs newly published seeds of the study and the ablation (`publish.pack_published`:
episodes.npz, thinned CSV logs; their frozen sweeps publish episodes.csv.gz and whole logs;
committed ones stay), runs
the analysis over the committed runs (docs/results/study) into
docs/results/study/analysis, writes the profile's settings (study/settings.md), and
replaces what is between `<!-- name -->` and `<!-- /name -->` of docs/results/README.md with
the generated file of that name (table.md, aggregate.md; headings one level down, the
missing runs counted instead of listed, aggregate.md's rank tables and per-cell cost a
link; policies.md,
from `docs/make_images.py --study`, when it is there; the third learner's summary from
`analysis.learners`, which the learners page gives the command of). The hand-written
text between the blocks stays as it is.
"""

from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

from torchrl_actionspaces.analysis import ablation, report
from torchrl_actionspaces.records import episodes
from torchrl_actionspaces.study import publish
from torchrl_actionspaces.training import profiles

RESULTS = Path(__file__).resolve().parent
STUDY = RESULTS / "study"
ABLATION_RUNS = RESULTS / "ablation" / "runs"
ALGORITHMS, TASKS = ["ppo", "sac"], ["peg_insertion", "hammer", "pushing"]
CONTROLLERS = ["impedance", "inverse_dynamics", "joint_pd", "torque"]
# aggregate.md's last section (a row per cell) stays there; the page links to it
COST = "## Runs: cost and unstable episodes"
COST_LINK = (
    "The ranks per task, and per cell the seeds, unstable episodes and wall time: "
    "[`study/analysis/aggregate.md`](study/analysis/aggregate.md#runs-cost-and-unstable-episodes)."
)
RANKS = "| controller |"  # aggregate.md's rank tables start so; the page leaves them out
LEARNERS = RESULTS / "learners" / "analysis" / "summary.md"  # analysis.learners'


def without_ranks(lines: list[str]) -> list[str]:
    """aggregate.md's lines without its rank tables (each from its `RANKS` header to the
    blank line after it, that blank line included)."""
    out, skipping = [], False
    for line in lines:
        if line.startswith(RANKS):
            skipping = True
        elif skipping and not line.startswith("|"):
            skipping = False
            continue
        if not skipping:
            out.append(line)
    return out
EXPECTED = ["--algorithms", ",".join(ALGORITHMS), "--tasks", ",".join(TASKS)]
EXPECTED += ["--controllers", ",".join(CONTROLLERS), "--seeds", "0-4"]


def published_count(seed_dir: Path) -> int | None:
    """How many episodes a published seed directory holds: its episodes.csv.gz's rows
    (the frozen sweep's), else its episodes.npz's; None if neither reads whole."""
    try:
        if (seed_dir / publish.FROZEN_SWEEP_EPISODES).exists():
            text = gzip.decompress((seed_dir / publish.FROZEN_SWEEP_EPISODES).read_bytes()).decode()
            return text.count("\n") - 1
        return len(episodes.read_episodes(seed_dir)[0])
    except (OSError, EOFError, ValueError):
        return None


def pack_new_seeds(tree: Path) -> list[Path]:
    """`publish.pack_published` each seed directory under `tree` that is not committed as
    it is (untracked, or republished by the sweep's second pass; the frozen sweeps
    publish episodes.csv.gz and whole logs), once it holds every episode its
    summary.json counts. Returns the directories that do not yet: the sweep publishes
    while this runs, summary.json before the episodes."""
    changed = subprocess.run(
        ["git", "ls-files", "--others", "--modified", "--exclude-standard", "--", str(tree)],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    names = {"summary.json", publish.FROZEN_SWEEP_EPISODES}
    waiting = []
    for seed_dir in sorted({Path(n).parent for n in changed if Path(n).name in names}):
        try:
            count = json.loads((seed_dir / "summary.json").read_text())["episodes"]
        except (OSError, ValueError, KeyError):
            count = None
        if count is None or published_count(seed_dir) != count:
            waiting.append(seed_dir)
        elif (seed_dir / publish.FROZEN_SWEEP_EPISODES).exists():
            publish.pack_published(seed_dir)
    return waiting


def main() -> None:
    os.chdir(RESULTS.parents[1])  # the repository: the tables' notes name paths from it
    waiting = pack_new_seeds(STUDY) + pack_new_seeds(ABLATION_RUNS)
    if waiting:  # the tables would read them half-published
        listed = "\n".join(f"  {path}" for path in waiting)
        raise SystemExit(f"not completely published yet, run again in a moment:\n{listed}")
    out = STUDY / "analysis"
    figures = [] if "--figures" in sys.argv[1:] else ["--no-figures"]
    study = ["docs/results/study", "--out", "docs/results/study/analysis"]
    report.main([*study, *EXPECTED, *figures])
    # the ablation's table reads the study's seeds 0 and 1 as its released row
    ablation.main([*ablation.readme_command(RESULTS / "ablation" / "README.md"), *figures])
    settings = profiles.profile_markdown("released", ALGORITHMS, TASKS, CONTROLLERS)
    (STUDY / "settings.md").write_text(settings)
    page = (RESULTS / "README.md").read_text()
    blocks = {
        "table.md": out / "table.md",
        "aggregate.md": out / "aggregate.md",
        "policies.md": STUDY / "videos" / "policies.md",
        "learners": LEARNERS,
    }
    for name, path in blocks.items():
        if name == "policies.md" and not path.exists():  # docs/make_images.py
            continue
        body = path.read_text().strip()
        if body.startswith("# "):  # without its title
            body = body.split("\n", 1)[1].strip()
        if COST in body:
            body = body[: body.index(COST)].strip() + "\n\n" + COST_LINK
        lines = without_ranks(body.splitlines())
        missing = [line for line in lines if line.startswith("- missing: ")]
        lines = [line for line in lines if line not in missing]
        if missing:  # listed in study/analysis/table.md; here only their number
            lines.append(f"- {len(missing)} runs missing, listed in `study/analysis/table.md`")
        body = "\n".join("#" + line if line.startswith("## ") else line for line in lines)
        begin, end = f"<!-- {name} -->\n", f"<!-- /{name} -->"
        if begin not in page or end not in page:
            raise ValueError(f"{RESULTS / 'README.md'} has no `{begin.strip()}` ... `{end}` block")
        start, stop = page.index(begin) + len(begin), page.index(end)
        page = page[:start] + body + "\n" + page[stop:]
    (RESULTS / "README.md").write_text(page)
    print(f"updated {RESULTS / 'README.md'}")


if __name__ == "__main__":
    main()
