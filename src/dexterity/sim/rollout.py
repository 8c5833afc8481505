"""Batched rollouts of environment steps on all cores, through ``mujoco.batch``.

The planner's hot path: one snapshot, ``N`` action sequences of ``tau`` environment steps,
and per step the reward and success of every row from the task's own vectorised read-outs.
Physics runs in MuJoCo's C thread pool with the GIL released, 20 substeps per call; Python
works once per environment step for a whole chunk of rows. Results equal a sequential
``env.step`` loop bit for bit, at any thread count.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import mujoco
import mujoco.batch
import numpy as np

from dexterity.sim.state import Snapshot, state_size

_MJ_WARNING_NUMBER = 1  # batch.warning is (nsim, mjNWARNING, [lastinfo, number])


class RolloutTask(Protocol):
    """What the engine needs of a task (:class:`dexterity.envs.Task` and the Humanoid task).

    ``fields`` are the MjData fields ``outcome`` reads after each environment step, as MuJoCo
    leaves them after ``mj_step`` (derived fields one substep behind the state);
    ``fields_before`` those it also needs from before the step (at a rollout's first step, from
    the snapshot after ``mj_forward``).
    """

    model: mujoco.MjModel
    goal_size: int
    n_substeps: int
    fields: tuple[str, ...]
    fields_before: tuple[str, ...]

    def controls(self, actions: np.ndarray) -> np.ndarray: ...

    def outcome(
        self, now: Mapping[str, np.ndarray], before: Mapping[str, np.ndarray], goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(reward, success, terminated)`` of each row's step."""
        ...

    # optional: ``residual(now, goal)``, each row's distance from success (goal-pose tasks only),
    # which the engine evaluates only when a rollout asks for residuals


@dataclass(frozen=True)
class RolloutResult:
    """Per row and environment step: ``rewards``/``success``/``terminated`` ``(N, tau)``; ``diverged (N,)``.

    A diverged row (MuJoCo warned of bad accelerations and reset it, or its state went
    non-finite) has rewards that mean nothing from the step it diverged on; planners must never
    pick it. ``states (N, tau, nstate)`` holds the integration state after every step, when asked.
    """

    rewards: np.ndarray
    success: np.ndarray
    terminated: np.ndarray
    diverged: np.ndarray
    states: np.ndarray | None = None
    residuals: np.ndarray | None = None


class RolloutEngine:
    """A thread pool of ``chunk`` simulations of one task, reused across calls.

    Use it as a context manager or call :meth:`close`; rows beyond ``chunk`` are run in
    successive chunks, so memory stays bounded for any ``N``.
    """

    def __init__(self, task: RolloutTask, chunk: int = 1024, nthread: int = 0) -> None:
        if chunk < 1:
            raise ValueError(f"chunk must be at least 1, got {chunk}")
        if nthread < 0:
            raise ValueError(f"nthread must be 0 (all cores) or positive, got {nthread}")
        self.task = task
        self.chunk = chunk
        self._batch = mujoco.batch.Batch(task.model, chunk, nthread)
        self._ctrl = self._batch.bind("ctrl")
        self._fields = {name: self._batch.bind(name) for name in {*task.fields, *task.fields_before, "qpos", "qvel"}}
        self.steps_simulated = 0  # environment steps, all rows, over the engine's lifetime

    @property
    def nthread(self) -> int:
        return self._batch.nthread

    def __enter__(self) -> RolloutEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._batch = None  # type: ignore[assignment]

    def rollout(
        self,
        snapshot: Snapshot,
        actions: np.ndarray,
        record_states: bool = False,
        residuals: bool = False,
        starts: np.ndarray | None = None,
        start_steps: np.ndarray | None = None,
    ) -> RolloutResult:
        """Run every row of ``actions (N, tau, nu)`` (environment actions) from ``snapshot``.

        With ``starts (N, nstate)`` and ``start_steps (N,)``, row ``i`` is simulated only from step
        ``start_steps[i]`` on, from the integration state ``starts[i]`` (the state an earlier rollout
        recorded after step ``start_steps[i] - 1`` of the same actions): its steps are then those of
        the whole rollout bit for bit, and only they are simulated and counted. Its results before
        that step are NaN (rewards, residuals, states) and false: the caller holds them.
        """
        actions = self._checked(snapshot, actions)
        begins = self._checked_starts(starts, start_steps, actions.shape[:2])
        if residuals and not hasattr(self.task, "residual"):
            raise ValueError(f"{type(self.task).__name__} defines no residual: plan it with residual_weight 0")
        n, tau, _ = actions.shape
        keys = ("rewards", "success", "terminated", "residuals") if residuals else ("rewards", "success", "terminated")
        out = {key: np.empty((n, tau)) for key in keys}
        diverged = np.zeros(n, dtype=bool)
        states = np.empty((n, tau, state_size(self.task.model))) if record_states else None
        for start in range(0, n, self.chunk):
            rows = slice(start, min(start + self.chunk, n))
            chunk_out = {key: value[rows] for key, value in out.items()}
            chunk_states = None if states is None else states[rows]
            chunk_starts = None if begins is None else (starts[rows], begins[rows])
            self._run_chunk(snapshot, actions[rows], chunk_out, diverged[rows], chunk_states, chunk_starts)
        if begins is None:
            self.steps_simulated += n * tau
        else:
            self.steps_simulated += int((tau - begins).sum())
            before = np.arange(tau)[None] < begins[:, None]
            for key, value in out.items():
                value[before] = 0.0 if key in ("success", "terminated") else np.nan
            if states is not None:
                states[before] = np.nan
        return RolloutResult(
            out["rewards"], out["success"], out["terminated"] > 0, diverged, states, out.get("residuals")
        )

    def _run_chunk(self, snapshot, actions, out, diverged, states, starts=None) -> None:
        batch, m, task = self._batch, len(actions), self.task
        ids = None if m == self.chunk else np.arange(m)
        batch.state[:m] = snapshot.state if starts is None else starts[0]
        goal = snapshot.goal if snapshot.goal.size else None
        if task.fields_before:
            batch.forward(ids)  # derived fields at the snapshot, as set_state leaves them
        before = {name: self._fields[name][:m].copy() for name in task.fields_before}
        for step in range(actions.shape[1]):
            stepped = ids
            if starts is not None:  # only the rows begun by this step (the rest keep their start state)
                begun = starts[1] <= step
                if not begun.any():
                    continue
                stepped = stepped if begun.all() else np.flatnonzero(begun)
            warnings = batch.warning[:m, :, _MJ_WARNING_NUMBER].sum(axis=1)
            self._ctrl[:m] = task.controls(actions[:, step])
            try:
                batch.step(stepped, nstep=task.n_substeps)
            except mujoco.batch.SimulationError as error:
                diverged[error.ids] = True
            now = {name: field[:m] for name, field in self._fields.items()}
            reward, success, terminated = task.outcome(now, before, goal)
            out["rewards"][:, step], out["success"][:, step], out["terminated"][:, step] = reward, success, terminated
            if "residuals" in out:
                out["residuals"][:, step] = task.residual(now, goal)
            before = {name: now[name].copy() for name in task.fields_before}
            diverged |= batch.warning[:m, :, _MJ_WARNING_NUMBER].sum(axis=1) > warnings
            diverged |= ~(np.isfinite(now["qpos"]).all(axis=1) & np.isfinite(now["qvel"]).all(axis=1))
            if states is not None:
                states[:, step] = batch.state[:m]

    def _checked_starts(self, starts, start_steps, shape: tuple[int, int]) -> np.ndarray | None:
        """``start_steps`` as integers, after checking both against ``(N, tau)``; None if not given."""
        if starts is None and start_steps is None:
            return None
        if starts is None or start_steps is None:
            raise ValueError("starts and start_steps go together: each row's state and the step it starts at")
        if self.task.fields_before:
            raise ValueError(
                f"{type(self.task).__name__} reads {', '.join(self.task.fields_before)} from before each step,"
                " which a stored state does not hold: its rollouts cannot start part-way"
            )
        n, tau = shape
        nstate = state_size(self.task.model)
        if np.shape(starts) != (n, nstate):
            raise ValueError(f"starts must be (N, {nstate}) for {n} rows, got shape {np.shape(starts)}")
        begins = np.asarray(start_steps)
        if begins.shape != (n,) or not np.issubdtype(begins.dtype, np.integer):
            raise ValueError(f"start_steps must be {n} integers, got {begins.dtype} of shape {begins.shape}")
        if np.any(begins < 0) or np.any(begins > tau):
            raise ValueError(f"start_steps must lie in [0, {tau}], got {begins.min()}..{begins.max()}")
        if not np.isfinite(starts).all():
            raise ValueError("starts hold NaN or inf")
        return begins

    def _checked(self, snapshot: Snapshot, actions: np.ndarray) -> np.ndarray:
        actions = np.asarray(actions, dtype=np.float64)
        nu = self.task.model.nu
        if actions.ndim != 3 or actions.shape[2] != nu:
            raise ValueError(f"actions must be (N, tau, {nu}), got shape {actions.shape}")
        if snapshot.state.shape != (state_size(self.task.model),):
            raise ValueError(
                f"snapshot state has {snapshot.state.size} numbers, this task's model needs"
                f" {state_size(self.task.model)}; it comes from another environment"
            )
        if snapshot.goal.size != self.task.goal_size:
            raise ValueError(f"snapshot goal has {snapshot.goal.size} numbers, this task's goal {self.task.goal_size}")
        if not np.isfinite(actions).all():
            raise ValueError("actions hold NaN or inf")
        return actions
