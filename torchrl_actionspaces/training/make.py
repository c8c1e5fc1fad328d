"""make_env: any task with any controller, as a TorchRL TransformedEnv; the env a recipe
trains on and the one a policy is evaluated in; the recipes' collectors."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from functools import partial
from typing import Any

import torch
from torchrl.collectors import Collector, MultiAsyncCollector
from torchrl.envs import RewardSum, TransformedEnv, VecNormV2
from torchrl.weight_update import SharedMemWeightSyncScheme

from torchrl_actionspaces import registry
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.registry import controller_defaults


def _keywords(cls: type) -> set[str]:
    """Keyword-only settings of `cls.__init__` and of its bases' (through **kwargs)."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        names |= {p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY}
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
            break
    return names


def _check_settings(
    settings: Mapping[str, Any], valid: set[str], what: str, renamed: Mapping[str, str]
) -> None:
    """InputError at a key of `settings` that is not in `valid`: one naming its new name
    where it was renamed, else one listing the valid keys."""
    for key in settings:
        if key in renamed and key not in valid:
            raise InputError(f"{what} setting {key!r} is now {renamed[key]!r}")
    unknown = sorted(set(settings) - valid)
    if unknown:
        raise InputError(f"unknown {what} setting(s) {unknown}; valid: {sorted(valid)}")


def make_env(
    task: str,
    controller: str,
    *,
    num_envs: int = 1,
    seed: int | list[int] | None = None,
    device: str | torch.device = "cpu",
    algorithm: str = registry.DEFAULT_ALGORITHM,
    env_settings: Mapping[str, Any] | None = None,
    controller_settings: Mapping[str, Any] | None = None,
) -> TransformedEnv:
    """`TransformedEnv(<Task>Env(num_envs, **env_settings), <Controller>(**settings))`,
    the controller first, `settings` its defaults updated with `controller_settings`.

    `algorithm` (a registered algorithm's name; default the first, PPO) selects the
    controller's defaults for its action family (the action bound, and for a squashed
    policy with inverse dynamics scale and stiffness: `registry.controller_defaults`)
    beneath `controller_settings`. `env_settings` are the task env's (for example
    `hole_clearance_m=0.007`, `physics_steps_per_substep=5`, `mass_scale` of the world's
    robot), `controller_settings` the controller's (`bound=1.0`, `mass_scale=1.1` of its
    model). An unknown key in either, or a setting the controller cannot take, raises
    InputError (a ValueError) naming the valid ones.
    """
    env_cls = registry.task(task).env
    ctrl_cls = registry.controller(controller).transform
    env_settings = dict(env_settings or {})
    _check_settings(env_settings, _keywords(env_cls) - {"seed", "device"}, f"{task} env", {})
    _check_settings(
        controller_settings or {},
        _keywords(ctrl_cls),
        f"{controller} controller",
        ctrl_cls.renamed_settings,
    )
    ctrl_settings = {**controller_defaults(controller, algorithm), **(controller_settings or {})}
    base = env_cls(num_envs, seed=seed, device=device, **env_settings)
    try:  # a controller's constructor only converts and checks its settings
        transform = ctrl_cls(**ctrl_settings)
    except (TypeError, ValueError) as error:
        if isinstance(error, InputError):
            raise
        raise InputError(f"bad {controller} setting in {ctrl_settings}: {error}") from error
    return TransformedEnv(base, transform)


def make_training_env(cfg: dict, algorithm: str, seeds: list[int] | None = None) -> TransformedEnv:
    """The env a recipe trains on: `make_env` with the algorithm's controller defaults
    (`registry.controller_defaults`) under `cfg["controller_settings"]`, plus the episode
    return (`RewardSum`) and, if `cfg["obs_norm"]`, running observation normalisation. With
    several `seeds` (default: [cfg["seed"]]) it is one env of len(seeds) blocks of
    `cfg["num_envs"]` worlds, block k (agent k's) seeded seeds[k]."""
    seeds = [cfg["seed"]] if seeds is None else list(seeds)
    if cfg["obs_norm"] and len(seeds) > 1:
        raise InputError(
            "obs_norm=true normalises over every world of the env, so it would mix the "
            "agents' statistics: train one seed per process with obs_norm"
        )
    env = make_env(
        cfg["task"],
        cfg["controller"],
        num_envs=cfg["num_envs"] * len(seeds),
        seed=seeds,
        algorithm=algorithm,
        env_settings=cfg["env_settings"],
        controller_settings=cfg["controller_settings"],
    )
    env.append_transform(RewardSum())
    if cfg["obs_norm"]:
        env.append_transform(VecNormV2(in_keys=["observation"], reduce_batch_dims=True))
    return env


def evaluation_env(cfg: dict, algorithm: str, num_envs: int, seed: int) -> TransformedEnv:
    """The run's task and controller with its training settings, raw observations (the
    policy normalises), its own `seed`, and the episode return."""
    return make_training_env(
        {**cfg, "obs_norm": False, "seed": seed, "num_envs": num_envs}, algorithm, seeds=[seed]
    )


class WorkerCollector(MultiAsyncCollector):
    """TorchRL's asynchronous collector with worker processes (`Collector(num_collectors=k)`),
    the policy's weights (and buffers) shared in place, so the workers act with every
    optimizer step as the in-process collector does, and its weight scheme shut down with
    it. TorchRL leaves that to the scheme's `__del__`, which at interpreter exit waits for
    a thread that cannot start: a run whose worker had failed hung instead of exiting."""

    def __init__(self, *args, **kwargs) -> None:
        self.scheme = SharedMemWeightSyncScheme(atomic=False)
        super().__init__(*args, weight_sync_schemes={"policy": self.scheme}, **kwargs)

    def shutdown(self, *args, **kwargs) -> None:
        """Stop the workers, then the weight scheme (also when construction failed)."""
        super().shutdown(*args, **kwargs)
        self.scheme.shutdown()


def make_collector(
    cfg: dict,
    algorithm: str,
    env: TransformedEnv,
    policy,
    total_frames: int,
    num_agents: int = 1,
    **kwargs,
) -> Collector | WorkerCollector:
    """A TorchRL Collector for at most `total_frames` steps per agent (`cfg["frames_per_batch"]`
    per agent in each batch; a resumed run stops it at its budget): on `env` in this
    process, or, for one agent, a WorkerCollector with `cfg["num_collectors"]` worker
    processes, each building its own env and seeded differently (env and policy noise)."""
    workers = cfg["num_collectors"]
    if workers and num_agents > 1:
        raise InputError(
            "num_collectors > 0 (worker processes) trains one seed per process; "
            "use num_collectors=0 with several seeds"
        )
    if workers and cfg["obs_norm"]:
        raise InputError(
            "obs_norm=true with num_collectors > 0: each worker would normalise with its own "
            "statistics, which checkpoints and videos do not see; use num_collectors=0"
        )
    frames_per_batch = cfg["frames_per_batch"] * num_agents
    settings = {
        "frames_per_batch": frames_per_batch,
        "total_frames": max(total_frames * num_agents, frames_per_batch),
        "auto_register_policy_transforms": False,
        **kwargs,
    }
    if not workers:
        return Collector(env, policy, **settings)
    collector = WorkerCollector(
        [partial(make_training_env, cfg, algorithm)] * workers, policy, **settings
    )
    collector.set_seed(cfg["seed"])
    return collector
