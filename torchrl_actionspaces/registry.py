"""The registry: every task and every controller, with what the rest of the package reads
about it.

A task is its env class, the label its tables and figures print, its name in the
gymnasium ids, its row in the paper's study and the released scene's settings; a
controller is its transform class, label, colour, gymnasium name, action bound per
algorithm, its column in the paper's study and the released code's settings of it.
`make_env`, `defaults.controller_defaults`, the profiles, the gymnasium ids, the sweep
and the analysis all read these entries, so a new controller is its class and one
`Controller` entry below (or `register_controller` at run time), a new task its env
class and one `Task` entry.

`TASKS` and `CONTROLLERS` are live read-only views, name -> class, in registration
order.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from torchrl_actionspaces.envs import ArmTaskEnv, HammerEnv, PegInsertionEnv, PushingEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot import JOINT_LIMIT_RAD
from torchrl_actionspaces.transforms import (
    ControllerTransform,
    ImpedanceController,
    InverseDynamicsController,
    JointPDController,
    OperationalSpaceController,
    TorqueController,
    VariableImpedanceController,
)

ALGORITHMS = ("ppo", "sac")
Friction = tuple[float | None, float | None, float | None]  # robot, tool, scene geoms


@dataclass(frozen=True)
class Task:
    """One task.

    Args:
        name: its name in configs, run directories and `make_env`.
        env: its `ArmTaskEnv` subclass.
        label: its name in tables and figures ("peg insertion").
        gym_name: its part of the gymnasium id ("PegInsertion").
        paper_order: its row among the paper's tasks (1 first); None: not in the
            paper's study.
        released_friction: the released scene's sliding friction of the robot, tool and
            scene geoms (None keeps ours for that part); None: no released scene, and
            `profile=released` refuses the task.
    """

    name: str
    env: type[ArmTaskEnv]
    label: str
    gym_name: str
    paper_order: int | None = None
    released_friction: Friction | None = None


@dataclass(frozen=True)
class Controller:
    """One controller (action space).

    Args:
        name: its name in configs, run directories and `make_env`.
        transform: its `ControllerTransform` subclass.
        label: its name in tables and figures ("joint PD").
        color: its matplotlib colour in the figures.
        gym_name: its part of the gymnasium id ("JointPD").
        defaults: per algorithm (each of `ALGORITHMS`), the settings `make_env` gives it
            beneath the user's: the action bound (policy units), and any other.
        paper_order: its column among the paper's controllers (1 first); None: not in
            the paper's study.
        released: the released code's settings of it where they differ from ours
            (constructor keyword -> value: the profiles' released rows).
    """

    name: str
    transform: type[ControllerTransform]
    label: str
    color: str
    gym_name: str
    defaults: Mapping[str, Mapping[str, Any]]
    paper_order: int | None = None
    released: Mapping[str, Any] = field(default_factory=dict)


_TASKS: dict[str, Task] = {}
_CONTROLLERS: dict[str, Controller] = {}


class _Classes(Mapping):
    """name -> class of the entries of one registry, live and read-only."""

    def __init__(self, entries: dict, attribute: str) -> None:
        self._entries, self._attribute = entries, attribute

    def __getitem__(self, name: str) -> type:
        return getattr(self._entries[name], self._attribute)

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return repr(dict(self))


TASKS: Mapping[str, type[ArmTaskEnv]] = _Classes(_TASKS, "env")
CONTROLLERS: Mapping[str, type[ControllerTransform]] = _Classes(_CONTROLLERS, "transform")


def task(name: str) -> Task:
    """The entry of task `name`; InputError naming the valid ones if there is none."""
    if name not in _TASKS:
        raise InputError(f"unknown task {name!r}; valid tasks: {', '.join(_TASKS)}")
    return _TASKS[name]


def controller(name: str) -> Controller:
    """The entry of controller `name`; InputError naming the valid ones if there is none."""
    if name not in _CONTROLLERS:
        raise InputError(
            f"unknown controller {name!r}; valid controllers: {', '.join(_CONTROLLERS)}"
        )
    return _CONTROLLERS[name]


def _in_paper_order(entries: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the paper's names in its order, the others in registration order)."""
    paper = [e for e in entries.values() if e.paper_order is not None]
    paper.sort(key=lambda e: e.paper_order)
    others = [e for e in entries.values() if e.paper_order is None]
    return tuple(e.name for e in paper), tuple(e.name for e in others)


def controller_label(name: str) -> str:
    """A controller's label; its name where it is not registered (a run of other code)."""
    return _CONTROLLERS[name].label if name in _CONTROLLERS else name


def controller_color(name: str) -> str | None:
    """A controller's colour; None (matplotlib's next) where it is not registered."""
    return _CONTROLLERS[name].color if name in _CONTROLLERS else None


def task_label(name: str) -> str:
    """A task's label; its name where it is not registered."""
    return _TASKS[name].label if name in _TASKS else name


def study_controllers() -> tuple[str, ...]:
    """The paper's controllers, in its table's column order."""
    return _in_paper_order(_CONTROLLERS)[0]


def later_controllers() -> tuple[str, ...]:
    """The controllers outside the paper's study, in registration order."""
    return _in_paper_order(_CONTROLLERS)[1]


def study_tasks() -> tuple[str, ...]:
    """The paper's tasks, in its table's row order."""
    return _in_paper_order(_TASKS)[0]


def task_order() -> tuple[str, ...]:
    """Every task: the paper's in its order, then the others."""
    return sum(_in_paper_order(_TASKS), ())


def controller_order() -> tuple[str, ...]:
    """Every controller: the paper's in its order, then the others."""
    return sum(_in_paper_order(_CONTROLLERS), ())


def register_task(entry: Task) -> Task:
    """Add a task (its name not yet taken); returns the entry."""
    if entry.name in _TASKS:
        raise InputError(f"task {entry.name!r} is registered already")
    if not (isinstance(entry.env, type) and issubclass(entry.env, ArmTaskEnv)):
        raise InputError(f"task {entry.name!r}: env must be an ArmTaskEnv subclass")
    _TASKS[entry.name] = entry
    return entry


def register_controller(entry: Controller) -> Controller:
    """Add a controller (its name not yet taken, defaults for every algorithm, each with
    a bound); returns the entry."""
    if entry.name in _CONTROLLERS:
        raise InputError(f"controller {entry.name!r} is registered already")
    if not (isinstance(entry.transform, type) and issubclass(entry.transform, ControllerTransform)):
        raise InputError(
            f"controller {entry.name!r}: transform must be a ControllerTransform subclass"
        )
    if set(entry.defaults) != set(ALGORITHMS) or not all(
        "bound" in settings for settings in entry.defaults.values()
    ):
        raise InputError(
            f"controller {entry.name!r}: defaults must give a bound for each of "
            f"{', '.join(ALGORITHMS)}"
        )
    _CONTROLLERS[entry.name] = entry
    return entry


def unregister_task(name: str) -> Task:
    """Remove task `name`; returns its entry."""
    return _TASKS.pop(task(name).name)


def unregister_controller(name: str) -> Controller:
    """Remove controller `name`; returns its entry."""
    return _CONTROLLERS.pop(controller(name).name)


# --- the tasks ---------------------------------------------------------------------------
register_task(
    Task(
        "peg_insertion",
        PegInsertionEnv,
        label="peg insertion",
        gym_name="PegInsertion",
        paper_order=1,
        released_friction=(0.2, 0.3, 0.2),  # the collision class; the peg tip geom 0.3
    )
)
register_task(
    Task(
        "hammer",
        HammerEnv,
        label="hammering",
        gym_name="Hammer",
        paper_order=2,
        # the collision class of full_hammer_experiment_no_gravity
        released_friction=(0.6, 0.6, 0.6),
    )
)
register_task(
    Task(
        "pushing",
        PushingEnv,
        label="pushing",
        gym_name="Pushing",
        paper_order=3,
        # robot class 0.6, peg tip 0.3; table and block 0.2 in both
        released_friction=(0.6, 0.3, None),
    )
)

# --- the controllers ---------------------------------------------------------------------
# The released code gave each controller an unnormalised Box in policy units: PPO's
# Gaussian (std 1 at the start) explored in these units and was clipped to the Box; SAC
# squashed with tanh onto it. So the bound sets how far an untrained policy moves the arm.
_POSE_SAC_BOUND = [1.67, 1.67, 1.67, 0.6, 0.6, 0.6]
register_controller(
    Controller(
        "torque",
        TorqueController,
        label="torque",
        color="C3",
        gym_name="Torque",
        # joint 1 up to 300 N m (PPO), up to 6 N m (SAC)
        defaults={"ppo": {"bound": 136.0}, "sac": {"bound": 2.73}},
        paper_order=4,
    )
)
register_controller(
    Controller(
        "joint_pd",
        JointPDController,
        label="joint PD",
        color="C2",
        gym_name="JointPD",
        defaults={
            "ppo": {"bound": (JOINT_LIMIT_RAD / 0.4).tolist()},
            "sac": {"bound": (0.2 * JOINT_LIMIT_RAD).tolist()},
        },
        paper_order=3,
        released={"kd_from": "unscaled"},
    )
)
register_controller(
    Controller(
        "inverse_dynamics",
        InverseDynamicsController,
        label="inverse dynamics",
        color="C1",
        gym_name="InverseDynamics",
        defaults={
            "ppo": {"bound": JOINT_LIMIT_RAD.tolist()},
            "sac": {"bound": (3 * JOINT_LIMIT_RAD).tolist(), "scale_rad": 1.0, "kp": 1.0},
        },
        paper_order=2,
        released={"inverse_dynamics_form": "continuous"},
    )
)
register_controller(
    Controller(
        "impedance",
        ImpedanceController,
        label="impedance",
        color="C0",
        gym_name="Impedance",
        defaults={"ppo": {"bound": 1.0}, "sac": {"bound": _POSE_SAC_BOUND}},
        paper_order=1,
        released={"inverse_dynamics_form": "continuous"},
    )
)
# Not in the paper or the released code. Their pose part has the impedance controller's
# meaning (a pose delta per action, the task's scales) and so its bounds: the same reach
# for an untrained policy. Variable impedance's stiffness numbers are bounded by 1 for
# both algorithms (the controller appends it): the log map's domain, [K_min, K_max];
# SAC's tanh covers it, PPO's std-1 Gaussian is clipped to it.
register_controller(
    Controller(
        "osc",
        OperationalSpaceController,
        label="OSC",
        color="C4",
        gym_name="OSC",
        defaults={"ppo": {"bound": 1.0}, "sac": {"bound": _POSE_SAC_BOUND}},
    )
)
register_controller(
    Controller(
        "variable_impedance",
        VariableImpedanceController,
        label="variable impedance",
        color="C5",
        gym_name="VariableImpedance",
        defaults={"ppo": {"bound": 1.0}, "sac": {"bound": _POSE_SAC_BOUND}},
    )
)
