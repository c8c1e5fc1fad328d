"""Physics of the paper's four controllers (the laws in README.md, "The six action
spaces"), each driving a free-space plant.

The plant is the arm + tool alone (`tests/plant.py`, `FreeSpacePlant`), stepped with
MuJoCo's Euler integrator at 0.01 s, the same as the task envs.
"""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from plant import FreeSpacePlant, drive

from torchrl_actionspaces.robot.arm import ASSETS
from torchrl_actionspaces.robot.rotations import mat_to_rotvec, rotvec_to_mat
from torchrl_actionspaces.transforms import (
    ImpedanceController,
    InverseDynamicsController,
    JointPDController,
    TorqueController,
)
from torchrl_actionspaces.transforms.impedance import task_acceleration

# A pose away from singularities and joint limits.
Q_NOMINAL = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.8, 0.0])
PUSH_START = np.array([-0.3964, 0.9037, 0.2983, -1.3277, 0.3214, 1.0627, -0.3716])
DT = 0.01


def bound(ctrl, tool="peg", gravity=False):
    ctrl.bind(tool, gravity=gravity, num_envs=1)
    return ctrl


def measured_acceleration(plant: FreeSpacePlant, torque: np.ndarray) -> np.ndarray:
    qdot = plant.qdot[0]
    plant.step(torque)
    return (plant.qdot[0] - qdot) / DT


# --- inverse dynamics ------------------------------------------------------------------
def test_inverse_dynamics_reaches_commanded_acceleration_exactly():
    """With an exact model, the joint acceleration over a substep equals
    Kp (q_des - q) - Kd qdot to 1e-8 relative, in every joint (gravity on, moving arm)."""
    rng = np.random.default_rng(0)
    ctrl = bound(InverseDynamicsController(), gravity=True)
    for _ in range(5):
        plant = FreeSpacePlant(
            "peg", True, Q_NOMINAL + rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.5, 0.5, 7)
        )
        action = rng.uniform(-0.2, 0.2, (1, 7))
        setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
        commanded = ctrl.stiffness * (setpoint[0] - plant.q) - ctrl.damping_gain * plant.qdot
        measured = measured_acceleration(plant, ctrl.torque(setpoint, plant.q, plant.qdot))
        np.testing.assert_allclose(measured, commanded[0], rtol=1e-8, atol=1e-8)


def test_inverse_dynamics_with_mismatched_model_is_measurably_inexact():
    """Gravity off, a controller model 20% heavier than the robot: the arm overshoots the
    commanded acceleration by 10-20% (20% less the unscaled dt D part of ID). With gravity
    on, the 20% gravity error dominates and the miss is larger than the command."""
    ctrl = bound(InverseDynamicsController(mass_scale=1.2), gravity=False)
    plant = FreeSpacePlant("peg", False, Q_NOMINAL)
    setpoint = ctrl.setpoint_from(np.full((1, 7), 0.1), plant.q, plant.qdot)
    commanded = (ctrl.stiffness * (setpoint[0] - plant.q))[0]
    measured = measured_acceleration(plant, ctrl.torque(setpoint, plant.q, plant.qdot))
    relative = np.linalg.norm(measured - commanded) / np.linalg.norm(commanded)
    assert 0.1 < relative < 0.2
    ctrl = bound(InverseDynamicsController(mass_scale=1.2), gravity=True)
    plant = FreeSpacePlant("peg", True, Q_NOMINAL)
    measured = measured_acceleration(plant, ctrl.torque(setpoint, plant.q, plant.qdot))
    assert np.linalg.norm(measured - commanded) > np.linalg.norm(commanded)


def test_continuous_time_inverse_would_be_inexact_under_euler():
    """Why ID uses H + dt D: the continuous-time torque H qdd + C + G + D qdot gives
    joint 7 (inertia below dt D) only about 27% of the commanded acceleration."""
    ctrl = bound(InverseDynamicsController())
    plant = FreeSpacePlant("peg", False, Q_NOMINAL)
    state = ctrl.robot_state(plant.q, plant.qdot)
    qdd = np.full((1, 7), 1.0)
    continuous = np.einsum("nij,nj->ni", state.H, qdd) + state.bias
    measured = measured_acceleration(plant, continuous)
    assert measured[6] == pytest.approx(0.27, abs=0.05)


# --- gravity compensation ----------------------------------------------------------
@pytest.mark.parametrize("make", [TorqueController, JointPDController])
def test_gravity_compensation_holds_the_arm(make):
    """Gravity on, zero action, policy steps of 10 substeps: the arm drifts < 1e-6 rad in
    2 s with compensation; without it, it falls by more than 0.1 rad."""
    held = drive(
        bound(make(), gravity=True),
        FreeSpacePlant("peg", True, PUSH_START),
        np.zeros(7),
        2.0,
        resample_every=10,
    )
    assert np.abs(held["q"] - PUSH_START).max() < 1e-6
    fallen = drive(
        bound(make(gravity_compensation=False), gravity=True),
        FreeSpacePlant("peg", True, PUSH_START),
        np.zeros(7),
        2.0,
        resample_every=10,
    )
    assert np.abs(fallen["q"] - PUSH_START).max() > 0.1


# --- the tool in the controller's own model ----------------------------------------
RELEASED_MODEL_TOOL_KG = 0.1582  # the released pushing controllers' peg (no <inertial>)
G_MPS2 = 9.81


def peg_geoms_centre_m() -> np.ndarray:
    """Volume-weighted centre (m, tool frame) of the peg tool's geoms in
    assets/peg_tool.xml: cylinders pi r^2 2h, boxes 8 abc."""
    tool = ET.parse(ASSETS / "peg_tool.xml").getroot().find("worldbody/body")
    volumes, centres = [], []
    for geom in tool.iter("geom"):
        size = np.array(geom.get("size").split(), dtype=float)
        cylinder = geom.get("type") == "cylinder"
        volumes.append(np.pi * size[0] ** 2 * 2 * size[1] if cylinder else 8 * size.prod())
        centres.append(np.array(geom.get("pos").split(), dtype=float))
    return np.average(centres, axis=0, weights=volumes)


def tool_weight_torque(plant: FreeSpacePlant, mass_kg: float, centre: np.ndarray):
    """Joint torques (N m) that hold `mass_kg` at `centre` (tool frame) against gravity:
    m g J_z, J_z the vertical row of that point's Jacobian."""
    mujoco.mj_forward(plant.model, plant.data)  # mj_jac reads cdof
    tool = plant.data.body("tool")
    point = tool.xpos + tool.xmat.reshape(3, 3) @ centre
    jacp = np.zeros((3, 7))
    mujoco.mj_jac(plant.model, plant.data, jacp, None, point, tool.id)
    return mass_kg * G_MPS2 * jacp[2]


@pytest.mark.parametrize("q", [PUSH_START, Q_NOMINAL])
def test_model_tool_mass_changes_gravity_torque_by_m_g_r(q):
    """model_tool_mass_kg=m: the controller's tool is m kg at its geoms' centre (27.4 mm
    along the tool axis), so its G is the simulated robot's minus the 1 kg tool at its
    origin plus m at that centre (m g J_z each, to 1e-9 N m); the gains' subtree masses
    stay the simulated tool's (released)."""
    plant = FreeSpacePlant("peg", True, q)
    simulated, released = (
        bound(TorqueController(), gravity=True),
        bound(TorqueController(model_tool_mass_kg=RELEASED_MODEL_TOOL_KG), gravity=True),
    )
    centre = peg_geoms_centre_m()
    assert centre[:2] == pytest.approx(0.0) and centre[2] == pytest.approx(0.0274, abs=1e-4)
    tool = released.model.body("tool").id
    assert released.model.body_mass[tool] == RELEASED_MODEL_TOOL_KG
    np.testing.assert_allclose(released.model.body_ipos[tool], centre, atol=1e-12)
    G_sim = simulated.robot_state(plant.q, plant.qdot).gravity[0]
    G_model = released.robot_state(plant.q, plant.qdot).gravity[0]
    expected = (
        G_sim
        - tool_weight_torque(plant, 1.0, np.zeros(3))
        + tool_weight_torque(plant, RELEASED_MODEL_TOOL_KG, centre)
    )
    np.testing.assert_allclose(G_model, expected, atol=1e-9)
    assert np.abs(G_sim - G_model).max() > 1.0  # N m: the 8 N the model misses
    np.testing.assert_array_equal(released.subtree_mass, simulated.subtree_mass)
    np.testing.assert_array_equal(released.torque_per_unit, simulated.torque_per_unit)


def test_joint_pd_hold_sags_until_its_springs_carry_the_weight_the_model_misses():
    """Gravity on, joint PD compensating with a 0.158 kg model tool (released pushing),
    the setpoint held at the pushing start. From rest, the first substep accelerates the
    arm by (H + dt D)^-1 (G_model - G) (MuJoCo's Euler, damping implicit; to 1e-9); after
    100 s it is at rest where Kp (q_des - q) holds the weight the model misses,
    g (1 kg J_z(tool origin) - m J_z(geoms' centre)), to 1e-3 N m, joint 2 0.65 rad
    down. With the setpoint renewed every policy step (released), the tip falls 1 cm in
    the first 0.1 s: onto the pushing table, 1 cm below the start."""
    ctrl = bound(JointPDController(model_tool_mass_kg=RELEASED_MODEL_TOOL_KG), gravity=True)
    exact = bound(JointPDController(), gravity=True)
    plant = FreeSpacePlant("peg", True, PUSH_START)
    setpoint = ctrl.setpoint_from(np.zeros((1, 7)), plant.q, plant.qdot)
    missing = (
        exact.robot_state(plant.q, plant.qdot).gravity
        - ctrl.robot_state(plant.q, plant.qdot).gravity
    )[0]
    mujoco.mj_forward(plant.model, plant.data)
    H = np.zeros((7, 7))
    mujoco.mj_fullM(plant.model, plant.data, H)
    plant.step(ctrl.torque(setpoint, plant.q, plant.qdot))
    expected = np.linalg.solve(H + DT * np.diag(plant.model.dof_damping), -missing)
    np.testing.assert_allclose(plant.qdot[0] / DT, expected, atol=1e-9)

    held = drive(ctrl, FreeSpacePlant("peg", True, PUSH_START), np.zeros(7), 100.0)
    settled = FreeSpacePlant("peg", True, held["q"][-1])
    weight = tool_weight_torque(settled, 1.0, np.zeros(3)) - tool_weight_torque(
        settled, RELEASED_MODEL_TOOL_KG, peg_geoms_centre_m()
    )
    assert np.abs(held["qdot"][-1]).max() < 1e-4
    np.testing.assert_allclose(ctrl.kp * (PUSH_START - held["q"][-1]), weight, atol=1e-3)
    assert held["q"][-1][1] - PUSH_START[1] == pytest.approx(0.65, abs=0.01)

    plant = FreeSpacePlant("peg", True, PUSH_START)
    z0 = plant.site("peg_tip")[0][2]
    policy_step = drive(ctrl, plant, np.zeros(7), 0.1, resample_every=10, site="peg_tip")
    assert z0 - policy_step["x"][-1][2] == pytest.approx(0.010, abs=0.001)


# --- convergence and decoupling ---------------------------------------------------
def step_response(ctrl, seconds):
    """Normalised error (q_des - q) / step for a 0.05 rad step in every joint, (T, 7)."""
    bound(ctrl)
    result = drive(
        ctrl, FreeSpacePlant("peg", False, Q_NOMINAL), np.full(7, 0.05 / ctrl.scale_rad), seconds
    )
    return (Q_NOMINAL + 0.05 - result["q"]) / 0.05, result["qdot"]


def test_inverse_dynamics_converges_decoupled_and_critically_damped():
    """Every joint follows the same response, the discrete-time solution of
    e'' = -Kp e - Kd e' under semi-implicit Euler (to 1e-8), within 1% of the continuous
    critically damped (1 + w t) exp(-w t), w = sqrt(Kp); after 10 s the error is < 0.1%."""
    ctrl = InverseDynamicsController()
    err, qdot = step_response(ctrl, 10.0)
    e, v, expected = 1.0, 0.0, []
    for _ in range(len(err)):
        v += DT * (-ctrl.stiffness * e - ctrl.damping_gain * v)
        e += DT * v
        expected.append(e)
    np.testing.assert_allclose(err, np.repeat(np.array(expected)[:, None], 7, 1), atol=1e-8)
    t = DT * np.arange(1, len(err) + 1)
    w = np.sqrt(ctrl.stiffness)
    np.testing.assert_allclose(err[:, 0], (1 + w * t) * np.exp(-w * t), atol=0.01)
    assert np.abs(err[-1]).max() < 1e-3 and np.abs(qdot[-1]).max() < 1e-4


def test_joint_pd_converges_but_is_coupled():
    """Joint PD reaches a held setpoint (error < 10% of the step after 30 s, at rest), but
    its joints respond differently: after 1 s the normalised errors differ by > 0.3."""
    err, qdot = step_response(JointPDController(), 30.0)
    assert np.abs(err[-1]).max() < 0.1 and np.abs(qdot[-1]).max() < 0.01
    assert np.abs(err[-1]).max() < np.abs(err[999]).max()
    assert np.ptp(err[99]) > 0.3


PAPER_KP = np.array([7.18, 5.63, 3.92, 2.97, 2.03, 1.08, 0.59])  # N m/rad, paper section IV


def test_joint_pd_stiffness_follows_the_paper():
    """Kp = 0.27 m_s = (7.18, 5.63, 3.92, 2.97, 2.03, 1.08, 0.59) N m/rad."""
    ctrl = bound(JointPDController())
    np.testing.assert_allclose(ctrl.kp, PAPER_KP, atol=0.01)


def test_joint_pd_damping_measured_from_its_torques_follows_the_paper():
    """The damping the law applies, measured as -d u / d qdot (joint j moving alone at
    +-0.5 rad/s at the held setpoint), is diagonal and equals the paper's Kd = dt Kp =
    0.01 s x (7.18, ..., 0.59) N m s/rad (Kd = min(dt Kp, 2 sqrt(m_s Kp)) is dt Kp on
    every joint of the iiwa), to the paper's rounding of Kp (5e-5 N m s/rad)."""
    ctrl = bound(JointPDController(), gravity=True)
    q = Q_NOMINAL[None]
    setpoint = ctrl.setpoint_from(np.zeros((1, 7)), q, np.zeros((1, 7)))
    at_rest = ctrl.torque(setpoint, q, np.zeros((1, 7)))[0]
    damping = np.empty((7, 7))
    for j in range(7):
        for speed in (0.5, -0.5):
            qdot = np.zeros((1, 7))
            qdot[0, j] = speed
            column = -(ctrl.torque(setpoint, q, qdot)[0] - at_rest) / speed
            if speed > 0:
                damping[:, j] = column
            else:  # linear in qdot: the same slope both ways
                np.testing.assert_allclose(column, damping[:, j], atol=1e-12)
    np.testing.assert_allclose(np.diag(damping), 0.01 * PAPER_KP, atol=5e-5)
    np.testing.assert_allclose(damping - np.diag(np.diag(damping)), 0.0, atol=1e-12)


# --- impedance ------------------------------------------------------------------------
def impedance_run(action, seconds, qdot0=None):
    ctrl = bound(ImpedanceController(position_scale_m=0.05, rotation_scale_rad=0.1))
    plant = FreeSpacePlant("peg", False, Q_NOMINAL, qdot0)
    x0, R0 = plant.site("peg_tip")
    return ctrl, drive(ctrl, plant, action, seconds, site="peg_tip"), x0, R0


def test_impedance_step_follows_critically_damped_task_space_response():
    """A 5 cm step along world x: the tip error follows e0 (1 + w t) exp(-w t), w = sqrt(2),
    within 1% of e0 over 6 s (the residual is Jdot qdot, omitted as in the paper, and
    Euler discretisation); the tip leaves the x line by < 0.5 mm."""
    ctrl, run, x0, _ = impedance_run([1, 0, 0, 0, 0, 0], 6.0)
    t = DT * np.arange(1, len(run["x"]) + 1)
    w = np.sqrt(ctrl.stiffness[0])
    err = x0[0] + 0.05 - run["x"][:, 0]
    np.testing.assert_allclose(err, 0.05 * (1 + w * t) * np.exp(-w * t), atol=5e-4)
    assert np.abs(run["x"][:, 1:] - x0[1:]).max() < 5e-4


def test_impedance_rotation_about_world_z_is_about_world_z():
    """A 0.1 rad rotation setpoint about world z: after 6 s the tool has turned 0.1 rad
    (to 1%) about world z (off-axis < 1e-4 rad) and its tip moved < 0.5 mm."""
    _, run, x0, R0 = impedance_run([0, 0, 0, 0, 0, 1], 6.0)
    turned = mat_to_rotvec(run["R"][-1] @ R0.T)
    assert turned[2] == pytest.approx(0.1, rel=0.01)
    assert np.abs(turned[:2]).max() < 1e-4
    assert np.abs(run["x"] - x0).max() < 5e-4


def test_impedance_null_space_motion_decays():
    """Joint velocity in the null space of J decays as exp(-B_null t): after 3 s it is
    5% (+-1%) of its start, while the tip moves < 5 mm."""
    ctrl = bound(ImpedanceController())
    J = ctrl.robot_state(Q_NOMINAL[None], np.zeros((1, 7))).J[0]
    null_direction = np.linalg.svd(J)[2][-1]
    _, run, x0, _ = impedance_run(np.zeros(6), 3.0, qdot0=0.5 * null_direction)
    assert np.linalg.norm(run["qdot"][-1]) / 0.5 == pytest.approx(np.exp(-3.0), abs=0.01)
    assert np.abs(run["x"] - x0).max() < 5e-3


def test_impedance_torques_stay_bounded_at_a_singular_pose():
    """At the fully stretched pose (J has rank 5: the straight arm cannot move its tip
    along itself), bang-bang actions at the SAC bound for 2 s: the law's own, unclipped
    torque stays finite and within 10x the actuator limits, thanks to the damped J+
    (1e-6; at 1e-9 it reaches 34x, undamped 3e14x)."""
    rng = np.random.default_rng(0)
    ctrl = bound(ImpedanceController(bound=np.array([1.67] * 3 + [0.6] * 3)))
    plant = FreeSpacePlant("peg", False, np.zeros(7))
    singular_values = np.linalg.svd(ctrl.robot_state(plant.q, plant.qdot).J[0])[1]
    assert singular_values[-1] < 1e-9 * singular_values[0]
    for _ in range(20):
        action = rng.choice([-1.0, 1.0], size=(1, 6)) * ctrl.bound
        setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
        for _ in range(10):
            raw = ctrl.control(setpoint, ctrl.robot_state(plant.q, plant.qdot))
            assert np.isfinite(raw).all()
            assert (np.abs(raw) <= 10 * ctrl.torque_limit_nm).all()
            plant.step(ctrl.torque(setpoint, plant.q, plant.qdot))


# --- action mapping -------------------------------------------------------------------
def test_zero_action_holds_and_unit_action_moves_setpoint_by_the_scale():
    """a = 0 gives the hold setpoint; a unit action moves it by exactly the scale."""
    q, qdot = Q_NOMINAL[None], np.zeros((1, 7))
    torque = bound(TorqueController())
    np.testing.assert_allclose(torque.setpoint_from(np.zeros((1, 7)), q, qdot)[0], 0.0)
    np.testing.assert_allclose(
        torque.setpoint_from(np.ones((1, 7)), q, qdot)[0][0],
        2.2 * torque.subtree_mass / torque.subtree_mass[0],
    )
    for ctrl, scale in [(JointPDController(), 0.4), (InverseDynamicsController(), 2.0)]:
        bound(ctrl)
        np.testing.assert_allclose(ctrl.setpoint_from(np.zeros((1, 7)), q, qdot)[0], q)
        unit = np.eye(7)[[3]]
        np.testing.assert_allclose(ctrl.setpoint_from(unit, q, qdot)[0] - q, scale * unit)
        np.testing.assert_allclose(ctrl.setpoint_from(unit, q, qdot)[1], 0.0)


@pytest.mark.parametrize("frame", ["world", "tool"])
def test_impedance_action_moves_setpoint_in_its_frame(frame):
    """Position delta s_p a in the world or tool-site frame; R_des = Exp(s_r a) R."""
    ctrl = bound(
        ImpedanceController(position_scale_m=0.3, rotation_scale_rad=0.1, position_frame=frame)
    )
    state = ctrl.robot_state(Q_NOMINAL[None], np.zeros((1, 7)))
    x_des, R_des, xd_des = ctrl.setpoint_from(np.zeros((1, 6)), Q_NOMINAL[None], np.zeros((1, 7)))
    np.testing.assert_allclose(x_des, state.x)
    np.testing.assert_allclose(R_des, state.R, atol=1e-12)
    np.testing.assert_allclose(xd_des, 0.0)
    a = np.array([[1.0, 0, 0, 0, 1.0, 0]])
    x_des, R_des, _ = ctrl.setpoint_from(a, Q_NOMINAL[None], np.zeros((1, 7)))
    axis = state.R[0][:, 0] if frame == "tool" else np.array([1.0, 0, 0])
    np.testing.assert_allclose(x_des[0] - state.x[0], 0.3 * axis, atol=1e-12)
    np.testing.assert_allclose(
        R_des[0], rotvec_to_mat(np.array([0, 0.1, 0])) @ state.R[0], atol=1e-12
    )


def test_velocity_setpoints_extend_the_action():
    """With velocity setpoints on, the action carries qd_des / xd_des too."""
    q, qdot = Q_NOMINAL[None], np.zeros((1, 7))
    ctrl = bound(JointPDController(velocity_setpoints=True))
    assert ctrl.action_dim == 14 and ctrl.bound.shape == (14,)
    _, qd_des = ctrl.setpoint_from(np.concatenate([np.zeros(7), np.ones(7)])[None], q, qdot)
    np.testing.assert_allclose(qd_des, 0.4)
    imp = bound(ImpedanceController(velocity_setpoints=True))
    assert imp.action_dim == 12
    _, _, xd_des = imp.setpoint_from(np.ones((1, 12)), q, qdot)
    np.testing.assert_allclose(xd_des[0], [0.9] * 3 + [0.3] * 3)


def test_bad_actions_raise():
    """A non-finite action is an error naming the env; so is a wrong shape."""
    ctrl = InverseDynamicsController()
    ctrl.bind("peg", gravity=False, num_envs=3)
    q, qdot = np.tile(Q_NOMINAL, (3, 1)), np.zeros((3, 7))
    action = np.zeros((3, 7))
    action[2, 0] = np.inf
    with pytest.raises(ValueError, match=r"env index\(es\) \[2\]"):
        ctrl.setpoint_from(action, q, qdot)
    with pytest.raises(ValueError, match="shape"):
        ctrl.setpoint_from(np.zeros((3, 6)), q, qdot)
    with pytest.raises(ValueError, match="bound"):
        TorqueController(bound=-1.0)
    with pytest.raises(ValueError, match="position_frame"):
        ImpedanceController(position_frame="tip")


def test_model_quantities_match_mj_forward():
    """H, C + G, G, J and the site pose of 3 envs from the controller's batched call equal
    MuJoCo's per-env mj_forward, mj_fullM and mj_jacSite (to rounding)."""
    ctrl = ImpedanceController()
    ctrl.needs = frozenset({"mass_matrix", "bias", "gravity", "jacobian"})
    ctrl.bind("peg", gravity=True, num_envs=3)
    rng = np.random.default_rng(3)
    q, qdot = Q_NOMINAL + rng.uniform(-0.5, 0.5, (3, 7)), rng.uniform(-1, 1, (3, 7))
    state = ctrl.robot_state(q, qdot)
    m = ctrl.model
    d = mujoco.MjData(m)
    for i in range(3):
        d.qpos[:], d.qvel[:] = q[i], qdot[i]
        mujoco.mj_forward(m, d)
        H = np.empty((7, 7))
        mujoco.mj_fullM(m, d, H)
        np.testing.assert_allclose(state.H[i], H, atol=1e-12)
        np.testing.assert_allclose(state.bias[i], d.qfrc_bias, atol=1e-10)
        J = np.empty((6, 7))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], ctrl.site_id)
        np.testing.assert_allclose(state.J[i], J, atol=1e-12)
        np.testing.assert_allclose(state.x[i], d.site_xpos[ctrl.site_id], atol=1e-12)
        np.testing.assert_allclose(state.R[i].ravel(), d.site_xmat[ctrl.site_id], atol=1e-12)
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(state.gravity[i], d.qfrc_bias, atol=1e-10)
    assert np.abs(state.gravity).max() > 1.0 and np.abs(state.J[:, :3]).max() > 0.1


def reference_task_acceleration(J, qdot, e, xd_des, K, B, null_damping, projector_damping):
    """The impedance law as matrices: J+ (K e + B (xd_des - J qdot)) - (I - J# J) B qdot."""
    JJt = J @ J.transpose(0, 2, 1)
    J_plus = J.transpose(0, 2, 1) @ np.linalg.inv(JJt + 1e-6 * np.eye(6))
    J_sharp = J.transpose(0, 2, 1) @ np.linalg.inv(JJt + projector_damping * np.eye(6))
    xdd = K * e + B * (xd_des - np.einsum("nij,nj->ni", J, qdot))
    null = qdot - np.einsum("nij,njk,nk->ni", J_sharp, J, qdot)
    return np.einsum("nij,nj->ni", J_plus, xdd) - null_damping * null


def test_compiled_impedance_law_equals_the_matrix_formula():
    """The per-env kernel (Cholesky solves) equals the law written with matrix inverses to
    1e-9 on 8 random poses, velocities and setpoints; where J J^T is exactly singular
    (a repeated row), its projector uses the damped inverse and stays finite."""
    rng = np.random.default_rng(7)
    ctrl = ImpedanceController()
    ctrl.bind("hammer", gravity=False, num_envs=8)
    q, qdot = Q_NOMINAL + rng.uniform(-0.6, 0.6, (8, 7)), rng.uniform(-1, 1, (8, 7))
    state = ctrl.robot_state(q, qdot)
    setpoint = ctrl.setpoint(rng.uniform(-1, 1, (8, 6)), state)
    setpoint = (setpoint[0], setpoint[1], rng.uniform(-0.5, 0.5, (8, 6)))
    K, B, b = ctrl.stiffness, ctrl.damping_gain, ctrl.null_damping_s
    K_rows, B_rows = np.tile(K, (8, 1)), np.tile(B, (8, 1))
    e = np.concatenate(
        [setpoint[0] - state.x, mat_to_rotvec(setpoint[1] @ state.R.transpose(0, 2, 1))], 1
    )
    qdd = np.empty((8, 7))
    task_acceleration(state.J, qdot, state.x, state.R, *setpoint, K_rows, B_rows, 1e-6, b, qdd)
    expected = reference_task_acceleration(state.J, qdot, e, setpoint[2], K, B, b, 0.0)
    np.testing.assert_allclose(qdd, expected, atol=1e-9 * np.abs(expected).max())
    assert np.abs(expected).max() > 0.1

    J = state.J.copy()
    J[:, 5] = J[:, 4]  # rank 5: J J^T singular
    task_acceleration(J, qdot, state.x, state.R, *setpoint, K_rows, B_rows, 1e-6, b, qdd)
    expected = reference_task_acceleration(J, qdot, e, setpoint[2], K, B, b, 1e-6)
    assert np.isfinite(qdd).all()
    np.testing.assert_allclose(qdd, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
