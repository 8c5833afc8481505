"""Action coupling as an MDP of its own: the agent sees (o_t, a_{t-1}) and picks mu_t.

The environment executes ``a_t = beta mu_t + (1 - beta) a_{t-1}``. Since ``a_{t-1}`` is part of
what the agent observes, the coupled problem is again a Markov decision process, and any
off-policy learner can run on it unchanged; only the critic must be told how ``mu`` becomes the
executed action (:class:`dexterity.rl.agent.CoupledCritic`).

Precision: observations and actions are float32, as the replay buffer stores them, and
:func:`couple` takes ``beta`` as a Python float, which NumPy and torch both round to float32 the
same way; the critic's recomputation of the executed action from a stored ``mu`` and ``a_prev``
is therefore bit-identical to what the simulator received.
"""

from __future__ import annotations

from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

OBSERVATION = "observation"
PREVIOUS_ACTION = "previous_action"

ArrayT = TypeVar("ArrayT")


def check_beta(beta: float) -> float:
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta must lie in (0, 1] (1.0 turns coupling off), got {beta}")
    return float(beta)


def couple(mu: ArrayT, previous_action: ArrayT, beta: float) -> ArrayT:
    """``beta mu + (1 - beta) a_prev``, for NumPy arrays and torch tensors alike."""
    return beta * mu + (1.0 - beta) * previous_action  # type: ignore[operator, return-value]


class ActionCoupling(gym.Wrapper):
    """Observations ``{"observation": o_t, "previous_action": a_{t-1}}``; ``step(mu)`` executes the coupled action.

    ``a_{t-1}`` after a reset is zero, unless the wrapped environment's reset info holds
    ``"previous_action"`` (a demonstration restart does, see :mod:`dexterity.rl.segments`).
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
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, action_space.shape, np.float32)
        self._previous = np.zeros(self._size, np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._previous = np.array(info.get(PREVIOUS_ACTION, np.zeros(self._size)), dtype=np.float32)
        return self._observe(observation), info

    def step(self, action: np.ndarray):
        mu = np.asarray(action, dtype=np.float32)
        executed = couple(mu, self._previous, self.beta)
        observation, reward, terminated, truncated, info = self.env.step(executed)
        self._previous = executed
        info["executed_action"] = executed.copy()
        return self._observe(observation), reward, terminated, truncated, info

    @property
    def previous_action(self) -> np.ndarray:
        return self._previous.copy()

    def state_dict(self) -> dict[str, Any]:
        return {PREVIOUS_ACTION: self._previous.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._previous = np.array(state[PREVIOUS_ACTION], dtype=np.float32)

    def _observe(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return {OBSERVATION: np.asarray(observation, dtype=np.float32), PREVIOUS_ACTION: self._previous.copy()}
