"""Regenerate the study's tables and paste them into the results page.

    python docs/results/update_page.py

Packs newly published seeds of the study and the ablation (`sweep.pack_published`:
episodes.npz, thinned CSV logs; their frozen sweeps publish episodes.csv.gz and whole logs;
committed ones stay), runs
the analysis over the committed runs (docs/results/study) into
docs/results/study/analysis, writes the profile's settings (study/settings.md), and
replaces what is between `<!-- name -->` and `<!-- /name -->` of docs/results/README.md with
the generated file of that name (table.md, aggregate.md; headings one level down, the
missing runs counted instead of listed; policies.md, from `docs/make_images.py
--study`, when it is there). The hand-written text between the blocks stays as it is.
"""

from __future__ import annotations

import gzip
import json
import os
import subprocess
from pathlib import Path

from torchrl_actionspaces import ablation, analysis, episodes, profiles, sweep

RESULTS = Path(__file__).resolve().parent
STUDY = RESULTS / "study"
ABLATION_RUNS = RESULTS / "ablation" / "runs"
ALGORITHMS, TASKS = ["ppo", "sac"], ["peg_insertion", "hammer", "pushing"]
CONTROLLERS = ["impedance", "inverse_dynamics", "joint_pd", "torque"]
EXPECTED = ["--algorithms", ",".join(ALGORITHMS), "--tasks", ",".join(TASKS)]
EXPECTED += ["--controllers", ",".join(CONTROLLERS), "--seeds", "0-4"]


def pack_new_seeds(tree: Path) -> None:
    """`sweep.pack_published` each seed directory under `tree` whose
    episodes.csv.gz is not committed as it is (untracked, or republished by the sweep's
    second pass; the study's frozen sweep publishes the CSV and whole logs), once it
    holds every episode its summary.json counts (the sweep publishes while this runs)."""
    changed = subprocess.run(
        ["git", "ls-files", "--others", "--modified", "--exclude-standard", "--", str(tree)],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    for name in sorted(set(changed)):
        path = Path(name)
        if path.name != episodes.PUBLISHED_BEFORE or not path.exists():
            continue
        try:  # the sweep may be writing it right now: leave it for the next run
            lines = gzip.decompress(path.read_bytes()).decode().count("\n")
            count = json.loads(path.with_name("summary.json").read_text())["episodes"]
        except (OSError, EOFError, ValueError, KeyError):
            count, lines = None, 0
        if count is None or lines != count + 1:
            print(f"{path}: not completely published yet, left as it is")
            continue
        try:
            sweep.pack_published(path.parent)
        except (OSError, ValueError) as error:  # the others are still packed
            print(f"{path.parent}: not packed ({error}), left as it is")


def main() -> None:
    os.chdir(RESULTS.parents[1])  # the repository: the tables' notes name paths from it
    pack_new_seeds(STUDY)
    pack_new_seeds(ABLATION_RUNS)
    out = STUDY / "analysis"
    analysis.main(["docs/results/study", "--out", "docs/results/study/analysis", *EXPECTED])
    # the ablation's table reads the study's seeds 0 and 1 as its released row
    ablation.main(ablation.readme_command(RESULTS / "ablation" / "README.md"))
    settings = profiles.profile_markdown("released", ALGORITHMS, TASKS, CONTROLLERS)
    (STUDY / "settings.md").write_text(settings)
    page = (RESULTS / "README.md").read_text()
    blocks = {"table.md": out, "aggregate.md": out, "policies.md": STUDY / "videos"}
    for name, where in blocks.items():
        if name == "policies.md" and not (where / name).exists():  # docs/make_images.py
            continue
        body = (where / name).read_text().strip()
        if body.startswith("# "):  # without its title
            body = body.split("\n", 1)[1].strip()
        lines = body.splitlines()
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
