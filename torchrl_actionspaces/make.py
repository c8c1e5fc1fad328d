"""make_env: any task with any controller, as a TorchRL TransformedEnv."""

from __future__ import annotations

import inspect

import torch
from torchrl.envs import TransformedEnv

from torchrl_actionspaces.envs import TASKS
from torchrl_actionspaces.transforms import CONTROLLERS


def _keywords(cls: type) -> set[str]:
    return {
        name
        for name, p in inspect.signature(cls.__init__).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }


def make_env(
    task: str,
    controller: str,
    *,
    num_envs: int = 1,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    **settings,
) -> TransformedEnv:
    """`TransformedEnv(<Task>Env(num_envs), <Controller>(...))`, the controller first.

    `settings` go to the task env or the controller, whichever takes the name (for
    example `hole_clearance_m=0.007`, `physics_steps_per_substep=5`, `bound=1.0`,
    `mass_scale=1.1`). Unknown names raise ValueError listing the valid ones.
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASKS)}")
    if controller not in CONTROLLERS:
        raise ValueError(
            f"unknown controller {controller!r}; valid controllers: {', '.join(CONTROLLERS)}"
        )
    env_cls, ctrl_cls = TASKS[task], CONTROLLERS[controller]
    env_keys = _keywords(env_cls) - {"seed", "device"}
    ctrl_keys = _keywords(ctrl_cls)
    unknown = set(settings) - env_keys - ctrl_keys
    if unknown:
        raise ValueError(
            f"unknown setting(s) {sorted(unknown)} for task {task!r} with controller "
            f"{controller!r}; valid settings: {sorted(env_keys | ctrl_keys)}"
        )
    base = env_cls(
        num_envs,
        seed=seed,
        device=device,
        **{k: v for k, v in settings.items() if k in env_keys},
    )
    transform = ctrl_cls(**{k: v for k, v in settings.items() if k in ctrl_keys})
    return TransformedEnv(base, transform)
