"""Shared test helpers: a free-space plant that a controller drives on raw arrays."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np

from torchrl_actionspaces.robot.arm import robot_model
from torchrl_actionspaces.transforms import ControllerTransform

SAC_BOUND = np.array([1.67] * 3 + [0.6] * 3)  # the task-space controllers' SAC bound


class FreeSpacePlant:
    """The arm + tool alone (no scene, no contacts), stepped 0.01 s at a time."""

    def __init__(self, tool: str, gravity: bool, q0: np.ndarray, qdot0=None):
        self.model = robot_model(tool, gravity=gravity)
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0 if qdot0 is None else qdot0
        mujoco.mj_kinematics(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[None].copy()

    @property
    def qdot(self) -> np.ndarray:
        return self.data.qvel[None].copy()

    def step(self, torque: np.ndarray) -> None:
        self.data.ctrl[:] = torque.reshape(-1)
        mujoco.mj_step(self.model, self.data)
        mujoco.mj_kinematics(self.model, self.data)

    def site(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        s = self.data.site(name)
        return s.xpos.copy(), s.xmat.reshape(3, 3).copy()


def drive(
    ctrl: ControllerTransform,
    plant: FreeSpacePlant,
    action: np.ndarray,
    seconds: float,
    *,
    resample_every: int | None = None,
    site: str | None = None,
) -> dict[str, np.ndarray]:
    """Run `ctrl` on `plant` for `seconds`; the setpoint is computed from `action` once
    (held), or every `resample_every` substeps (as in a policy step). Returns q, qdot and,
    if `site` is given, the site position and orientation after each substep."""
    action = np.atleast_2d(np.asarray(action, dtype=np.float64))
    setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
    out = {"q": [], "qdot": [], "x": [], "R": []}
    for k in range(round(seconds / 0.01)):
        if resample_every and k and k % resample_every == 0:
            setpoint = ctrl.setpoint_from(action, plant.q, plant.qdot)
        plant.step(ctrl.torque(setpoint, plant.q, plant.qdot))
        out["q"].append(plant.q[0])
        out["qdot"].append(plant.qdot[0])
        if site is not None:
            x, R = plant.site(site)
            out["x"].append(x)
            out["R"].append(R)
    return {k: np.array(v) for k, v in out.items()}


def approach_to_stretched_pose_torque(
    ctrl: ControllerTransform, extra_action: np.ndarray | None = None
) -> list[float]:
    """Largest |u| / limit over the 64 bang-bang pose actions at the SAC bound (then
    `extra_action`), at rest at q = eps (0, 1, 0, -1, 0, 1, 0), eps from 0.3 rad to 0
    (the stretched pose), one value per eps."""
    signs = np.array(list(itertools.product([-1.0, 1.0], repeat=6)))
    n = len(signs)
    ctrl.bind("peg", gravity=True, num_envs=n)
    action = signs * SAC_BOUND
    if extra_action is not None:
        action = np.concatenate([action, np.tile(extra_action, (n, 1))], 1)
    worst = []
    for eps in (0.3, 0.1, 0.03, 0.01, 0.003, 0.001, 0.0):
        q, qdot = np.tile(eps * np.array([0, 1, 0, -1, 0, 1, 0.0]), (n, 1)), np.zeros((n, 7))
        raw = ctrl.control(ctrl.setpoint_from(action, q, qdot), ctrl.robot_state(q, qdot))
        assert np.isfinite(raw).all()
        worst.append(float((np.abs(raw) / ctrl.torque_limit_nm).max()))
    return worst
