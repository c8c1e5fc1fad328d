"""Publishing: a complete seed's small files copied into the committed tree (no
checkpoints, no replay buffer), its episodes packed and its logs thinned, or its compact
record (`compact.compact_published`)."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

from torchrl_actionspaces.records import episodes
from torchrl_actionspaces.records.compact import compact_published
from torchrl_actionspaces.study.plan import RunSpec, seed_state

LOG_BIN_STEPS = 10_000  # a published CSV log keeps one row per this many steps

# What the study's sweep, frozen at its commit, publishes for a seed: its episodes.csv
# gzipped (all three columns); `pack_published` turns it into episodes.npz.
FROZEN_SWEEP_EPISODES = "episodes.csv.gz"

def publish_seed(spec: RunSpec, seed: int, dest: Path, compact: bool = False) -> Path | None:
    """Copy a complete seed's small files into `dest` (same layout as the root): its
    config.yaml, summary.json, CSV logs and episodes.csv, then `pack_published` them;
    no checkpoints, no replay buffer; with `compact`, then its compact record
    (`compact.compact_published`: summary, config and a thinned curve). Returns the
    published directory, or None when the seed is not complete."""
    source = spec.run_dir(seed)
    if seed_state(source, spec.total_frames) != "complete":  # not run here, or not done
        return None
    target = dest / spec.cell / f"seed{seed}"
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for name in ("config.yaml", "summary.json", "episodes.csv"):
        shutil.copy2(source / name, target / name)
    for scalars in source.glob("*/scalars"):  # the CSV logger's <exp_name>/scalars/*.csv
        shutil.copytree(scalars, target / scalars.relative_to(source))
    pack_published(target)
    if compact:
        compact_published(target)
    return target


def snapshot_seed(spec: RunSpec, seed: int, dest: Path) -> Path | None:
    """Copy what a seed still training has so far into `dest` (same layout as
    `publish_seed`): its config.yaml and its episodes (as of its last checkpoint) as
    episodes.npz, no summary, so the analysis reads it as running and the sweep does not
    count it complete; publishing the seed when it completes replaces it. Returns the
    directory, or None when the seed is complete (here or in `dest`) or has no episodes
    yet."""
    source, target = spec.run_dir(seed), dest / spec.cell / f"seed{seed}"
    if "complete" in (seed_state(s, spec.total_frames) for s in (source, target)):
        return None
    if not (source / "config.yaml").exists() or not (source / "episodes.csv").exists():
        return None
    if not len(episodes.parse_csv((source / "episodes.csv").read_text())["end_step"]):
        return None
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for name in ("config.yaml", "episodes.csv"):
        shutil.copy2(source / name, target / name)
    pack_published(target)
    return target


def pack_published(seed_dir: Path) -> None:
    """Make a published seed directory small, in place: its episodes.csv (or the
    `FROZEN_SWEEP_EPISODES` the study's frozen sweep publishes) becomes episodes.npz
    (`episodes.write_npz`: end steps and scores), and each CSV log keeps one row per
    `LOG_BIN_STEPS` steps (`thin_log`). Episodes that do not parse raise before anything
    is written; each file is replaced atomically, and the CSV is deleted last, so a
    directory that still holds it has not been packed completely (packing it again
    finishes the job)."""
    sources = [seed_dir / n for n in ("episodes.csv", FROZEN_SWEEP_EPISODES)]
    sources = [path for path in sources if path.exists()]
    for path in sources:
        data = path.read_bytes()
        text = (gzip.decompress(data) if path.suffix == ".gz" else data).decode()
        episodes.write_npz(text, seed_dir / episodes.PUBLISHED)
    for log in seed_dir.glob("*/scalars/*.csv"):
        text = log.read_text()
        thinned = thin_log(text)
        if thinned != text:
            episodes.write_atomic(log, thinned.encode())
    for path in sources:
        path.unlink()


def thin_log(text: str, bin_steps: int = LOG_BIN_STEPS) -> str:
    """A CSV log (`step,value` rows, no header) keeping, of each run of consecutive rows
    in the same `bin_steps`-step bin (step // bin_steps), its last row, as written. A log
    with a row per episode (SAC: every 20-31 steps) keeps a row per `bin_steps` steps;
    one logged every `bin_steps` steps or less often (PPO's per-update rows) is kept
    whole. A resumed run's rows stay in their order."""
    lines = text.splitlines()
    bins = [int(line.split(",", 1)[0]) // bin_steps for line in lines]
    kept = [line for i, line in enumerate(lines) if i + 1 == len(lines) or bins[i + 1] != bins[i]]
    return "".join(f"{line}\n" for line in kept)
