"""PPO on one task x controller cell: `python recipes/ppo.py key=value ...`.

The recipe is torchrl_actionspaces/recipes/ppo.py, its settings ppo.yaml beside it.
"""

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.recipes.ppo import main

if __name__ == "__main__":
    run_cli(main)
