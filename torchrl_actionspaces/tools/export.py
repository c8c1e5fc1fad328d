"""Export every agent of a run as a published actor (`training.actors`: its weights as
tensors, its architecture as data).

    python -m torchrl_actionspaces.tools.export RUN_DIR OUT_DIR

For each agent of RUN_DIR (`trained.load_policies`: the run, or each `seed<k>/` under it)
writes OUT_DIR/<algorithm>_<task>_<controller>_seed<k>.pt and .json beside it;
`python -m torchrl_actionspaces.tools.evaluate OUT_DIR/<name>.json` evaluates one.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.training.actors import export_actor
from torchrl_actionspaces.training.trained import load_policies


def export_actors(run_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """`export_actor` for every agent of `run_dir`; the JSON paths, by seed."""
    return [export_actor(agent, Path(out_dir)) for agent in load_policies(run_dir)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.export", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("run_dir", type=Path, help="a run directory, or one holding seed<k>/")
    parser.add_argument("out_dir", type=Path, help="where the .pt and .json files go")
    args = parser.parse_args(argv)
    for path in export_actors(args.run_dir, args.out_dir):
        print(f"wrote {path} and {path.with_suffix('.pt').name}")
    return 0


if __name__ == "__main__":
    run_cli(main)
