"""`python -m torchrl_actionspaces.ablation`: the ablation's table and curves
(`torchrl_actionspaces.analysis.ablation`)."""

from torchrl_actionspaces.analysis.ablation import main
from torchrl_actionspaces.cli import run_cli

if __name__ == "__main__":
    run_cli(main)
