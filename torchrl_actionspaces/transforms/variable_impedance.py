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

from typing import Any

import numpy as np

from torchrl_actionspaces.errors import InputError
from torchrl_actionspaces.transforms.base import (
    PoseSetpointController,
    critical_damping,
    positive,
    six,
)
from torchrl_actionspaces.transforms.impedance import impedance_law
from torchrl_actionspaces.transforms.model import RobotState
from torchrl_actionspaces.transforms.osc import osc_law

LAWS = ("impedance", "osc")
STIFFNESS_MIN = (0.2, 0.2, 0.2, 0.6, 0.6, 0.6)
STIFFNESS_MAX = (20.0, 20.0, 20.0, 60.0, 60.0, 60.0)


class VariableImpedanceController(PoseSetpointController):
    """Policy action -> tool-site pose delta and stiffness, tracked by `law`.

    Args:
        stiffness_min, stiffness_max: K_min, K_max (s^-2), 6 numbers each.
        law: "impedance" (J+ and inverse dynamics) or "osc" (task-space inertia).
        pinv_damping: the impedance law's J+ damping.
        inertia_damping: OSC's lambda (kg^-1).
        **pose: the setpoint's settings, as for `ImpedanceController`
            (`PoseSetpointController`); `bound` one number or one per pose number (the
            stiffness numbers' bound is then 1, the domain of the map), or one per
            action number; `compensation`, "full" (C + G + D qdot) or "rigid_body"
            (C + G, the joint damping left to act), in either law.
    """

    extra_dim = 6  # the stiffness part a_K

    def __init__(
        self,
        *,
        stiffness_min: np.ndarray = STIFFNESS_MIN,
        stiffness_max: np.ndarray = STIFFNESS_MAX,
        law: str = "impedance",
        pinv_damping: float = 1e-6,
        inertia_damping: float = 1e-4,
        **pose: Any,
    ) -> None:
        if law not in LAWS:
            raise InputError(f"law must be one of {LAWS}, got {law!r}")
        super().__init__(**pose)
        k_min, k_max = six(stiffness_min), six(stiffness_max)
        if not ((k_min > 0).all() and (k_max > k_min).all() and np.isfinite(k_max).all()):
            raise InputError(
                f"need 0 < stiffness_min < stiffness_max, finite; got {k_min} and {k_max}"
            )
        self.stiffness_min, self.stiffness_max = k_min, k_max
        self.law = law
        self.pinv_damping = float(pinv_damping)
        self.inertia_damping = positive("inertia_damping", inertia_damping)

    def stiffness_of(self, a_K: np.ndarray) -> np.ndarray:
        """K = K_min (K_max / K_min)^((a_K + 1) / 2) (s^-2) for a_K in [-1, 1], (N, 6)."""
        return self.stiffness_min * (self.stiffness_max / self.stiffness_min) ** ((a_K + 1) / 2)

    def setpoint(self, action: np.ndarray, state: RobotState) -> tuple[np.ndarray, ...]:
        K = self.stiffness_of(action[:, self.pose_dim :])
        return (*self.pose_setpoint(action, state), K, critical_damping(K))

    def control(self, setpoint: tuple[np.ndarray, ...], state: RobotState) -> np.ndarray:
        x_des, R_des, xd_des, K, B = setpoint
        law, regularisation = (
            (osc_law, self.inertia_damping)
            if self.law == "osc"
            else (impedance_law, self.pinv_damping)
        )
        return self.pose_torque(law, regularisation, state, (x_des, R_des, xd_des), K, B)
