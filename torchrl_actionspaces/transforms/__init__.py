"""The action spaces, as TorchRL transforms placed closest to the base env: the paper's
four, then operational-space control and variable impedance (the controllers by name:
`registry.CONTROLLERS`).

Each controller's file holds its law (a compiled kernel that both its `control` and its
fused substep call); `base.py` the substep loop, the TorchRL plumbing and the joint and
pose setpoint classes, `model.py` the model quantities, `kernels.py` the
compiled pieces the laws share.
"""

from torchrl_actionspaces.transforms.base import ControllerTransform
from torchrl_actionspaces.transforms.impedance import ImpedanceController
from torchrl_actionspaces.transforms.inverse_dynamics import InverseDynamicsController
from torchrl_actionspaces.transforms.joint_pd import JointPDController
from torchrl_actionspaces.transforms.model import RobotState
from torchrl_actionspaces.transforms.osc import OperationalSpaceController
from torchrl_actionspaces.transforms.torque import TorqueController
from torchrl_actionspaces.transforms.variable_impedance import VariableImpedanceController

__all__ = [
    "ControllerTransform",
    "ImpedanceController",
    "InverseDynamicsController",
    "JointPDController",
    "OperationalSpaceController",
    "RobotState",
    "TorqueController",
    "VariableImpedanceController",
]
