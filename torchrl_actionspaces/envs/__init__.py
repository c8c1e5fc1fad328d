"""Task envs: batched MuJoCo worlds taking joint torques for one 100 Hz substep."""

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.envs.hammer import HammerEnv
from torchrl_actionspaces.envs.peg_insertion import PegInsertionEnv
from torchrl_actionspaces.envs.pushing import PushingEnv

TASKS: dict[str, type[ArmTaskEnv]] = {
    "peg_insertion": PegInsertionEnv,
    "hammer": HammerEnv,
    "pushing": PushingEnv,
}

__all__ = ["TASKS", "ArmTaskEnv", "HammerEnv", "PegInsertionEnv", "PushingEnv"]
