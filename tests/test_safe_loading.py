"""Loading a checkpoint or a policy runs no code from it (issue #34): a checkpoint holding
an object that would run code when unpickled is refused by resume, by `load_policies`
and by `evaluate`, with an `error:` line, and the code does not run."""

import shutil
from pathlib import Path

import pytest
import torch
from test_cli import cli_error
from test_recipes import SMALL, recipe, run

from torchrl_actionspaces import evaluate
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.policy import load_policies

FRAMES = 1024  # the trained run's one checkpoint


class RunsCode:
    """Unpickled, it writes `marker`: any code a hostile checkpoint could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return exec, (f"open({self.marker!r}, 'w').write('ran')",)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A one-seed PPO run of FRAMES steps, to copy from."""
    out = tmp_path_factory.mktemp("trained")
    run("ppo", out, f"total_frames={FRAMES}", "logger.backend=none")
    return out


def checkpoint_of(run_dir: Path) -> Path:
    return run_dir / "seed0" / "checkpoints" / f"ckpt_{FRAMES:012d}.pt"


@pytest.fixture
def hostile(trained, tmp_path) -> tuple[Path, Path]:
    """A copy of the trained run whose checkpoint holds a RunsCode, and its marker."""
    run_dir, marker = tmp_path / "run", tmp_path / "code_ran"
    shutil.copytree(trained, run_dir)
    torch.save({"frames": FRAMES, "agents": {"x": RunsCode(marker)}}, checkpoint_of(run_dir))
    return run_dir, marker


def test_the_hostile_checkpoint_runs_code_when_unpickled_without_restriction(hostile):
    """The control: what the other tests refuse does run code under torch.load's
    weights_only=False, which resume and load_policies used."""
    run_dir, marker = hostile
    torch.load(checkpoint_of(run_dir), weights_only=False)
    assert marker.read_text() == "ran"


def test_resume_refuses_a_checkpoint_that_would_run_code(hostile, capsys):
    run_dir, marker = hostile
    argv = [*SMALL["ppo"], f"output_dir={run_dir}", f"total_frames={2 * FRAMES}", "resume=true"]
    message = cli_error(capsys, recipe("ppo").main, [*argv, "logger.backend=none"])
    assert "not only tensors and plain data" in message and "convert_checkpoints" in message
    assert not marker.exists()


def test_load_policies_and_evaluate_refuse_a_checkpoint_that_would_run_code(hostile, capsys):
    run_dir, marker = hostile
    with pytest.raises(InputError, match="not only tensors and plain data"):
        load_policies(run_dir)
    message = cli_error(capsys, evaluate.main, [str(run_dir), "--episodes", "1"], "evaluate")
    assert str(checkpoint_of(run_dir)) in message
    assert not marker.exists()
    assert not (run_dir / "eval.json").exists()
