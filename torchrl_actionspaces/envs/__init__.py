"""Task envs: batched MuJoCo worlds taking joint torques for one 100 Hz substep."""

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.envs.hammer import HammerEnv

TASKS: dict[str, type[ArmTaskEnv]] = {"hammer": HammerEnv}

__all__ = ["TASKS", "ArmTaskEnv", "HammerEnv"]
