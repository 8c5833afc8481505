"""TOPDM and MPPI: sampling-based model-predictive control over batched rollouts.

One :class:`Planner` per episode. ``plan`` optimises action sequences from a snapshot and returns
the action to execute; between calls it keeps what the next plan is warm-started from (the best
sequence and the executed action), which :meth:`Planner.state_dict` exposes for checkpoints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dexterity.planning.config import PlannerConfig
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot


@dataclass(frozen=True)
class PlanStats:
    """What one control step's optimisation did."""

    best_scores: np.ndarray  # best score found so far, after each iteration
    iterations: int
    simulated_steps: int  # environment steps rolled out
    seconds: float
    rollout_seconds: float  # of which inside the rollout engine (the rest is planner overhead)


def couple(means: np.ndarray, previous: np.ndarray, beta: float) -> np.ndarray:
    """Coupled actions ``a_s = beta mu_s + (1 - beta) a_{s-1}`` for ``means (N, tau, nu)``.

    ``previous (N, nu)`` is each row's action before the sequence; a row whose previous action
    is all zero (the episode's start, or forgotten) starts uncoupled: ``a_0 = mu_0``.
    """
    actions = np.empty_like(means)
    has_previous = np.any(previous != 0.0, axis=-1, keepdims=True)
    actions[:, 0] = np.where(has_previous, beta * means[:, 0] + (1.0 - beta) * previous, means[:, 0])
    for s in range(1, means.shape[1]):
        actions[:, s] = beta * means[:, s] + (1.0 - beta) * actions[:, s - 1]
    return actions


def step_weights(horizon: int, tau_scaler: float) -> np.ndarray:
    return tau_scaler ** np.arange(1, horizon + 1, dtype=np.float64)


def scores(
    rewards: np.ndarray,
    success: np.ndarray,
    diverged: np.ndarray,
    config: PlannerConfig,
    terminated: np.ndarray | None = None,
) -> np.ndarray:
    """``sum_j r_j s_j (+ sum_j success_j s_{tau-1-j})``; diverged rows score -inf.

    With ``mask_after_termination``, a row's rewards after its first terminating step count 0.
    """
    weights = step_weights(rewards.shape[1], config.tau_scaler)
    if config.mask_after_termination and terminated is not None:
        alive_before = np.cumprod(np.concatenate([np.ones_like(terminated[:, :1]), 1 - terminated[:, :-1]], 1), 1)
        rewards = rewards * alive_before
    total = rewards @ weights
    if config.success_bonus:
        total = total + success @ weights[::-1]
    return np.where(diverged, -np.inf, total)


class Planner:
    """Plans one episode with TOPDM or MPPI (``config.method``) on a :class:`RolloutEngine`."""

    def __init__(self, config: PlannerConfig, engine: RolloutEngine, episode_steps: int, rng: np.random.Generator):
        config.check_episode(episode_steps)
        self.config = config
        self.engine = engine
        self.episode_steps = episode_steps
        self.rng = rng
        self.nu = engine.task.model.nu
        self.previous_best: np.ndarray | None = None  # (tau, nu) means of the last plan's best
        self.previous_action = np.zeros(self.nu)  # the action executed last

    # ---------------------------------------------------------------- checkpointing
    def state_dict(self) -> dict:
        return {
            "previous_best": None if self.previous_best is None else self.previous_best.copy(),
            "previous_action": self.previous_action.copy(),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        best = state["previous_best"]
        self.previous_best = None if best is None else np.array(best, dtype=np.float64)
        self.previous_action = np.array(state["previous_action"], dtype=np.float64)
        self.rng.bit_generator.state = state["rng"]

    # ---------------------------------------------------------------- planning
    def plan(self, snapshot: Snapshot, t: int) -> tuple[np.ndarray, PlanStats]:
        """The action to execute in ``snapshot`` at control step ``t``, and what it cost."""
        start = time.perf_counter()
        self._rollout_seconds = 0.0
        iterations = self.config.iterations_at(t, self.episode_steps)
        if self.config.method == "topdm":
            action, best_means, best_scores = self._topdm(snapshot, iterations)
        else:
            action, best_means, best_scores = self._mppi(snapshot, iterations)
        self.previous_best = best_means
        self.previous_action = action
        stats = PlanStats(
            best_scores=best_scores,
            iterations=iterations,
            simulated_steps=iterations * self.config.population * self.config.horizon,
            seconds=time.perf_counter() - start,
            rollout_seconds=self._rollout_seconds,
        )
        return action, stats

    def _evaluate(self, snapshot: Snapshot, means: np.ndarray, previous: np.ndarray):
        actions = couple(means, previous, self.config.beta)
        start = time.perf_counter()
        result = self.engine.rollout(snapshot, actions)
        self._rollout_seconds += time.perf_counter() - start
        return actions, scores(result.rewards, result.success, result.diverged, self.config, result.terminated)

    def _sparse_noise(self, means: np.ndarray) -> np.ndarray:
        """Each entry gets ``sigma_n N(0,1)`` with probability ``f_n`` (modification 3)."""
        noise = self.config.sigma_noise * self.rng.standard_normal(means.shape)
        if self.config.noise_frac < 1.0:
            noise *= self.rng.random(means.shape) < self.config.noise_frac
        return np.clip(means + noise, -1.0, 1.0)

    def _initial_means(self) -> tuple[np.ndarray, int]:
        """Fresh means, with the carried-over rows first; returns the number carried."""
        c = self.config
        means = np.clip(c.sigma_init * self.rng.standard_normal((c.population, c.horizon, self.nu)), -1.0, 1.0)
        carried = 0
        if c.carry_over and self.previous_best is not None:
            carried = round(c.carry_frac * c.population)
            if carried:
                means[:carried, :-1] = self._sparse_noise(
                    np.broadcast_to(self.previous_best[1:], (carried, c.horizon - 1, self.nu))
                )
        return means, carried

    def _initial_previous(self) -> np.ndarray:
        previous = np.broadcast_to(self.previous_action, (self.config.population, self.nu)).copy()
        if self.config.forget_frac > 0:
            previous[self.rng.random(self.config.population) < self.config.forget_frac] = 0.0
        return previous

    def _topdm(self, snapshot: Snapshot, iterations: int):
        c = self.config
        means, carried = self._initial_means()
        previous = self._initial_previous()
        populations = [p for p in (np.arange(carried), np.arange(carried, c.population)) if len(p)]
        best_score, best_row, history = -np.inf, None, np.empty(iterations)
        for it in range(iterations):
            actions, row_scores = self._evaluate(snapshot, means, previous)
            top = int(np.argmax(row_scores))
            if row_scores[top] > best_score:
                best_score, best_row = row_scores[top], (means[top].copy(), actions[top].copy())
            history[it] = best_score
            if it == iterations - 1:
                break
            for rows in populations:  # ranked and refilled separately, sharing one global best
                n_elite = round(c.elite_frac * len(rows))
                elites = rows[np.argsort(-row_scores[rows], kind="stable")[:n_elite]]
                copies = np.tile(elites, len(rows) // n_elite)
                new_means, new_previous = means[copies], previous[copies]
                new_means[n_elite:] = self._sparse_noise(new_means[n_elite:])
                means[rows], previous[rows] = new_means, new_previous
        if best_row is None:
            raise RuntimeError("every rollout diverged: the simulation is unstable from this state")
        best_means, best_actions = best_row
        return best_actions[0].copy(), best_means, history

    def _mppi(self, snapshot: Snapshot, iterations: int):
        c = self.config
        means, _ = self._initial_means()
        previous = self._initial_previous()
        best_score, history, mean = -np.inf, np.empty(iterations), means[0]
        for it in range(iterations):
            _, row_scores = self._evaluate(snapshot, means, previous)
            best_score = max(best_score, float(np.max(row_scores)))
            history[it] = best_score
            finite = np.isfinite(row_scores)
            if not finite.any():
                raise RuntimeError("every rollout diverged: the simulation is unstable from this state")
            weights = np.where(finite, np.exp(c.kappa * (row_scores - np.max(row_scores[finite]))), 0.0)
            mean = np.tensordot(weights / weights.sum(), means, axes=1)
            if it < iterations - 1:
                means = self._sparse_noise(np.broadcast_to(mean, means.shape))
        action = couple(mean[None], self.previous_action[None], c.beta)[0, 0]
        return action, mean, history
