"""Recipe configs: a YAML file of defaults plus `key=value` command-line overrides.

Keys are dotted for nested sections (`logger.backend=wandb`). A value is parsed as YAML
(`lr=1e-3`, `resume=true`, `controller_settings.bound=[1, 1, 1, 0.5, 0.5, 0.5]`) and must
match the type of its default; sections whose default is an empty mapping
(`controller_settings`, `env_settings`) accept any key, checked later by `make_env`.

A config with a `profile` key (the recipes') is resolved for its task x controller x
algorithm cell (`torchrl_actionspaces.profiles`): yaml defaults < the profile's values
< explicit overrides.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from torchrl_actionspaces.profiles import check_profile, profile_overrides

Config = dict[str, Any]
FREE_SECTIONS = ("controller_settings", "env_settings")


def parse_seeds(text: str | int | list) -> list[int]:
    """Seeds as "0,1,2", a range "0-4", a mix ("0-2,7"), one integer or a list of them."""
    if isinstance(text, bool):
        raise ValueError(f"seeds must be non-negative integers, got {text!r}")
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
        raise ValueError(f'seeds must look like "0-4" or "0,3,7", got {text!r}') from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"seeds must be non-negative integers, got {text!r}")
    return sorted(set(seeds))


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
        cfg = yaml.safe_load(f)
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
            raise ValueError(f"config key {key!r} takes true/false, got {value!r}")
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
        raise ValueError(
            f"config key {key!r} takes a {type(default).__name__}, got {value!r} "
            f"({type(value).__name__})"
        )
    return value


def apply_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A copy of `cfg` with `key=value` overrides applied; unknown keys raise ValueError."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override {item!r} is not of the form key=value")
        _set(cfg, key, yaml.safe_load(raw) if raw else None)
    return cfg


def _set(cfg: Config, key: str, value: Any) -> None:
    """cfg[dotted key] = value, in place; unknown keys and wrong types raise ValueError."""
    *sections, leaf = key.split(".")
    node = cfg
    for part in sections:
        node = node.get(part) if isinstance(node, dict) else None
    if not isinstance(node, dict) or (
        leaf not in node and not (len(sections) == 1 and sections[0] in FREE_SECTIONS)
    ):
        raise ValueError(f"unknown config key {key!r}; valid keys: {', '.join(_keys(cfg))}")
    node[leaf] = _check_type(key, node[leaf], value) if leaf in node else value
