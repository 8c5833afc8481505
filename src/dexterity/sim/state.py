"""Immutable snapshots of a simulation, for planners, demonstrations and checkpoints.

A snapshot holds MuJoCo's full integration state (``mjSTATE_INTEGRATION``: time, qpos, qvel,
act, warm start, controls, applied forces, ...) plus the task's goal and step count. Restoring
it makes the following steps bit-identical to the run it was taken from.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def frozen_copy(array: np.ndarray) -> np.ndarray:
    """A read-only float64 copy: stored states must not change under whoever holds them."""
    out = np.array(array, dtype=np.float64, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Snapshot:
    """``state``: the ``mjSTATE_INTEGRATION`` vector; ``goal``: flat goal (empty if none)."""

    state: np.ndarray
    goal: np.ndarray
    step: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", frozen_copy(self.state))
        object.__setattr__(self, "goal", frozen_copy(self.goal))
        object.__setattr__(self, "step", int(self.step))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Snapshot)
            and self.step == other.step
            and np.array_equal(self.state, other.state)
            and np.array_equal(self.goal, other.goal)
        )

    __hash__ = None  # type: ignore[assignment]


def state_size(model: mujoco.MjModel) -> int:
    return mujoco.mj_stateSize(model, INTEGRATION)


def read_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    state = np.empty(state_size(model))
    mujoco.mj_getState(model, data, state, INTEGRATION)
    return state


def write_state(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> None:
    """Load an integration state and recompute everything derived from it."""
    expected = state_size(model)
    if state.shape != (expected,):
        raise ValueError(
            f"state has shape {state.shape}, but this model's integration state has {expected} numbers;"
            " was it taken from another environment?"
        )
    mujoco.mj_setState(model, data, state, INTEGRATION)
    mujoco.mj_forward(model, data)


def state_slices(model: mujoco.MjModel) -> dict[str, slice]:
    """Where each component (``time``, ``qpos``, ``qvel``, ``ctrl``, ...) lies in a state vector.

    Components are stored in the order of their bits, as ``mj_getState`` writes them.
    """
    bits = sorted(
        (int(member), name.removeprefix("mjSTATE_").lower())
        for name, member in mujoco.mjtState.__members__.items()
        if int(member) & (int(member) - 1) == 0 and int(member) & int(INTEGRATION)
    )
    slices, start = {}, 0
    for bit, name in bits:
        size = mujoco.mj_stateSize(model, mujoco.mjtState(bit))
        slices[name] = slice(start, start + size)
        start += size
    return slices
