"""torchrl-actionspaces: which action space should a manipulation policy act in?"""

from torchrl_actionspaces.envs import TASKS

__all__ = ["TASKS"]
