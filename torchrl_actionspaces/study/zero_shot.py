"""Zero-shot robustness: exported policies evaluated with the world or the controller's
model wrong, on a grid fixed before any evaluation.

    python -m torchrl_actionspaces.study.zero_shot ACTORS_DIR --out OUT_DIR [--episodes 100]
        [--perturbations grid,...] [--scale observation_scale.json]

Reads every exported actor (`torchrl_actionspaces.tools.export`: <name>.json and .pt) under
ACTORS_DIR and evaluates it `--episodes` episodes with its mean action (evaluation seed
0, the same start states in every column) in its own task and controller under each
perturbation of `GRID` (`--perturbations`: a comma-separated list of names of
`PERTURBATIONS`, where "grid" stands for GRID's); writes OUT_DIR/<name>.json (mean score
and the episodes' scores per perturbation) and, where observation noise is asked for,
OUT_DIR/observation_scale.json. `--tasks hammer` evaluates one task's actors only. An
interrupted evaluation resumes: rerun the same command.

The observation noise is relative to each observation entry's scale: the standard
deviation of that entry over every observation the task's policies are given in their
nominal episodes (all action spaces and seeds under ACTORS_DIR pooled, so every action
space of a task meets the same noise), computed first. Where a task's action spaces
observe different layouts (peg insertion's impedance, as released, without the joint
terms), each entry is pooled over the observations that have it. `--scale FILE` takes
each task's scale from an earlier evaluation's observation_scale.json instead, so that
new actors meet the noise the earlier ones met.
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
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.study import ROBUSTNESS_DAMPING as DAMPING
from torchrl_actionspaces.study import ROBUSTNESS_GRID as GRID
from torchrl_actionspaces.training.actors import Actor, load_actor, loaded_actor
from torchrl_actionspaces.training.trained import evaluate_policy

PERTURBATIONS: dict[str, tuple[str, str, float] | None] = GRID | DAMPING
SCALE_FILE = "observation_scale.json"


def perturbation_names(text: str) -> list[str]:
    """The perturbations a comma-separated list names, "grid" standing for GRID's, in
    the order given and once each."""
    names: list[str] = []
    for word in (w.strip() for w in text.split(",")):
        for name in GRID if word == "grid" else [word]:
            if name not in PERTURBATIONS:
                raise InputError(
                    f"unknown perturbation {name!r}; valid: grid, {', '.join(PERTURBATIONS)}"
                )
            if name not in names:
                names.append(name)
    return names


def needs_scale(names: list[str]) -> bool:
    """Whether any of the perturbations `names` adds observation noise."""
    rows = [PERTURBATIONS[name] for name in names]
    return any(row is not None and row[1] == "observation_noise" for row in rows)


def perturbed_config(cfg: dict, name: str, scale: np.ndarray | None = None) -> dict:
    """`cfg` with perturbation `name` of PERTURBATIONS; observation noise needs the
    task's observation `scale` (std = fraction x scale, per entry)."""
    if name not in PERTURBATIONS:
        raise KeyError(f"unknown perturbation {name!r}; valid: {', '.join(PERTURBATIONS)}")
    out = {**cfg, "env_settings": dict(cfg["env_settings"])}
    out["controller_settings"] = dict(cfg["controller_settings"])
    if PERTURBATIONS[name] is None:
        return out
    section, key, value = PERTURBATIONS[name]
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


def nominal_observations(
    path: Path, episodes: int, actor: Actor | None = None
) -> tuple[str, torch.Tensor, dict]:
    """The task of the actor at `path` (`actor`: already loaded), the observations it is
    given in its nominal episodes, and their evaluation."""
    actor = actor or load_actor(path)
    recorder = Recorder(actor)
    agent = loaded_actor(path, policy=recorder, actor=actor)
    result, _ = evaluate_policy(agent, episodes, deterministic=True)
    return actor.spec["task"], torch.cat(recorder.observations), result


def pooled_std(observations: list[torch.Tensor]) -> torch.Tensor:
    """Each entry's standard deviation (Bessel-corrected) over every row of `observations`
    [rows, entries] that has it, the shorter layouts aligned to the longest's last entries
    (peg insertion's `observe_joints=False` drops the 14 leading joint terms)."""
    width = max(o.shape[1] for o in observations)
    padded = torch.cat(
        [
            torch.nn.functional.pad(o.double(), (width - o.shape[1], 0), value=float("nan"))
            for o in observations
        ]
    )
    present = ~padded.isnan()
    count = present.sum(0)
    values = padded.nan_to_num(0.0)
    mean = values.sum(0) / count
    return (((values - mean) * present) ** 2).sum(0).div(count - 1).sqrt()


def check_layouts(task: str, layouts: list[tuple[dict, int]]) -> None:
    """The actors of `task` observe one layout, or the full one and the full one without
    its joint terms (`observe_joints=False`); anything else cannot be pooled."""
    full = max(size for _, size in layouts)
    for cfg, size in layouts:
        if size != full and cfg["env_settings"].get("observe_joints", True):
            raise InputError(
                f"{task}: an actor observes {size} entries, others {full}, and not by "
                "observe_joints=False: their observation scales cannot be pooled"
            )


def evaluate_grid(
    actors: list[Path],
    out: Path,
    episodes: int,
    names: list[str] | None = None,
    given_scales: dict[str, dict] | None = None,
) -> dict[str, dict]:
    """Evaluate every actor under every perturbation (`names`: default all of GRID);
    writes out/<actor>.json each and, where observation noise is asked for,
    out/observation_scale.json; returns the evaluations by actor. `given_scales`: each
    task's observation scale as an observation_scale.json holds it, instead of pooling.

    Resumes: a task whose scale was pooled from the same actors and episodes (or given)
    keeps it, and an actor whose file holds the same episodes and perturbations is not
    rerun."""
    names = list(GRID) if names is None else names
    noisy = needs_scale(names)
    out.mkdir(parents=True, exist_ok=True)
    loaded = {path: load_actor(path) for path in actors}
    by_task: dict[str, list[Path]] = {}
    for path in actors:
        by_task.setdefault(loaded[path].spec["task"], []).append(path)
    scale_file = out / SCALE_FILE
    scales = json.loads(scale_file.read_text()) if scale_file.exists() else {}
    results = {}
    for task, paths in by_task.items():
        nominal, scale, kept = {}, None, True
        if noisy and given_scales is not None:
            if task not in given_scales:
                raise InputError(f"the observation scales given hold no {task!r}")
            scales[task] = given_scales[task]
            scale_file.write_text(json.dumps(scales, indent=1) + "\n")
        elif noisy:
            pooled = {"episodes": episodes, "actors": [path.name for path in paths]}
            kept = {key: scales.get(task, {}).get(key) for key in pooled} == pooled
            if not kept:
                nominal = pool_scale(task, paths, loaded, episodes, scales)
                scale_file.write_text(json.dumps(scales, indent=1) + "\n")
        if noisy:
            scale = scales[task]["std"]  # an actor observing fewer entries takes the last ones
        for path in tqdm(paths, desc=f"{task}: perturbed episodes", unit="policy"):
            previous = (
                json.loads((out / path.name).read_text())
                if kept and (out / path.name).exists()
                else {}
            )
            if (
                previous.get("episodes") == episodes
                and list(previous.get("perturbations", {})) == names
            ):
                results[path.name] = previous
                continue
            size = loaded[path].spec["layer_sizes"][0]
            own = None if scale is None else scale[len(scale) - size :]
            results[path.name] = evaluate_actor(
                path, loaded[path], episodes, names, own, nominal.get(path)
            )
            (out / path.name).write_text(json.dumps(results[path.name]) + "\n")
    return results


def pool_scale(
    task: str, paths: list[Path], loaded: dict[Path, Actor], episodes: int, scales: dict
) -> dict[Path, dict]:
    """Pool `task`'s observation scale over the nominal episodes of the actors at `paths`
    into `scales[task]`; returns those nominal evaluations by actor."""
    nominal, seen = {}, []
    for path in tqdm(paths, desc=f"{task}: nominal episodes", unit="policy"):
        _, observations, nominal[path] = nominal_observations(path, episodes, loaded[path])
        seen.append(observations)
    layouts = [
        (loaded[path].spec["config"], o.shape[1]) for path, o in zip(paths, seen, strict=True)
    ]
    check_layouts(task, layouts)
    scales[task] = {
        "episodes": episodes,
        "actors": [path.name for path in paths],
        "std": pooled_std(seen).tolist(),
    }
    return nominal


def evaluate_actor(
    path: Path,
    actor: Actor,
    episodes: int,
    names: list[str],
    scale: list[float] | None,
    nominal: dict | None = None,
) -> dict:
    """The grid entry of one actor: each perturbation's mean score, unstable episodes and
    scores (`nominal`: its nominal evaluation, if already run)."""
    spec = actor.spec
    entry = {
        "actor": path.name,
        **{key: spec[key] for key in ("algorithm", "task", "controller", "seed")},
        "episodes": episodes,
        "perturbations": {},
    }
    for name in names:
        if name == "nominal" and nominal is not None:
            result = nominal
        else:
            cfg = perturbed_config(spec["config"], name, scale)
            result, _ = evaluate_policy(
                loaded_actor(path, cfg, actor=actor), episodes, deterministic=True
            )
        entry["perturbations"][name] = {
            "mean_score": result["mean_score"],
            "unstable_episodes": result["unstable_episodes"],
            "scores": [round(s, 4) for s in result["scores"]],
        }
    return entry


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
        prog="python -m torchrl_actionspaces.study.zero_shot", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("actors", type=Path, help="a folder of exported actors")
    parser.add_argument("--out", type=Path, required=True, help="where the evaluations go")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--tasks", help="comma-separated tasks to evaluate (default: all found)")
    parser.add_argument(
        "--perturbations",
        default="grid",
        help="comma-separated perturbations ('grid': the study's grid; default), of: "
        + ", ".join(PERTURBATIONS),
    )
    parser.add_argument(
        "--scale",
        type=Path,
        help="an observation_scale.json whose per-task scales the observation noise takes "
        "(default: pooled from these actors' nominal episodes)",
    )
    args = parser.parse_args(argv)
    names = perturbation_names(args.perturbations)
    given = None
    if args.scale is not None:
        if not args.scale.is_file():
            raise MissingInputError(f"no observation scale file {args.scale}")
        given = json.loads(args.scale.read_text())
    torch.set_num_threads(1)
    actors = find_actors(args.actors)
    if args.tasks:
        tasks = args.tasks.split(",")
        task_of = {p: json.loads(p.read_text())["task"] for p in actors}
        unknown = sorted(set(tasks) - set(task_of.values()))
        if unknown:
            raise MissingInputError(
                f"no exported actor of {', '.join(unknown)} under {args.actors}"
            )
        actors = [p for p in actors if task_of[p] in tasks]
    evaluate_grid(actors, args.out, args.episodes, names, given)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    run_cli(main)
