"""Action coupling, the one rule the planner and the RL agent share.

The executed action is ``a_t = beta mu_t + (1 - beta) a_{t-1}``; ``beta`` lies in (0, 1] and 1.0
turns coupling off. An episode's first action has no ``a_{t-1}`` and is executed *uncoupled*,
``a_0 = mu_0`` (spec, TOPDM step 3: "a row whose a_prev is zero starts uncoupled"; the RL
restarts use zeros as the previous action at a demonstration's first state, which means the
same). Whether there is a previous action is therefore an explicit flag, one per row, never
guessed from the numbers by this module:

- the planner (:func:`dexterity.planning.planner.couple`) flags the rows whose previous action
  is not all zero (all zero: the episode's start, or forgotten);
- the RL wrapper (:class:`dexterity.rl.coupling.ActionCoupling`) clears the flag at an
  episode's start and at a restart from a demonstration's first state, and observes it, so that
  the critic recouples a stored ``mu`` exactly as it was executed.

:func:`couple` works on NumPy arrays and torch tensors alike and takes ``beta`` as a Python
float, which NumPy and torch both round to float32 the same way for float32 inputs.
"""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np

ArrayT = TypeVar("ArrayT")


def check_beta(beta: float) -> float:
    """``beta`` as a Python float, or ValueError unless it lies in (0, 1]."""
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta must lie in (0, 1] (1.0 turns coupling off), got {beta}")
    return float(beta)


def _mix(mu: Any, previous_action: Any, beta: float) -> Any:
    return beta * mu + (1.0 - beta) * previous_action


def couple(mu: ArrayT, previous_action: ArrayT, has_previous: Any, beta: float) -> ArrayT:
    """One step: ``beta mu + (1 - beta) a_prev`` in the rows that have a previous action, ``mu`` elsewhere.

    ``mu`` and ``previous_action`` have shape ``(..., nu)``; ``has_previous`` is a bool, or a
    bool array of shape ``(...)`` (a torch bool tensor for torch inputs). Returns a new array.
    """
    beta = check_beta(beta)
    mixed = _mix(mu, previous_action, beta)
    if isinstance(mixed, np.ndarray) or np.isscalar(mixed):
        return np.where(np.asarray(has_previous)[..., None], mixed, mu)
    return mixed.where(has_previous[..., None], mu)  # a torch tensor


def couple_sequence(
    means: np.ndarray, previous_action: np.ndarray, has_previous: np.ndarray, beta: float
) -> np.ndarray:
    """Coupled actions of sequences ``means (N, tau, nu)`` that follow ``previous_action (N, nu)``.

    ``a_0 = couple(mu_0, a_prev, has_previous)``, then ``a_s = beta mu_s + (1 - beta) a_{s-1}``.
    """
    beta = check_beta(beta)
    actions = np.empty_like(means)
    actions[:, 0] = couple(means[:, 0], previous_action, has_previous, beta)
    for s in range(1, means.shape[1]):
        actions[:, s] = _mix(means[:, s], actions[:, s - 1], beta)
    return actions
