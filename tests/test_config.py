"""Config overrides: numbers parse as a user writes them, and every documented command's
`key=value` arguments load."""

import math
import re
import shlex
from pathlib import Path

import pytest

from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.training.config import load_config, parse_value

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1e-3", 1e-3),
        ("2.5E-4", 2.5e-4),
        ("1E6", 1e6),
        ("1e+3", 1000.0),
        (".5", 0.5),
        ("-.5", -0.5),
        ("+2.", 2.0),
        ("1_000.25", 1000.25),
        ("3.0e-4", 3e-4),
    ],
)
def test_floats_parse_as_python_writes_them(text, expected):
    value = parse_value(text)
    assert type(value) is float and value == expected


@pytest.mark.parametrize(
    "text, expected", [("1_000_000", 1_000_000), ("010", 10), ("-3", -3), ("0", 0)]
)
def test_ints_parse_as_python_writes_them(text, expected):
    """Underscores group digits; a leading zero is decimal (YAML 1.1 alone reads 010 as 8)."""
    value = parse_value(text)
    assert type(value) is int and value == expected


def test_non_numbers_stay_what_yaml_makes_them():
    assert parse_value("1e-3e") == "1e-3e"
    assert parse_value("1__0") == "1__0"
    assert parse_value("1:30") == "1:30"  # YAML 1.1 alone: sexagesimal 90
    assert parse_value("true") is True
    assert parse_value("[1, .5, 2e-1]") == [1, 0.5, 0.2]
    assert parse_value(".inf") == math.inf and parse_value("-.inf") == -math.inf
    assert math.isnan(parse_value(".nan"))


def test_overrides_fill_keys_with_the_default_type():
    cfg = load_config(
        RECIPES / "ppo.yaml",
        ["lr=1e-3", "total_frames=1_000_000", "clip_epsilon=.5", "frames_per_batch=4e3"],
    )
    assert cfg["lr"] == 1e-3 and type(cfg["lr"]) is float
    assert cfg["total_frames"] == 1_000_000 and type(cfg["total_frames"]) is int
    assert cfg["clip_epsilon"] == 0.5
    assert cfg["frames_per_batch"] == 4000 and type(cfg["frames_per_batch"]) is int
    with pytest.raises(ValueError, match="'total_frames' takes an int, got 1.5"):
        load_config(RECIPES / "ppo.yaml", ["total_frames=1.5"])
    with pytest.raises(ValueError, match="'lr' takes a float, got '1e-3e'"):
        load_config(RECIPES / "ppo.yaml", ["lr=1e-3e"])


def documented_commands() -> list[tuple[str, list[str]]]:
    """(recipe, key=value arguments) of every `python recipes/<name>.py ...` command in the
    README and in the yaml files' comment headers (line continuations joined)."""
    texts = [(ROOT / "README.md").read_text()]
    for path in RECIPES.glob("*.yaml"):
        texts.append("\n".join(line.lstrip("# ") for line in path.read_text().splitlines()))
    commands = []
    for text in texts:
        text = text.replace("\\\n", " ")
        for match in re.finditer(r"python recipes/(\w+)\.py([^\n`]*)", text):
            args = [arg for arg in shlex.split(match[2]) if "=" in arg]
            commands.append((match[1], args))
    return commands


def test_every_documented_command_loads():
    """The commands in the README and the yaml headers (`lr=1e-3` among them) load."""
    commands = documented_commands()
    assert ("ppo", ["task=hammer", "lr=1e-3"]) in commands
    assert ("sac", ["task=pushing"]) in commands
    for recipe, args in commands:
        cfg = load_config(RECIPES / f"{recipe}.yaml", args)
        for arg in args:
            key, _, raw = arg.partition("=")
            node = cfg
            for part in key.split("."):
                node = node[part]
            assert node == parse_value(raw), (recipe, arg)
