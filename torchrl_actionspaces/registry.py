"""The registry: every task, controller and algorithm, with what the rest of the package
reads about it.

A task is its env class, the label its tables and figures print, its name in the
gymnasium ids, its row in the paper's study and the released scene's settings; a
controller is its transform class, label, colour, gymnasium name, action bound per
action family, its column in the paper's study and the released code's settings of it;
an algorithm is its recipe, its action family, how its agents are built, act and are
exported, its budget in a study and its reward scale. `make_env`,
`controller_defaults`, the profiles, the gymnasium ids, the sweep, evaluation,
export and the analysis all read these entries, so a new controller is its class and one
`Controller` entry below (or `register_controller` at run time), a new task its env
class and one `Task` entry, a new algorithm its recipe and one `Algorithm` entry.

`TASKS` and `CONTROLLERS` are live read-only views, name -> class, in registration
order; `ALGORITHMS` name -> entry.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn
from torchrl.data import TensorSpec

from torchrl_actionspaces.algorithms import crossq, sac, td3
from torchrl_actionspaces.algorithms.crossq import CrossQAgents, make_crossq_networks
from torchrl_actionspaces.algorithms.ensemble import StackedMLP
from torchrl_actionspaces.algorithms.ppo import PPOAgents, make_ppo_actor_critic
from torchrl_actionspaces.algorithms.sac import SACAgents, make_sac_networks
from torchrl_actionspaces.algorithms.td3 import TD3Agents, make_td3_networks
from torchrl_actionspaces.envs import ArmTaskEnv, HammerEnv, PegInsertionEnv, PushingEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.recipes import RECIPES
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD
from torchrl_actionspaces.transforms.base import ControllerTransform
from torchrl_actionspaces.transforms.impedance import ImpedanceController
from torchrl_actionspaces.transforms.inverse_dynamics import InverseDynamicsController
from torchrl_actionspaces.transforms.joint_pd import JointPDController
from torchrl_actionspaces.transforms.osc import OperationalSpaceController
from torchrl_actionspaces.transforms.torque import TorqueController
from torchrl_actionspaces.transforms.variable_impedance import VariableImpedanceController

# A policy's action distribution, the key of a controller's defaults: "gaussian" acts in
# the controller's units and is clipped to its bound (PPO's Gaussian); "squashed" acts in
# normalised units a in [-1, 1], the env receiving mid + half a (tanh onto the bound).
FAMILIES = ("gaussian", "squashed")
DEFAULT_ALGORITHM = "ppo"  # make_env's, whose defaults are the released PPO configs'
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
        defaults: per action family (each of `FAMILIES`), the settings `make_env` gives
            it beneath the user's: the action bound (policy units), and any other.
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


@dataclass(frozen=True)
class Algorithm:
    """One learning algorithm.

    Args:
        name: its name in configs, run directories, the sweep and `make_env`.
        label: its name in tables and figures ("SAC").
        recipe: its recipe module's file; its settings are the `.yaml` beside it.
        family: its policy's action distribution (one of `FAMILIES`): which of a
            controller's defaults it gets, and whether its actions are normalised.
        networks: (observation size, the env's action spec, the run's config) -> one
            agent's freshly initialised networks (from torch's global generator).
        stack: (the agents' networks, the run's config) -> their K-agent module.
        act: (agents, observation [K, n, obs], deterministic) -> action [K, n, A], a
            draw of each policy (noise from torch's global generator) or its mode: in
            the controller's units ("gaussian") or normalised ("squashed").
        actor: one agent's module -> (its actor's StackedMLP, the exported actor's
            distribution fields, its weights besides the MLP's): what export writes.
        study_frames: its budget per seed in a study (environment steps).
        reward_scale: task -> the reward scale of a run whose `reward_scale` is null.
        released_as: the algorithm whose released settings and corrections the profiles
            give it: its own name where the released code had it, else the nearest.
        initial_value: (agents, observation [K, n, obs]) -> V(s) [K, n] of an on-policy
            agent's critic (the exploration analysis's critic lag); None off-policy.
        paper_order: its place among the paper's algorithms (1 first); None: not in the
            paper's study.
    """

    name: str
    label: str
    recipe: Path
    family: str
    networks: Callable[[int, TensorSpec, Mapping[str, Any]], Any]
    stack: Callable[[list, Mapping[str, Any]], nn.Module]
    act: Callable[[nn.Module, Tensor, bool], Tensor]
    actor: Callable[[nn.Module], tuple[StackedMLP, dict[str, Any], dict[str, Tensor]]]
    study_frames: int
    reward_scale: Callable[[str], float]
    released_as: str
    initial_value: Callable[[nn.Module, Tensor], Tensor] | None = None
    paper_order: int | None = None

    @property
    def config(self) -> Path:
        """Its recipe's settings file."""
        return self.recipe.with_suffix(".yaml")


_TASKS: dict[str, Task] = {}
_CONTROLLERS: dict[str, Controller] = {}
_ALGORITHMS: dict[str, Algorithm] = {}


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


class _Entries(Mapping):
    """name -> entry of one registry, live and read-only."""

    def __init__(self, entries: dict) -> None:
        self._entries = entries

    def __getitem__(self, name: str) -> Any:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"({', '.join(map(repr, self._entries))})"


TASKS: Mapping[str, type[ArmTaskEnv]] = _Classes(_TASKS, "env")
CONTROLLERS: Mapping[str, type[ControllerTransform]] = _Classes(_CONTROLLERS, "transform")
ALGORITHMS: Mapping[str, Algorithm] = _Entries(_ALGORITHMS)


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


def algorithm(name: str) -> Algorithm:
    """The entry of algorithm `name`; InputError naming the valid ones if there is none."""
    if name not in _ALGORITHMS:
        raise InputError(
            f"unknown algorithm {name!r}; valid algorithms: {', '.join(_ALGORITHMS)}"
        )
    return _ALGORITHMS[name]


def _in_paper_order(entries: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(the paper's names in its order, the others in registration order)."""
    paper = [e for e in entries.values() if e.paper_order is not None]
    paper.sort(key=lambda e: e.paper_order)
    others = [e for e in entries.values() if e.paper_order is None]
    return tuple(e.name for e in paper), tuple(e.name for e in others)


def controller_defaults(controller_name: str, algorithm_name: str) -> dict[str, Any]:
    """Controller settings `make_env` gives beneath the user's (the bound, and for a
    squashed policy with inverse dynamics its scale and gain): the controller entry's for
    the algorithm's action family, a copy."""
    family = algorithm(algorithm_name).family
    return copy.deepcopy(dict(controller(controller_name).defaults[family]))


def default_reward_scale(task_name: str, algorithm_name: str) -> float:
    """The reward scale of a run whose `reward_scale` is null: the algorithm's rule."""
    return algorithm(algorithm_name).reward_scale(task_name)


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


def study_algorithms() -> tuple[str, ...]:
    """The paper's algorithms, in its order."""
    return _in_paper_order(_ALGORITHMS)[0]


def later_algorithms() -> tuple[str, ...]:
    """The algorithms outside the paper's study, in registration order."""
    return _in_paper_order(_ALGORITHMS)[1]


def algorithm_label(name: str) -> str:
    """An algorithm's label; its name in capitals where it is not registered."""
    return _ALGORITHMS[name].label if name in _ALGORITHMS else name.upper()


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
    """Add a controller (its name not yet taken, defaults for every action family, each
    with a bound); returns the entry."""
    if entry.name in _CONTROLLERS:
        raise InputError(f"controller {entry.name!r} is registered already")
    if not (isinstance(entry.transform, type) and issubclass(entry.transform, ControllerTransform)):
        raise InputError(
            f"controller {entry.name!r}: transform must be a ControllerTransform subclass"
        )
    if set(entry.defaults) != set(FAMILIES) or not all(
        "bound" in settings for settings in entry.defaults.values()
    ):
        raise InputError(
            f"controller {entry.name!r}: defaults must give a bound for each action family "
            f"({', '.join(FAMILIES)})"
        )
    _CONTROLLERS[entry.name] = entry
    return entry


def register_algorithm(entry: Algorithm) -> Algorithm:
    """Add an algorithm (its name not yet taken, a known action family, a recipe file and
    its settings beside it, released as a registered algorithm or itself); returns it."""
    if entry.name in _ALGORITHMS:
        raise InputError(f"algorithm {entry.name!r} is registered already")
    if entry.family not in FAMILIES:
        raise InputError(
            f"algorithm {entry.name!r}: family {entry.family!r} is not one of "
            f"{', '.join(FAMILIES)}"
        )
    if not (entry.recipe.is_file() and entry.config.is_file()):
        raise InputError(
            f"algorithm {entry.name!r}: no recipe {entry.recipe} with settings {entry.config}"
        )
    if entry.released_as != entry.name and entry.released_as not in _ALGORITHMS:
        raise InputError(
            f"algorithm {entry.name!r}: released_as {entry.released_as!r} is not registered"
        )
    _ALGORITHMS[entry.name] = entry
    return entry


def unregister_task(name: str) -> Task:
    """Remove task `name`; returns its entry."""
    return _TASKS.pop(task(name).name)


def unregister_controller(name: str) -> Controller:
    """Remove controller `name`; returns its entry."""
    return _CONTROLLERS.pop(controller(name).name)


def unregister_algorithm(name: str) -> Algorithm:
    """Remove algorithm `name`; returns its entry."""
    return _ALGORITHMS.pop(algorithm(name).name)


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
# The "gaussian" defaults are the released PPO configs', the "squashed" ones the released
# SAC configs' (SAC was the released code's one squashed policy: a later squashed learner
# gets its settings, so that the comparison changes the learner and nothing else).
_POSE_SQUASHED_BOUND = [1.67, 1.67, 1.67, 0.6, 0.6, 0.6]
register_controller(
    Controller(
        "torque",
        TorqueController,
        label="torque",
        color="C3",
        gym_name="Torque",
        # joint 1 up to 300 N m (PPO), up to 6 N m (SAC)
        defaults={"gaussian": {"bound": 136.0}, "squashed": {"bound": 2.73}},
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
            "gaussian": {"bound": (JOINT_LIMIT_RAD / 0.4).tolist()},
            "squashed": {"bound": (0.2 * JOINT_LIMIT_RAD).tolist()},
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
            "gaussian": {"bound": JOINT_LIMIT_RAD.tolist()},
            "squashed": {
                "bound": (3 * JOINT_LIMIT_RAD).tolist(),
                "scale_rad": 1.0,
                "stiffness": 1.0,
            },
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
        defaults={"gaussian": {"bound": 1.0}, "squashed": {"bound": _POSE_SQUASHED_BOUND}},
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
        defaults={"gaussian": {"bound": 1.0}, "squashed": {"bound": _POSE_SQUASHED_BOUND}},
    )
)
register_controller(
    Controller(
        "variable_impedance",
        VariableImpedanceController,
        label="variable impedance",
        color="C5",
        gym_name="VariableImpedance",
        defaults={"gaussian": {"bound": 1.0}, "squashed": {"bound": _POSE_SQUASHED_BOUND}},
    )
)


# --- the algorithms ----------------------------------------------------------------------
def _ppo_act(agents: PPOAgents, obs: Tensor, deterministic: bool) -> Tensor:
    loc, scale = agents.distribution(obs)
    return loc if deterministic else loc + torch.randn_like(loc) * scale


def _ppo_actor(agents: PPOAgents) -> tuple[StackedMLP, dict[str, Any], dict[str, Tensor]]:
    log_std = agents.scale["log_std"].detach()[0].clone()
    return agents.policy, {"distribution": "gaussian", "scale_min": agents.scale_lb}, {
        "log_std": log_std
    }


def _distribution(description: dict[str, Any]) -> dict[str, Any]:
    """The distribution fields of an algorithm module's `actor_description` (export
    writes the layers itself)."""
    layers = ("module", "layer_sizes", "activation")
    return {k: v for k, v in description.items() if k not in layers}


def _squashed_reward_scale(task: str) -> float:
    """SAC's rule, which the later squashed learners take: hammering x100 (released; in a
    calibration run unscaled SAC did not learn it), 1 elsewhere."""
    return 100.0 if task == "hammer" else 1.0


def _squashed_act(agents: nn.Module, obs: Tensor, deterministic: bool) -> Tensor:
    return agents.act(obs, deterministic)


def _actor_of(module: Any) -> Callable[[nn.Module], tuple[StackedMLP, dict, dict]]:
    """`Algorithm.actor` of an algorithm module with an `actor_description`."""
    return lambda agents: (agents.policy, _distribution(module.actor_description(agents)), {})


register_algorithm(
    Algorithm(
        "ppo",
        label="PPO",
        recipe=RECIPES / "ppo.py",
        family="gaussian",
        networks=lambda obs_size, action_spec, cfg: make_ppo_actor_critic(
            obs_size, action_spec, cfg["hidden"]
        ),
        stack=lambda networks, cfg: PPOAgents([n[0] for n in networks], [n[1] for n in networks]),
        act=_ppo_act,
        actor=_ppo_actor,
        study_frames=1_000_000,
        reward_scale=lambda task: 1.0,
        released_as="ppo",
        initial_value=lambda agents, obs: agents.value(obs).squeeze(-1),
        paper_order=1,
    )
)
register_algorithm(
    Algorithm(
        "sac",
        label="SAC",
        recipe=RECIPES / "sac.py",
        family="squashed",
        networks=lambda obs_size, action_spec, cfg: make_sac_networks(
            obs_size, action_spec.shape[-1], cfg["hidden"]
        ),
        stack=lambda networks, cfg: SACAgents(networks, alpha_init=cfg["alpha_init"]),
        act=_squashed_act,
        actor=_actor_of(sac),
        study_frames=500_000,
        reward_scale=_squashed_reward_scale,
        released_as="sac",
        paper_order=2,
    )
)
# Later off-policy learners with a squashed policy: SAC's action family, reward scale and
# released rows (the released code had neither), each paper's own settings in its yaml.
register_algorithm(
    Algorithm(
        "td3",
        label="TD3",
        recipe=RECIPES / "td3.py",
        family="squashed",
        networks=lambda obs_size, action_spec, cfg: make_td3_networks(
            obs_size, action_spec.shape[-1], cfg["hidden"]
        ),
        stack=lambda networks, cfg: TD3Agents(networks, cfg["exploration_noise"]),
        act=_squashed_act,
        actor=_actor_of(td3),
        study_frames=500_000,
        reward_scale=_squashed_reward_scale,
        released_as="sac",
    )
)
register_algorithm(
    Algorithm(
        "crossq",
        label="CrossQ",
        recipe=RECIPES / "crossq.py",
        family="squashed",
        networks=lambda obs_size, action_spec, cfg: make_crossq_networks(
            obs_size,
            action_spec.shape[-1],
            cfg["hidden"],
            cfg["critic_hidden"],
            momentum=cfg["renorm_momentum"],
            warmup_steps=cfg["renorm_warmup"],
        ),
        stack=lambda networks, cfg: CrossQAgents(networks, alpha_init=cfg["alpha_init"]),
        act=_squashed_act,
        actor=_actor_of(crossq),
        study_frames=500_000,
        reward_scale=_squashed_reward_scale,
        released_as="sac",
    )
)
