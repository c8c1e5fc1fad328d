"""The study layer: the comparison as a sweep of recipe runs, its publication, and the
experiments beside it.

- this module: the studies' definitions (the first study's controllers, profile, SAC's
  passes; each algorithm's budget per seed is its registry entry's `study_frames`; the
  second study's cells; the robustness study's grid), which the analysis reads;
- `plan`: one recipe process per cell and group of seeds, each seed's state;
- `launchers`: local processes, or a Slurm job array through submitit;
- `publish`: a finished seed's small files into the committed tree;
- `sweep`: the command line, `python -m torchrl_actionspaces.study.sweep`;
- `exploration`: what an untrained policy does in each action space;
- `zero_shot`: exported policies evaluated under the robustness grid.

The library (envs, controllers, algorithms, training, recipes) imports nothing of it.
"""

from torchrl_actionspaces import registry

# The paper's controllers in its order (its table's columns); the sweep starts the
# costliest first. The others (registry.later_controllers) run when asked for.
CONTROLLER_ORDER = registry.study_controllers()
# The study's rule (docs/results/README.md, "How it was run"): its headline profile, and
# SAC's two passes to its budget: every cell to this many steps per seed, then the cells
# with a seed short of the criterion on to 500k.
STUDY_PROFILE = "released"
STUDY_FIRST_PASS = {"sac": 150_000}
# The second study's cells (docs/results/reproduction/commands.sh): algorithm, task ->
# controllers; the paper reached the criterion in each but SAC pushing with torque.
SECOND_STUDY = {
    ("ppo", "pushing"): ("impedance", "inverse_dynamics", "joint_pd", "torque"),
    ("sac", "peg_insertion"): ("inverse_dynamics", "joint_pd", "torque"),
    ("sac", "hammer"): ("joint_pd",),
    ("sac", "pushing"): ("impedance", "inverse_dynamics", "joint_pd", "torque"),
}
# The robustness study's perturbations (`zero_shot`): name -> (config section, key,
# value); "observation_noise" values are fractions of the observation scale. Fixed
# before any evaluation (the study's plan).
ROBUSTNESS_GRID: dict[str, tuple[str, str, float] | None] = {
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
# Evaluated beyond the grid (docs/results/robustness/compensation.md): the world damping
# less than the controllers' model, where the released compensation, which cancels the
# model's damping, goes unstable.
ROBUSTNESS_DAMPING: dict[str, tuple[str, str, float]] = {
    "joint damping x0.5": ("env_settings", "damping_scale", 0.5),
    "joint damping x0.75": ("env_settings", "damping_scale", 0.75),
}
