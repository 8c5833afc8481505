"""A later attempt that begins part-way through the first: branch restarts.

Most unsolved episodes fail at their end, with the object already in the goal's hand but not yet
turned or placed, and whether those last steps succeed depends on the planner's samples: planned
again from the same state with another random stream, 4 of 7 unsolved EggHandOver episodes ended
solved (``results/tail/``). Planning only those steps again costs a fraction of planning the whole
episode again, so a branch takes the first attempt's record up to its branch step and plans the
rest itself. A finished file keeps no planner state, so the branch's planner is warm-started from
the actions the first attempt executed, uncoupled into the planner's means (:func:`warm_start`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from dexterity.data.demonstration import Demonstration, DemonstrationError
from dexterity.planning.config import PlannerConfig
from dexterity.sim.state import Snapshot

if TYPE_CHECKING:
    from dexterity.planning.planner import Planner

BRANCH_KEYS = ("attempt", "restart_step")
"""The configuration record's keys that tell a branch from the attempt it branches off."""


def warm_start(demo: Demonstration, config: PlannerConfig, start: int) -> np.ndarray | None:
    """The means of the plan the episode executed from step ``start - 1`` on, what a planner at
    ``start`` carries over: the recorded actions uncoupled, ``mu_s = (a_s - (1 - beta) a_{s-1}) / beta``,
    held at the last one past the episode's end. None where there is nothing to carry (no carry-over,
    spline knots, or no action before ``start - 1``), and the planner then starts from fresh noise."""
    if not config.carry_over or config.knots or start < 2:
        return None
    actions = np.asarray(demo.actions, dtype=np.float64)
    length = config.horizon + config.lookahead
    executed = actions[start - 1 : start - 1 + length]
    means = (executed - (1.0 - config.beta) * actions[start - 2 : start - 2 + len(executed)]) / config.beta
    held = np.broadcast_to(actions[-1], (length - len(means), actions.shape[1]))  # mu = a holds a constant
    return np.clip(np.concatenate([means, held]), -1.0, 1.0)


def branch_record(fresh: Demonstration, first: Demonstration, step: int) -> Demonstration:
    """``fresh`` (a branch's empty demonstration) holding ``first``'s record of the steps before ``step``.

    ``first`` must be the same episode (task, seed, reset, goal) planned by the same configuration,
    and have planned past ``step``; anything else would splice two episodes into one file.
    """
    problems = [name for name in ("env_id", "seed") if getattr(first, name) != getattr(fresh, name)]
    if not first.starts_like(fresh):
        problems.append("reset")
    if _without_branch(first.config) != _without_branch(fresh.config):
        problems.append("planner configuration")
    if problems:
        raise DemonstrationError(
            f"a branch must continue its own episode: the first attempt's {', '.join(problems)} differ"
        )
    if not 0 < step < first.steps:
        raise ValueError(f"a branch step must lie inside the first attempt's {first.steps} steps, got {step}")
    lists = [f.name for f in dataclasses.fields(Demonstration) if f.default_factory is list]
    taken = {name: list(getattr(first, name)[:step]) for name in lists}
    return dataclasses.replace(fresh, versions=first.versions, **taken)


def start_branch(env, planner: Planner, first: Demonstration, step: int) -> None:
    """Put ``env`` in the state ``first`` left after step ``step - 1`` and warm-start ``planner`` from
    its executed actions, keeping the planner's own random stream (the branch's)."""
    env.set_state(Snapshot(first.states[step - 1], first.goal, step))
    best = warm_start(first, planner.config, step)
    planner.load_state_dict(
        {
            "previous_best": best,
            "previous_elites": best[None] if planner.config.keep_elites and best is not None else None,
            "previous_action": first.actions[step - 1],
            "has_previous_action": True,
            "bank": 0,
            "rng": planner.rng.bit_generator.state,
        }
    )


def _without_branch(config: dict) -> dict:
    return {key: value for key, value in config.items() if key not in BRANCH_KEYS}
