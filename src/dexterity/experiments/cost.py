"""What an experiment will cost before it runs: every run's steps, and the hours they take here.

A user choosing ``--budget`` wants to know whether the answer is minutes or weeks. The steps are
exact (the same run lists the experiments plan and train, at their nominal cost: an adaptive
planner may stop early and simulate less). The hours divide them by rates measured on this machine:
the rollout engine's simulated steps per second on one thread, taken now for each task (a few
hundred rollouts from a reset, so the contacts of later states make a real episode somewhat slower),
and training steps per second from the TD3 benchmark's file where a checkout has one.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.experiments.budget import planner_runs, rl_steps
from dexterity.planning.runner import paper_episode_steps


@dataclass(frozen=True)
class Cost:
    """Runs of one method on one task and what each costs: simulated steps (``plan``) or
    environment steps of training (``train``)."""

    env_id: str
    method: str
    kind: str
    runs: int
    steps_per_run: int

    @property
    def steps(self) -> int:
        return self.runs * self.steps_per_run


def experiment_costs(
    name: str,
    budget: float,
    seeds: int,
    rl_budget: float | None = None,
    topdm_preset: str | None = None,
    overrides: dict[str, object] | None = None,
    episode_steps: int | None = None,
) -> list[Cost]:
    """The runs ``dexterity experiment NAME`` would plan and train, grouped by task and method."""
    from dexterity.experiments import penspin
    from dexterity.experiments.figures import experiment

    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    rl_budget = budget if rl_budget is None else rl_budget
    if name in ("penspin", "action-coupling"):
        tasks, planners = (penspin.ENV_ID,), penspin.PLANNERS if name == "penspin" else ()
        learners = penspin.FIGURE_5_LEARNERS if name == "penspin" else penspin.APPENDIX_B_LEARNERS
    else:
        spec = experiment(name)
        tasks, planners, learners = spec.tasks, spec.planners, spec.learners
    costs: dict[tuple[str, str, str], list[int]] = {}
    for method, run in planner_runs(tasks, planners, budget, seeds, topdm_preset, overrides, episode_steps):
        steps = episode_steps or paper_episode_steps(run.env_id)
        costs.setdefault((run.env_id, method, "plan"), []).append(run.config.nominal_sim_steps(steps))
    for env_id in tasks:
        for method in learners:
            costs[(env_id, method, "train")] = [rl_steps(rl_budget)] * seeds
    return [Cost(env_id, method, kind, len(steps), steps[0]) for (env_id, method, kind), steps in costs.items()]


def simulation_rate(env_id: str, rows: int = 64, horizon: int = 5, seconds: float = 0.5) -> float:
    """Simulated environment steps per second of the rollout engine on one thread, from a reset."""
    from dexterity.envs.registry import make_planning_env
    from dexterity.sim.rollout import RolloutEngine

    env = make_planning_env(env_id)
    env.reset(seed=0)
    snapshot = env.get_state()
    actions = np.random.default_rng(0).uniform(-1, 1, (rows, horizon, env.action_space.shape[0]))
    done, begin = 0, time.perf_counter()
    with RolloutEngine(env.task, chunk=rows, nthread=1) as engine:
        while time.perf_counter() - begin < seconds or done == 0:
            engine.rollout(snapshot, actions)
            done += rows * horizon
    env.close()
    return done / (time.perf_counter() - begin)


def training_rate(results: str | os.PathLike | None = None) -> float | None:
    """Training environment steps per second from ``benchmarks/results/td3.json`` (the checkout's,
    by default), or None where there is none."""
    path = Path(results) if results is not None else Path(__file__).parents[3] / "benchmarks/results/td3.json"
    try:
        return float(json.loads(path.read_text())["rates"]["learning_env_steps_per_second"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def format_costs(costs: Sequence[Cost], cores: int, plan_rates: dict[str, float], train_rate: float | None) -> str:
    """A row per task and method with its hours on one core, and the wall time on ``cores``.

    Runs are spread one per core and one run is not split, so the wall time is at least the total
    over the cores and at least the longest single run (a 10M-step TD3 run is a day on any cluster).
    """
    from dexterity.evaluation import columns

    rows, plan_hours, train_hours, longest = [], 0.0, 0.0, 0.0
    for c in costs:
        rate = plan_rates.get(c.env_id) if c.kind == "plan" else train_rate
        hours = None if rate is None else c.steps / rate / 3600
        if hours is not None:
            longest = max(longest, hours / c.runs)
        if hours is not None and c.kind == "plan":
            plan_hours += hours
        elif hours is not None:
            train_hours += hours
        rows.append(
            [c.env_id, c.method, c.kind, str(c.runs), f"{c.steps_per_run:,}", f"{c.steps:,}",
             "?" if hours is None else f"{hours:.2f}"]
        )  # fmt: skip
    table = columns(["task", "method", "kind", "runs", "steps/run", "steps", "h (1 core)"], rows)
    total = plan_hours + train_hours
    lines = [
        table,
        "",
        f"planning: {plan_hours:.1f} core-hours at the engine's rate measured now on one thread, per task",
        "training: "
        + (
            f"{train_hours:.1f} core-hours at {train_rate:.0f} steps/s (benchmarks/results/td3.json)"
            if train_rate
            else "no training rate on this machine (make bench writes one)"
        ),  # fmt: skip
        f"about {max(total / cores, longest):.1f} h on {cores} cores, runs spread one per core (--ray);"
        f" the longest run alone takes {longest:.1f} h",
    ]
    return "\n".join(lines)
