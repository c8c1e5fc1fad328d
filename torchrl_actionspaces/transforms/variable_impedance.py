"""Variable impedance in end-effector space (VICES, Martin-Martin et al., IROS 2019).

The policy chooses the stiffness as well as the pose. Action (12 numbers; 18 with
velocity setpoints): the impedance controller's pose part a[0:6] (the same setpoint,
scales and frames), then the stiffness part a_K (the last 6) in [-1, 1], on a log scale

    K = K_min (K_max / K_min)^((a_K + 1) / 2)   (s^-2, per axis),   B = 2 sqrt(K) (s^-1)

and held with the setpoint over the substeps. The gains go through the impedance law
(`law="impedance"`, paper eq. 6 through inverse dynamics, `ImpedanceController`) or
through operational-space control (`law="osc"`, `OperationalSpaceController`); either
way K is a gain on acceleration and the response e'' = -K e - B e' is critically damped.
An external force F at the site then settles at K e = -Lambda^-1 F (Lambda the
task-space inertia): the realised stiffness is the commanded one, Lambda K in N/m. (Through
the impedance law the force also keeps the joints drifting in J's null space, which that
law only damps; through OSC the arm comes to rest.)

Ranges: K_min = (0.2, 0.2, 0.2, 0.6, 0.6, 0.6), K_max = (20, 20, 20, 60, 60, 60) s^-2,
a factor of 10 either side of the paper's fixed K = (2, 2, 2, 6, 6, 6) at their
geometric middle, so that a_K = 0 is the paper's impedance controller. robosuite's OSC,
the VICES implementation, maps [-1, 1] linearly onto kp in [0, 300] s^-2 with 5 cm and
0.5 rad per unit action: at most 15 m/s^2 and 150 rad/s^2 per unit action. Here
K_max with the hammering scales (0.9 m, 0.3 rad) gives 18 m/s^2 and 18 rad/s^2: the
same reach in position, an eighth of it in rotation. A log scale because a stiffness
is a ratio: the policy's resolution is the same fraction of K across the range.
sqrt(K_max) dt = 0.08 at the 100 Hz substep, well inside the stable range of the
discrete loop. Near singularities the impedance law's torque grows with K (its J+
damping is the paper's 1e-6); OSC's damped Lambda bounds it more tightly.
"""

from __future__ import annotations

import numpy as np

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.transforms.base import PoseSetpointController, RobotState
from torchrl_actionspaces.transforms.impedance import impedance_acceleration
from torchrl_actionspaces.transforms.osc import operational_space_torque

LAWS = ("impedance", "osc")
STIFFNESS_MIN = (0.2, 0.2, 0.2, 0.6, 0.6, 0.6)
STIFFNESS_MAX = (20.0, 20.0, 20.0, 60.0, 60.0, 60.0)


class VariableImpedanceController(PoseSetpointController):
    """Policy action -> tool-site pose delta and stiffness, tracked by `law`.

    Args:
        position_scale_m, rotation_scale_rad, position_frame, velocity_setpoints: the
            setpoint, as for `ImpedanceController` (defaults: the task's).
        bound: action bound, policy units: one number or one per pose number (the
            stiffness numbers' bound is then 1, the domain of the map), or one per
            action number.
        stiffness_min, stiffness_max: K_min, K_max (s^-2), 6 numbers each.
        law: "impedance" (J+ and inverse dynamics) or "osc" (task-space inertia).
        null_damping_s: B_null (s^-1). pinv_damping: the impedance law's J+ damping.
        inertia_damping: OSC's lambda (kg^-1).
    """

    def __init__(
        self,
        *,
        position_scale_m: float | None = None,
        rotation_scale_rad: float | None = None,
        position_frame: str | None = None,
        bound: float | np.ndarray = 1.0,
        stiffness_min: np.ndarray = STIFFNESS_MIN,
        stiffness_max: np.ndarray = STIFFNESS_MAX,
        law: str = "impedance",
        null_damping_s: float = 1.0,
        pinv_damping: float = 1e-6,
        inertia_damping: float = 1e-4,
        velocity_setpoints: bool = False,
        mass_scale: float = 1.0,
        substeps: int = 10,
    ) -> None:
        if law not in LAWS:
            raise InputError(f"law must be one of {LAWS}, got {law!r}")
        pose_dim = 12 if velocity_setpoints else 6
        bound = np.asarray(bound, dtype=np.float64)
        if bound.size != pose_dim + 6:
            bound = np.concatenate([np.broadcast_to(bound, (pose_dim,)), np.ones(6)])
        super().__init__(
            position_scale_m=position_scale_m,
            rotation_scale_rad=rotation_scale_rad,
            position_frame=position_frame,
            velocity_setpoints=velocity_setpoints,
            bound=bound,
            needs=frozenset({"mass_matrix", "bias", "jacobian"}),
            mass_scale=mass_scale,
            substeps=substeps,
            extra_dim=6,
        )
        k_min = np.broadcast_to(np.asarray(stiffness_min, dtype=float), (6,)).copy()
        k_max = np.broadcast_to(np.asarray(stiffness_max, dtype=float), (6,)).copy()
        if not ((k_min > 0).all() and (k_max > k_min).all() and np.isfinite(k_max).all()):
            raise InputError(
                f"need 0 < stiffness_min < stiffness_max, finite; got {k_min} and {k_max}"
            )
        self.stiffness_min, self.stiffness_max = k_min, k_max
        self.law = law
        self.null_damping_s = float(null_damping_s)
        self.pinv_damping = float(pinv_damping)
        if not inertia_damping > 0:
            raise InputError(f"inertia_damping must be positive, got {inertia_damping}")
        self.inertia_damping = float(inertia_damping)

    def stiffness(self, a_K: np.ndarray) -> np.ndarray:
        """K = K_min (K_max / K_min)^((a_K + 1) / 2) (s^-2) for a_K in [-1, 1], (N, 6)."""
        return self.stiffness_min * (self.stiffness_max / self.stiffness_min) ** ((a_K + 1) / 2)

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        K = self.stiffness(action[:, self.pose_dim :])
        return (*self.pose_setpoint(action, state), K, 2 * np.sqrt(K))

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        x_des, R_des, xd_des, K, B = setpoint
        pose = (x_des, R_des, xd_des)
        if self.law == "osc":
            return operational_space_torque(
                self, state, pose, K, B, self.inertia_damping, self.null_damping_s
            )
        qdd = impedance_acceleration(state, pose, K, B, self.pinv_damping, self.null_damping_s)
        return self.inverse_dynamics(state, qdd)
