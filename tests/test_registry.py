"""The registry is the one place a task or controller is declared: a toy controller,
registered here (and removed afterwards), is found by make_env, the gymnasium ids, the
sweep's plan and the analysis's labels and colours; a task without released settings is
refused by profile=released with an InputError."""

import gymnasium
import numpy as np
import pytest
from test_analysis import learns_after, write_run

from torchrl_actionspaces import make_env, registry
from torchrl_actionspaces.analysis import curves, tables
from torchrl_actionspaces.analysis.results import find_runs
from torchrl_actionspaces.envs import HammerEnv
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.gymnasium_envs import env_id, register_cells
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.study import sweep
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.transforms import ControllerTransform, RobotState


class ToyController(ControllerTransform):
    """u = a - D qdot: a joint torque per unit action (N m), damped by D (N m s/rad)."""

    def __init__(
        self, *, bound: float = 1.0, damping_nms: float = 2.0, mass_scale=1.0, substeps=10
    ):
        super().__init__(
            action_dim=NUM_JOINTS,
            bound=bound,
            needs=frozenset(),
            mass_scale=mass_scale,
            substeps=substeps,
        )
        self.damping_nms = float(damping_nms)

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        return (action.copy(),)

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        return setpoint[0] - self.damping_nms * state.qdot


@pytest.fixture
def toy():
    """The toy controller, registered for the test only."""
    entry = registry.register_controller(
        registry.Controller(
            "toy",
            ToyController,
            label="toy damping",
            color="C9",
            gym_name="Toy",
            defaults={"gaussian": {"bound": 2.0}, "squashed": {"bound": 0.5}},
        )
    )
    yield entry
    registry.unregister_controller("toy")
    for name in [name for name in gymnasium.registry if "-Toy-" in name]:
        del gymnasium.registry[name]


def test_a_registered_controller_is_found_by_make_env(toy):
    env = make_env("hammer", "toy", num_envs=2, seed=0)
    assert isinstance(env.transform, ToyController)
    np.testing.assert_array_equal(env.transform.bound, np.full(NUM_JOINTS, 2.0))
    assert make_env("hammer", "toy", algorithm="sac").transform.bound[0] == 0.5
    rollout = env.rollout(3, break_when_any_done=False)
    assert rollout.batch_size == (2, 3)
    assert "toy" in registry.CONTROLLERS and registry.CONTROLLERS["toy"] is ToyController


def test_a_registered_controller_gets_its_gymnasium_ids(toy):
    new = register_cells()
    assert sorted(new) == sorted(env_id(task, "toy") for task in registry.TASKS)
    assert env_id("pushing", "toy") == "torchrl_actionspaces/Pushing-Toy-v0"
    env = gymnasium.make("torchrl_actionspaces/Hammer-Toy-v0")
    env.reset(seed=0)
    observation, *_ = env.step(np.zeros(NUM_JOINTS, dtype=np.float32))
    assert observation.shape == env.observation_space.shape
    assert register_cells() == []


def test_a_registered_controller_is_in_the_sweeps_plan_but_not_the_study(toy, tmp_path, capsys):
    cell = ["--root", str(tmp_path), "--tasks", "hammer", "--algorithms", "ppo", "--seeds", "0"]
    assert sweep.main([*cell, "--controllers", "toy", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "fresh   ppo/hammer/toy/seeds 0" in out and "controller=toy" in out
    assert sweep.main([*cell, "--dry-run"]) == 0
    assert "controller=toy" not in capsys.readouterr().out
    assert "toy" in registry.later_controllers() and "toy" not in registry.study_controllers()


def test_a_registered_controller_has_its_label_and_colour_in_the_analysis(
    toy, tmp_path, monkeypatch
):
    for controller in ("toy", "impedance"):
        for seed in (0, 1):
            write_run(tmp_path, "ppo", "hammer", controller, seed, learns_after(10 + seed))
    runs, _ = find_runs([tmp_path])
    table = tables.make_table(runs)
    assert table.controllers == ["impedance", "toy"]  # the paper's first
    header = tables.table_markdown(table).splitlines()[2]
    assert header == "|  | impedance | toy damping |"
    colours = {}

    def keep_colours(fig, paths, dpi=120):
        for line in fig.axes[0].get_lines():
            colours[line.get_label()] = line.get_color()
        return paths

    monkeypatch.setattr(curves, "save_figure", keep_colours)
    curves.plot_curves(table, tmp_path)
    assert colours["toy damping"] == "C9" and colours["impedance"] == "C0"


def test_a_task_without_released_settings_is_refused_by_the_released_profile():
    registry.register_task(
        registry.Task("toy_hammer", HammerEnv, label="toy hammering", gym_name="ToyHammer")
    )
    try:
        recipe = registry.algorithm("ppo").config
        cell = ["task=toy_hammer", "controller=torque"]
        assert (
            load_config(recipe, [*cell, "profile=paper"], algorithm="ppo")["task"] == "toy_hammer"
        )
        assert make_env("toy_hammer", "torque").base_env.num_envs == 1
        for profile in ("released", "reproduction"):
            with pytest.raises(InputError, match="task 'toy_hammer' has no released settings"):
                load_config(recipe, [*cell, f"profile={profile}"], algorithm="ppo")
        with pytest.raises(InputError, match="no released settings"):
            load_config(recipe, [*cell, "released=contact_friction"], algorithm="ppo")
    finally:
        registry.unregister_task("toy_hammer")
    assert "toy_hammer" not in registry.TASKS


def test_the_registry_refuses_a_second_entry_of_a_name_and_incomplete_entries():
    entry = registry.controller("torque")
    with pytest.raises(InputError, match="registered already"):
        registry.register_controller(entry)
    with pytest.raises(InputError, match=r"a bound for each action family \(gaussian, squashed\)"):
        registry.register_controller(
            registry.Controller(
                "half", ToyController, "half", "C9", "Half", defaults={"gaussian": {"bound": 1.0}}
            )
        )
    with pytest.raises(InputError, match="ControllerTransform subclass"):
        registry.register_controller(
            registry.Controller("env", HammerEnv, "env", "C9", "Env", defaults={})
        )
    with pytest.raises(InputError, match="unknown controller 'hybrid'; valid controllers: torque"):
        registry.controller("hybrid")
    assert "half" not in registry.CONTROLLERS and "env" not in registry.CONTROLLERS
