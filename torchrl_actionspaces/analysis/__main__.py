"""`python -m torchrl_actionspaces.analysis`: `report.main`."""

from torchrl_actionspaces.analysis.report import main
from torchrl_actionspaces.cli import run_cli

if __name__ == "__main__":
    run_cli(main)
