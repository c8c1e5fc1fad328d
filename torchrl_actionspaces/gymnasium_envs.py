"""Gymnasium interface to the same tasks and controllers, for stable-baselines3, cleanrl
and other gymnasium tools. Importing this module registers one id per cell of the
registry (`register_cells` again after registering a task or controller at run time):

    import gymnasium, torchrl_actionspaces.gymnasium_envs
    env = gymnasium.make("torchrl_actionspaces/Hammer-Impedance-v0")

A step is one 10 Hz policy action run through the controller over 10 substeps, on the
same base env and controller code as `make_env` (one world, raw arrays, no TensorDict).
Episodes end by truncation at the task's time limit; `info` carries the task `metric`
and the `unstable` flag. An id's action space is SAC's box by default (`algorithm="sac"`):
the range a squashed policy covers, so that a uniform draw from it (gymnasium's
`action_space.sample()`, its env checker) is an action a policy could take;
`algorithm="ppo"` gives PPO's box, which PPO's Gaussian is clipped to. With
`render_mode="rgb_array"`, `env.render()` is the task camera's picture (offscreen
OpenGL: MUJOCO_GL=egl or osmesa), so gymnasium's wrappers that record frames
(RecordVideo, RenderCollection) work.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from torchrl_actionspaces import registry
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.training.make import make_env

# The ids' algorithm: the paper's with a squashed policy (SAC), whose box is the range
# its actions cover, as a gymnasium action space is (`action_space.sample()` draws from it)
GYM_ALGORITHM = next(
    name for name in registry.study_algorithms() if registry.algorithm(name).family == "squashed"
)


def env_id(task: str, controller: str) -> str:
    """The registered id of a cell, e.g. torchrl_actionspaces/Hammer-Impedance-v0 (the
    registry entries' `gym_name`s)."""
    names = registry.task(task).gym_name, registry.controller(controller).gym_name
    return "torchrl_actionspaces/{}-{}-v0".format(*names)


class ActionSpaceEnv(gymnasium.Env):
    """One world of `task` driven through `controller`; `env_settings` and
    `controller_settings` as for `make_env`.

    `algorithm` (a registered algorithm's name, default SAC) selects its controller
    defaults (action bound, and for SAC with inverse dynamics scale and stiffness)
    beneath `controller_settings`, as `make_env` does. SAC's box is the default because
    a squashed policy acts anywhere in it, as a uniform draw does; PPO's boxes are
    limits that clip a Gaussian of std 1 in the controller's units (the torque box,
    joint 1 up to 300 N m, clips noise of std 2.2 N m): sampled uniformly, the torque
    box spins the light wrist past the stability limit within a step.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str,
        controller: str,
        seed: int | None = None,
        algorithm: str = GYM_ALGORITHM,
        render_mode: str | None = None,
        env_settings: dict[str, Any] | None = None,
        controller_settings: dict[str, Any] | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(f"unknown render_mode {render_mode!r}; valid: rgb_array (or None)")
        self.render_mode = render_mode
        transformed = make_env(
            task,
            controller,
            num_envs=1,
            seed=seed,
            algorithm=algorithm,
            env_settings=env_settings,
            controller_settings=controller_settings,
        )
        self.base = transformed.base_env
        self.controller = transformed.transform
        size = self.base.observation_size
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        bound = self.controller.bound.astype(np.float32)
        self.action_space = gymnasium.spaces.Box(-bound, bound, dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.base.set_seed(seed)
        self.base.reset_worlds([0])
        out = self.base.raw_output()
        return out["observation"][0].astype(np.float32), {"metric": float(out["metric"][0])}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64).reshape(1, -1)
        self.base.substep(self.controller.run_substeps(self.base, action))
        out = self.base.raw_output()
        info = {"metric": float(out["metric"][0]), "unstable": bool(out["unstable"][0])}
        obs = out["observation"][0].astype(np.float32)
        return obs, float(out["reward"][0]), False, bool(out["finished"][0]), info

    def render(self) -> np.ndarray | None:
        """The world from the task's camera, uint8 RGB (360, 480, 3), with
        render_mode="rgb_array"; None (with a warning) without a render mode."""
        if self.render_mode is None:
            gymnasium.logger.warn('render() needs the env made with render_mode="rgb_array"')
            return None
        return self.base.render(0)

    def close(self) -> None:
        """Release the renderer (its OpenGL context), if one was made."""
        self.base.close(raise_if_closed=False)


def register_cells() -> list[str]:
    """Register the id of every task x controller of the registry not registered yet;
    returns the new ids."""
    new = []
    for task in registry.TASKS:
        for controller in registry.CONTROLLERS:
            if env_id(task, controller) not in gymnasium.registry:
                gymnasium.register(
                    env_id(task, controller),
                    entry_point=ActionSpaceEnv,
                    kwargs={"task": task, "controller": controller},
                    disable_env_checker=False,
                )
                new.append(env_id(task, controller))
    return new


register_cells()
