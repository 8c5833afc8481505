"""The one definition of every reward and success test of the suite.

Plain vectorised functions of goals and simulator quantities, with any leading batch shape:
``step`` calls them on one state, the planner on every row of a batch of rollouts, and HER
implementations through ``compute_reward``. There is no second copy anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexterity import portable
from dexterity.envs.rotations import rotation_distance

POSE_SIZE = 7  # position (3) then quaternion (w, x, y, z)
REWARD_TYPES = ("dense", "sparse")


def split_poses(goal: np.ndarray) -> np.ndarray:
    """``(..., 7 k)`` flat goals as ``(..., k, 7)`` poses, one per object."""
    goal = np.asarray(goal, dtype=np.float64)
    if goal.shape[-1] % POSE_SIZE:
        raise ValueError(f"a goal has 7 numbers per object, got a last dimension of {goal.shape[-1]}")
    return goal.reshape(*goal.shape[:-1], goal.shape[-1] // POSE_SIZE, POSE_SIZE)


def pose_distances(achieved: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation distance per object, each ``(..., k)``."""
    a, d = split_poses(achieved), split_poses(desired)
    offset = a[..., :3] - d[..., :3]
    d_pos = np.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2 + offset[..., 2] ** 2)
    d_rot = rotation_distance(a[..., 3:], d[..., 3:])
    return d_pos, d_rot


@dataclass(frozen=True)
class PoseReward:
    """Reward and success of reaching goal poses with one or more objects.

    Dense: ``sum_objects exp(-scale * (pos_weight * d_pos + d_rot))``. Sparse: ``success - 1``.
    Success: every object within ``pos_tolerance`` and ``rot_tolerance``.
    ``floor_z``: the dense reward is 0 while any object's centre is below it (the published
    single-hand trajectories score a dropped pen so).
    """

    reward_type: str
    pos_weight: float
    scale: float
    pos_tolerance: float = 0.01
    rot_tolerance: float = 0.1
    floor_z: float | None = None

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise ValueError(f"unknown reward type {self.reward_type!r}; known types: {', '.join(REWARD_TYPES)}")

    def evaluate(self, achieved: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(reward, success)`` from one computation of the distances."""
        d_pos, d_rot = pose_distances(achieved, desired)
        success = self.succeeded(d_pos, d_rot).astype(np.float64)
        if self.reward_type == "sparse":
            return success - 1.0, success
        reward = np.sum(portable.exp(-self.scale * (self.pos_weight * d_pos + d_rot)), axis=-1)
        if self.floor_z is not None:
            dropped = np.any(split_poses(achieved)[..., 2] < self.floor_z, axis=-1)
            reward = np.where(dropped, 0.0, reward)
        return reward, success

    def residual(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """``sum_objects d_pos / pos_tolerance + d_rot / rot_tolerance``: how far every object is from
        passing the success test, each distance in units of its own tolerance (1 cm and 0.1 rad weigh
        alike, as the test weighs them, whatever the reward's ``pos_weight`` and ``scale``)."""
        d_pos, d_rot = pose_distances(achieved, desired)
        return np.sum(d_pos / self.pos_tolerance + d_rot / self.rot_tolerance, axis=-1)

    def succeeded(self, d_pos: np.ndarray, d_rot: np.ndarray) -> np.ndarray:
        """The success test on distances already computed (``(..., objects)``): every object within both."""
        return np.all((d_pos < self.pos_tolerance) & (d_rot < self.rot_tolerance), axis=-1)

    def success(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return self.evaluate(achieved, desired)[1]

    def reward(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return self.evaluate(achieved, desired)[0]


PEN_TILT_WEIGHT = 15.0


def pen_spin_reward(spin_velocity: np.ndarray, z_top: np.ndarray, z_bottom: np.ndarray) -> np.ndarray:
    """``w_x - 15 |z_bottom - z_top|``: spin fast about an axis across the pen, keep it level."""
    return spin_velocity - PEN_TILT_WEIGHT * np.abs(z_bottom - z_top)
