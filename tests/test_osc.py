"""Physics of operational-space control, each test driving a free-space plant or a task env.

The plant is the arm + tool alone (plant.FreeSpacePlant), Euler at 0.01 s as in the tasks.
"""

import numpy as np
import pytest
import torch
from plant import SAC_BOUND, FreeSpacePlant, approach_to_stretched_pose_torque, drive
from tensordict import TensorDict

from torchrl_actionspaces import make_env
from torchrl_actionspaces.robot.rotations import mat_to_rotvec
from torchrl_actionspaces.transforms import ImpedanceController, OperationalSpaceController
from torchrl_actionspaces.transforms.osc import task_torque

DT = 0.01
# Three poses away from singularities whose task-space inertias differ: the apparent
# mass along x (Lambda_xx) is 11.5, 6.1 and 14.3 kg.
CONFIGURATIONS = [
    np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.8, 0.0]),
    np.array([-0.7, -0.7, -0.4, -1.2, -0.2, -1.1, -0.8]),
    np.array([-0.5, 0.6, 0.5, -1.2, 0.0, 1.1, -0.6]),
]


def bound_osc(**settings) -> OperationalSpaceController:
    ctrl = OperationalSpaceController(**settings)
    ctrl.bind("peg", gravity=True, num_envs=1)
    return ctrl


def task_inertia(ctrl, q: np.ndarray) -> np.ndarray:
    """Lambda = (J Hd^-1 J^T)^-1 at q (undamped), from the controller's model."""
    state = ctrl.robot_state(q[None], np.zeros((1, 7)))
    J, Hd = state.J[0], ctrl.discrete_mass_matrix(state)[0]
    return np.linalg.inv(J @ np.linalg.solve(Hd, J.T))


class FixedStiffnessImpedance(OperationalSpaceController):
    """Plain (Hogan) impedance for the contrast: u = J^T (K_c e + B_c (xd_des - J qdot))
    + C + G + D qdot with constant Cartesian gains K_c = Lambda_0 K (N/m) and B_c =
    Lambda_0 B, Lambda_0 the task-space inertia at one pose: OSC at that pose, without
    the configuration's inertia elsewhere."""

    def control(self, setpoint, state):
        x_des, R_des, xd_des = setpoint
        e = np.concatenate([x_des - state.x, mat_to_rotvec(R_des @ state.R.transpose(0, 2, 1))], 1)
        xd = np.einsum("nij,nj->ni", state.J, state.qdot)
        wrench = (self.stiffness * e + self.damping_gain * (xd_des - xd)) @ self.lambda_0.T
        return np.einsum("nji,nj->ni", state.J, wrench) + state.bias + self.damping * state.qdot


def x_step_response(ctrl, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 5 cm step along world x from q0 (gravity on), 6 s: the normalised x error
    (x_des - x) / 0.05 and the largest drift off the x line (m)."""
    ctrl.bind("peg", gravity=True, num_envs=1)
    plant = FreeSpacePlant("peg", True, q0)
    x0, _ = plant.site("peg_tip")
    run = drive(ctrl, plant, [1, 0, 0, 0, 0, 0], 6.0, site="peg_tip")
    return (x0[0] + 0.05 - run["x"][:, 0]) / 0.05, np.abs(run["x"][:, 1:] - x0[1:]).max()


def critically_damped(k: float, steps: int) -> np.ndarray:
    """(1 + w t) exp(-w t), w = sqrt(k), at t = dt, 2 dt, ..."""
    t = DT * np.arange(1, steps + 1)
    w = np.sqrt(k)
    return (1 + w * t) * np.exp(-w * t)


def test_osc_decouples_the_same_response_at_three_configurations():
    """A 5 cm step in x at three poses whose task-space inertias differ (Lambda_xx 6-14
    kg): the error follows the analytic critically damped curve, w = sqrt(2), within 2%
    of the step at every pose (measured 0.4-0.6%: Jdot qdot omitted, Euler's 0.01 s) and
    leaves the x line by < 1 mm (0.2-0.5 mm). The same law with the inertia of the first
    pose held fixed (plain Cartesian impedance, gains in N/m) matches there (< 2%) but
    misses by > 5% at the other two (measured 40% and 9%): the decoupling is Lambda's."""
    curve = critically_damped(2.0, 600)
    lambda_0 = task_inertia(bound_osc(), CONFIGURATIONS[0])
    for i, q0 in enumerate(CONFIGURATIONS):
        err, off_axis = x_step_response(OperationalSpaceController(position_scale_m=0.05), q0)
        assert np.abs(err - curve).max() < 0.02
        assert off_axis < 1e-3
        plain = FixedStiffnessImpedance(position_scale_m=0.05)
        plain.lambda_0 = lambda_0
        err, _ = x_step_response(plain, q0)
        if i == 0:
            assert np.abs(err - curve).max() < 0.02
        else:
            assert np.abs(err - curve).max() > 0.05


def test_paper_impedance_through_inverse_dynamics_decouples_too():
    """The paper's impedance controller is realised through inverse dynamics (qdd = J+ f,
    u = ID(qdd)), which also gives J qdd = f: at the same three poses its step response
    is within 2% of the same curve (measured 0.4-0.6%). OSC differs from it in the joint
    motion (Jbar f, least kinetic energy, against J+ f, least norm), not in task space."""
    curve = critically_damped(2.0, 600)
    for q0 in CONFIGURATIONS:
        err, off_axis = x_step_response(ImpedanceController(position_scale_m=0.05), q0)
        assert np.abs(err - curve).max() < 0.02
        assert off_axis < 1e-3


def test_osc_null_space_motion_decays_without_moving_the_tip():
    """Joint velocity that leaves the tip still decays as exp(-B_null t): after 3 s it is
    5% (+-1%) of its start, and the tip moves < 5 mm meanwhile."""
    ctrl = bound_osc(position_scale_m=0.05)
    J = ctrl.robot_state(CONFIGURATIONS[0][None], np.zeros((1, 7))).J[0]
    null_direction = np.linalg.svd(J)[2][-1]
    plant = FreeSpacePlant("peg", True, CONFIGURATIONS[0], 0.5 * null_direction)
    x0, _ = plant.site("peg_tip")
    run = drive(ctrl, plant, np.zeros(6), 3.0, site="peg_tip")
    assert np.linalg.norm(run["qdot"][-1]) / 0.5 == pytest.approx(np.exp(-3.0), abs=0.01)
    assert np.abs(run["x"] - x0).max() < 5e-3


@pytest.mark.parametrize("controller", ["osc", "variable_impedance"])
def test_zero_action_holds_the_pose_in_the_pushing_scene(controller):
    """Pushing's scene, gravity on, zero action for the whole 2 s episode (20 policy
    steps): the joints move < 1e-6 rad and the peg tip < 1e-6 m (gravity compensated
    by the controller's model, which equals the robot's)."""
    env = make_env("pushing", controller, num_envs=2, seed=0)
    env.reset()
    base = env.base_env
    q0, tip0 = base.qpos[:, :7].copy(), base.site_pos(base._tip).copy()
    zero = TensorDict({"action": torch.zeros(env.action_spec.shape)}, batch_size=[2])
    for _ in range(20):
        env.step(zero.clone())
    assert np.abs(base.qpos[:, :7] - q0).max() < 1e-6
    assert np.abs(base.site_pos(base._tip) - tip0).max() < 1e-6


def test_osc_torques_stay_bounded_at_a_singular_pose():
    """At the fully stretched (singular) pose, bang-bang actions at the SAC bound for 2 s,
    as the impedance controller is tested: the unclipped torque stays finite and within
    10x the actuator limits (measured 0.70x; 0.51x and 0.56x with seeds 1 and 2), the
    applied torque within the limits."""
    rng = np.random.default_rng(0)
    ctrl = OperationalSpaceController(bound=SAC_BOUND)
    ctrl.bind("peg", gravity=False, num_envs=1)
    plant = FreeSpacePlant("peg", False, np.zeros(7))
    for _ in range(20):
        action = rng.choice([-1.0, 1.0], size=(1, 6)) * ctrl.bound
        setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
        for _ in range(10):
            raw = ctrl.control(setpoint, ctrl.robot_state(plant.q, plant.qdot))
            assert np.isfinite(raw).all()
            assert (np.abs(raw) <= 10 * ctrl.torque_limit_nm).all()
            torque = ctrl.torque(setpoint, plant.q, plant.qdot)
            assert (np.abs(torque) <= ctrl.torque_limit_nm).all()
            plant.step(torque)


def test_damped_task_inertia_bounds_the_torque_approaching_the_singularity():
    """Approaching the stretched pose, the damped Lambda keeps the unclipped torque of
    every bang-bang action within the limits (measured peak 0.75x at eps = 0.03, falling
    to 0.05x at the pose); with lambda = 1e-8 instead it grows as the pose nears (30x at
    eps = 0.001): the bound is the damping's."""
    damped = approach_to_stretched_pose_torque(OperationalSpaceController(bound=SAC_BOUND))
    assert max(damped) < 1.0
    undamped = approach_to_stretched_pose_torque(
        OperationalSpaceController(bound=SAC_BOUND, inertia_damping=1e-8)
    )
    assert max(undamped) > 10.0


def reference_osc_torque(J, Hd, qdot, e, xd_des, K, B, lam, b_null):
    """The law as matrices: J^T Lambda f + (I - J^T Jbar^T)(-b Hd qdot), no C + G + D qdot."""
    Jt = J.transpose(0, 2, 1)
    Lam = np.linalg.inv(J @ np.linalg.solve(Hd, Jt) + lam * np.eye(6))
    Jbar = np.linalg.solve(Hd, Jt) @ Lam
    f = K * e + B * (xd_des - np.einsum("nij,nj->ni", J, qdot))
    u_null = -b_null * np.einsum("nij,nj->ni", Hd, qdot)
    projector = np.eye(7) - Jt @ Jbar.transpose(0, 2, 1)
    return np.einsum("nij,njk,nk->ni", Jt, Lam, f) + np.einsum("nij,nj->ni", projector, u_null)


def test_compiled_osc_law_equals_the_matrix_formula():
    """The per-env kernel (Cholesky solves) equals the law written with matrix inverses to
    1e-9 relative on 8 random poses, velocities, setpoints and per-env gains."""
    rng = np.random.default_rng(5)
    ctrl = OperationalSpaceController()
    ctrl.bind("hammer", gravity=False, num_envs=8)
    q, qdot = CONFIGURATIONS[0] + rng.uniform(-0.6, 0.6, (8, 7)), rng.uniform(-1, 1, (8, 7))
    state = ctrl.robot_state(q, qdot)
    x_des, R_des, _ = ctrl.setpoint(rng.uniform(-1, 1, (8, 6)), state)
    xd_des = rng.uniform(-0.5, 0.5, (8, 6))
    K = rng.uniform(1, 50, (8, 6))
    B = 2 * np.sqrt(K)
    Hd = ctrl.discrete_mass_matrix(state)
    u = np.empty((8, 7))
    task_torque(state.J, Hd, qdot, state.x, state.R, x_des, R_des, xd_des, K, B, 1e-4, 1.0, u)
    e = np.concatenate([x_des - state.x, mat_to_rotvec(R_des @ state.R.transpose(0, 2, 1))], 1)
    expected = reference_osc_torque(state.J, Hd, qdot, e, xd_des, K, B, 1e-4, 1.0)
    np.testing.assert_allclose(u, expected, atol=1e-9 * np.abs(expected).max())
    assert np.abs(expected).max() > 1.0


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="inertia_damping"):
        OperationalSpaceController(inertia_damping=0.0)
    with pytest.raises(ValueError, match="position_frame must be one of"):
        OperationalSpaceController(position_frame="tip")
