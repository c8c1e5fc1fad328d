"""What the model-based controllers compensate (`compensation`, docs/design.md, "What the
controllers compensate"): "full", the released law, cancels C + G + D qdot, the joint
damping D its model holds included, and diverges in a world that damps less; "rigid_body"
cancels C + G alone and leaves the damping to act, so it holds in every world, at the
cost of a wrist that follows its setpoint at the pace of its passive damping.

Every world here is gravity-free hammering (or its bare arm): its start pose is
deterministic and 14 cm from the nail, so a hold touches nothing.
"""

from pathlib import Path

import numpy as np
import pytest
import torch
from plant import FreeSpacePlant, drive

import torchrl_actionspaces
from torchrl_actionspaces import make_env
from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS
from torchrl_actionspaces.robot.rotations import mat_to_rotvec
from torchrl_actionspaces.training.config import load_config
from torchrl_actionspaces.training.make import make_training_env
from torchrl_actionspaces.transforms import (
    ImpedanceController,
    InverseDynamicsController,
    OperationalSpaceController,
    VariableImpedanceController,
)

MODEL_BASED = ("inverse_dynamics", "impedance", "osc", "variable_impedance")
CLASSES = (
    InverseDynamicsController,
    ImpedanceController,
    OperationalSpaceController,
    VariableImpedanceController,
)
RECIPES = Path(torchrl_actionspaces.__file__).parent / "recipes"
HAMMER_START = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 0.0, 0.0])
Q_NOMINAL = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.8, 0.0])  # away from singularities
DT = 0.01
KICK_RAD_S = 0.1
HOLD_S = 5.0
# the slowest damping rate of a kicked hold (s^-1): inverse dynamics' Kd; the task-space
# laws damp joint motion that leaves the site still at B_null only
SLOWEST_DAMPING_S = {"inverse_dynamics": 2 * np.sqrt(1.1), "impedance": 1.0}
SLOWEST_DAMPING_S["osc"] = SLOWEST_DAMPING_S["variable_impedance"] = 1.0


def kicked_hold(controller: str, compensation: str, **world) -> dict[str, float]:
    """Hammering, 4 worlds, a 5 s episode: every joint kicked to +-0.1 rad/s (seeded
    signs) at the start pose, then zero actions (each policy step's setpoint the pose at
    its start) for 5 s. Returns the worlds flagged unstable, the largest joint speed
    (rad/s) at the end of any policy step and at the end of the hold, and the largest
    joint drift (rad) from the start pose."""
    env = make_env(
        "hammer", controller, num_envs=4, seed=0,
        controller_settings={"compensation": compensation},
        env_settings={"episode_substeps": round(HOLD_S / DT), **world},
    )  # fmt: skip
    base = env.base_env
    td = env.reset()
    start = base.qpos[:, :NUM_JOINTS].copy()
    signs = np.random.default_rng(0).choice([-1.0, 1.0], (4, NUM_JOINTS))
    base.qvel[:, :NUM_JOINTS] = KICK_RAD_S * signs
    base.forward()
    unstable = np.zeros(4, dtype=bool)
    peak = drift = 0.0
    for _ in range(round(HOLD_S / (10 * DT))):
        td["action"] = torch.zeros(env.action_spec.shape)
        td = env.step(td)["next"]
        unstable |= td["unstable"].numpy().reshape(-1)
        peak = max(peak, np.abs(base.qvel[:, :NUM_JOINTS]).max())
        drift = max(drift, np.abs(base.qpos[:, :NUM_JOINTS] - start).max())
    final = np.abs(base.qvel[:, :NUM_JOINTS]).max()
    return {"unstable": int(unstable.sum()), "peak": peak, "final": final, "drift": drift}


def test_the_two_compensations_differ_by_the_damping_torque_alone():
    """One meaning across the four controllers: at any state and setpoint, the torque of
    "full" less that of "rigid_body" is the model's damping torque D qdot (N m), to
    rounding (1e-12 N m against torques of up to tens of N m)."""
    rng = np.random.default_rng(1)
    q = np.tile(Q_NOMINAL, (3, 1)) + rng.uniform(-0.3, 0.3, (3, NUM_JOINTS))
    qdot = rng.uniform(-1.0, 1.0, (3, NUM_JOINTS))
    for cls in CLASSES:
        torques = []
        for compensation in ("full", "rigid_body"):
            ctrl = cls(compensation=compensation)
            ctrl.bind("peg", gravity=True, num_envs=3)
            action = np.random.default_rng(2).uniform(-0.3, 0.3, (3, ctrl.action_dim))
            setpoint = ctrl.setpoint_from(action, q, qdot)
            torques.append(ctrl.control(setpoint, ctrl.robot_state(q, qdot)))
        np.testing.assert_allclose(torques[0] - torques[1], ctrl.damping * qdot, atol=1e-12)


def test_rigid_body_inverse_dynamics_reaches_the_commanded_acceleration_less_the_damping():
    """With an exact model and compensation="rigid_body", u = (H + dt D) qdd* + C + G, so
    the Euler step (H + dt D) qdd = u - C - G - D qdot gives qdd = qdd* - (H + dt D)^-1 D
    qdot: the commanded acceleration at rest, less the passive damping of the arm's own
    velocity when it moves (gravity on, 1e-8 relative, as the full law's exactness)."""
    rng = np.random.default_rng(0)
    ctrl = InverseDynamicsController(compensation="rigid_body")
    ctrl.bind("peg", gravity=True, num_envs=1)
    for moving in (False, True, True, True):
        q0 = Q_NOMINAL + rng.uniform(-0.3, 0.3, NUM_JOINTS)
        qdot0 = rng.uniform(-0.5, 0.5, NUM_JOINTS) if moving else np.zeros(NUM_JOINTS)
        plant = FreeSpacePlant("peg", True, q0, qdot0)
        setpoint = ctrl.setpoint_from(rng.uniform(-0.2, 0.2, (1, 7)), plant.q, plant.qdot)
        commanded = ctrl.stiffness * (setpoint[0] - plant.q) - ctrl.damping_gain * plant.qdot
        state = ctrl.robot_state(plant.q, plant.qdot)
        passive = np.linalg.solve(ctrl.discrete_mass_matrix(state)[0], ctrl.damping * qdot0)
        torque = ctrl.torque(setpoint, plant.q, plant.qdot)
        plant.step(torque)
        measured = (plant.qdot[0] - qdot0) / DT
        np.testing.assert_allclose(measured, commanded[0] - passive, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("controller", MODEL_BASED)
def test_the_released_compensation_diverges_where_the_world_damps_less(controller):
    """The finding pinned: with the world's joint damping half the model's, the full law's
    D qdot leaves every joint a net velocity feedback of +0.5 D qdot, far above what its
    own damping absorbs on the wrist (joint 7: Kd (H_77 + dt D) = 3% of D), so after the
    kick every world diverges (flagged unstable: a joint past 50 rad/s or MuJoCo's
    divergence warning) within the 5 s hold."""
    assert kicked_hold(controller, "full", damping_scale=0.5)["unstable"] == 4


@pytest.mark.parametrize("controller", MODEL_BASED)
@pytest.mark.parametrize(
    "world",
    [{"damping_scale": 0.5}, {"damping_scale": 0.9}, {"damping_scale": 2.0}, {"torque_gain": 1.1}],
    ids=["damping x0.5", "damping x0.9", "damping x2", "torque gain x1.1"],
)
def test_rigid_body_compensation_holds_the_pose_whatever_the_world(controller, world):
    """compensation="rigid_body" cancels no damping, so the world's damping (any) and an
    actuator gain over 1 leave every joint damped: after the 0.1 rad/s kick no world is
    unstable; no joint exceeds twice the kick (the kick's energy, dissipated, not pumped;
    measured at most 1.5x); every joint is back under 1e-3 rad/s at 5 s (the kick decayed
    at the slowest damping rate, 1 s^-1: 0.1 e^-5 = 7e-4); and no joint drifts further
    than a joint kicked at v0 and damped at rate c travels, v0 / c, with 20% for the
    coupling of the joints (c the law's slowest damping: Kd 2.1 s^-1 for inverse
    dynamics, B_null 1 s^-1 for the task-space laws)."""
    hold = kicked_hold(controller, "rigid_body", **world)
    assert hold["unstable"] == 0
    assert hold["peak"] < 2 * KICK_RAD_S
    assert hold["final"] < 1e-3
    assert hold["drift"] < 1.2 * KICK_RAD_S / SLOWEST_DAMPING_S[controller]


@pytest.mark.parametrize("cls", CLASSES[1:])
@pytest.mark.parametrize("q0", [Q_NOMINAL, HAMMER_START], ids=["nominal pose", "hammer start"])
def test_rigid_body_task_space_laws_still_reach_the_setpoint(cls, q0):
    """Nominal world, bare arm at rest, a held step of (2, -2, 2) cm and (0.05, 0, -0.05)
    rad (35 mm, 0.071 rad). The full law's response is the critically damped one
    (K = 2 s^-2 position, 6 s^-2 rotation): within 1% of the step at 5 s. With
    "rigid_body" the site still reaches the setpoint (at rest qdd = qdd*, so e = 0 is
    the only equilibrium), but the wrist moves at the pace of its passive damping: its
    slowest mode, joint 7's, decays at about K_rot (H_77 + dt D) / D = 6 / 71 = 0.084
    s^-1, so at 20 s at most e^(-0.084 x 20) = 19% of the step is left; and at 5 s more
    than 10% still is (the cost, pinned)."""
    step = np.array([0.02, -0.02, 0.02, 0.05, 0.0, -0.05])
    errors = {}
    for compensation in ("full", "rigid_body"):
        ctrl = cls(compensation=compensation)
        ctrl.bind("hammer", gravity=False, num_envs=1)
        plant = FreeSpacePlant("hammer", False, q0)
        action = np.zeros((1, ctrl.action_dim))
        action[0, :6] = step / np.repeat([ctrl.position_scale_m, ctrl.rotation_scale_rad], 3)
        x_des, R_des, _ = ctrl.setpoint_from(action, plant.q, plant.qdot)[:3]
        out = drive(ctrl, plant, action, 20.0, site="hammer_face")
        position = np.linalg.norm(out["x"] - x_des[0], axis=1) / np.linalg.norm(step[:3])
        rotation = [np.linalg.norm(mat_to_rotvec(R_des[0] @ R.T)) for R in out["R"]]
        errors[compensation] = np.stack([position, np.array(rotation) / np.linalg.norm(step[3:])])
    at_5_s, at_20_s = round(5.0 / DT) - 1, round(20.0 / DT) - 1
    assert errors["full"][:, at_5_s].max() < 0.01
    assert errors["rigid_body"][:, at_20_s].max() < np.exp(-6 / 71 * 20.0)
    assert errors["rigid_body"][:, at_5_s].max() > 0.1


def test_compensation_is_a_setting_of_the_model_based_controllers_only():
    """`make_env(..., compensation=...)` and the recipes' `controller_settings.compensation`
    reach the four model-based controllers (default "full", the released law, under every
    profile); joint PD and torque, which cancel no modelled damping, refuse it, and so
    does an unknown value."""
    for controller in MODEL_BASED:
        assert make_env("hammer", controller).transform.compensation == "full"
        env = make_env("hammer", controller, controller_settings={"compensation": "rigid_body"})
        assert env.transform.compensation == "rigid_body"
    for controller in ("joint_pd", "torque"):
        with pytest.raises(InputError, match="compensation"):
            make_env("hammer", controller, controller_settings={"compensation": "rigid_body"})
    with pytest.raises(InputError, match="unknown compensation 'damping'"):
        make_env("hammer", "impedance", controller_settings={"compensation": "damping"})
    overrides = ["task=hammer", "controller=inverse_dynamics", "num_envs=1", "profile=released"]
    cfg = load_config(RECIPES / "ppo.yaml", overrides, "ppo")
    assert make_training_env(cfg, "ppo").transform[0].compensation == "full"
    cfg = load_config(
        RECIPES / "ppo.yaml", [*overrides, "controller_settings.compensation=rigid_body"], "ppo"
    )
    ctrl = make_training_env(cfg, "ppo").transform[0]
    assert (ctrl.compensation, ctrl.inverse_dynamics_form) == ("rigid_body", "continuous")
