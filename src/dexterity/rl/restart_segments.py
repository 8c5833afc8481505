"""Data collection in segments with demonstration restarts (paper section 4, public code).

Data comes in segments of ``segment_length`` steps. At each segment start one kind is drawn:

- ``"demo"`` with probability ``p_demo``: the simulator is loaded to a restart point drawn
  uniformly from all states of all demonstrations, with that state's previous action (none at a
  demonstration's first state);
- ``"reset"`` with probability ``p_reset``: a fresh reset, no previous action;
- ``"episode"`` otherwise: the ongoing episode continues where its last segment left it (its
  simulator state and previous action are kept aside while other segments run), or a new one
  starts if none is ongoing. Episodes last the environment's time limit (250 steps for PenSpin)
  counted over their own segments only.

Both probabilities decay geometrically with the number of segments started before (public
code) or of steps taken before (the paper's text).

Every segment ends in a *truncation* (``truncated=True``), as does an episode at its time limit
(which ends its segment early; the public code carries on with the segment from a fresh reset).
An off-policy learner then stores the step's true successor as its next observation and
bootstraps from it; the state a jump lands in is the first observation of the next segment and
is never linked to the step before it. A step on which MuJoCo had to reset an unstable
simulation is reported as *terminated* instead: its successor is not the physics' successor, so
it must not be bootstrapped either.

The public code keeps the ongoing episode in an environment of its own; here one simulator
serves all segment kinds and the episode is set aside as a snapshot, which restores bit for bit.
(The public code resumes an episode segment from the observation of the episode's first reset
instead of its current one, a slip this does not copy.)

The wrapper sits on the raw environment (no ``TimeLimit``: it counts the episode itself) and
below :class:`~dexterity.rl.coupling.ActionCoupling`, to which it hands the previous action, and
whether there is one, through the reset info; it therefore sees, and remembers, executed actions.
What it needs of the raw environment is :class:`Restartable`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import mujoco
import numpy as np

from dexterity.envs.task import Task
from dexterity.rl.config import DECAY_MODES
from dexterity.rl.coupling import HAS_PREVIOUS_ACTION, PREVIOUS_ACTION
from dexterity.rl.restart_points import RestartPoint
from dexterity.sim.state import Snapshot

SEGMENT_STREAM = 0x5E6  # spawn key of the segment draws' stream: independent of the reset noise


@dataclass(frozen=True)
class RestartSchedule:
    """Initial probabilities of the two restart kinds and their geometric decay."""

    p_demo: float
    p_reset: float
    decay: float
    decay_per: str = "segment"

    def __post_init__(self) -> None:
        if not (0.0 <= self.p_demo <= 1.0 and 0.0 <= self.p_reset <= 1.0 and self.p_demo + self.p_reset <= 1.0):
            raise ValueError(
                f"p_demo and p_reset must lie in [0, 1] with a sum of at most 1, got {self.p_demo}, {self.p_reset}"
            )
        if not 0.0 < self.decay <= 1.0:
            raise ValueError(f"decay must lie in (0, 1], got {self.decay}")
        if self.decay_per not in DECAY_MODES:
            raise ValueError(f"decay_per must be one of {', '.join(DECAY_MODES)}, got {self.decay_per!r}")

    def probabilities(self, segments_before: int, steps_before: int) -> tuple[float, float]:
        """``(p_demo, p_reset)`` for a segment that starts after so many segments and steps."""
        factor = self.decay ** (segments_before if self.decay_per == "segment" else steps_before)
        return self.p_demo * factor, self.p_reset * factor

    def kind(self, u: float, segments_before: int, steps_before: int) -> str:
        """The segment kind for a uniform draw ``u`` in [0, 1)."""
        p_demo, p_reset = self.probabilities(segments_before, steps_before)
        if u < p_demo:
            return "demo"
        if u < p_demo + p_reset:
            return "reset"
        return "episode"


@runtime_checkable
class Restartable(Protocol):
    """What :class:`SegmentRestarts` uses of the raw environment (:class:`dexterity.envs.HandEnv` has it).

    ``get_state``/``set_state`` move the simulator to a snapshot; after ``set_state`` no step has
    produced an observation, so the segment's first one is read off the state with ``task``'s
    ``observation(qpos, qvel)`` on ``data``; ``np_random`` is saved with the wrapper's state.
    """

    task: Task
    data: mujoco.MjData
    np_random: np.random.Generator

    def get_state(self) -> Snapshot: ...

    def set_state(self, snapshot: Snapshot) -> None: ...


@dataclass
class _Episode:
    """The ongoing episode, kept aside while other segments use the simulator."""

    snapshot: Snapshot
    previous_action: np.ndarray
    has_previous_action: bool
    elapsed: int


class SegmentRestarts(gym.Wrapper):
    """Segments with demonstration and reset restarts around an environment that is :class:`Restartable`.

    ``reset()`` starts the next segment; its info holds ``"segment"`` (the kind),
    ``"previous_action"``, ``"has_previous_action"``, ``"new_episode"`` and, for demo segments,
    ``"restart_index"``. The first
    ``reset(seed=...)`` seeds both the segment draws and the environment's resets, from
    independent streams. Every step's info holds ``"segment"`` and ``"episode_step"`` (0 outside
    episode segments).
    """

    def __init__(
        self,
        env: gym.Env,
        points: Sequence[RestartPoint],
        schedule: RestartSchedule,
        segment_length: int,
        episode_steps: int,
    ) -> None:
        super().__init__(env)
        if segment_length < 1:
            raise ValueError(f"segment_length must be at least 1, got {segment_length}")
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be at least 1, got {episode_steps}")
        if schedule.p_demo > 0 and not points:
            raise ValueError(f"p_demo is {schedule.p_demo} but there are no restart points; pass demonstrations")
        base = env.unwrapped
        if not isinstance(base, Restartable):
            needed = ("task", "data", "np_random", "get_state", "set_state")
            missing = ", ".join(name for name in needed if not hasattr(base, name))
            raise TypeError(
                f"demonstration restarts need {', '.join(needed)} of the environment; {base} lacks {missing}"
            )
        size = base.action_space.shape[0]
        for point in points:
            if point.previous_action.shape != (size,):
                raise ValueError(
                    f"restart point {point.origin} has a previous action of shape {point.previous_action.shape},"
                    f" this environment's actions have {size} numbers"
                )
        self.points = list(points)
        self.schedule = schedule
        self.segment_length = int(segment_length)
        self.episode_steps = int(episode_steps)
        self._size = size
        self._rng: np.random.Generator | None = None
        self._segments = 0
        self._steps = 0
        self._kind = "episode"
        self._segment_step = 0
        self._elapsed = 0
        self._episode_over = True
        self._episode: _Episode | None = None
        self._previous = np.zeros(size)
        self._has_previous = False

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        base = self.env.unwrapped
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SEGMENT_STREAM,)))
            base.reset(seed=seed)
            self._segments, self._steps, self._episode, self._episode_over = 0, 0, None, True
        elif self._rng is None:
            self._rng = np.random.default_rng()
        if self._kind == "episode" and not self._episode_over:
            self._episode = _Episode(base.get_state(), self._previous.copy(), self._has_previous, self._elapsed)
        kind = self.schedule.kind(float(self._rng.random()), self._segments, self._steps)
        info: dict[str, Any] = {"segment": kind, "new_episode": False}
        if kind == "demo":
            index = int(self._rng.integers(len(self.points)))
            point = self.points[index]
            base.set_state(Snapshot(point.state, np.zeros(0), 0))
            self._previous, self._has_previous = point.previous_action.copy(), point.has_previous_action
            info["restart_index"] = index
        elif kind == "reset":
            base.reset()
            self._previous, self._has_previous = np.zeros(self._size), False
        elif self._episode is None:
            base.reset()
            self._previous, self._has_previous = np.zeros(self._size), False
            self._elapsed, self._episode_over = 0, False
            info["new_episode"] = True
        else:
            episode = self._episode
            base.set_state(episode.snapshot)
            self._previous, self._has_previous = episode.previous_action.copy(), episode.has_previous_action
            self._elapsed, self._episode, self._episode_over = episode.elapsed, None, False
        self._kind, self._segment_step = kind, 0
        self._segments += 1
        info[PREVIOUS_ACTION] = self._previous.copy()
        info[HAS_PREVIOUS_ACTION] = self._has_previous
        return self._observation(), info

    def step(self, action: np.ndarray):
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._previous, self._has_previous = np.array(action, dtype=np.float64), True
        self._steps += 1
        self._segment_step += 1
        unstable = bool(info.get("unstable", False))
        if self._kind == "episode":
            self._elapsed += 1
            if unstable or self._elapsed >= self.episode_steps:
                self._episode_over = True
        info.update(segment=self._kind, episode_step=self._elapsed if self._kind == "episode" else 0)
        terminated = bool(terminated) or unstable
        segment_over = self._segment_step >= self.segment_length or (self._kind == "episode" and self._episode_over)
        truncated = not terminated and (bool(truncated) or segment_over)
        return observation, reward, terminated, truncated, info

    # ------------------------------------------------------------------ read-outs and checkpoints
    def probabilities(self) -> tuple[float, float]:
        """``(p_demo, p_reset)`` that the next segment start will use."""
        return self.schedule.probabilities(self._segments, self._steps)

    def state_dict(self) -> dict[str, Any]:
        """Everything the next steps depend on, as arrays and plain values."""
        if self._rng is None:
            raise RuntimeError("reset(seed=...) the environment before taking its state")
        base = self.env.unwrapped
        snapshot = base.get_state()
        episode = self._episode
        return {
            "rng": self._rng.bit_generator.state,
            "env_rng": base.np_random.bit_generator.state,
            "counters": [self._segments, self._steps, self._segment_step, self._elapsed],
            "kind": self._kind,
            "episode_over": self._episode_over,
            "previous_action": self._previous.copy(),
            "has_previous_action": self._has_previous,
            "sim": {"state": snapshot.state.copy(), "step": snapshot.step},
            "episode": None
            if episode is None
            else {
                "state": episode.snapshot.state.copy(),
                "step": episode.snapshot.step,
                "previous_action": episode.previous_action.copy(),
                "has_previous_action": episode.has_previous_action,
                "elapsed": episode.elapsed,
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Take a :meth:`state_dict`; a value of the wrong kind or size raises ValueError before it is used."""
        if state["kind"] not in ("demo", "reset", "episode") or len(state["counters"]) != 4:
            raise ValueError(f"segment state of kind {state['kind']!r} with counters {state['counters']!r}")
        for previous in (
            state["previous_action"],
            *([state["episode"]["previous_action"]] if state["episode"] else []),
        ):
            if np.shape(previous) != (self._size,):
                raise ValueError(f"segment state's previous action has shape {np.shape(previous)}, not ({self._size},)")
        if min(int(c) for c in state["counters"]) < 0:
            raise ValueError(f"segment state's counters {state['counters']!r} are negative")
        base = self.env.unwrapped
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = state["rng"]
        base.np_random.bit_generator.state = state["env_rng"]
        self._segments, self._steps, self._segment_step, self._elapsed = (int(c) for c in state["counters"])
        self._kind = str(state["kind"])
        self._episode_over = bool(state["episode_over"])
        self._previous = np.array(state["previous_action"], dtype=np.float64)
        self._has_previous = bool(state["has_previous_action"])
        base.set_state(Snapshot(state["sim"]["state"], np.zeros(0), state["sim"]["step"]))
        episode = state["episode"]
        self._episode = (
            None
            if episode is None
            else _Episode(
                Snapshot(episode["state"], np.zeros(0), episode["step"]),
                np.array(episode["previous_action"], dtype=np.float64),
                bool(episode["has_previous_action"]),
                int(episode["elapsed"]),
            )
        )

    def _observation(self) -> np.ndarray:
        base = self.env.unwrapped
        return base.task.observation(base.data.qpos, base.data.qvel)
