"""`python -m torchrl_actionspaces.beside`: a second study's cells beside the first's
(`torchrl_actionspaces.analysis.beside`)."""

from torchrl_actionspaces.analysis.beside import main
from torchrl_actionspaces.cli import run_cli

if __name__ == "__main__":
    run_cli(main)
