"""Per-algorithm defaults of the action spaces (the action bounds) and the reward scale.

The released code gave each controller an unnormalised Box in policy units: PPO's
Gaussian (std 1 at the start) explored in these units and was clipped to the Box; SAC
squashed with tanh onto it. So the bound sets how far an untrained policy moves the arm.
"""

from __future__ import annotations

from typing import Any

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot import JOINT_LIMIT_RAD

ALGORITHMS = ("ppo", "sac")


def controller_defaults(controller: str, algorithm: str) -> dict[str, Any]:
    """Controller settings (bound, and for SAC + inverse dynamics scale and Kp)."""
    if algorithm not in ALGORITHMS:
        raise InputError(
            f"unknown algorithm {algorithm!r}; valid algorithms: {', '.join(ALGORITHMS)}"
        )
    half_range = JOINT_LIMIT_RAD
    table = {
        ("torque", "ppo"): {"bound": 136.0},  # joint 1 up to 300 N m
        ("torque", "sac"): {"bound": 2.73},  # joint 1 up to 6 N m
        ("joint_pd", "ppo"): {"bound": (half_range / 0.4).tolist()},
        ("joint_pd", "sac"): {"bound": (0.2 * half_range).tolist()},
        ("inverse_dynamics", "ppo"): {"bound": half_range.tolist()},
        ("inverse_dynamics", "sac"): {
            "bound": (3 * half_range).tolist(),
            "scale_rad": 1.0,
            "kp": 1.0,
        },
        ("impedance", "ppo"): {"bound": 1.0},
        ("impedance", "sac"): {"bound": [1.67, 1.67, 1.67, 0.6, 0.6, 0.6]},
        # Not in the paper or the released code. Their pose part has the impedance
        # controller's meaning (a pose delta per action, the task's scales) and so its
        # bounds: the same reach for an untrained policy. Variable impedance's stiffness
        # numbers are bounded by 1 for both algorithms (the controller appends it): the
        # log map's domain, [K_min, K_max]; SAC's tanh covers it, PPO's std-1 Gaussian
        # is clipped to it.
        ("osc", "ppo"): {"bound": 1.0},
        ("osc", "sac"): {"bound": [1.67, 1.67, 1.67, 0.6, 0.6, 0.6]},
        ("variable_impedance", "ppo"): {"bound": 1.0},
        ("variable_impedance", "sac"): {"bound": [1.67, 1.67, 1.67, 0.6, 0.6, 0.6]},
    }
    if (controller, algorithm) not in table:
        valid = sorted({c for c, _ in table})
        raise InputError(
            f"unknown controller {controller!r}; valid controllers: {', '.join(valid)}"
        )
    return dict(table[controller, algorithm])


def default_reward_scale(task: str, algorithm: str) -> float:
    """SAC on hammering scales the reward by 100 (released; unscaled SAC did not learn)."""
    return 100.0 if (algorithm, task) == ("sac", "hammer") else 1.0
