"""`python -m torchrl_actionspaces.exploration`: what an untrained policy does in each action space
(`torchrl_actionspaces.analysis.exploration`)."""

from torchrl_actionspaces.analysis.exploration import main
from torchrl_actionspaces.cli import run_cli

if __name__ == "__main__":
    run_cli(main)
