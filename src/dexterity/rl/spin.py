"""When is the pen spinning? A definition that a return alone does not give.

The PenSpin reward ``w_x - 15 |z_bottom - z_top|`` mixes spin speed and tilt, so a return says
little about whether the pen actually turns. Here a step counts as *spinning* when

- the pen's mean angular velocity about its spin axis (``w_x``, the body-frame x component of
  its free joint's angular velocity, the reward's first term) over the last
  :data:`SPIN_WINDOW` steps (0.4 s, zero before the episode started) is at least
  :data:`SPIN_THRESHOLD` rad/s, a third of a turn per second, and
- the pen is not dropped: its centre is at least :data:`DROP_Z` high (it rests at 0.15 on the
  palm and ends at -0.19 on the floor).

The window averages over the moments when fingers catch and re-launch the pen, in which ``w_x``
dips briefly even in good spinning: the authors' six TOPDM demonstrations spin by this
definition for 52 to 107 consecutive steps, but their instantaneous ``w_x`` stays above
2 rad/s for only 10 to 36. A pen rocked back and forth averages to about 0 and does not count.
*Spin steps* of an episode is its longest run of consecutive spinning steps.
"""

from __future__ import annotations

import numpy as np

SPIN_WINDOW = 10
SPIN_THRESHOLD = 2.0
DROP_Z = 0.05


def spinning(spin_velocity: np.ndarray, pen_z: np.ndarray) -> np.ndarray:
    """Per step of one episode, whether the pen is spinning (see the module docstring)."""
    spin_velocity = np.asarray(spin_velocity, dtype=np.float64)
    window_mean = np.convolve(spin_velocity, np.ones(SPIN_WINDOW) / SPIN_WINDOW)[: len(spin_velocity)]
    return (window_mean >= SPIN_THRESHOLD) & (np.asarray(pen_z) >= DROP_Z)


def longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of consecutive True values."""
    best = current = 0
    for value in np.asarray(mask, dtype=bool):
        current = current + 1 if value else 0
        best = max(best, current)
    return best


def spin_steps(spin_velocity: np.ndarray, pen_z: np.ndarray) -> int:
    return longest_run(spinning(spin_velocity, pen_z))


def pen_readout(env) -> tuple[float, float]:
    """``(w_x, centre z)`` of the pen in a PenSpin environment's current state."""
    base = env.unwrapped
    task = base.task
    return float(base.data.qvel[task.pen_spin_dof]), float(base.data.qpos[task.object_qpos[0][2]])
