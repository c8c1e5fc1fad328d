"""Profiles: the paper's settings, the released code's, and every difference between them.

`profile=paper` (the recipes' default) is this project's defaults, which follow the paper
where it states a value and the released configuration where it is silent.
`profile=released` reproduces the released experiment configuration (gym-kuka-mujoco at
a01877d, its `examples/param_files/working*/` configs and the stable-baselines 2.5.0
defaults they rely on) for each task x controller x algorithm cell, as far as it is
known. Each difference is one row of `DIFFERENCES`: what differs, the paper's and the
released value, where the released one comes from, and, for a cell, the recipe config
overrides (dotted keys of recipes/<algorithm>.yaml) that give each value. A row that does not
apply to a cell gives none.

In a recipe: yaml defaults < the profile's values < explicit key=value overrides, and
the run's config.yaml records the resolved values. `released=` and `paper=` switch
single rows (comma-separated names) against the profile, so one ablation row is

    python recipes/ppo.py task=hammer controller=joint_pd profile=paper released=ppo_lr

and "everything released but X" is `profile=released paper=X`.

Where no released config exists (SAC on peg insertion; SAC on pushing with torque,
inverse dynamics or impedance) `released` takes the nearest released analogue: the
task's environment options from its released configs (they are shared by every
controller of a task), the pushing SAC reward scale and budget of the one released
pushing SAC config (joint PD), and the project's SAC budget on peg insertion (no
released figure). `RELEASED_CONFIGS` lists the cells that have a config.

`profile=reproduction` is `released` plus `CORRECTIONS`: the changes that the evidence
of the first study, its ablation and the pushing diagnosis supports for reaching what
the paper reached, each with its reason and source. Each row was written down before
any 5-seed run of a cell it applies to, and is frozen from then on (a changed setting
is a new, labelled row).

An algorithm the released code did not have takes the rows of the released algorithm
its registry entry names (`registry.Algorithm.released_as`: SAC for a later off-policy
learner with a squashed policy), so that its cells differ from that algorithm's in the
learner alone.

The later action spaces (`osc`, `variable_impedance`) have no released values: the
released code had neither. `profile=released` gives them the rows that belong to the
task and algorithm (learning rate, observation, physics, budget) and nothing of a
controller's own.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from torchrl_actionspaces import registry
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import JOINT_LIMIT_RAD

PROFILES = ("paper", "released", "reproduction")
Overrides = dict[str, Any]
Cell = tuple[str, str, str]  # task, controller, algorithm

# Cells with a released config file: (task, controller, algorithm) -> its path under
# examples/param_files/.
RELEASED_CONFIGS = {
    **{
        (task, controller, "ppo"): f"working/{folder}/{prefix}{name}:PPO2.json"
        for task, folder, name in (
            ("peg_insertion", "peg_insertion", "PegInsertion"),
            ("hammer", "hammer", "Hammer"),
            ("pushing", "pushing", "Pushing"),
        )
        for controller, prefix in (
            ("torque", "Torque"),
            ("joint_pd", "PD"),
            ("inverse_dynamics", "ID"),
            ("impedance", "ImpedanceV2"),
        )
    },
    **{
        ("hammer", controller, "sac"): f"working_SAC/hammer/{prefix}Hammer:SAC.json"
        for controller, prefix in (
            ("torque", "Torque"),
            ("joint_pd", "PD"),
            ("inverse_dynamics", "ID"),
            ("impedance", "ImpedanceV2"),
        )
    },
    ("pushing", "joint_pd", "sac"): "working_SAC/pushing/PDPushing:SAC.json",
}

# Released environment budgets (total_timesteps) that differ from the recipes' defaults
# (PPO 1M, SAC 250k).
RELEASED_BUDGETS = {
    ("peg_insertion", "inverse_dynamics", "ppo"): 10_000_000,
    ("peg_insertion", "impedance", "ppo"): 500_000,
    ("hammer", "inverse_dynamics", "sac"): 500_000,
    ("hammer", "impedance", "sac"): 500_000,
    **{("pushing", c, "sac"): 1_000_000 for c in ("torque", "joint_pd", "inverse_dynamics")},
    ("pushing", "impedance", "sac"): 1_000_000,
}
DEFAULT_BUDGETS = {"ppo": 1_000_000, "sac": 250_000}

RELEASED_CLEARANCE_M = 0.013865 - 0.006725  # hole 25's apothem minus the peg radius


@dataclass(frozen=True)
class Difference:
    """One paper-vs-released difference: `values(cell)` gives the (paper, released)
    config overrides for a cell, or None where the row does not apply."""

    item: str
    paper: str
    released: str
    source: str
    values: Callable[[str, str, str], tuple[Overrides, Overrides] | None]


def _both(key: str, paper: Any, released: Any) -> tuple[Overrides, Overrides]:
    return {key: paper}, {key: released}


def _ppo_lr(task: str, controller: str, algorithm: str):
    return _both("lr", 2.5e-4, 1e-3) if algorithm == "ppo" else None


def _budget(task: str, controller: str, algorithm: str):
    released = RELEASED_BUDGETS.get((task, controller, algorithm))
    if released is None:
        return None
    return _both("total_frames", DEFAULT_BUDGETS[algorithm], released)


def _sac_reward_scale(task: str, controller: str, algorithm: str):
    return _both("reward_scale", None, 10.0) if (task, algorithm) == ("pushing", "sac") else None


def _torque_limit(task: str, controller: str, algorithm: str):
    return _both("env_settings.torque_limit_nm", None, 300.0)


def _contact_friction(task: str, controller: str, algorithm: str):
    """The released scene's friction of the task (`registry.Task.released_friction`)."""
    friction = registry.task(task).released_friction
    if friction is None:
        raise InputError(
            f"task {task!r} has no released settings (its registry entry's "
            "released_friction): profile=released and profile=reproduction need them"
        )
    parts = ("robot_friction", "tool_friction", "scene_friction")
    released = dict(zip(parts, friction, strict=True))
    released = {f"env_settings.{k}": v for k, v in released.items() if v is not None}
    return dict.fromkeys(released), released


def _controller_setting(key: str, paper: Any) -> Callable:
    """A row of one controller setting, for the controllers whose registry entry gives
    the released code's value of it (`registry.Controller.released`)."""

    def values(task: str, controller: str, algorithm: str):
        released = registry.controller(controller).released
        if key not in released:
            return None
        return _both(f"controller_settings.{key}", paper, released[key])

    return values


def _hammer(key: str, paper: Any, released: Any) -> Callable:
    def values(task: str, controller: str, algorithm: str):
        return _both(f"env_settings.{key}", paper, released) if task == "hammer" else None

    return values


def _peg(key: str, paper: Any, released: Any) -> Callable:
    def values(task: str, controller: str, algorithm: str):
        return _both(f"env_settings.{key}", paper, released) if task == "peg_insertion" else None

    return values


def _pushing(key: str, paper: Any, released: Any) -> Callable:
    def values(task: str, controller: str, algorithm: str):
        return _both(f"env_settings.{key}", paper, released) if task == "pushing" else None

    return values


def _peg_impedance_observation(task: str, controller: str, algorithm: str):
    if (task, controller) != ("peg_insertion", "impedance"):
        return None
    return _both("env_settings.observe_joints", True, False)


DIFFERENCES: dict[str, Difference] = {
    "ppo_lr": Difference(
        "PPO learning rate",
        "2.5e-4",
        "1e-3 (every PPO config)",
        "working/*/*:PPO2.json actor_options.learning_rate",
        _ppo_lr,
    ),
    "budget": Difference(
        "environment steps per run, where the released budget differs",
        "PPO 1M, SAC 250k",
        "PPO peg insertion: inverse dynamics 10M, impedance 500k; SAC hammering: "
        "inverse dynamics and impedance 500k; SAC pushing 1M (joint PD; the others by analogy)",
        "learning_options.total_timesteps",
        _budget,
    ),
    "sac_reward_scale": Difference(
        "SAC reward scale on pushing",
        "1",
        "10 (joint PD; the others by analogy)",
        "working_SAC/pushing/PDPushing:SAC.json env_options.reward_scale",
        _sac_reward_scale,
    ),
    "torque_limit": Difference(
        "actuator torque limits",
        "320, 320, 176, 176, 110, 40, 40 N m (the iiwa 14's)",
        "300 N m on every joint",
        "assets/kuka/kuka_actuators.xml:2-8; kuka_env.py:93",
        _torque_limit,
    ),
    "contact_friction": Difference(
        "sliding friction of the robot, tool and scene geoms",
        "MuJoCo's 1.0 (pushing table and block 0.2)",
        "hammering 0.6 everywhere; peg insertion 0.2, peg tip 0.3; "
        "pushing robot 0.6, peg tip 0.3, table and block 0.2",
        "the scenes' collision default class; peg/peg_collision.xml:11",
        _contact_friction,
    ),
    "inverse_dynamics_form": Difference(
        "the inverse dynamics of the inverse-dynamics and impedance controllers",
        "discrete-time (H + dt D) qdd + C + G + D qdot, exact under Euler",
        "continuous-time mj_inverse H qdd + C + G + D qdot (joint 7 gets about 27%)",
        "controllers/inverse_dynamics_controller.py:109-111, impedance_controller_v2.py",
        _controller_setting("inverse_dynamics_form", "discrete"),
    ),
    "pd_damping": Difference(
        "joint PD damping",
        "Kd = min(dt Kp, 2 sqrt(m_s Kp)) = 0.0027 m_s N m s/rad",
        "the same with the per-kg kp = 0.27: 0.0027 N m s/rad on every joint",
        "controllers/pd_controller.py:9-10, 110",
        _controller_setting("kd_from", "scaled"),
    ),
    "hammer_episode": Difference(
        "hammering episode",
        "3 s = 300 substeps (30 steps)",
        "31 steps: the float time 300 x 0.01 s is not > 3.0",
        "kuka_env.py:107 with time_limit 3.0",
        _hammer("episode_substeps", None, 310),
    ),
    "hammer_observation": Difference(
        "hammering observation",
        "28: 10 q, 10 qdot, nail h and hdot, face - nail top, face normal to down, face velocity",
        "16: 10 [q, h, qdot, hdot]",
        "hammer_env.py:65-86; kuka_env.py:133-150",
        _hammer("observation", "full", "state"),
    ),
    "nail_observation_scale": Difference(
        "scale of the nail's h and hdot in the hammering observation",
        "1 (SI units)",
        "10, like the joints (obs_scaling 0.1)",
        "hammer_env.py:65-86",
        _hammer("nail_observation_scale", 1.0, 10.0),
    ),
    "nail_friction_solimp": Difference(
        "solver impedance of the nail's static friction (frictionloss 20 N)",
        "0.9999 0.9999 0.001",
        '"1 .9 0.001"',
        "assets/hammer/nail_collision.xml:4",
        _hammer("nail_friction_solimp", [0.9999, 0.9999, 0.001], [1.0, 0.9, 0.001]),
    ),
    "nail_limit_solimp": Difference(
        "solver impedance of the nail's 10 cm joint limit",
        "0.999 0.999 0.001",
        "MuJoCo's default 0.9 0.95 0.001",
        "assets/hammer/nail_collision.xml:4 (no solimplimit)",
        _hammer("nail_limit_solimp", [0.999, 0.999, 0.001], [0.9, 0.95, 0.001]),
    ),
    "peg_clearance": Difference(
        "peg insertion radial clearance",
        "2 mm",
        "7.14 mm (hole 25: apothem 13.865 mm, peg radius 6.725 mm)",
        "hole_id 25; assets/hole/...id=025.xml; peg/peg_collision.xml:11",
        _peg("hole_clearance_m", 0.002, round(RELEASED_CLEARANCE_M, 6)),
    ),
    "peg_observation_frame": Difference(
        "frame of the peg insertion observation's positions and velocities",
        "world",
        "peg-tip frame (in_peg_frame; the orientation error stays in the world frame)",
        "peg_insertion_env.py:143-197; working/peg_insertion/*.json in_peg_frame",
        _peg("observation_frame", "world", "peg_tip"),
    ),
    "peg_impedance_observation": Difference(
        "joints in the peg insertion observation with the impedance controller",
        "29 numbers, the joints included, as with every controller",
        "15: the joints dropped (observe_joints false)",
        "working/peg_insertion/ImpedanceV2PegInsertion:PPO2.json:24",
        _peg_impedance_observation,
    ),
    "peg_hole_distribution": Difference(
        "peg insertion hole poses",
        "tilt U[0, 45 deg] about a horizontal axis (mean 22.5 deg), position U +-0.1 m",
        "a fixed list of 250 reachable poses drawn by rotating about the axis u / |u|, "
        "u ~ U[-1, 1]^3, by U[-45, 45 deg] (list tilt mean 12.7 deg); "
        "here that generator's distribution, drawn at each reset",
        "utils/gen_random_reachable_holes.py, utils/randomize.py; "
        "random_reachable_holes_small_randomness.npy (not readable here)",
        _peg("hole_rotation", "horizontal_axis", "random_axis"),
    ),
    "pushing_observation": Difference(
        "pushing observation",
        "26: 10 q, 10 qdot, block pose relative to the peg tip, tip velocity",
        "6: 10 x tip linear and angular velocity (a bug overwrote the rest)",
        "pushing_env.py:172",
        _pushing("observation", "full", "tip_velocity"),
    ),
    "pushing_orientation_penalty": Difference(
        "pushing peg-orientation reward term, 0.01 angle^2",
        "angle of the peg axis from straight down",
        "angle of the whole tip rotation from straight down (about the peg axis too)",
        "pushing_env.py:123-127",
        _pushing("orientation_penalty", "tilt", "rotation"),
    ),
    "pushing_block_solimp": Difference(
        "pushing block contact solver impedance",
        "MuJoCo's default 0.9 0.95 0.001",
        '"1 .9 0.001"',
        "assets/pushing/block_collision.xml",
        _pushing("block_solimp", None, [1.0, 0.9, 0.001]),
    ),
}


@dataclass(frozen=True)
class Correction:
    """One row of `profile=reproduction` beyond `released`: `values(cell)` gives its
    config overrides for a cell, or None where it does not apply."""

    item: str
    value: str
    reason: str
    source: str
    values: Callable[[str, str, str], Overrides | None]


def _pushing_observation(task: str, controller: str, algorithm: str) -> Overrides | None:
    return {"env_settings.observation": "full"} if task == "pushing" else None


def _pushing_ppo_entropy(task: str, controller: str, algorithm: str) -> Overrides | None:
    return {"ent_coef": 0.0} if (task, algorithm) == ("pushing", "ppo") else None


def _sac_hammer_joint_pd_bound(task: str, controller: str, algorithm: str) -> Overrides | None:
    if (task, controller, algorithm) != ("hammer", "joint_pd", "sac"):
        return None
    return {"controller_settings.bound": [round(float(x), 5) for x in JOINT_LIMIT_RAD]}


# The authors' SAC peg-insertion files of e9966b4 ("good SAC Peg files", 2019-02-12):
# RelativeInverseDynamicsController action_limit 0.09 (Box 0.09 x half range, scale 1,
# kp_id 1); SACTorqueController action_limit 0.015 with action_scaling 10: Box
# 300 / 10 x 0.015 = 0.45, u = 10 (m_s / m_s1) a, so 4.5 N m at joint 1.
PEG_SAC_ID_BOUND_FRACTION = 0.09
PEG_SAC_TORQUE_JOINT1_NM = 4.5


def _sac_peg_bounds(task: str, controller: str, algorithm: str) -> Overrides | None:
    if (task, algorithm) != ("peg_insertion", "sac"):
        return None
    if controller == "inverse_dynamics":
        bound = PEG_SAC_ID_BOUND_FRACTION * JOINT_LIMIT_RAD
        return {"controller_settings.bound": [round(float(x), 5) for x in bound]}
    if controller == "torque":
        return {"controller_settings.bound": round(PEG_SAC_TORQUE_JOINT1_NM / 2.2, 5)}
    return None


def _window_500(task: str, controller: str, algorithm: str) -> Overrides:
    return {"also_windows": [500]}


CORRECTIONS: dict[str, Correction] = {
    "pushing_observation": Correction(
        "pushing observation",
        "the paper's 26 numbers (joints, block pose relative to the peg tip, tip velocity)",
        "the released 6 numbers are a bug (line 172 overwrites the observation it built), "
        "and with them the policy cannot see the block: it pushes blind",
        "pushing_env.py:151-185; the paper's section III",
        _pushing_observation,
    ),
    "pushing_ppo_entropy": Correction(
        "PPO's entropy coefficient on pushing",
        "0 (the paper's Table II: 0.01)",
        "the pushing diagnosis's pre-registered rule: with the paper's observation and "
        "entropy coefficient 0 (push_obs_ent0) both impedance seeds reached the criterion "
        "(0.28M, 0.31M), more than the observation alone (1 of 4 runs) or with the "
        "position weight 20 (1 of 4); the first study's pushing policies had grown their "
        "exploration std to 1.1-2.0 on a reward whose advantages are weak",
        "docs/results/pushing (commands.sh, README.md)",
        _pushing_ppo_entropy,
    ),
    "sac_hammer_joint_pd_bound": Correction(
        "SAC action bound of joint PD on hammering",
        "the full joint half range (dq up to 0.4 half range)",
        "the released 0.2 half range moves an untrained tool 17 mm per step against "
        "72-111 mm for the other controllers; with the full half range the ablation's "
        "sac_jpd_box row learned at torque's pace (0.08M on one seed), as in the paper",
        "working_SAC/hammer/PDHammer:SAC.json action_limit 0.08; docs/results/ablation",
        _sac_hammer_joint_pd_bound,
    ),
    "sac_peg_bounds": Correction(
        "SAC action bounds on peg insertion (inverse dynamics, torque)",
        "inverse dynamics 0.09 x joint half range; torque 4.5 N m at joint 1 (bound 2.045)",
        "no released SAC peg config; the released run borrowed hammering's Box (3 x half "
        "range, which spreads an untrained tool over 752 mm; torque's 785 mm); the "
        "authors' own SAC peg files give these, at the same 10 Hz policy rate",
        "e9966b4:examples/param_files/{InverseDynamics,Torque}PegInsertion:SAC.json",
        _sac_peg_bounds,
    ),
    "window_500": Correction(
        "also measure the criterion over 500 episodes",
        "summary.json records steps to criterion over 100 and 500 episodes; a seed stops "
        "once both are reached",
        "the released plot scripts smooth pushing and insertion over 500 episodes",
        "plotting/plot_results_pushing.py, plot_results_insertion.py (window=500)",
        _window_500,
    ),
}


def check_profile(profile: str, released: Iterable[str] = (), paper: Iterable[str] = ()) -> None:
    """Raise InputError for an unknown profile or difference name, or a name in both."""
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; valid profiles: {', '.join(PROFILES)}")
    released, paper = tuple(released), tuple(paper)
    unknown = sorted(set(released + paper) - set(DIFFERENCES))
    if unknown:
        raise InputError(
            f"unknown difference(s) {unknown}; valid differences: {', '.join(DIFFERENCES)}"
        )
    both = sorted(set(released) & set(paper))
    if both:
        raise InputError(f"difference(s) {both} are in both released= and paper=")


def difference_values(
    name: str, task: str, controller: str, algorithm: str
) -> tuple[Overrides, Overrides]:
    """(paper, released) config overrides of row `name` for a cell; empty where it does
    not apply."""
    check_profile("paper", released=(name,))
    values = DIFFERENCES[name].values(task, controller, registry.algorithm(algorithm).released_as)
    return ({}, {}) if values is None else values


def profile_overrides(
    profile: str,
    task: str,
    controller: str,
    algorithm: str,
    *,
    released: Iterable[str] = (),
    paper: Iterable[str] = (),
) -> Overrides:
    """Config overrides (dotted key -> value) of `profile` for a cell, with the rows in
    `released` switched to their released values and those in `paper` to the paper's.

    `paper` gives no overrides of its own: the recipes' defaults are its values.
    """
    released, paper = tuple(released), tuple(paper)
    check_profile(profile, released, paper)
    rows = DIFFERENCES if profile in ("released", "reproduction") else {}
    out: Overrides = {}
    for name in [*rows, *released]:
        if name not in paper:
            out.update(difference_values(name, task, controller, algorithm)[1])
    for name in paper:
        out.update(difference_values(name, task, controller, algorithm)[0])
    if profile == "reproduction":
        analogue = registry.algorithm(algorithm).released_as
        for correction in CORRECTIONS.values():
            out.update(correction.values(task, controller, analogue) or {})
    return out


def profile_markdown(
    profile: str, algorithms: Iterable[str], tasks: Iterable[str], controllers: Iterable[str]
) -> str:
    """A markdown list of what `profile` sets in each cell, beyond the recipes' yaml
    defaults (the paper profile), as the recipes' key=value overrides."""
    lines = [f"# profile={profile}: the settings it changes from the recipes' defaults", ""]
    for algorithm in algorithms:
        for task in tasks:
            for controller in controllers:
                values = profile_overrides(profile, task, controller, algorithm)
                text = " ".join(f"`{key}={value}`" for key, value in values.items())
                lines.append(f"- {algorithm}/{task}/{controller}: {text or 'nothing'}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """`python -m torchrl_actionspaces.training.profiles released`: what the profile sets in every
    cell of the study (the paper's tasks and controllers)."""
    if len(argv) != 1:
        raise InputError(f"give one profile ({', '.join(PROFILES)})")
    check_profile(argv[0])
    cells = registry.ALGORITHMS, registry.study_tasks(), registry.study_controllers()
    print(profile_markdown(argv[0], *cells), end="")
    return 0


if __name__ == "__main__":
    from torchrl_actionspaces.cli import run_cli

    run_cli(main, prog="python -m torchrl_actionspaces.training.profiles")
