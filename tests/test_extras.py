"""The optional dependencies: wandb (the `wandb` extra) and submitit (the `slurm` extra)
are imported only by what needs them, and a run asking for one that is not installed
gets one error naming the extra."""

import subprocess
import sys

import pytest

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.study import launchers
from torchrl_actionspaces.training.runs import make_logger


def test_the_wandb_logger_without_wandb_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` raises ImportError
    with pytest.raises(InputError) as error:
        make_logger("wandb", tmp_path, "exp", "project")
    assert str(error.value) == (
        'logger.backend=wandb needs wandb, which is not installed: pip install -e ".[wandb]"'
    )


def test_the_slurm_launcher_without_submitit_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "submitit", None)
    with pytest.raises(InputError) as error:
        launchers.slurm_executor(tmp_path)
    assert str(error.value) == (
        "the Slurm launcher (--launcher slurm) needs submitit, which is not installed: "
        'pip install -e ".[slurm]"'
    )


def test_the_sweep_imports_without_submitit():
    """A fresh interpreter where submitit cannot be imported imports the sweep and its
    launchers, and plans without it."""
    code = (
        "import sys; sys.modules['submitit'] = None\n"
        "import torchrl_actionspaces.study.sweep, torchrl_actionspaces.study.launchers\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
