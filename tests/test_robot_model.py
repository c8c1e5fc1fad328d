"""The iiwa 14 model matches the published parameters (docs/design.md, "The robot model")."""

import mujoco
import numpy as np
import pytest

from torchrl_actionspaces.robot.arm import (
    JOINT_LIMIT_RAD,
    TORQUE_LIMIT_NM,
    robot_model,
    scene_model,
    subtree_mass,
)

HAMMER_START = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 0.0, 0.0])
PUSH_START = np.array([-0.3964, 0.9037, 0.2983, -1.3277, 0.3214, 1.0627, -0.3716])


def site_at(model: mujoco.MjModel, q: np.ndarray, site: str) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[:7] = q
    mujoco.mj_kinematics(model, data)
    return data.site(site).xpos.copy()


@pytest.mark.parametrize("tool", ["peg", "hammer"])
def test_subtree_masses_match_spec(tool):
    """Joint i carries links i..7 plus the 1 kg tool: 26.61 ... 2.2 kg, to 0.01 kg."""
    model = robot_model(tool, gravity=False)
    expected = [26.61, 20.85, 14.5, 11.0, 7.5, 4.0, 2.2]
    np.testing.assert_allclose(subtree_mass(model), expected, atol=0.01)


def test_limits_damping_and_actuators():
    """Joint ranges, torque limits (motor ctrlrange), damping 0.5 and zero armature."""
    model = robot_model("peg", gravity=False)
    np.testing.assert_allclose(model.jnt_range[:7, 1], JOINT_LIMIT_RAD)
    np.testing.assert_allclose(model.jnt_range[:7, 0], -JOINT_LIMIT_RAD)
    np.testing.assert_allclose(JOINT_LIMIT_RAD[[1, 3, 5]], 2.0944)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], TORQUE_LIMIT_NM)
    np.testing.assert_allclose(TORQUE_LIMIT_NM, [320, 320, 176, 176, 110, 40, 40])
    assert model.actuator_ctrllimited.all()
    np.testing.assert_allclose(model.dof_damping[:7], 0.5)
    np.testing.assert_allclose(model.dof_armature[:7], 0.0)
    np.testing.assert_allclose(model.actuator_gear[:, 0], 1.0)


def test_forward_kinematics_checkpoints():
    """Tool sites sit at the published zero-configuration positions, to 1 mm (the digits
    they are given to)."""
    peg = robot_model("peg", gravity=False)
    hammer = robot_model("hammer", gravity=False)
    np.testing.assert_allclose(site_at(peg, np.zeros(7), "peg_tip"), [0.2, 0, 2.42], atol=1e-3)
    np.testing.assert_allclose(site_at(peg, HAMMER_START, "peg_tip"), [0.637, 0, 1.774], atol=1e-3)
    np.testing.assert_allclose(
        site_at(hammer, HAMMER_START, "hammer_face"), [0.670, 0, 1.746], atol=1e-3
    )
    np.testing.assert_allclose(site_at(peg, PUSH_START, "peg_tip"), [0.83, -0.02, 1.18], atol=1e-3)


def test_hammer_face_starts_above_nail():
    """At the hammering start the face is about 14 cm above and 2 cm beside the nail head."""
    model = scene_model("hammer", "hammer", gravity=False)
    face = site_at(model, HAMMER_START, "hammer_face")
    nail_top = site_at(model, HAMMER_START, "nail_top")
    np.testing.assert_allclose(nail_top, [0.65, 0, 1.605], atol=1e-9)
    assert face[2] - nail_top[2] == pytest.approx(0.14, abs=0.005)
    assert face[0] - nail_top[0] == pytest.approx(0.02, abs=0.005)


def test_controller_model_has_no_scene_and_no_contacts():
    """The controllers' model is arm + tool only, with contacts disabled."""
    model = robot_model("hammer", gravity=True)
    assert model.nq == 7 and model.nbody == 10  # world, link0..7, tool
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -9.81])


def test_mass_scale_perturbs_links_and_tool():
    """mass_scale multiplies link and tool masses and inertias (model mismatch)."""
    nominal = robot_model("peg", gravity=False)
    heavy = robot_model("peg", gravity=False, mass_scale=1.2)
    np.testing.assert_allclose(subtree_mass(heavy), 1.2 * subtree_mass(nominal))
    np.testing.assert_allclose(heavy.body_inertia[2:], 1.2 * nominal.body_inertia[2:])
    with pytest.raises(ValueError, match="mass_scale"):
        robot_model("peg", gravity=False, mass_scale=0.0)
    with pytest.raises(ValueError, match="valid tools"):
        robot_model("wrench", gravity=False)
