"""Regenerate the study's tables and paste them into the results page.

    python docs/results/update_page.py

Turns the episodes of newly published seeds into episodes.npz (the study's frozen sweep
publishes episodes.csv.gz; `episodes.write_npz`, lossless: committed ones stay), runs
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

from torchrl_actionspaces import analysis, episodes, profiles

RESULTS = Path(__file__).resolve().parent
STUDY = RESULTS / "study"
ALGORITHMS, TASKS = ["ppo", "sac"], ["peg_insertion", "hammer", "pushing"]
CONTROLLERS = ["impedance", "inverse_dynamics", "joint_pd", "torque"]
EXPECTED = ["--algorithms", ",".join(ALGORITHMS), "--tasks", ",".join(TASKS)]
EXPECTED += ["--controllers", ",".join(CONTROLLERS), "--seeds", "0-4"]


def pack_new_episodes() -> None:
    """Rewrite each episodes.csv.gz under the study that is not committed as it is
    (untracked, or republished by the sweep's second pass) as episodes.npz, once it
    holds every episode its summary.json counts (the sweep publishes while this runs)."""
    changed = subprocess.run(
        ["git", "ls-files", "--others", "--modified", "--exclude-standard", "--", str(STUDY)],
        capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    for name in sorted(set(changed)):
        path = Path(name)
        if path.name != episodes.PUBLISHED_BEFORE or not path.exists():
            continue
        summary = path.with_name("summary.json")
        try:  # the sweep may be writing it right now: leave it for the next run
            text = gzip.decompress(path.read_bytes()).decode()
            count = json.loads(summary.read_text())["episodes"]
        except (OSError, EOFError, ValueError, KeyError):
            count, text = None, ""
        if count is None or len(text.splitlines()) != count + 1:
            print(f"{path}: not completely published yet, left as it is")
            continue
        try:
            episodes.write_npz(text, path.with_name(episodes.PUBLISHED))
        except (OSError, ValueError) as error:  # the others are still packed
            print(f"{path}: not packed ({error}), left as it is")
            continue
        path.unlink()


def main() -> None:
    os.chdir(RESULTS.parents[1])  # the repository: the tables' notes name paths from it
    pack_new_episodes()
    out = STUDY / "analysis"
    analysis.main(["docs/results/study", "--out", "docs/results/study/analysis", *EXPECTED])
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
