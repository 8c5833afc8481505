"""Goal sampling, one function per rule of the original suite.

Draw order matters for reproducibility and is documented per function.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexterity.envs.rotations import quat_from_angle_axis


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in world coordinates: ``((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))``."""

    ranges: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]

    @property
    def low(self) -> np.ndarray:
        return np.array([r[0] for r in self.ranges])

    @property
    def high(self) -> np.ndarray:
        return np.array([r[1] for r in self.ranges])

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.low + self.high)

    def contains(self, points: np.ndarray) -> np.ndarray:
        return np.all((points >= self.low) & (points <= self.high), axis=-1)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Angle ``U(-pi, pi)`` about an axis ``U(-1, 1)^3`` normalised (angle drawn first)."""
    angle = rng.uniform(-np.pi, np.pi)
    axis = rng.uniform(-1.0, 1.0, size=3)
    return quat_from_angle_axis(angle, axis)


def two_box_goal(rng: np.random.Generator, boxes: tuple[Box, Box], object_positions: np.ndarray) -> np.ndarray:
    """Goals of the two-hand tasks, flat ``(7 k,)`` for ``k`` objects.

    The first object's goal is in the box whose centre is farther from it, so that it must be
    passed to the other hand; a second object gets the other box. Draws: every position (in
    object order), then one rotation per object.
    """
    first = int(
        np.linalg.norm(boxes[1].centre - object_positions[0]) > np.linalg.norm(boxes[0].centre - object_positions[0])
    )
    order = [first, 1 - first][: len(object_positions)]
    positions = [rng.uniform(boxes[b].low, boxes[b].high) for b in order]
    rotations = [random_rotation(rng) for _ in order]
    return np.concatenate([np.concatenate([p, q]) for p, q in zip(positions, rotations)])


SINGLE_HAND_OFFSET = Box(((-0.04, 0.04), (-0.06, 0.02), (0.0, 0.06)))


def single_hand_goal(rng: np.random.Generator, object_position: np.ndarray) -> np.ndarray:
    """Goal of the single-hand tasks: the settled object plus a uniform offset, then a rotation."""
    position = object_position + rng.uniform(SINGLE_HAND_OFFSET.low, SINGLE_HAND_OFFSET.high)
    return np.concatenate([position, random_rotation(rng)])
