"""Bad input: the errors a user's settings, names, paths or command lines cause.

`InputError` is a ValueError, so `except ValueError` still catches it; the command-line
entry points (`cli.run_cli`) turn it, and only it, into `error: <message>` and exit
status 2. A ValueError that is not an InputError is a bug or a crash and keeps its
traceback. `optional_module` imports a dependency of an extra, or says which extra.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from types import ModuleType
from typing import Any


class InputError(ValueError):
    """A setting, name or value the user gave is unknown, of the wrong type or impossible."""


class MissingInputError(InputError, FileNotFoundError):
    """A file or directory the user named (a run directory, a checkpoint) is not there."""


class CorruptFileError(InputError):
    """A file the user pointed at is there but damaged: not what this project writes."""


def optional_module(name: str, extra: str, use: str) -> ModuleType:
    """`import name`, a dependency only `use` needs; if it is not installed, an InputError
    naming the extra that installs it (`pip install -e ".[extra]"`)."""
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise InputError(
            f'{use} needs {name}, which is not installed: pip install -e ".[{extra}]"'
        ) from error


def check_positive(cfg: Mapping[str, Any], *keys: str) -> None:
    """InputError unless every `cfg[key]` is > 0 (budgets, sizes, intervals)."""
    for key in keys:
        if not cfg[key] > 0:
            raise InputError(f"{key} must be positive, got {cfg[key]}")
