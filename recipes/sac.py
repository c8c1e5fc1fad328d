"""SAC on one task x controller cell: `python recipes/sac.py key=value ...`.

The recipe is torchrl_actionspaces/recipes/sac.py, its settings sac.yaml beside it.
"""

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.recipes.sac import main

if __name__ == "__main__":
    run_cli(main)
