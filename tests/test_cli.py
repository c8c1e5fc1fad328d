"""The command-line entry points: bad input is `<prog>: error: <message>` and exit status 2,
with no traceback; a crash keeps its exception (and so its traceback)."""

import subprocess
import sys

import pytest
import torch
import yaml
from tensordict import TensorDict
from test_recipes import RECIPES, SCRIPTS, SMALL, recipe

from torchrl_actionspaces import make_env
from torchrl_actionspaces.analysis import report
from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError


def cli_error(capsys, main, argv: list[str], prog: str = "ppo.py") -> str:
    """The one stderr line `run_cli(main, argv)` prints; asserts it exits with status 2."""
    with pytest.raises(SystemExit) as exit_info:
        run_cli(main, argv, prog=prog)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{prog}: error: "), err
    return err[len(f"{prog}: error: ") :].rstrip("\n")


@pytest.mark.parametrize(
    ("name", "argv", "message"),
    [
        ("ppo", ["learning_rate=1e-3"], "unknown config key 'learning_rate'; valid keys: task,"),
        ("ppo", ["lr=fast"], "config key 'lr' takes a float, got 'fast' (str)"),
        ("ppo", ["resume=maybe"], "config key 'resume' takes true/false, got 'maybe'"),
        ("ppo", ["seed"], "override 'seed' is not of the form key=value"),
        ("sac", ["total_frames=0"], "total_frames must be positive, got 0"),
        ("sac", ["logger.backend=tensorboard"], "unknown logger.backend 'tensorboard'"),
        ("ppo", ["controller=hybrid"], "unknown controller 'hybrid'; valid controllers:"),
        ("ppo", ["task=stacking"], "unknown task 'stacking'; valid tasks:"),
        (
            "ppo",
            ["controller_settings.gain=2"],
            "unknown impedance controller setting(s) ['gain']; valid: ",
        ),
        ("ppo", ["controller_settings.bound=[1, 2]"], "bound must be one number or 6 numbers"),
        ("ppo", ["controller_settings.bound=-1"], "bound must be positive and finite"),
        (
            "sac",
            ["controller=torque", "controller_settings.scale_nm=strong"],
            "bad torque setting in {'bound': 2.73, 'scale_nm': 'strong'}: could not convert",
        ),
        (
            "ppo",
            ["env_settings.physics_steps_per_substep=0"],
            "physics_steps_per_substep must be a positive integer, got 0",
        ),
        (
            "ppo",
            ["env_settings.episode_substeps=0"],
            "episode_substeps must be a positive integer, got 0",
        ),
        ("ppo", ["env_settings.observation=pixels"], "unknown observation 'pixels'; valid:"),
        (
            "sac",
            ["controller=joint_pd", "controller_settings.kd_from=mass"],
            "unknown kd_from 'mass'; valid choices: scaled, unscaled",
        ),
        ("sac", ["window=0"], "window must be positive, got 0"),
        ("ppo", ["lr=-1"], "lr must be positive, got -1.0"),
        ("ppo", ["clip_epsilon=0"], "clip_epsilon must be positive, got 0.0"),
        ("sac", ["lr=-3e-4"], "lr must be positive, got -0.0003"),
        ("sac", ["tau=0"], "tau must be positive, got 0.0"),
        ("td3", ["policy_delay=0"], "policy_delay must be positive, got 0"),
        ("td3", ["target_noise=nan"], "target_noise must be >= 0, got nan"),
        ("crossq", ["renorm_momentum=2"], "renorm_momentum must be in (0, 1], got 2"),
        ("ppo", ["gamma=2"], "gamma must be in (0, 1], got 2.0"),
        ("sac", ["gamma=0"], "gamma must be in (0, 1], got 0.0"),
        ("td3", ["gamma=1.5"], "gamma must be in (0, 1], got 1.5"),
        ("ppo", ["gae_lambda=1.5"], "gae_lambda must be in [0, 1], got 1.5"),
    ],
)
def test_bad_recipe_input_is_one_line_and_exit_2(tmp_path, capsys, name, argv, message):
    main = recipe(name).main
    error = cli_error(capsys, main, [*SMALL[name], f"output_dir={tmp_path}", *argv], f"{name}.py")
    assert error.startswith(message), error
    assert not list(tmp_path.glob("**/summary.json"))


@pytest.mark.parametrize("name", ["ppo", "sac", "td3", "crossq"])
def test_recipe_help_lists_every_setting_with_its_default_and_comment(tmp_path, capsys, name):
    """--help (or -h) prints usage and one line per setting of the recipe's yaml, nested
    ones dotted: key=default, then its comment; it trains nothing."""
    assert recipe(name).main(["--help", f"output_dir={tmp_path}"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {name}.py [key=value ...]")
    with open(RECIPES / f"{name}.yaml") as f:
        defaults = yaml.safe_load(f)
    keys = [k for k, v in defaults.items() if not isinstance(v, dict) or not v]
    keys += [f"logger.{k}" for k in defaults["logger"]]
    settings = [line.split()[0] for line in out.splitlines() if line.startswith("  ")]
    assert [s.partition("=")[0] for s in settings] == keys
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    assert lines["logger.backend=csv"].endswith("csv | wandb (offline) | none")
    assert "exit_on_agent_stop=false" in lines and lines["exit_on_agent_stop=false"].endswith(
        "(the sweep resumes them as fewer agents, which is cheaper)"
    )
    assert recipe(name).main(["-h"]) == 0 and capsys.readouterr().out == out
    assert not list(tmp_path.iterdir())


def test_resume_without_checkpoint_is_bad_input(tmp_path, capsys):
    """A resume of a folder without the run is one error line, and makes no folder."""
    error = cli_error(capsys, recipe("ppo").main, [f"output_dir={tmp_path}", "resume=true"])
    expected = tmp_path / "seed0" / "checkpoints"
    assert error == (
        f"resume=true but {expected} hold no checkpoint of a frame count common to all seeds"
    )
    assert not list(tmp_path.iterdir())


def test_status_passes_through_and_crashes_keep_their_exception(capsys):
    """main's int is the exit status, anything else exits 0; a ValueError that is not
    bad input (here a non-finite action, the policy's fault) propagates unchanged."""
    with pytest.raises(SystemExit) as exit_info:
        run_cli(lambda argv: 3, [])
    assert exit_info.value.code == 3
    with pytest.raises(SystemExit) as exit_info:
        run_cli(lambda argv: {"complete": True}, [])
    assert exit_info.value.code == 0

    def crash(argv):
        env = make_env("hammer", "torque", num_envs=2)
        env.reset()
        action = torch.tensor([[0.0] * 7, [float("nan")] * 7])
        env.step(TensorDict({"action": action}, batch_size=[2]))

    with pytest.raises(ValueError, match=r"non-finite .* env index\(es\) \[1\]") as crash_info:
        run_cli(crash, [])
    assert not isinstance(crash_info.value, InputError)
    assert capsys.readouterr().err == ""


def test_analysis_reports_a_crash_as_a_crash(tmp_path, monkeypatch):
    """A ValueError from deep inside the analysis (here the plotting) is not turned into a
    usage error: it propagates, where a missing run directory exits 2."""
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path / "missing"), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2

    def broken_plot(table, out):
        raise ValueError("matplotlib: bad figure")

    monkeypatch.setattr(report, "plot_curves", broken_plot)
    monkeypatch.setattr(report, "make_table", lambda *args, **kwargs: None)
    monkeypatch.setattr(report, "table_markdown", lambda table: "")
    monkeypatch.setattr(report, "table_latex", lambda table: "")
    with pytest.raises(ValueError, match="bad figure"):
        report.main([str(tmp_path), "--out", str(tmp_path / "out")])


@pytest.mark.parametrize(
    ("command", "last_line"),
    [
        (
            [str(SCRIPTS / "ppo.py"), "lr=fast"],
            "ppo.py: error: config key 'lr' takes a float, got 'fast' (str)",
        ),
        (
            [str(SCRIPTS / "sac.py"), "total_frames=-5"],
            "sac.py: error: total_frames must be positive, got -5",
        ),
        (
            [str(SCRIPTS / "ppo.py"), "controller=inverse_dynamics", "controller_settings.kp=1.0"],
            "ppo.py: error: inverse_dynamics controller setting 'kp' is now 'stiffness'",
        ),
        (
            ["-m", "torchrl_actionspaces.study.sweep", "--dry-run", "--seeds", "0-x"],
            'python -m torchrl_actionspaces.study.sweep: error: seeds must look like "0-4" or '
            "\"0,3,7\", got '0-x'",
        ),
        (
            ["-m", "torchrl_actionspaces.study.sweep", "--jobs", "0", "--tasks", "hammer"],
            "sweep.py: error: jobs must be positive, got 0",
        ),
        (
            ["-m", "torchrl_actionspaces.analysis", "no/such/dir", "--out", "x"],
            "python -m torchrl_actionspaces.analysis: error: no/such/dir does not exist",
        ),
    ],
)
def test_entry_points_exit_2_without_a_traceback(tmp_path, command, last_line):
    """Each entry point's `__main__` hook, as a user runs it."""
    done = subprocess.run(
        [sys.executable, *command, *(["--root", str(tmp_path)] if "--jobs" in command else [])],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1] == last_line
