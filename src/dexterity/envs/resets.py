"""The reset rules of the suite, each a function of (task, data, rng).

Every rule leaves ``data`` in the episode's first state; the goal is sampled afterwards from
the object's position there.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dexterity.envs.families import OVERARM_BASE_TZ, OVERARM_HAND_2_RX
from dexterity.envs.goals import random_rotation
from dexterity.envs.names import hand_joint
from dexterity.envs.rotations import quat_multiply
from dexterity.envs.task import N_SUBSTEPS, SETTLE_STEPS, Task

SINGLE_HAND_POSITION_NOISE = 0.005
ON_PALM_HEIGHT = 0.04
MAX_RESET_TRIES = 100


def _settle(task: Task, data: mujoco.MjData) -> None:
    """Zero action (controls at their range centres) for ten environment steps."""
    data.ctrl[:] = task.controls(np.zeros(task.action_size))
    for _ in range(SETTLE_STEPS):
        mujoco.mj_step(task.model, data, nstep=N_SUBSTEPS)


def _rotate_object(task: Task, data: mujoco.MjData, k: int, rng: np.random.Generator) -> None:
    quat = task.object_qpos[k][3:]
    data.qpos[quat] = quat_multiply(data.qpos[quat], random_rotation(rng))


def reset_settle(task: Task, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """Two-hand tasks: initial state, each egg or block turned at random, then settled."""
    mujoco.mj_resetData(task.model, data)
    if task.spec.object in task.spec.definition.randomise_rotation:
        for k in range(task.n_objects):
            _rotate_object(task, data, k, rng)
    mujoco.mj_forward(task.model, data)
    _settle(task, data)


def reset_overarm(task: Task, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """Overarm catch: a fixed throwing pose, no randomisation and no settling."""
    model = task.model
    mujoco.mj_resetData(model, data)
    for hand in range(task.n_hands):
        data.qpos[model.joint(hand_joint("base_tz", hand)).qposadr[0]] = OVERARM_BASE_TZ
    data.qpos[model.joint(hand_joint("base_rx", 1)).qposadr[0]] = OVERARM_HAND_2_RX
    data.ctrl[:] = task.controls(np.zeros(task.action_size))
    mujoco.mj_forward(model, data)


def reset_single_hand(task: Task, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """Single-hand tasks, as gym's manipulation envs: rotation (block), position noise, settle.

    Retried until the object rests on the palm (centre above 4 cm).
    """
    model = task.model
    position = task.object_qpos[0][:3]
    for _ in range(MAX_RESET_TRIES):
        mujoco.mj_resetData(model, data)
        if task.spec.object in task.spec.definition.randomise_rotation:
            _rotate_object(task, data, 0, rng)
        data.qpos[position] += rng.normal(scale=SINGLE_HAND_POSITION_NOISE, size=3)
        quat = task.object_qpos[0][3:]
        data.qpos[quat] /= np.linalg.norm(data.qpos[quat])
        mujoco.mj_forward(model, data)
        _settle(task, data)
        if object_on_palm(task, data.qpos):
            return
    raise RuntimeError(f"the object fell off the palm in {MAX_RESET_TRIES} resets in a row")


def object_on_palm(task: Task, qpos: np.ndarray) -> bool:
    """The single-hand reset's acceptance test: the object's centre above 4 cm."""
    return bool(qpos[task.object_qpos[0][2]] > ON_PALM_HEIGHT)


def reset_could_produce(task: Task, qpos: np.ndarray) -> bool:
    """Whether the task's reset rule accepts a state with these positions (only the single-hand one tests)."""
    return task.spec.definition.reset != "single_hand" or object_on_palm(task, qpos)


RESET_RULES = {"settle": reset_settle, "overarm": reset_overarm, "single_hand": reset_single_hand}
