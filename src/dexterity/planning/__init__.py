"""TOPDM, MPPI and their ablations, and the closed-loop runner."""

from dexterity.planning.config import PRESETS, PlannerConfig, preset
from dexterity.planning.planner import Planner, PlanStats
from dexterity.planning.runner import plan_episode

__all__ = ["PRESETS", "PlanStats", "Planner", "PlannerConfig", "plan_episode", "preset"]
