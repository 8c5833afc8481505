"""The environment suite: scenes, task families, shared rewards and the Gymnasium env."""

from dexterity.envs.hand_env import GoalHandEnv, HandEnv, NoGoalHandEnv
from dexterity.envs.registry import TASKS, register_all, task_spec
from dexterity.envs.task import Task, TaskSpec

__all__ = ["GoalHandEnv", "HandEnv", "NoGoalHandEnv", "TASKS", "Task", "TaskSpec", "register_all", "task_spec"]
