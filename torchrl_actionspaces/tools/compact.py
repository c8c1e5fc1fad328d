"""Compact published runs in place: `records.compact.compact_published` on every seed
directory under the directories given.

    python -m torchrl_actionspaces.tools.compact DIR [DIR ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import MissingInputError
from torchrl_actionspaces.records.compact import compact_published


def main(argv: list[str] | None = None) -> int:
    """`python -m torchrl_actionspaces.tools.compact DIR ...`: every published seed
    directory (one holding summary.json) under each DIR becomes its compact record."""
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.compact",
        description=main.__doc__.splitlines()[0],
    )
    parser.add_argument("dirs", nargs="+", type=Path, metavar="DIR")
    args = parser.parse_args(argv)
    for root in args.dirs:
        if not root.is_dir():
            raise MissingInputError(f"{root} is not a directory")
        for summary in sorted(root.rglob("summary.json")):
            compact_published(summary.parent)
            print(f"compact: {summary.parent}")
    return 0


if __name__ == "__main__":
    run_cli(main, prog="python -m torchrl_actionspaces.tools.compact")
