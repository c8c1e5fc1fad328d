"""torchrl-actionspaces: which action space should a manipulation policy act in?"""

from torchrl_actionspaces.registry import CONTROLLERS, TASKS
from torchrl_actionspaces.training.make import make_env

__all__ = ["CONTROLLERS", "TASKS", "make_env"]
