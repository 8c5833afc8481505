"""Action coupling as an MDP of its own: the agent sees (o_t, a_{t-1}) and picks mu_t.

The environment executes ``a_t = beta mu_t + (1 - beta) a_{t-1}`` (:func:`dexterity.coupling.couple`,
the rule the planner uses too), and an episode's first action, which has no ``a_{t-1}``, is
executed uncoupled: ``a_0 = mu_0``. Since ``a_{t-1}`` and whether there is one are part of what
the agent observes, the coupled problem is again a Markov decision process, and any off-policy
learner can run on it unchanged; only the critic must be told how ``mu`` becomes the executed
action (:class:`dexterity.rl.agent.CoupledCritic`).

Precision: observations and actions are float32, as the replay buffer stores them, and
:func:`~dexterity.coupling.couple` takes ``beta`` as a Python float, which NumPy and torch both
round to float32 the same way; the critic's recomputation of the executed action from a stored
``mu``, ``a_prev`` and flag is therefore bit-identical to what the simulator received.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dexterity.coupling import check_beta, couple

OBSERVATION = "observation"
PREVIOUS_ACTION = "previous_action"
HAS_PREVIOUS_ACTION = "has_previous_action"
"""Observation key (and reset info key) of the flag: ``[1.0]`` if ``a_{t-1}`` exists, ``[0.0]`` if not."""


def _flag(has_previous: bool) -> np.ndarray:
    return np.array([1.0 if has_previous else 0.0], dtype=np.float32)


def observed_has_previous(observation: dict[str, Any]) -> Any:
    """The per-row "has a previous action" flags of (a batch of) observations, as bools.

    Works on NumPy arrays and torch tensors: ``(..., 1)`` floats in, ``(...)`` bools out.
    """
    return observation[HAS_PREVIOUS_ACTION][..., 0] > 0.5


class ActionCoupling(gym.Wrapper):
    """Observations ``{"observation": o_t, "previous_action": a_{t-1}, "has_previous_action": [0 or 1]}``.

    ``step(mu)`` executes the coupled action. After a reset there is no previous action
    (``a_{t-1}`` observed as zero, flag 0, the first action uncoupled), unless the wrapped
    environment's reset info holds ``"previous_action"`` and ``"has_previous_action"`` (a restart
    from a demonstration's later state does, see :mod:`dexterity.rl.restart_segments`).
    ``info["executed_action"]`` of every step is the action the simulator received.
    """

    def __init__(self, env: gym.Env, beta: float) -> None:
        super().__init__(env)
        self.beta = check_beta(beta)
        if not isinstance(env.observation_space, spaces.Box):
            raise ValueError(
                f"action coupling needs a flat Box observation (PenSpin-v0); {env.spec.id if env.spec else env}"
                f" observes {env.observation_space}"
            )
        action_space = env.action_space
        if not np.all(action_space.low == -1.0) or not np.all(action_space.high == 1.0):
            raise ValueError(f"action coupling expects actions in [-1, 1], got {action_space}")
        self._size = action_space.shape[0]
        self.observation_space = spaces.Dict(
            {
                OBSERVATION: spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32),
                PREVIOUS_ACTION: spaces.Box(-1.0, 1.0, action_space.shape, np.float32),
                HAS_PREVIOUS_ACTION: spaces.Box(0.0, 1.0, (1,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, action_space.shape, np.float32)
        self._previous = np.zeros(self._size, np.float32)
        self._has_previous = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._has_previous = bool(info.get(HAS_PREVIOUS_ACTION, False))
        previous = info.get(PREVIOUS_ACTION) if self._has_previous else None
        self._previous = np.zeros(self._size, np.float32) if previous is None else np.array(previous, np.float32)
        return self._observe(observation), info

    def step(self, action: np.ndarray):
        mu = np.asarray(action, dtype=np.float32)
        executed = couple(mu, self._previous, self._has_previous, self.beta)
        observation, reward, terminated, truncated, info = self.env.step(executed)
        self._previous, self._has_previous = executed, True
        info["executed_action"] = executed.copy()
        return self._observe(observation), reward, terminated, truncated, info

    @property
    def previous_action(self) -> np.ndarray:
        return self._previous.copy()

    @property
    def has_previous_action(self) -> bool:
        return self._has_previous

    def state_dict(self) -> dict[str, Any]:
        return {PREVIOUS_ACTION: self._previous.copy(), HAS_PREVIOUS_ACTION: self._has_previous}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if np.shape(state[PREVIOUS_ACTION]) != (self._size,):
            raise ValueError(f"coupling state's previous action has shape {np.shape(state[PREVIOUS_ACTION])}")
        self._previous = np.array(state[PREVIOUS_ACTION], dtype=np.float32)
        self._has_previous = bool(state[HAS_PREVIOUS_ACTION])

    def _observe(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return {
            OBSERVATION: np.asarray(observation, dtype=np.float32),
            PREVIOUS_ACTION: self._previous.copy(),
            HAS_PREVIOUS_ACTION: _flag(self._has_previous),
        }
