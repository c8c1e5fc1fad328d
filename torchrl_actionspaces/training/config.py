"""Recipe configs: a YAML file of defaults plus `key=value` command-line overrides.

Keys are dotted for nested sections (`logger.backend=wandb`). A value is parsed as YAML
(`resume=true`, `controller_settings.bound=[1, 1, 1, 0.5, 0.5, 0.5]`) with numbers as
Python writes them (`1e-3`, `2.5E-4`, `1_000_000`, `.5`; YAML 1.1 alone reads `1e-3` as a
string and `010` as octal 8) and must match the type of its default; an integral float
fills an int key (`total_frames=1e6`). Sections whose default is an empty mapping
(`controller_settings`, `env_settings`) accept any key, checked later by `make_env`.

A config with a `profile` key (the recipes') is resolved for its task x controller x
algorithm cell (`torchrl_actionspaces.training.profiles`): yaml defaults < the profile's values
< explicit overrides. A recipe's `output_dir` left null is the cell's own directory
(`recipe_config`, `default_output_dir`).
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import yaml

from torchrl_actionspaces.errors import CorruptFileError, InputError, MissingInputError
from torchrl_actionspaces.registry import ALGORITHMS
from torchrl_actionspaces.training.profiles import check_profile, profile_overrides

Config = dict[str, Any]
FREE_SECTIONS = ("controller_settings", "env_settings")

_INT_TAG, _FLOAT_TAG = "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_DIGITS = r"[0-9](?:_?[0-9])*"
_EXPONENT = rf"[eE][-+]?{_DIGITS}"
_INT = re.compile(rf"^[-+]?{_DIGITS}$")
_FLOAT = re.compile(
    rf"^[-+]?(?:{_DIGITS}\.(?:{_DIGITS})?(?:{_EXPONENT})?|\.{_DIGITS}(?:{_EXPONENT})?"
    rf"|{_DIGITS}{_EXPONENT}|\.(?:inf|Inf|INF))$|^\.(?:nan|NaN|NAN)$"
)


def _construct_float(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float:
    """float() of the scalar; YAML's `.inf` / `-.inf` / `.nan` lose their dot first."""
    text = loader.construct_scalar(node)
    if text[-1].isalpha():
        text = text.replace(".", "", 1)
    return float(text)


class _Loader(yaml.SafeLoader):
    """YAML's safe loader with Python's number literals (int(), float()) for plain scalars."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver(_INT_TAG, _INT, list("-+0123456789"))
_Loader.add_implicit_resolver(_FLOAT_TAG, _FLOAT, list("-+.0123456789"))
_Loader.add_constructor(_INT_TAG, lambda loader, node: int(loader.construct_scalar(node)))
_Loader.add_constructor(_FLOAT_TAG, _construct_float)


def parse_value(text: str) -> Any:
    """A YAML value with Python's number literals: `1e-3` -> 0.001, `1_000_000` -> 1000000."""
    return yaml.load(text, Loader=_Loader)


def read_yaml_file(path: str | Path, *, python_numbers: bool = False) -> Config:
    """The mapping a YAML file of settings holds (a run's config.yaml), read with YAML's
    safe loader (`python_numbers`: with Python's number literals, as the recipes' own
    files are read); CorruptFileError when it is not YAML or not a mapping."""
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.load(f, Loader=_Loader) if python_numbers else yaml.safe_load(f)
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or getattr(error, "reason", None) or error
        raise CorruptFileError(f"{path} is corrupt: not YAML ({problem}{where})") from None
    if not isinstance(data, dict):
        raise CorruptFileError(
            f"{path} is corrupt: a {type(data).__name__}, not the mapping of settings a run writes"
        )
    return data


def parse_seeds(text: str | int | list) -> list[int]:
    """Seeds as "0,1,2", a range "0-4", a mix ("0-2,7"), one integer or a list of them."""
    if isinstance(text, bool):
        raise InputError(f"seeds must be non-negative integers, got {text!r}")
    if isinstance(text, int):
        text = str(text)
    if isinstance(text, list):
        text = ",".join(str(item) for item in text)
    seeds: list[int] = []
    try:
        for item in str(text).split(","):
            low, _, high = item.strip().partition("-")
            seeds += range(int(low), int(high or low) + 1)
    except ValueError:
        raise InputError(f'seeds must look like "0-4" or "0,3,7", got {text!r}') from None
    if not seeds or min(seeds) < 0:
        raise InputError(f"seeds must be non-negative integers, got {text!r}")
    return sorted(set(seeds))


def parse_list(text: str, valid: tuple[str, ...], what: str) -> list[str]:
    """A comma-separated list of names, each one of `valid`."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    unknown = [item for item in items if item not in valid]
    if unknown or not items:
        raise InputError(
            f"unknown {what} {', '.join(unknown) or '(none)'}; valid: {', '.join(valid)}"
        )
    return items


def parse_frames(text: str | None, algorithms: list[str]) -> dict[str, int | None]:
    """`--total-frames`: one number for every algorithm, or "ppo=1000000,sac=250000"."""
    frames: dict[str, int | None] = dict.fromkeys(algorithms)
    if text is None:
        return frames
    if "=" not in text:
        return dict.fromkeys(algorithms, _frame_count(text))
    for item in text.split(","):
        algorithm, _, value = item.partition("=")
        parse_list(algorithm, ALGORITHMS, "algorithm")
        frames[algorithm.strip()] = _frame_count(value)
    return frames


def _frame_count(text: str) -> int:
    """A step count written as an int or an integral float ("500000", "5e5", "1_000_000")."""
    value = parse_value(text)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise InputError(f"total frames must be an integer, got {text!r}")
    return value


def config_seeds(cfg: Config) -> list[int]:
    """The seeds a recipe trains, one agent each: `seeds` if set, else [`seed`]."""
    return parse_seeds(cfg["seed"] if cfg.get("seeds") is None else cfg["seeds"])


def load_config(
    path: str | Path, overrides: list[str] | tuple[str, ...] = (), algorithm: str | None = None
) -> Config:
    """Defaults from the YAML file at `path`, then each `key=value` override in order.

    With a `profile` key in the file, the profile's values for the cell (task and
    controller as overridden, `algorithm`) go between the two; without `algorithm` the
    profile's names are only checked.
    """
    with open(path) as f:
        cfg = yaml.load(f, Loader=_Loader)
    explicit = apply_overrides(cfg, overrides)
    if "profile" not in cfg:
        return explicit
    rows = {k: _names(explicit[k]) for k in ("released", "paper")}
    check_profile(explicit["profile"], **rows)
    if algorithm is None:
        return explicit
    values = profile_overrides(
        explicit["profile"], explicit["task"], explicit["controller"], algorithm, **rows
    )
    cfg = copy.deepcopy(cfg)
    for key, value in values.items():
        _set(cfg, key, value)
    return apply_overrides(cfg, overrides)


def default_output_dir(cfg: Config, algorithm: str) -> str:
    """Where a recipe run writes when `output_dir` is not given: one directory per
    algorithm, task, controller and profile, with the profile's switched rows, e.g.
    `runs/ppo_hammer_torque_paper` or `runs/ppo_hammer_joint_pd_paper+released=ppo_lr`."""
    name = f"{algorithm}_{cfg['task']}_{cfg['controller']}_{cfg.get('profile', 'paper')}"
    for key in ("released", "paper"):
        rows = _names(cfg.get(key))
        if rows:
            name += f"+{key}={','.join(rows)}"
    return f"runs/{name}"


def _names(text: str | None) -> tuple[str, ...]:
    """Comma-separated names ("ppo_lr,hammer_episode") as a tuple; None or "" is empty."""
    return tuple(name.strip() for name in (text or "").split(",") if name.strip())


def _keys(cfg: Config, prefix: str = "") -> list[str]:
    out = []
    for k, v in cfg.items():
        if isinstance(v, dict) and k not in FREE_SECTIONS:
            out += _keys(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}")
    return out


def _check_type(key: str, default: Any, value: Any) -> Any:
    if default is None or value is None:
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"config key {key!r} takes true/false, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, float) and isinstance(value, str):
        try:  # YAML 1.1 reads 1e-3 (no dot) as a string
            return float(value)
        except ValueError:
            pass
    if isinstance(default, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, type(default)) or isinstance(value, bool) != isinstance(default, bool):
        kind = type(default).__name__
        raise InputError(
            f"config key {key!r} takes {'an' if kind[0] in 'aeiou' else 'a'} {kind}, "
            f"got {value!r} ({type(value).__name__})"
        )
    return value


def apply_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A copy of `cfg` with `key=value` overrides applied; unknown keys raise InputError."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise InputError(f"override {item!r} is not of the form key=value")
        _set(cfg, key, parse_value(raw) if raw else None)
    return cfg


def _set(cfg: Config, key: str, value: Any) -> None:
    """cfg[dotted key] = value, in place; unknown keys and wrong types raise InputError."""
    *sections, leaf = key.split(".")
    node = cfg
    for part in sections:
        node = node.get(part) if isinstance(node, dict) else None
    if not isinstance(node, dict) or (
        leaf not in node and not (len(sections) == 1 and sections[0] in FREE_SECTIONS)
    ):
        raise InputError(f"unknown config key {key!r}; valid keys: {', '.join(_keys(cfg))}")
    node[leaf] = _check_type(key, node[leaf], value) if leaf in node else value


# Settings a resumed run may change: its budget, where and how it reports, which of its
# seeds go on. Any other explicit setting must equal the run's own (its config.yaml).
RESUME_MAY_CHANGE = (
    "total_frames",
    "output_dir",
    "resume",
    "overwrite",
    "seed",
    "seeds",
    "progress",
    "checkpoint_interval",
    "torch_threads",
    "video_interval",
    "stop_at_criterion",
    "exit_on_agent_stop",
    "logger",
)


# Settings that are fractions, and their ranges: a discount of 1 is no discount, above 1
# the returns grow without bound; 0 discounts everything after the first reward
FRACTIONS = {"gamma": "(0, 1]", "gae_lambda": "[0, 1]"}


def check_fractions(cfg: Config) -> None:
    """InputError unless each of `FRACTIONS` that `cfg` has lies in its range."""
    for key, interval in FRACTIONS.items():
        value = cfg.get(key)
        if value is None:
            continue
        above_low = value >= 0 if interval.startswith("[") else value > 0
        if not (above_low and value <= 1):
            raise InputError(f"{key} must be in {interval}, got {value}")


def recipe_config(path: str | Path, overrides: list[str], algorithm: str) -> Config:
    """A recipe's settings (`recipe_settings`), checked (its fractions in range), with
    `output_dir` the cell's own directory when it is not given (`default_output_dir`)."""
    cfg = recipe_settings(path, overrides, algorithm)
    check_fractions(cfg)
    if cfg.get("output_dir", "") is None:
        cfg["output_dir"] = default_output_dir(cfg, algorithm)
    return cfg


def recipe_settings(path: str | Path, overrides: list[str], algorithm: str) -> Config:
    """A recipe's settings: `load_config`, or with `resume=true` the run's own.

    Resuming reads `output_dir/seed<k>/config.yaml` of the seeds given (default: every
    seed directory holding one) and takes its settings, so that `output_dir=... resume=true
    total_frames=N` continues the run as it was trained. An explicit setting that differs
    from the run's raises InputError, except those in `RESUME_MAY_CHANGE`. Nothing is
    written. Without any config.yaml there is no run to take settings from: the
    settings are `load_config`'s (and the recipe reports the missing checkpoints)."""
    with open(path) as f:
        defaults = yaml.load(f, Loader=_Loader)
    explicit = apply_overrides(defaults, overrides)
    if explicit.get("resume") and explicit.get("overwrite"):
        raise InputError(
            "resume=true continues the run in output_dir and overwrite=true replaces it: "
            "give one of them"
        )
    if not explicit.get("resume"):
        return load_config(path, overrides, algorithm)
    if explicit["output_dir"] is None:  # the cell's default directory, as trained
        explicit["output_dir"] = default_output_dir(
            load_config(path, overrides, algorithm), algorithm
        )
    out = Path(explicit["output_dir"])
    keys = {item.partition("=")[0] for item in overrides}
    if keys & {"seed", "seeds"}:
        seeds = config_seeds(explicit)
    else:
        seeds = sorted(
            int(p.name[4:])
            for p in out.glob("seed*")
            if p.name[4:].isdigit() and (p / "config.yaml").exists()
        )
    files = [out / f"seed{seed}" / "config.yaml" for seed in seeds]
    present = [file for file in files if file.exists()]
    if not present:
        return load_config(path, overrides, algorithm)
    if len(present) < len(files):
        missing = next(file for file in files if not file.exists())
        raise MissingInputError(f"resume=true but {missing} is missing: no such run to resume")
    saved = [read_yaml_file(file, python_numbers=True) for file in files]
    run = saved[0]
    if run.get("algorithm") != algorithm:
        raise InputError(
            f"resume=true but {files[0]} is a {run.get('algorithm')} run, not {algorithm}"
        )
    for file, other in zip(files[1:], saved[1:], strict=True):
        differ = sorted(
            key
            for key in run.keys() | other.keys()
            if key not in RESUME_MAY_CHANGE and run.get(key) != other.get(key)
        )
        if differ:
            raise InputError(
                f"resume=true but {files[0]} and {file} differ in {', '.join(differ)}: "
                "resume those seeds one at a time (seeds=...)"
            )
    cfg = copy.deepcopy(defaults)
    for key, default in cfg.items():
        if key in run and key not in ("seed", "seeds"):
            nested = isinstance(default, dict) and key not in FREE_SECTIONS
            cfg[key] = {**default, **run[key]} if nested else run[key]
    for item in overrides:
        key = item.partition("=")[0]
        if key.split(".")[0] in RESUME_MAY_CHANGE:
            continue
        wanted = _get(apply_overrides(cfg, [item]), key)
        if wanted != _get(cfg, key):
            raise InputError(
                f"resume=true but {item} conflicts with the run's {key}="
                f"{_get(cfg, key, '(unset)')} ({files[0]}); drop it to continue the run, "
                "or train a new run in another output_dir"
            )
    cfg = apply_overrides(cfg, overrides)  # the others equal the run's own
    cfg["output_dir"] = str(out)  # where the run is now
    if not keys & {"seed", "seeds"}:
        cfg["seed"], cfg["seeds"] = seeds[0], seeds
    return cfg


def _get(cfg: Config, key: str, missing: Any = None) -> Any:
    """cfg[dotted key], or `missing` when a part of it is not there."""
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return missing
        node = node[part]
    return node


def config_help(path: str | Path) -> str:
    """Every setting of the YAML file at `path` as `key=default  comment`, one line each
    (a comment continued on the next lines joined to it), nested keys dotted."""
    lines: list[list[str]] = []  # [key=default, comment]
    sections: list[tuple[int, str]] = []  # (indent, name) of the open sections
    for raw in Path(path).read_text().splitlines():
        text, _, comment = raw.partition("#")
        indent, comment = len(raw) - len(raw.lstrip()), comment.strip()
        if not text.strip():
            if comment and indent and lines:  # an indented comment line goes on
                lines[-1][1] = f"{lines[-1][1]} {comment}".strip()
            continue
        key, _, value = text.strip().partition(":")
        sections = [(i, name) for i, name in sections if i < indent]
        if not value.strip():  # a section: its keys follow, indented
            sections.append((indent, key))
            continue
        dotted = ".".join([*(name for _, name in sections), key])
        lines.append([f"{dotted}={value.strip()}", comment])
    width = max(len(setting) for setting, _ in lines)
    return "\n".join(f"  {setting:<{width}}  {comment}".rstrip() for setting, comment in lines)


def recipe_help(script: str | Path, doc: str) -> str:
    """A recipe's `--help`: usage, the first paragraph of its docstring `doc`, and its
    settings with their defaults (`config_help` of the YAML file beside it)."""
    script = Path(script)
    summary = " ".join(doc.strip().split("\n\n")[0].split())
    return (
        f"usage: {script.name} [key=value ...]\n\n{summary}\n\n"
        f"settings (key=default, from {script.with_suffix('.yaml').name}; the profile's "
        "values replace some defaults per cell):\n"
        f"{config_help(script.with_suffix('.yaml'))}"
    )
