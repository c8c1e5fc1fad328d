"""The rotation log (a compiled kernel) inverts Rodrigues' formula at every angle."""

import mujoco
import numpy as np
import pytest

from torchrl_actionspaces.robot.rotations import mat_to_rotvec, relative_rotvec, rotvec_to_mat


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.3, 2.0, 2.999, 3.001, 3.1, np.pi - 1e-7])
def test_log_inverts_exp(angle):
    """For 100 random axes, log(Exp(r)) = r to 1e-12 rad, on both sides of the 3 rad
    switch between the skew-part and symmetric-part formulas."""
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(100, 3))
    r = angle * axes / np.linalg.norm(axes, axis=1, keepdims=True)
    np.testing.assert_allclose(mat_to_rotvec(rotvec_to_mat(r)), r, atol=1e-12)


def test_log_at_pi_and_shapes():
    """At exactly pi the result is +-angle axis (both are the rotation); shapes follow the
    input's batch dimensions; MuJoCo's quaternion route gives the same vector."""
    R = rotvec_to_mat(np.array([0.0, np.pi, 0.0]))
    r = mat_to_rotvec(R)
    assert np.linalg.norm(r) == pytest.approx(np.pi) and abs(r[1]) == pytest.approx(np.pi)
    assert mat_to_rotvec(np.eye(3)[None, None].repeat(2, 1)).shape == (1, 2, 3)
    q, v = np.empty(4), np.empty(3)
    R = rotvec_to_mat(np.array([0.4, -1.2, 0.7]))
    mujoco.mju_mat2Quat(q, R.ravel())
    mujoco.mju_quat2Vel(v, q, 1.0)
    np.testing.assert_allclose(mat_to_rotvec(R), v, atol=1e-12)


def test_relative_rotvec_is_the_log_of_a_times_b_transposed():
    """relative_rotvec(a, b) = rotvec(a b^T) for batches and for one fixed matrix."""
    rng = np.random.default_rng(1)
    a, b = rotvec_to_mat(rng.normal(size=(5, 3))), rotvec_to_mat(rng.normal(size=(5, 3)))
    expected = mat_to_rotvec(a @ b.transpose(0, 2, 1))
    np.testing.assert_allclose(relative_rotvec(a, b), expected, atol=1e-13)
    np.testing.assert_allclose(
        relative_rotvec(a[0], b), mat_to_rotvec(a[0] @ b.transpose(0, 2, 1)), atol=1e-13
    )


def test_exp_matches_mujoco_axis_angle():
    """Exp(r) equals MuJoCo's quaternion of (r/|r|, |r|) as a matrix, to 1e-14."""
    rng = np.random.default_rng(2)
    for r in [*rng.normal(size=(20, 3)), np.array([1e-10, 0.0, 0.0]), np.zeros(3)]:
        angle = np.linalg.norm(r)
        quat, mat = np.empty(4), np.empty(9)
        axis = r / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
        mujoco.mju_axisAngle2Quat(quat, axis, angle)
        mujoco.mju_quat2Mat(mat, quat)
        np.testing.assert_allclose(rotvec_to_mat(r), mat.reshape(3, 3), atol=1e-14)
    assert rotvec_to_mat(np.zeros((2, 4, 3))).shape == (2, 4, 3, 3)
