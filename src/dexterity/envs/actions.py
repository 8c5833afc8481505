"""Environment actions: their validation and the absolute mapping to MuJoCo controls.

Shared by the suite's tasks and the Humanoid task, so that every environment checks and maps
actions in one way.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np


class ControlMap:
    """``ctrl = clip(c + a h, lo, hi)``, ``c, h`` the centre and half-width of ``actuator_ctrlrange``.

    Actions in [-1, 1] span each actuator's whole range; works on any leading batch shape.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.low, self.high = model.actuator_ctrlrange.T.copy()
        self.centre = (self.high + self.low) / 2
        self.half_range = (self.high - self.low) / 2

    def __call__(self, action: np.ndarray) -> np.ndarray:
        return np.clip(self.centre + action * self.half_range, self.low, self.high)


def checked_action(action: Any, expected: tuple[int, ...]) -> np.ndarray:
    """The action as float64, or a ValueError naming a wrong shape or non-finite entries."""
    action = np.asarray(action, dtype=np.float64)
    if action.shape != expected:
        raise ValueError(f"action has shape {action.shape}, expected {expected}")
    if not np.all(np.isfinite(action)):
        bad = np.flatnonzero(~np.isfinite(action))
        raise ValueError(f"action has non-finite values (NaN or inf) at indices {bad.tolist()}")
    return action
