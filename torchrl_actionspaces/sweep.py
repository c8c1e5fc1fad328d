"""`python -m torchrl_actionspaces.sweep`: the study's sweep (`torchrl_actionspaces.study`)."""

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.study.sweep import main

if __name__ == "__main__":
    run_cli(main)
