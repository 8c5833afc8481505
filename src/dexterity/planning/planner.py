"""TOPDM and MPPI: sampling-based model-predictive control over batched rollouts.

One :class:`Planner` per episode. ``plan`` optimises action sequences from a snapshot and returns
the action to execute; between calls it keeps what the next plan is warm-started from (the best
sequence and the executed action), which :meth:`Planner.state_dict` exposes for checkpoints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dexterity import portable
from dexterity.coupling import couple_sequence
from dexterity.planning.config import PlannerConfig
from dexterity.planning.experience import Experience, object_features, uncouple
from dexterity.planning.sampling import coloured_noise, interpolation_matrix, shift_matrix
from dexterity.sim.rollout import RolloutEngine, RolloutResult
from dexterity.sim.state import Snapshot, state_slices

DROPPED_REWARD = np.finfo(np.float64).tiny
"""What ``log_rewards`` takes a dropped object's reward of 0 to be: its log, -708, puts a dropping
rollout below every one that keeps the object (a pose reward's log, -(20 d_pos + d_rot), stays above
-100 anywhere in the scene)."""


@dataclass(frozen=True)
class PlanStats:
    """What one control step's optimisation did."""

    best_scores: np.ndarray  # best score found so far, after each iteration
    iterations: int
    simulated_steps: int  # environment steps rolled out
    seconds: float
    rollout_seconds: float  # of which inside the rollout engine (the rest is planner overhead)


def couple(means: np.ndarray, previous: np.ndarray, has_previous: np.ndarray, beta: float) -> np.ndarray:
    """Coupled actions ``a_s = beta mu_s + (1 - beta) a_{s-1}`` for ``means (N, tau, nu)``.

    ``previous (N, nu)`` is each row's action before the sequence; rows whose ``has_previous`` is
    false (the episode's start, or the action forgotten) start uncoupled, ``a_0 = mu_0``
    (:mod:`dexterity.coupling`).
    """
    return couple_sequence(means, previous, has_previous, beta)


def step_weights(horizon: int, tau_scaler: float) -> np.ndarray:
    return portable.power(tau_scaler, np.arange(1, horizon + 1, dtype=np.float64))


def scores(
    rewards: np.ndarray,
    success: np.ndarray,
    diverged: np.ndarray,
    config: PlannerConfig,
    terminated: np.ndarray | None = None,
    residuals: np.ndarray | None = None,
    final_column: int | None = None,
    changes: np.ndarray | None = None,
) -> np.ndarray:
    """``sum_j r_j s_j (+ sum_j success_j s_{tau-1-j}) (+ w sum_j log(r_j) s_j) (- w' sum_j residual_j s_j)
    (+ w'' success_final) (- w_a sum_j change_j s_j)``; diverged rows score -inf.

    With ``mask_after_termination``, a row's rewards after its first terminating step count 0.
    ``residuals`` (the task's, per row and step) are needed when ``residual_weight`` is on.
    ``final_column``: the step of the rollouts that is the episode's last, for ``final_success_weight``
    (none of them when it lies past the horizon). ``changes`` (:func:`action_changes`) are needed when
    ``action_rate_weight`` is on.
    """
    weights = step_weights(rewards.shape[1], config.tau_scaler)
    if config.mask_after_termination and terminated is not None:
        alive_before = np.cumprod(np.concatenate([np.ones_like(terminated[:, :1]), 1 - terminated[:, :-1]], 1), 1)
        rewards = rewards * alive_before
    total = rewards @ weights
    if config.log_reward_weight:
        total = total + config.log_reward_weight * (log_rewards(rewards, diverged) @ weights)
    if config.residual_weight:
        if residuals is None:
            raise ValueError("residual_weight needs the rollouts' residuals (RolloutEngine.rollout(residuals=True))")
        total = total - config.residual_weight * (np.where(diverged[:, None], 0.0, residuals) @ weights)
    if config.action_rate_weight:
        if changes is None:
            raise ValueError("action_rate_weight needs the rollouts' action changes (action_changes)")
        total = total - config.action_rate_weight * (changes @ weights)
    if config.success_bonus:
        total = total + success @ weights[::-1]
    if config.final_success_weight and final_column is not None and final_column < success.shape[1]:
        total = total + config.final_success_weight * success[:, final_column]
    return np.where(diverged, -np.inf, total)


def action_changes(actions: np.ndarray, previous: np.ndarray, has_previous: np.ndarray) -> np.ndarray:
    """``||a_s - a_{s-1}||^2`` of each row and step of ``actions (N, tau, nu)``, ``(N, tau)``: the first
    step's against the row's ``previous (N, nu)`` action, 0 where it has none (the episode's start)."""
    before = np.concatenate([previous[:, None], actions[:, :-1]], axis=1)
    changes = np.square(actions - before).sum(axis=2)
    changes[:, 0] *= has_previous
    return changes


def log_rewards(rewards: np.ndarray, diverged: np.ndarray) -> np.ndarray:
    """``log r`` of every step of the rows that did not diverge (their rows are scored -inf anyway).

    A reward of 0 is a dropped object's (``floor_z_dropped``); its log is taken as ``log(DROPPED_REWARD)``
    rather than -inf, so the rows that drop the object still rank among themselves, by when they drop it.
    """
    live = rewards[~diverged]
    if live.size and not np.all(live >= 0):
        raise ValueError(
            f"log_reward_weight needs non-negative rewards (a dense pose reward), but this task's rewards reach"
            f" {live.min():g}: plan it with log_reward_weight 0"
        )
    return portable.log(np.maximum(np.where(diverged[:, None], 1.0, rewards), DROPPED_REWARD))


class Planner:
    """Plans one episode with TOPDM or MPPI (``config.method``) on a :class:`RolloutEngine`.

    The search runs over decision variables ``z`` of shape ``(knots, nu)`` (one knot per step
    unless ``config.knots``), expanded to per-step means by the interpolation matrix. With every
    sample-efficiency option off this is the paper's TOPDM, drawing the same random numbers in the
    same order, so the paper's presets plan exactly the demonstrations they planned before.
    """

    def __init__(
        self,
        config: PlannerConfig,
        engine: RolloutEngine,
        episode_steps: int,
        rng: np.random.Generator,
        experience: Experience | None = None,
    ):
        config.check_episode(episode_steps)
        if config.experience_rows and experience is None:
            raise ValueError(
                f"experience_rows {config.experience_rows} draws on the experience set {config.experience!r}:"
                " pass its Experience (dexterity.planning.experience.load_experience)"
            )
        self.experience = experience
        if config.residual_until_within or config.log_reward_from_within or config.experience_rows:
            self._slices = state_slices(engine.task.model)  # where the objects' pose and motion lie in a state
        self.config = config
        self.engine = engine
        self.episode_steps = episode_steps
        self.rng = rng
        self.nu = engine.task.model.nu
        self.length = 0  # steps a sequence holds: the horizon and its lookahead (set per plan's horizon)
        self._use_horizon(config)
        self.previous_best: np.ndarray | None = None  # (knots, nu) decision variables of the last plan's best
        self.previous_elites: np.ndarray | None = None  # (keep_elites, knots, nu) of the last plan's final population
        self.previous_action = np.zeros(self.nu)  # the action executed last
        self.has_previous_action = False  # false until this episode has executed one
        self.pending = np.zeros((0, self.nu))  # the last plan's actions still to execute (replan_every)
        self.offset = 1  # control steps since the last plan: how far its sequences move to warm-start the next
        self.bank = 0  # iterations saved by earlier plans (budget_bank)
        self.previous_score: float | None = None  # the last plan's best score (persist_below)
        self._phase_configs: dict[tuple, PlannerConfig] = {}  # the scoring configs of the phases, by their overrides
        self._final_column = episode_steps - 1  # the rollout step that is the episode's last, for the plan at t
        self._scoring = config  # what the current plan's rollouts are scored by, over its horizon
        self._rated = slice(None)  # the action dimensions the action rate counts
        if config.tail_frac and getattr(engine.task, "fields_before", ()):
            raise ValueError(
                f"{type(engine.task).__name__} reads the state before each step, which a stored state does not"
                " hold: plan it with tail_frac 0"
            )
        if config.action_rate_dims == "bases":
            self._rated = getattr(engine.task, "base_actuators", None)
            if self._rated is None:
                raise ValueError(f"{type(engine.task).__name__} has no hand bases: plan it with action_rate_dims 'all'")

    @property
    def knot_counts(self) -> tuple[int, ...]:
        """The knots a plan of this planner can hold: one count, or the transfer's and the arrival's."""
        lengths = {self.config.horizon, self.config.transfer_horizon or self.config.horizon}
        return tuple(sorted(self.config.knots or length + self.config.lookahead for length in lengths))

    def _use_horizon(self, config: PlannerConfig) -> None:
        """Knots, shift and noise growth of plans over ``config``'s horizon (``transfer_horizon`` changes it)."""
        if config.horizon + config.lookahead == self.length:
            return
        self.length = config.horizon + config.lookahead
        self.knots = config.knots or self.length
        kind = config.interpolation if config.knots else "zero"  # one knot per step: a plain shift
        self._expand = interpolation_matrix(self.knots, self.length, kind) if config.knots else None
        self._kind = kind
        self._shifts: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # shift_matrix by the steps moved
        self._horizon_scale = 1.0 + config.horizon_noise_growth * np.linspace(0.0, 1.0, self.knots)[:, None]

    # ---------------------------------------------------------------- checkpointing
    def state_dict(self) -> dict:
        return {
            "previous_best": None if self.previous_best is None else self.previous_best.copy(),
            "previous_elites": None if self.previous_elites is None else self.previous_elites.copy(),
            "previous_action": self.previous_action.copy(),
            "has_previous_action": self.has_previous_action,
            "pending": self.pending.copy(),
            "offset": self.offset,
            "bank": self.bank,
            "previous_score": self.previous_score,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        best, elites = state["previous_best"], state.get("previous_elites")
        self.previous_best = None if best is None else np.array(best, dtype=np.float64)
        self.previous_elites = None if elites is None else np.array(elites, dtype=np.float64)
        self.previous_action = np.array(state["previous_action"], dtype=np.float64)
        self.has_previous_action = bool(state["has_previous_action"])
        self.pending = np.array(state.get("pending", np.zeros((0, self.nu))), dtype=np.float64).reshape(-1, self.nu)
        self.offset = int(state.get("offset", 1))
        self.bank = int(state.get("bank", 0))
        score = state.get("previous_score")
        self.previous_score = None if score is None else float(score)
        self.rng.bit_generator.state = state["rng"]

    # ---------------------------------------------------------------- planning
    def plan(self, snapshot: Snapshot, t: int) -> tuple[np.ndarray, PlanStats]:
        """The action to execute in ``snapshot`` at control step ``t``, and what it cost (nothing for
        an action of an earlier plan, ``replan_every``)."""
        start = time.perf_counter()
        if len(self.pending):
            action, self.pending = self.pending[0].copy(), self.pending[1:]
            self.previous_action, self.offset = action, self.offset + 1
            return action, PlanStats(np.zeros(0), 0, 0, time.perf_counter() - start, 0.0)
        self._start_plan(snapshot, t)
        iterations = self.config.iterations_at(t, self.episode_steps)
        if self.config.method == "topdm":
            best_actions, best_z, best_scores = self._topdm(
                snapshot, iterations, *self._scoring.rollout_steps(t, self.episode_steps)
            )
        else:
            best_actions, best_z, best_scores = self._mppi(snapshot, iterations)
        action = best_actions[0].copy()
        self.pending = best_actions[1 : self.config.replan_every].copy()
        self.previous_best = best_z
        self.previous_score = float(best_scores[-1])
        self.previous_action = action
        self.has_previous_action = True
        self.offset = 1
        stats = PlanStats(
            best_scores=best_scores,
            iterations=len(best_scores),
            simulated_steps=self._simulated,
            seconds=time.perf_counter() - start,
            rollout_seconds=self._rollout_seconds,
        )
        return action, stats

    def _start_plan(self, snapshot: Snapshot, t: int) -> None:
        """What a plan from ``snapshot`` at control step ``t`` counts and scores by: its clocks, the rollout
        step that is the episode's last, and its phase's scoring configuration and horizon."""
        self._rollout_seconds, self._simulated = 0.0, 0
        self._final_column = self.episode_steps - 1 - t
        self._scoring = self._scoring_config(snapshot)
        self._use_horizon(self._scoring)

    def _scoring_config(self, snapshot: Snapshot) -> PlannerConfig:
        """The configuration a plan from ``snapshot`` scores by, over its horizon, by how far each object
        is from its goal position. While some object is at least ``residual_until_within`` away the
        residual counts, over ``transfer_horizon`` if set; once every object is within it, plans score
        without the residual, over ``horizon``. The log reward counts only once every object is within
        ``log_reward_from_within`` (``PlannerConfig.residual_until_within``, ``log_reward_from_within``)."""
        config = self.config
        if not (config.residual_until_within or config.log_reward_from_within):
            return config
        distance, _ = self.engine.task.pose_errors(snapshot.state[self._slices["qpos"]], snapshot.goal)
        overrides: dict[str, object] = {}
        if config.residual_until_within and not np.any(distance >= config.residual_until_within):
            overrides.update(residual_weight=0.0, residual_until_within=0.0, transfer_horizon=0)
        elif config.transfer_horizon:
            overrides.update(horizon=config.transfer_horizon)
        if config.log_reward_from_within and np.any(distance >= config.log_reward_from_within):
            overrides.update(log_reward_weight=0.0, log_reward_from_within=0.0)
        key = tuple(overrides.items())
        if key not in self._phase_configs:
            self._phase_configs[key] = config.with_overrides(**overrides)
        return self._phase_configs[key]

    def _evaluate(
        self,
        snapshot: Snapshot,
        z: np.ndarray,
        previous: np.ndarray,
        has_previous: np.ndarray,
        steps: int | None = None,
        parents: tuple[np.ndarray, RolloutResult, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, RolloutResult]:
        """Rollouts of the first ``steps`` steps of ``z``'s sequences (all of them by default):
        ``(actions, scores, result)``. ``parents``, ``(actions, result, parent row of each row)`` of
        the last iteration's rollouts (``tail_frac``), lets each row start where it leaves its parent."""
        # a cubic spline can overshoot its knots: actions stay in [-1, 1] like every other plan's
        means = z if self._expand is None else np.clip(np.einsum("hk,nku->nhu", self._expand, z), -1.0, 1.0)
        actions = couple(means[:, :steps], previous, has_previous, self.config.beta)
        residuals = bool(self._scoring.residual_weight)
        if parents is None:
            record = bool(self.config.tail_frac)  # the states the next iteration's rows may start from
            result = self._rollout(snapshot, actions, record_states=record, residuals=residuals)
            simulated = actions.shape[0] * actions.shape[1]
        else:
            result, simulated = self._rollout_from_parents(snapshot, actions, residuals, *parents)
        self._simulated += simulated
        row_scores = scores(
            result.rewards,
            result.success,
            result.diverged,
            self._scoring,
            result.terminated,
            result.residuals,
            self._final_column,
            action_changes(actions[..., self._rated], previous[:, self._rated], has_previous)
            if self._scoring.action_rate_weight
            else None,
        )
        return actions, row_scores, result

    def _rollout(self, snapshot: Snapshot, actions: np.ndarray, **options: object) -> RolloutResult:
        """The engine's rollout, its time counted as the rollouts' (the rest of a plan is overhead)."""
        start = time.perf_counter()
        result = self.engine.rollout(snapshot, actions, **options)
        self._rollout_seconds += time.perf_counter() - start
        return result

    def _rollout_from_parents(
        self, snapshot: Snapshot, actions: np.ndarray, residuals: bool, theirs: np.ndarray, parent: RolloutResult,
        rows: np.ndarray,
    ) -> tuple[RolloutResult, int]:  # fmt: skip
        """Rollouts of ``actions`` that simulate only the steps after each row's first ``shared`` ones,
        those equal to its parent's (row ``rows[i]`` of ``theirs``): those are taken from the parent's
        rollout, bit for bit what rolling them out again would give. A diverged parent shares nothing."""
        tau = actions.shape[1]
        shared = np.cumprod(np.all(actions == theirs[rows], axis=2), axis=1).sum(axis=1)
        shared[parent.diverged[rows]] = 0
        starts = np.where(shared[:, None] > 0, parent.states[rows, np.maximum(shared - 1, 0)], snapshot.state[None])
        tail = self._rollout(
            snapshot, actions, record_states=True, residuals=residuals, starts=starts, start_steps=shared
        )
        inherited = np.arange(tau)[None] < shared[:, None]

        def joined(mine: np.ndarray | None, its: np.ndarray | None) -> np.ndarray | None:
            if mine is None:
                return None
            where = inherited if mine.ndim == 2 else inherited[:, :, None]
            return np.where(where, its[rows], mine)

        result = RolloutResult(
            joined(tail.rewards, parent.rewards),
            joined(tail.success, parent.success),
            joined(tail.terminated, parent.terminated),
            tail.diverged,
            joined(tail.states, parent.states),
            joined(tail.residuals, parent.residuals),
        )
        return result, int((tau - shared).sum())

    def _noise(self, shape: tuple[int, ...]) -> np.ndarray:
        """Unit Gaussian noise over ``(rows, knots, nu)``, white or coloured along the knots."""
        if self.config.noise_exponent == 0.0:
            return self.rng.standard_normal(shape)
        rows, knots, nu = shape
        return coloured_noise(self.rng, (rows, nu, knots), self.config.noise_exponent).transpose(0, 2, 1)

    def _perturb(
        self,
        z: np.ndarray,
        iteration: int = 0,
        knots: np.ndarray | slice = slice(None),
        spread: np.ndarray | None = None,
    ) -> np.ndarray:
        """Sparse noise (modification 3): each entry gets ``sigma_n N(0,1)`` with probability ``f_n``.

        With coloured noise the choice is per action dimension, so a perturbation stays smooth in
        time; ``noise_decay``, ``elite_noise_floor`` (with the elites' ``spread``, ``(knots, nu)``),
        ``horizon_noise_growth``, ``noise_scale_range`` and ``explore_frac`` shape its scale. ``knots``
        says which of the horizon's knots ``z`` holds (all of them unless carried over).
        """
        c = self.config
        sigma = c.sigma_noise * c.noise_decay**iteration
        if spread is not None and c.elite_noise_floor:
            sigma = sigma * np.clip(spread / c.sigma_noise, c.elite_noise_floor, 1.0)
        if c.horizon_noise_growth:
            sigma = sigma * self._horizon_scale[knots]
        noise = sigma * self._noise(z.shape)
        if c.noise_frac < 1.0:
            mask_shape = z.shape if c.noise_exponent == 0.0 else (z.shape[0], 1, z.shape[2])
            noise *= self.rng.random(mask_shape) < c.noise_frac
        if c.noise_scale_range > 1.0:
            log_range = np.log(c.noise_scale_range)
            noise *= np.exp(self.rng.uniform(-log_range, log_range, size=(z.shape[0], 1, 1)))
        if c.explore_frac:
            wide = self.rng.random(z.shape[0]) < c.explore_frac
            noise[wide] = c.sigma_init * self._noise((int(wide.sum()), *z.shape[1:]))
        return np.clip(z + noise, -1.0, 1.0)

    def _tails_only(self, unperturbed: np.ndarray, perturbed: np.ndarray) -> np.ndarray:
        """``perturbed`` with a ``tail_frac`` share of its rows given back their ``unperturbed`` knots
        before a random one (1 to knots - 1): sequences changed only after their first steps."""
        rows = len(perturbed)
        tail = self.rng.random(rows) < self.config.tail_frac
        first = self.rng.integers(1, self.knots, size=rows)
        kept = tail[:, None] & (np.arange(self.knots)[None] < first[:, None])
        return np.where(kept[:, :, None], unperturbed, perturbed)

    def _initial_populations(self, snapshot: Snapshot | None = None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """``(z, previous action, has previous action)`` of the carried population (if any) and the fresh one;
        with ``experience_rows``, the experience's proposals from ``snapshot`` fill the last rows."""
        c = self.config
        z = np.clip(c.sigma_init * self._noise((c.population, self.knots, self.nu)), -1.0, 1.0)
        carried = 0
        if c.carry_over and self.previous_best is not None:
            carried = round(c.carry_frac * c.population)
            if carried:
                z[:carried] = self._carried(z[:carried])
        previous = np.broadcast_to(self.previous_action, (c.population, self.nu)).copy()
        has_previous = np.full(c.population, self.has_previous_action)
        if c.forget_frac > 0:
            forgotten = self.rng.random(c.population) < c.forget_frac
            previous[forgotten], has_previous[forgotten] = 0.0, False
        if c.experience_rows:
            self._propose(snapshot, z, previous, has_previous)
        parts = (slice(0, carried), slice(carried, None))
        return [(z[rows], previous[rows], has_previous[rows]) for rows in parts if len(z[rows])]

    def proposal_scores(self, snapshot: Snapshot, t: int) -> np.ndarray:
        """The scores the experience's proposals from ``snapshot`` get in the plan at control step ``t``,
        nearest first, as the plan scores its first population (no random number is drawn). Equal to the
        plan's best after its first iteration, a proposal led the search; after its last, it was executed."""
        if not self.config.experience_rows:
            raise ValueError("proposal_scores scores the experience's proposals: this planner has experience_rows 0")
        self._start_plan(snapshot, t)
        rows = min(self.config.experience_rows, self.experience.episodes)
        z = np.zeros((rows, self.knots, self.nu))
        previous = np.broadcast_to(self.previous_action, (rows, self.nu)).copy()
        has_previous = np.full(rows, self.has_previous_action)
        self._propose(snapshot, z, previous, has_previous)
        steps = self._scoring.rollout_steps(t, self.episode_steps)[0]
        return self._evaluate(snapshot, z, previous, has_previous, steps)[1]

    def _propose(self, snapshot: Snapshot, z: np.ndarray, previous: np.ndarray, has_previous: np.ndarray) -> None:
        """The experience's proposals from ``snapshot`` written over the last rows of ``z``, as the means
        that couple from each row's previous action to the actions executed then."""
        qpos, qvel = (snapshot.state[self._slices[name]] for name in ("qpos", "qvel"))
        sequences = self.experience.proposals(
            object_features(self.engine.task, qpos, qvel, snapshot.goal), self.config.experience_rows, self.length
        )
        rows = slice(len(z) - len(sequences), None)
        z[rows] = uncouple(sequences, previous[rows], has_previous[rows], self.config.beta)

    def _carried(self, fresh: np.ndarray) -> np.ndarray:
        """Rows warm-started from the last plan shifted by one step; knots past its horizon stay fresh.

        With ``keep_elites`` the rows cycle over the last plan's elites, each kept once unperturbed;
        otherwise every row is a perturbed copy of the best (the paper's modification 2).
        """
        keep = self.config.keep_elites and self.previous_elites is not None
        parents = self.previous_elites if keep else self.previous_best[None]
        shifted, known = self._shifted(parents)
        rows = np.resize(np.arange(len(parents)), len(fresh))
        out = fresh.copy()
        start = len(parents) if keep else 0
        out[:, known] = shifted[rows]
        out[start:, known] = self._perturb(out[start:, known], 0, known)
        return out

    def _shifted(self, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``parents (P, knots', nu)`` moved ``offset`` steps later (those executed since they were
        planned) onto this plan's knots: the values of the knots they reach, ``(P, reached, nu)``, and
        which knots those are (the rest stay fresh).

        Plans of another horizon (the transfer's and the arrival's, one knot per step) are cut to this
        plan's steps, or reach only as far as they planned. With ``shift_fill`` "hold" every knot is
        reached: those past the old horizon repeat its end.
        """
        everywhere = np.ones(self.knots, dtype=bool)
        hold = self.config.shift_fill == "hold"
        by = self.offset
        if parents.shape[1] == self.knots:
            if by not in self._shifts:
                self._shifts[by] = shift_matrix(self.knots, self.length, self._kind, by)
            shift, beyond = self._shifts[by]
            moved = np.einsum("jk,pku->pju", shift, parents)  # the curve is held past its end
            return (moved, everywhere) if hold else (moved[:, ~beyond], ~beyond)
        if hold:  # each knot takes the parent's step ``by`` later, and the steps past its end its last
            return parents[:, np.minimum(np.arange(by, self.knots + by), parents.shape[1] - 1)], everywhere
        reached = max(min(parents.shape[1] - by, self.knots), 0)
        return parents[:, by : by + reached], np.arange(self.knots) < reached

    def _topdm(self, snapshot: Snapshot, iterations: int, steps: int, long: int):
        """One control step's search, rolling out ``steps`` steps, ``long`` for the rows looked ahead."""
        c = self.config
        populations = self._initial_populations(snapshot)
        initial_sizes = [len(z) for z, _, _ in populations]
        n_elites = [round(c.elite_frac * size) for size in initial_sizes]
        best_score, best_row, history, stale = -np.inf, None, [], 0
        parents = None  # with tail_frac: the last iteration's rollouts and each row's parent among them
        while True:
            z, previous, has_previous = (np.concatenate(parts) for parts in zip(*populations))
            actions, row_scores, result = self._evaluate(snapshot, z, previous, has_previous, steps, parents)
            success = result.success
            rows = np.arange(len(z))  # the row of z behind each entry of actions, row_scores and success
            ranking = row_scores  # what the elites are chosen by, a score per row of z
            if long > steps:
                sizes = [len(part) for part, _, _ in populations]
                rows, actions, row_scores, success = self._look_ahead(
                    snapshot, z, previous, has_previous, row_scores, sizes, n_elites, long
                )
                ranking = np.full(len(z), -np.inf)  # rows not looked ahead rank below every row that was
                ranking[rows] = row_scores
            best = int(np.argmax(row_scores))
            top = rows[best]
            stale += 1
            if row_scores[best] > best_score:
                best_score, best_row, stale = row_scores[best], (z[top].copy(), actions[best].copy(), success[best]), 0
            history.append(best_score)
            done = len(history)
            falling = self._falling(best_score)
            if c.patience and stale >= c.patience and not falling:
                break
            if c.stop_when_held and best_row is not None and np.all(best_row[2] > 0):
                break
            # the bank extends a plan still improving by one schedule, one falling by persist_draw
            schedules = c.persist_draw if falling else 1 if stale == 0 else 0
            if done >= iterations + (min(self.bank, schedules * iterations) if c.budget_bank else 0):
                break
            offset, refilled, parent_rows = 0, [], []
            for (part_z, part_previous, part_has), initial, n_elite in zip(populations, initial_sizes, n_elites):
                part_scores = ranking[offset : offset + len(part_z)]
                elites = self._elites(part_z, part_scores, n_elite)
                copies = np.resize(elites, c.population_at(initial, done))
                parent_rows.append(offset + copies)
                offset += len(part_z)
                new_z, elite_z = part_z[copies], part_z[elites]
                spread = elite_z.std(axis=0) if c.elite_noise_floor else None
                perturbed = self._perturb(new_z[n_elite:], done, spread=spread)
                new_z[n_elite:] = self._tails_only(new_z[n_elite:], perturbed) if c.tail_frac else perturbed
                if c.elite_mean and len(new_z) > n_elite:  # after the noise: the random stream is unchanged
                    new_z[n_elite] = elite_z.mean(axis=0)
                refilled.append((new_z, part_previous[copies], part_has[copies]))
            populations = refilled
            if c.tail_frac:
                parents = (actions, result, np.concatenate(parent_rows))
        if best_row is None:
            raise RuntimeError("every rollout diverged: the simulation is unstable from this state")
        if c.budget_bank:
            self.bank += iterations - len(history)
        if c.keep_elites:
            self.previous_elites = z[np.argsort(-ranking, kind="stable")[: c.keep_elites]].copy()
        best_z, best_actions, _ = best_row
        return best_actions, best_z, np.array(history)

    def _falling(self, best_score: float) -> bool:
        """Whether a plan's best score so far lies more than ``persist_below`` below the last plan's."""
        below = self.config.persist_below
        return bool(below) and self.previous_score is not None and best_score < self.previous_score - below

    def _elites(self, z: np.ndarray, row_scores: np.ndarray, n_elite: int) -> np.ndarray:
        """The rows of ``z`` kept as elites: the best ``n_elite`` by ``row_scores``, at most
        ``elites_per_first_step`` of them with one first step (config) while other first steps are
        left; if too few are, the best of the rows passed over make up the number."""
        order = np.argsort(-row_scores, kind="stable")
        cap = self.config.elites_per_first_step
        if not cap:
            return order[:n_elite]
        _, first_step = np.unique(z[order, 0], axis=0, return_inverse=True)
        held = np.zeros(first_step.max() + 1, dtype=int)
        under_cap = np.zeros(len(order), dtype=bool)
        for rank, step in enumerate(first_step.ravel()):
            under_cap[rank] = held[step] < cap
            held[step] += under_cap[rank]
        return np.concatenate([order[under_cap], order[~under_cap]])[:n_elite]

    def _look_ahead(self, snapshot, z, previous, has_previous, scores_over_horizon, sizes, n_elites, steps):
        """The rows of ``z`` worth a longer look (each part's best ``2 x elites`` over the horizon),
        rolled out for ``steps``, the horizon and the lookahead: ``(rows, actions, scores, success)``."""
        rows, start = [], 0
        for size, n_elite in zip(sizes, n_elites):
            order = np.argsort(-scores_over_horizon[start : start + size], kind="stable")
            rows.append(start + order[: self.config.looked_ahead(size, n_elite)])
            start += size
        rows = np.concatenate(rows)
        actions, scores, result = self._evaluate(snapshot, z[rows], previous[rows], has_previous[rows], steps)
        return rows, actions, scores, result.success

    def _mppi(self, snapshot: Snapshot, iterations: int):
        c = self.config
        z, previous, has_previous = (np.concatenate(parts) for parts in zip(*self._initial_populations(snapshot)))
        best_score, history, mean = -np.inf, np.empty(iterations), z[0]
        for it in range(iterations):
            _, row_scores, _ = self._evaluate(snapshot, z, previous, has_previous)
            best_score = max(best_score, float(np.max(row_scores)))
            history[it] = best_score
            finite = np.isfinite(row_scores)
            if not finite.any():
                raise RuntimeError("every rollout diverged: the simulation is unstable from this state")
            weights = np.where(finite, portable.exp(c.kappa * (row_scores - np.max(row_scores[finite]))), 0.0)
            mean = np.tensordot(weights / weights.sum(), z, axes=1)
            if it < iterations - 1:
                z = self._perturb(np.broadcast_to(mean, z.shape))
        actions = couple(mean[None], self.previous_action[None], np.array([self.has_previous_action]), c.beta)[0]
        return actions, mean, history
