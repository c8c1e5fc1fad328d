"""Where a controller's model quantities come from: the simulation's worlds or its own model.

Where the controller's model is the simulated robot, the controller reads H, C + G, G, J
and the tool-site pose from the worlds the base env has just stepped instead of running
its own model's forward pass; these tests show that this changes no number.
"""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_actionspaces import CONTROLLERS, TASKS, make_env
from torchrl_actionspaces.envs import HammerEnv
from torchrl_actionspaces.robot.arm import NUM_JOINTS, compile_model, robot_xml
from torchrl_actionspaces.study import CONTROLLER_ORDER as PAPER_CONTROLLERS
from torchrl_actionspaces.transforms import ImpedanceController, TorqueController

ALL_NEEDS = frozenset({"mass_matrix", "bias", "gravity", "jacobian"})


def random_states(env, rng: np.random.Generator) -> None:
    """Random arm positions and velocities in every world, the scene's state as it is."""
    env.qpos[:, :NUM_JOINTS] = rng.uniform(-2.0, 2.0, (env.num_envs, NUM_JOINTS))
    env.qvel[:, :NUM_JOINTS] = rng.uniform(-3.0, 3.0, (env.num_envs, NUM_JOINTS))
    env.forward()


@pytest.mark.parametrize("task", TASKS)
def test_simulation_quantities_equal_the_controller_model_bit_for_bit(task):
    """The arm's block of the scene's mass matrix, its bias C + G (pushing: gravity on),
    G, J and the tool-site pose equal the arm-only model's exactly, at random states.

    The scene's other bodies (hole, nail, block) hang off the world: separate trees
    that enter neither the arm's rows of H nor its bias, and MuJoCo computes the arm's
    rows from the arm's bodies alone, in the same order."""
    env = make_env(task, "impedance", num_envs=8, seed=0)
    ctrl, base = env.transform, env.base_env
    ctrl.needs = ALL_NEEDS
    ctrl._bind_to(base)
    assert ctrl._simulation is not None
    rng = np.random.default_rng(0)
    env.reset()
    for _ in range(3):
        random_states(base, rng)
        q, qdot = base.qpos[:, :NUM_JOINTS].copy(), base.qvel[:, :NUM_JOINTS].copy()
        simulated = ctrl._simulation.state(q, qdot)
        own = ctrl.robot_state(q, qdot)
        for name in ("H", "bias", "gravity", "J", "x", "R"):
            np.testing.assert_array_equal(getattr(simulated, name), getattr(own, name), name)
    assert np.abs(own.gravity).max() > 10.0 if base.gravity else not own.gravity.any()
    # G is the bias at rest (a forward pass of the own model at qdot = 0)
    ctrl._own.needs = frozenset({"bias"})
    np.testing.assert_array_equal(ctrl.robot_state(q, 0 * qdot).bias, simulated.gravity)


class HammerWithPayload(HammerEnv):
    """Hammering whose simulated tool carries an extra 0.5 kg the controller's model lacks."""

    def _build_model(self, timestep_s: float) -> mujoco.MjModel:
        root = robot_xml(self.tool, self.scene)
        payload = ET.SubElement(root.find(".//body[@name='tool']"), "body", pos="0.05 0 0.1")
        ET.SubElement(payload, "inertial", pos="0 0 0", mass="0.5", diaginertia="1e-3 1e-3 1e-3")
        return compile_model(root, gravity=self.gravity, timestep_s=timestep_s)


def test_a_body_attached_to_the_arm_keeps_the_controllers_own_model():
    """A payload on the tool enters the simulated arm's mass matrix but not the
    controller's model, so the simulation's quantities are not the controller's: it
    keeps its own model (and so does a controller with mass_scale != 1 or a model tool
    mass)."""
    base = HammerWithPayload(num_envs=2, seed=0)
    env = TransformedEnv(base, ImpedanceController())
    assert env.transform._simulation is None
    ctrl = ImpedanceController()
    plain = TransformedEnv(HammerEnv(num_envs=2, seed=0), ctrl)
    assert ctrl._simulation is not None
    for e in (env, plain):
        e.reset()
    mass = base.batch.bind("M")
    base.forward()
    H_simulated = mass[:, ctrl._simulation.dense_index]
    H_own = ctrl.robot_state(base.qpos[:, :NUM_JOINTS], base.qvel[:, :NUM_JOINTS]).H
    assert np.abs(H_simulated - H_own).max() > 1e-3
    heavier = TransformedEnv(HammerEnv(num_envs=2, seed=0), TorqueController(mass_scale=1.2))
    assert heavier.transform._simulation is None
    lighter = TorqueController(model_tool_mass_kg=0.5)
    TransformedEnv(HammerEnv(num_envs=2, seed=0), lighter)
    assert lighter._simulation is None


def rollout(task: str, controller: str, reuse_simulation: bool, steps: int = 12):
    """Arm and scene state, observation and reward after each of `steps` policy steps of
    4 worlds under uniform random actions over the whole bound."""
    env = make_env(task, controller, num_envs=4, seed=1)
    env.transform.reuse_simulation = reuse_simulation
    generator = torch.Generator().manual_seed(0)
    bound = torch.as_tensor(env.transform.bound, dtype=torch.float32)
    scale = 0.05 if controller == "torque" else 1.0  # the PPO torque bound spins the arm
    env.reset()
    rows = []
    for _ in range(steps):
        action = scale * bound * (2 * torch.rand(4, bound.numel(), generator=generator) - 1)
        out = env.step(TensorDict({"action": action}, batch_size=[4]))["next"]
        base = env.base_env
        rows.append(
            np.concatenate(
                [base.qpos, base.qvel, out["observation"].numpy(), out["reward"].numpy()], 1
            )
        )
    ctrl = env.transform
    return np.stack(rows), ctrl._simulation is not None, ctrl._kernel_arrays is not None


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_rollouts_from_the_simulation_equal_those_of_the_own_model(task, controller):
    """With mass_scale 1, reading the model quantities from the simulation gives the
    same rollout as the controller's own model, bit for bit; for the paper's four
    controllers each substep is then one compiled call (`fused_torque`), which computes
    the quantities, the law and the clip with the same operations in the same order."""
    reused, used_simulation, fused = rollout(task, controller, reuse_simulation=True)
    own, _, _ = rollout(task, controller, reuse_simulation=False)
    assert used_simulation
    assert fused == (controller in PAPER_CONTROLLERS)
    assert np.abs(np.diff(reused[:, :, :NUM_JOINTS], axis=0)).max() > 1e-3  # the arm moves
    np.testing.assert_array_equal(reused, own)


class LimpImpedance(ImpedanceController):
    """The impedance controller's setpoints with a law of its own: no torque at all."""

    def control(self, setpoint, state):
        return np.zeros_like(state.q)


def test_a_subclass_with_its_own_law_is_stepped_through_that_law():
    """A subclass that changes only `control` must not run its parent's compiled
    kernel: with zero torque the arm falls under pushing's gravity, where the impedance
    law (its kernel) holds it, joint speeds after 0.1 s well apart."""
    assert ImpedanceController().fused and not LimpImpedance().fused
    speeds = []
    for controller in (ImpedanceController(), LimpImpedance()):
        env = TransformedEnv(make_env("pushing", "torque", num_envs=2, seed=0).base_env, controller)
        env.reset()
        env.step(TensorDict({"action": torch.zeros(2, 6)}, batch_size=[2]))
        speeds.append(np.abs(env.base_env.qvel[:, :NUM_JOINTS]).max())
    held, limp = speeds
    assert held < 0.05 < 0.2 < limp
