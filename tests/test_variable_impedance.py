"""Physics of the variable impedance controller (VICES), driving a free-space plant.

The plant is the arm + tool alone (plant.FreeSpacePlant), Euler at 0.01 s as in the tasks.
"""

import mujoco
import numpy as np
import pytest
from plant import SAC_BOUND, FreeSpacePlant, approach_to_stretched_pose_torque

from torchrl_actionspaces.robot.rotations import mat_to_rotvec
from torchrl_actionspaces.transforms import (
    ImpedanceController,
    OperationalSpaceController,
    VariableImpedanceController,
)

Q_NOMINAL = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.8, 0.0])
PAPER_K = np.array([2.0, 2.0, 2.0, 6.0, 6.0, 6.0])


def test_stiffness_action_maps_onto_the_range_on_a_log_scale():
    """a_K = -1, 0, 1 give K_min, the paper's K (the geometric middle) and K_max; a_K
    beyond the bound is clipped to it; B = 2 sqrt(K); the pose part is the impedance
    controller's setpoint."""
    ctrl = VariableImpedanceController()
    ctrl.bind("peg", gravity=False, num_envs=4)
    assert ctrl.action_dim == 12
    np.testing.assert_allclose(ctrl.bound, 1.0)
    q, qdot = np.tile(Q_NOMINAL, (4, 1)), np.zeros((4, 7))
    pose = np.tile([0.3, -0.2, 0.1, 0.5, 0.0, -0.4], (4, 1))
    a_K = np.array([-1.0, 0.0, 1.0, 3.0])[:, None] * np.ones(6)
    x_des, R_des, xd_des, K, B = ctrl.setpoint_from(np.concatenate([pose, a_K], 1), q, qdot)
    np.testing.assert_allclose(K[0], [0.2] * 3 + [0.6] * 3)
    np.testing.assert_allclose(K[1], PAPER_K)
    np.testing.assert_allclose(K[2], [20.0] * 3 + [60.0] * 3)
    np.testing.assert_allclose(K[3], K[2])
    np.testing.assert_allclose(B, 2 * np.sqrt(K))
    imp = ImpedanceController()
    imp.bind("peg", gravity=False, num_envs=4)
    for ours, theirs in zip((x_des, R_des, xd_des), imp.setpoint_from(pose, q, qdot), strict=True):
        np.testing.assert_allclose(ours, theirs)


@pytest.mark.parametrize(
    ("law", "fixed"), [("impedance", ImpedanceController), ("osc", OperationalSpaceController)]
)
def test_middle_stiffness_is_the_fixed_gain_controller(law, fixed):
    """With a_K = 0 the controller is its law's fixed-gain controller at the paper's
    gains: the same torques (to 1e-12 N m) along 30 steps of random poses, gravity on."""
    rng = np.random.default_rng(2)
    ours = VariableImpedanceController(law=law)
    theirs = fixed()
    for ctrl in (ours, theirs):
        ctrl.bind("hammer", gravity=True, num_envs=1)
    plant = FreeSpacePlant("hammer", True, Q_NOMINAL)
    for _ in range(30):
        pose = rng.uniform(-0.3, 0.3, (1, 6))
        mine = ours.setpoint_from(np.concatenate([pose, np.zeros((1, 6))], 1), plant.q, plant.qdot)
        reference = theirs.setpoint_from(pose, plant.q, plant.qdot)
        for _ in range(10):
            torque = ours.torque(mine, plant.q, plant.qdot)
            np.testing.assert_allclose(
                torque, theirs.torque(reference, plant.q, plant.qdot), rtol=0, atol=1e-12
            )
            plant.step(torque)
    assert np.abs(plant.q - Q_NOMINAL).max() > 0.05  # the arm went somewhere


@pytest.mark.parametrize("law", ["impedance", "osc"])
@pytest.mark.parametrize("a_K", [0.0, 1.0])
def test_commanded_stiffness_is_realised_under_a_steady_force(law, a_K):
    """A steady force F along world x at the peg tip (gravity on, setpoint held), 10 s:
    the tip settles where K e = -a, a = J Hd^-1 J^T (F, 0) the acceleration F alone would
    give (from the plant's own model at the settled pose): the realised stiffness
    -a_x / e_x is the commanded K_x within 5% at K = 2 and 20 s^-2 (measured within
    0.01%, and 0.13% through the impedance law), the 6-vector K e + a within 5% of |a|,
    and the tip is still (|J qdot| < 1 mm/s). Through OSC the arm is at rest (|qdot| <
    1e-5 rad/s; measured 1e-6); through the impedance law, whose null space is not
    dynamically consistent, the force keeps the joints drifting there (measured 0.002
    and 0.015 rad/s, the tip 0.1 mm/s). F = 0.01 K N keeps e near 1.4 cm."""
    ctrl = VariableImpedanceController(position_scale_m=0.05, rotation_scale_rad=0.1, law=law)
    ctrl.bind("peg", gravity=True, num_envs=1)
    K = ctrl.stiffness_of(np.full(6, a_K))
    force = np.array([0.01 * K[0], 0.0, 0.0])
    plant = FreeSpacePlant("peg", True, Q_NOMINAL)
    m, d = plant.model, plant.data
    site = m.site("peg_tip").id
    body = m.site_bodyid[site]
    action = np.concatenate([np.zeros(6), np.full(6, a_K)])[None]
    setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
    for _ in range(1000):
        d.xfrc_applied[body, :3] = force  # at the body's centre of mass: add the moment
        d.xfrc_applied[body, 3:] = np.cross(d.site_xpos[site] - d.xipos[body], force)
        plant.step(ctrl.torque(setpoint, plant.q, plant.qdot))
    x, R = plant.site("peg_tip")
    e = np.concatenate([setpoint[0][0] - x, mat_to_rotvec(setpoint[1][0] @ R.T)])
    mujoco.mj_forward(m, d)
    H = np.empty((7, 7))
    mujoco.mj_fullM(m, d, H)
    J = np.empty((6, 7))
    mujoco.mj_jacSite(m, d, J[:3], J[3:], site)
    Hd = H + m.opt.timestep * np.diag(m.dof_damping)
    a = J @ np.linalg.solve(Hd, J[:3].T @ force)
    assert -a[0] / e[0] == pytest.approx(K[0], rel=0.05)
    assert np.linalg.norm(K * e + a) < 0.05 * np.linalg.norm(a)
    assert np.linalg.norm(J @ d.qvel) < 1e-3
    if law == "osc":
        assert np.abs(d.qvel).max() < 1e-5


def test_variable_impedance_torques_stay_bounded_approaching_the_singularity():
    """At K_max, approaching the stretched pose at rest, every bang-bang pose action at
    the SAC bound: through OSC the unclipped torque stays within 10x the limits (measured
    peak 7.4x); through the impedance law it is at most the paper's impedance
    controller's at the same actions times K_max / K = 10 (+5%; measured 24.7x against
    2.5x): the J+ damping bounds it in proportion to the gains."""
    stiff = np.ones(6)
    osc_law = approach_to_stretched_pose_torque(
        VariableImpedanceController(bound=SAC_BOUND, law="osc"), stiff
    )
    assert max(osc_law) < 10.0
    impedance_law = approach_to_stretched_pose_torque(
        VariableImpedanceController(bound=SAC_BOUND, law="impedance"), stiff
    )
    paper = approach_to_stretched_pose_torque(ImpedanceController(bound=SAC_BOUND))
    assert (np.array(impedance_law) <= 10.5 * np.array(paper)).all()


def test_bound_and_settings():
    """A pose-only bound gets 1 for the stiffness numbers (the map's domain); bad settings
    raise, naming the valid choices."""
    ctrl = VariableImpedanceController(bound=SAC_BOUND)
    np.testing.assert_allclose(ctrl.bound, np.concatenate([SAC_BOUND, np.ones(6)]))
    ctrl = VariableImpedanceController(bound=2.0, velocity_setpoints=True)
    assert ctrl.action_dim == 18
    np.testing.assert_allclose(ctrl.bound, [2.0] * 12 + [1.0] * 6)
    with pytest.raises(ValueError, match=r"law must be one of \('impedance', 'osc'\)"):
        VariableImpedanceController(law="hybrid")
    with pytest.raises(ValueError, match="stiffness_min < stiffness_max"):
        VariableImpedanceController(stiffness_min=5.0, stiffness_max=5.0)
