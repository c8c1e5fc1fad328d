"""Task envs: batched MuJoCo worlds taking joint torques for one 100 Hz substep (the
tasks by name: `registry.TASKS`)."""

from torchrl_actionspaces.envs.base import ArmTaskEnv
from torchrl_actionspaces.envs.hammer import HammerEnv
from torchrl_actionspaces.envs.peg_insertion import PegInsertionEnv
from torchrl_actionspaces.envs.pushing import PushingEnv

__all__ = ["ArmTaskEnv", "HammerEnv", "PegInsertionEnv", "PushingEnv"]
