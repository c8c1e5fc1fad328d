"""A simulated world that differs from the controller's model of it (robustness studies).

Each perturbation changes the base env's world only; a controller keeps its own model
(`transforms.base`), so what is changed here is what the controller does not know:

- `payload_kg`: a point mass at the tool's control site, added to the tool body
  (mass, centre of mass and inertia, by the parallel-axis theorem);
- `friction_scale`: every geom's sliding friction times this (after any set value);
- `damping_scale`: the arm joints' viscous damping (N m s / rad) times this;
- `torque_gain`: each arm actuator's force per unit of control times this, so the
  joints receive gain x u for a commanded u (clipped at the limits first);
- `actuation_delay_substeps`: the torque commanded at substep k is applied at substep
  k + d (a `DelayLine`); the first d substeps of an episode apply its first command.
"""

from __future__ import annotations

import mujoco
import numpy as np

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.robot.arm import NUM_JOINTS


def check_perturbations(
    payload_kg: float,
    friction_scale: float,
    damping_scale: float,
    torque_gain: float,
    actuation_delay_substeps: int,
) -> None:
    """Raise InputError for a value no world can have."""
    if not (np.isfinite(payload_kg) and payload_kg >= 0):
        raise InputError(f"payload_kg must be finite and >= 0, got {payload_kg}")
    for name, value in (
        ("friction_scale", friction_scale),
        ("damping_scale", damping_scale),
        ("torque_gain", torque_gain),
    ):
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"{name} must be finite and > 0, got {value}")
    delay = actuation_delay_substeps
    if not isinstance(delay, int) or isinstance(delay, bool) or delay < 0:
        raise InputError(f"actuation_delay_substeps must be an integer >= 0, got {delay!r}")


def add_point_mass(model: mujoco.MjModel, body: int, point: np.ndarray, mass_kg: float) -> None:
    """Add a point mass at `point` (body frame, m) to `body`: the new mass, centre of mass
    c' = (m c + m_p p) / (m + m_p) and inertia about c', I' = R diag(I) R^T + m (|d|^2 1 -
    d d^T) + m_p (|e|^2 1 - e e^T) with d = c - c', e = p - c', re-diagonalised into
    body_inertia and body_iquat. The model's derived constants are recomputed."""
    if mass_kg == 0:
        return
    m, c = float(model.body_mass[body]), model.body_ipos[body].copy()
    rotation = np.empty(9)
    mujoco.mju_quat2Mat(rotation, model.body_iquat[body])
    rotation = rotation.reshape(3, 3)
    total = m + mass_kg
    com = (m * c + mass_kg * point) / total

    def shift(offset: np.ndarray, mass: float) -> np.ndarray:
        return mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))

    inertia = rotation @ np.diag(model.body_inertia[body]) @ rotation.T
    inertia = inertia + shift(c - com, m) + shift(point - com, mass_kg)
    principal, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:  # a rotation, not a reflection
        axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, axes.reshape(-1))
    model.body_mass[body] = total
    model.body_ipos[body] = com
    model.body_inertia[body] = principal
    model.body_iquat[body] = quat
    mujoco.mj_setConst(model, mujoco.MjData(model))


def perturb_world(
    model: mujoco.MjModel,
    tool_site: int,
    *,
    payload_kg: float = 0.0,
    friction_scale: float = 1.0,
    damping_scale: float = 1.0,
    torque_gain: float = 1.0,
) -> None:
    """Apply the model perturbations above to the simulated world's `model`, in place;
    the defaults leave it unchanged (no field is written)."""
    if payload_kg:
        add_point_mass(
            model, int(model.site_bodyid[tool_site]), model.site_pos[tool_site], payload_kg
        )
    if friction_scale != 1.0:
        model.geom_friction[:, 0] *= friction_scale
    if damping_scale != 1.0:
        model.dof_damping[:NUM_JOINTS] *= damping_scale
    if torque_gain != 1.0:
        model.actuator_gainprm[:NUM_JOINTS, 0] *= torque_gain


class DelayLine:
    """The arm's controls `delay` substeps late: `shift(ctrl)` replaces the commanded
    ctrl[:, :7] with the one commanded `delay` substeps before, in place. A world reset
    (`restart`) applies its first command until `delay` commands have passed."""

    def __init__(self, num_envs: int, delay: int) -> None:
        self.delay = delay
        self.queue = np.zeros((delay, num_envs, NUM_JOINTS))  # oldest first
        self.fresh = np.ones(num_envs, dtype=bool)

    def restart(self, index: np.ndarray) -> None:
        """Worlds `index` start an episode: nothing commanded before."""
        self.fresh[index] = True

    def shift(self, ctrl: np.ndarray) -> None:
        """ctrl[:, :7] <- the command of `delay` substeps ago; this one joins the queue."""
        commanded = ctrl[:, :NUM_JOINTS].copy()
        if self.fresh.any():
            self.queue[:, self.fresh] = commanded[self.fresh]
            self.fresh[:] = False
        ctrl[:, :NUM_JOINTS] = self.queue[0]
        self.queue = np.concatenate([self.queue[1:], commanded[None]])
