"""The four action spaces, as TorchRL transforms placed closest to the base env."""

from torchrl_actionspaces.transforms.base import ControllerTransform, RobotState
from torchrl_actionspaces.transforms.impedance import ImpedanceController
from torchrl_actionspaces.transforms.inverse_dynamics import InverseDynamicsController
from torchrl_actionspaces.transforms.joint_pd import JointPDController
from torchrl_actionspaces.transforms.torque import TorqueController

CONTROLLERS: dict[str, type[ControllerTransform]] = {
    "torque": TorqueController,
    "joint_pd": JointPDController,
    "inverse_dynamics": InverseDynamicsController,
    "impedance": ImpedanceController,
}

__all__ = [
    "CONTROLLERS",
    "ControllerTransform",
    "ImpedanceController",
    "InverseDynamicsController",
    "JointPDController",
    "RobotState",
    "TorqueController",
]
