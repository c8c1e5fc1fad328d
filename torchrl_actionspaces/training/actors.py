"""A trained actor to publish: its weights as tensors and its architecture as data.

`export_actor` writes an agent (`trained.LoadedPolicy`) as
OUT_DIR/<algorithm>_<task>_<controller>_seed<k>.pt, the actor's weights (a dict
of tensors: read with `torch.load(weights_only=True)`, nothing in it runs), and .json
beside it, which describes the actor in data:

    format        "torchrl_actionspaces-actor-1"
    algorithm, task, controller, seed, frames (steps trained), config (the run's
                  config.yaml but output_dir: how to build its env)
    layer_sizes   [observation, hidden..., output]: Linear layers, `activation` ("tanh"
                  or "relu") after each but the last
    action_low, action_high
                  the controller's action bound (its units)
    distribution  "gaussian" (PPO): a = y + scale eps, y the MLP's output, scale =
                  max(exp(log_std), scale_min), log_std a weight; the controller clips a
                  to the bound. "tanh_gaussian" (SAC): y = (mu, log sigma), log sigma
                  clipped to log_std_range, a = mid + half tanh(mu + sigma eps) with mid,
                  half the bound's centre and half-width. eps ~ N(0, I); deterministic:
                  eps = 0. "deterministic_tanh" (TD3): a = mid + half tanh(y), with or
                  without `deterministic` (exploration_noise: its training noise).
    weights       the .pt file's name

`load_actor(json_path)` rebuilds it as an `Actor`, which acts as `policy.Policy` does;
`python -m torchrl_actionspaces.tools.evaluate OUT_DIR/<name>.json` evaluates it in its env.
Runs trained with obs_norm are not exported (their normalisation is not described).
"""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from torchrl_actionspaces.algorithms.sac import squashed_sample
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.training.runs import refusal
from torchrl_actionspaces.training.trained import LoadedPolicy

FORMAT = "torchrl_actionspaces-actor-1"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


class Actor(nn.Module):
    """observation [n, obs] -> action [n, A] of an exported actor (see the module's
    docstring for `spec`, its JSON); eps from torch's global generator."""

    def __init__(self, spec: dict[str, Any]) -> None:
        super().__init__()
        self.spec, sizes = spec, spec["layer_sizes"]
        self.observation_size = sizes[0]
        layers: list[nn.Module] = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(n_in, n_out), ACTIVATIONS[spec["activation"]]()]
        self.mlp = nn.Sequential(*layers[:-1])
        if spec["distribution"] == "gaussian":
            self.log_std = nn.Parameter(torch.zeros(sizes[-1]))
        low, high = torch.tensor(spec["action_low"]), torch.tensor(spec["action_high"])
        self.mid, self.half = (high + low) / 2, (high - low) / 2

    def forward(self, observation: Tensor, deterministic: bool = False) -> Tensor:
        with torch.no_grad():
            y = self.mlp(observation)
            if self.spec["distribution"] == "gaussian":
                scale = (torch.zeros_like(y) + self.log_std).exp().clamp_min(self.spec["scale_min"])
                return y if deterministic else y + torch.randn_like(y) * scale
            if self.spec["distribution"] == "deterministic_tanh":
                return self.mid + self.half * torch.tanh(y)
            mu, log_std = y.chunk(2, -1)
            log_std = log_std.clamp(*self.spec["log_std_range"])
            unit = (
                torch.tanh(mu)
                if deterministic
                else squashed_sample(mu, log_std, torch.randn_like(mu))[0]
            )
            return self.mid + self.half * unit


def export_actor(agent: LoadedPolicy, out_dir: Path) -> Path:
    """Write `agent`'s actor as <name>.pt and <name>.json into `out_dir`; the JSON's path."""
    policy = agent.policy
    if policy.normalizer is not None:
        raise InputError(f"{agent.run_dir} was trained with obs_norm: its actor is not exported")
    stacked, distribution, extra_weights = policy.entry.actor(policy.agents)
    activation = type(stacked.activation).__name__.lower()
    weights = {}
    for i, layer in enumerate(stacked.layers):
        weights[f"mlp.{2 * i}.weight"] = layer.weight.detach()[0].clone()
        weights[f"mlp.{2 * i}.bias"] = layer.bias.detach()[0, 0].clone()
    weights.update(extra_weights)
    name = f"{agent.algorithm}_{agent.cfg['task']}_{agent.cfg['controller']}_seed{agent.seed}"
    spec: dict[str, Any] = {
        "format": FORMAT,
        "algorithm": agent.algorithm,
        "task": agent.cfg["task"],
        "controller": agent.cfg["controller"],
        "seed": agent.seed,
        "frames": agent.frames,
        "layer_sizes": [stacked.layers[0].weight.shape[-1]]
        + [layer.weight.shape[1] for layer in stacked.layers],
        "activation": activation,
        "action_low": (policy.mid - policy.half).reshape(-1).tolist(),
        "action_high": (policy.mid + policy.half).reshape(-1).tolist(),
        "weights": f"{name}.pt",
        "config": {key: value for key, value in agent.cfg.items() if key != "output_dir"},
        **distribution,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.save(weights, out_dir / spec["weights"])
    path = out_dir / f"{name}.json"
    path.write_text(json.dumps(spec, indent=2) + "\n")
    return path


def load_actor(path: str | Path) -> Actor:
    """The actor an `export_actor` JSON describes, with its weights (read as tensors only)."""
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"no exported actor {path}")
    spec = json.loads(path.read_text())
    if spec.get("format") != FORMAT:
        raise InputError(f"{path} is not an exported actor of format {FORMAT}")
    weights = path.parent / spec["weights"]
    if not weights.is_file():
        raise MissingInputError(f"no weights {weights} beside {path}")
    actor = Actor(spec)
    try:
        actor.load_state_dict(torch.load(weights, weights_only=True))
    except pickle.UnpicklingError as error:
        raise InputError(f"{weights} holds not only tensors ({refusal(error)})") from None
    except RuntimeError as error:
        raise InputError(f"{weights} does not fit the actor {path} describes: {error}") from None
    return actor


def loaded_actor(
    path: str | Path,
    cfg: dict | None = None,
    policy: Callable | None = None,
    actor: Actor | None = None,
) -> LoadedPolicy:
    """The exported actor at `path` (`actor`: already loaded from it) as an agent the
    evaluator runs, with config `cfg` (default: its own) and `policy` (default: the
    actor)."""
    path = Path(path)
    actor = actor or load_actor(path)
    spec = actor.spec
    return LoadedPolicy(
        spec["seed"],
        cfg or spec["config"],
        spec["algorithm"],
        policy or actor,
        spec["frames"],
        path,
    )

