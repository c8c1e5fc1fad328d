"""torchrl-actionspaces: which action space should a manipulation policy act in?"""

from torchrl_actionspaces.make import make_env
from torchrl_actionspaces.registry import CONTROLLERS, TASKS

__all__ = ["CONTROLLERS", "TASKS", "make_env"]
