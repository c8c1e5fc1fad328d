"""Zero-shot robustness: exported policies evaluated with the world or the controller's
model wrong, on a grid fixed before any evaluation.

    python -m torchrl_actionspaces.robustness ACTORS_DIR --out OUT_DIR [--episodes 100]

Reads every exported actor (`torchrl_actionspaces.export`: <name>.json and .pt) under
ACTORS_DIR and evaluates it `--episodes` episodes with its mean action (evaluation seed
0, the same start states in every column) in its own task and controller under each
perturbation of `GRID`; writes OUT_DIR/<name>.json (mean score and the episodes' scores
per perturbation) and OUT_DIR/observation_scale.json.

The observation noise is relative to each observation entry's scale: the standard
deviation of that entry over every observation the task's policies are given in their
nominal episodes (all action spaces and seeds under ACTORS_DIR pooled, so every action
space of a task meets the same noise), computed first.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import MissingInputError
from torchrl_actionspaces.evaluate import evaluate_policy
from torchrl_actionspaces.export import Actor, load_actor
from torchrl_actionspaces.policy import LoadedPolicy

# name -> (config section, key, value); "observation_noise" values are fractions of the
# observation scale. Fixed before any evaluation (the robustness study's plan).
GRID: dict[str, tuple[str, str, float] | None] = {
    "nominal": None,
    "model mass x0.8": ("controller_settings", "mass_scale", 0.8),
    "model mass x0.9": ("controller_settings", "mass_scale", 0.9),
    "model mass x1.1": ("controller_settings", "mass_scale", 1.1),
    "model mass x1.25": ("controller_settings", "mass_scale", 1.25),
    "payload 1 kg": ("env_settings", "payload_kg", 1.0),
    "friction x0.5": ("env_settings", "friction_scale", 0.5),
    "friction x2": ("env_settings", "friction_scale", 2.0),
    "joint damping x2": ("env_settings", "damping_scale", 2.0),
    "torque gain x0.9": ("env_settings", "torque_gain", 0.9),
    "torque gain x1.1": ("env_settings", "torque_gain", 1.1),
    "delay 1 substep": ("env_settings", "actuation_delay_substeps", 1),
    "observation noise 1%": ("env_settings", "observation_noise", 0.01),
    "observation noise 5%": ("env_settings", "observation_noise", 0.05),
}
SCALE_FILE = "observation_scale.json"


def perturbed_config(cfg: dict, name: str, scale: np.ndarray | None = None) -> dict:
    """`cfg` with perturbation `name` of GRID; observation noise needs the task's
    observation `scale` (std = fraction x scale, per entry)."""
    if name not in GRID:
        raise KeyError(f"unknown perturbation {name!r}; valid: {', '.join(GRID)}")
    out = {**cfg, "env_settings": dict(cfg["env_settings"])}
    out["controller_settings"] = dict(cfg["controller_settings"])
    if GRID[name] is None:
        return out
    section, key, value = GRID[name]
    if key == "observation_noise":
        if scale is None:
            raise ValueError(f"{name!r} needs the task's observation scale")
        key, value = "observation_noise_std", (value * np.asarray(scale)).tolist()
    out[section][key] = value
    return out


class Recorder:
    """A policy that also keeps every observation it is given."""

    def __init__(self, policy: Callable) -> None:
        self.policy, self.observations = policy, []

    def __call__(self, observation: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        self.observations.append(observation.detach().clone())
        return self.policy(observation, deterministic)


def agent_of(
    path: Path, cfg: dict | None = None, policy: Callable | None = None, actor: Actor | None = None
) -> LoadedPolicy:
    """The exported actor at `path` (`actor`: already loaded from it) as the evaluator's
    agent, with config `cfg` (default: its own) and `policy` (default: the actor)."""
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


def nominal_observations(
    path: Path, episodes: int, actor: Actor | None = None
) -> tuple[str, torch.Tensor, dict]:
    """The task of the actor at `path` (`actor`: already loaded), the observations it is
    given in its nominal episodes, and their evaluation."""
    actor = actor or load_actor(path)
    recorder = Recorder(actor)
    agent = agent_of(path, policy=recorder, actor=actor)
    result, _ = evaluate_policy(agent, episodes, deterministic=True)
    return actor.spec["task"], torch.cat(recorder.observations), result


def evaluate_grid(
    actors: list[Path], out: Path, episodes: int, names: list[str] | None = None
) -> dict[str, dict]:
    """Evaluate every actor under every perturbation (`names`: default all of GRID);
    writes out/<actor>.json each and out/observation_scale.json; returns them by actor."""
    names = list(GRID) if names is None else names
    out.mkdir(parents=True, exist_ok=True)
    loaded = {path: load_actor(path) for path in actors}
    observations: dict[str, list[torch.Tensor]] = {}
    nominal = {}
    for path in tqdm(actors, desc="nominal episodes", unit="policy"):
        task, seen, nominal[path] = nominal_observations(path, episodes, loaded[path])
        observations.setdefault(task, []).append(seen)
    scale = {task: torch.cat(seen).double().std(0).tolist() for task, seen in observations.items()}
    (out / SCALE_FILE).write_text(json.dumps(scale, indent=1) + "\n")
    results = {}
    with tqdm(total=len(actors) * len(names), desc="perturbed episodes", unit="eval") as bar:
        for path in actors:
            spec = loaded[path].spec
            entry = {
                "actor": path.name,
                **{key: spec[key] for key in ("algorithm", "task", "controller", "seed")},
                "episodes": episodes,
                "perturbations": {},
            }
            for name in names:
                if name == "nominal":
                    result = nominal[path]
                else:
                    cfg = perturbed_config(spec["config"], name, scale[spec["task"]])
                    agent = agent_of(path, cfg, actor=loaded[path])
                    result, _ = evaluate_policy(agent, episodes, deterministic=True)
                entry["perturbations"][name] = {
                    "mean_score": result["mean_score"],
                    "unstable_episodes": result["unstable_episodes"],
                    "scores": [round(s, 4) for s in result["scores"]],
                }
                bar.update()
            (out / path.name).write_text(json.dumps(entry) + "\n")
            results[path.name] = entry
    return results


def find_actors(root: Path) -> list[Path]:
    """Every exported actor's JSON under `root`, sorted."""
    found = sorted(
        p
        for p in root.rglob("*.json")
        if json.loads(p.read_text()).get("format", "").endswith("actor-1")
    )
    if not found:
        raise MissingInputError(f"no exported actor under {root}")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.robustness", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("actors", type=Path, help="a folder of exported actors")
    parser.add_argument("--out", type=Path, required=True, help="where the evaluations go")
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    evaluate_grid(find_actors(args.actors), args.out, args.episodes)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
