"""Per-algorithm defaults of the action spaces (the action bounds: `registry`) and the
reward scale."""

from __future__ import annotations

import copy
from typing import Any

from torchrl_actionspaces import registry
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import ALGORITHMS


def controller_defaults(controller: str, algorithm: str) -> dict[str, Any]:
    """Controller settings (bound, and for SAC + inverse dynamics scale and Kp): the
    registry entry's for `algorithm`, a copy."""
    if algorithm not in ALGORITHMS:
        raise InputError(
            f"unknown algorithm {algorithm!r}; valid algorithms: {', '.join(ALGORITHMS)}"
        )
    return copy.deepcopy(dict(registry.controller(controller).defaults[algorithm]))


def default_reward_scale(task: str, algorithm: str) -> float:
    """SAC on hammering scales the reward by 100 (released; unscaled SAC did not learn)."""
    return 100.0 if (algorithm, task) == ("sac", "hammer") else 1.0
