"""Restart points: the demonstration states that a segment can start from, with their previous action.

Two sources are read:

- this project's demonstration files (:mod:`dexterity.data.demonstration`): ``initial_state``
  (no previous action) and the state after every action (previous action: that action);
- the SCDM authors' converted trajectories (``shared/data/scdm``, keys ``time``, ``qpos``,
  ``qvel``, ``actions``), through :func:`dexterity.data.convert.convert_scdm`: state t is rebuilt
  on our model from its time, qpos and qvel, its previous action is ``actions[t-1]`` (none at
  t = 0). Their states are exact reset points; their actions do not replay open loop on current
  MuJoCo, and are used only as the previous action that coupling needs.

A file made for another environment is refused by name (the converter infers an SCDM file's
environment from its folder or its original path).

Restart points obey the reset's own validity rule: in the single-hand tasks a reset is retried
until the object rests on the palm, so a demonstration's states after it dropped the object
(an imperfect planner run loses the pen and then records it lying still) are left out; they
would start segments that nothing can be learnt from.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.data.convert import convert_scdm
from dexterity.data.demonstration import Demonstration, DemonstrationError, expand_paths, load_demonstration
from dexterity.envs.registry import task_spec
from dexterity.envs.resets import reset_could_produce
from dexterity.envs.task import Task
from dexterity.sim.state import frozen_copy, state_slices

SCDM_KEYS = ("time", "qpos", "qvel", "actions")


@dataclass(frozen=True, eq=False)
class RestartPoint:
    """An ``mjSTATE_INTEGRATION`` vector and the action executed just before it; ``origin``: file[index].

    A demonstration's first state has no previous action (``has_previous_action=False``, the
    previous action zeros, as the spec stores it): a segment that starts there executes its first
    action uncoupled, as an episode's first step does.
    """

    state: np.ndarray
    previous_action: np.ndarray
    origin: str
    has_previous_action: bool = True

    def __post_init__(self) -> None:
        for name in ("state", "previous_action"):
            object.__setattr__(self, name, frozen_copy(getattr(self, name)))
        object.__setattr__(self, "has_previous_action", bool(self.has_previous_action))
        if not self.has_previous_action and np.any(self.previous_action != 0.0):
            raise ValueError(f"restart point {self.origin} has no previous action, but a nonzero one is given")


def load_restart_points(paths: Sequence[str | os.PathLike], env_id: str) -> list[RestartPoint]:
    """Every state of every demonstration in ``paths`` (files or folders), checked against ``env_id``."""
    task = Task.from_spec(task_spec(env_id))
    points: list[RestartPoint] = []
    for path in expand_paths(paths):
        keys = _keys(path)
        if "format" in keys:
            points.extend(_project_points(path, env_id, task))
        elif set(SCDM_KEYS) <= keys:
            points.extend(_scdm_points(path, env_id, task))
        else:
            raise ValueError(
                f"{path}: neither a dexterity demonstration nor an SCDM trajectory (keys: {', '.join(sorted(keys))})"
            )
    return points


def points_digest(points: Sequence[RestartPoint]) -> str:
    """SHA-256 of all states and previous actions: a resumed run must restart from the same points."""
    digest = hashlib.sha256()
    for point in points:
        digest.update(point.state.tobytes())
        digest.update(point.previous_action.tobytes())
        digest.update(bytes([point.has_previous_action]))
    return digest.hexdigest()


def _keys(path: Path) -> set[str]:
    try:
        with np.load(path, allow_pickle=False) as archive:
            return set(archive.files)
    except Exception as error:  # zipfile, zlib and NumPy raise many types for a damaged file
        raise DemonstrationError(f"{path}: not a readable .npz file (truncated or corrupt?): {error}") from None


def _project_points(path: Path, env_id: str, task: Task) -> list[RestartPoint]:
    demo = load_demonstration(path, model=task.model)
    if demo.env_id != env_id:
        raise ValueError(f"{path}: a demonstration for {demo.env_id}, not for {env_id}")
    return _points(path, demo, task)


def _points(path: Path, demo: Demonstration, task: Task) -> list[RestartPoint]:
    zero = np.zeros(len(demo.actions[0]) if demo.actions else int(demo.layout[2]))
    states = [demo.initial_state, *demo.states]
    previous = [zero, *demo.actions]
    qpos = state_slices(task.model)["qpos"]
    return [
        RestartPoint(s, a, f"{path.name}[{t}]", has_previous_action=t > 0)
        for t, (s, a) in enumerate(zip(states, previous))
        if reset_could_produce(task, s[qpos])
    ]


def _scdm_points(path: Path, env_id: str, task: Task) -> list[RestartPoint]:
    """Through the converter, which rebuilds the states on our model and infers the file's env."""
    demo = convert_scdm(path)
    if demo.env_id != env_id:
        raise ValueError(f"{path}: an SCDM trajectory of {demo.env_id}, not of {env_id}")
    return _points(path, demo, task)
