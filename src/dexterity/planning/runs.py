"""Many planned episodes into one folder: the file each run owns, resuming, local or on Ray.

Every caller that plans more than one episode (``dexterity plan``, the demo, the experiments)
goes through :func:`plan_runs`, so a run's file name, which resuming depends on, has one home:
:func:`run_path`. A finished run's file is a complete demonstration; planning it again loads it
and returns at once, and an interrupted one resumes from the checkpoint its file holds.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from dexterity.cluster import map_runs
from dexterity.data.demonstration import Demonstration
from dexterity.planning.config import PlannerConfig
from dexterity.planning.runner import paper_episode_steps, plan_episode


@dataclass(frozen=True)
class Run:
    """One episode to plan: a task, a planner configuration, a seed and an episode length."""

    env_id: str
    config: PlannerConfig
    seed: int
    episode_steps: int | None = None  # None: the paper's for this task
    attempt: int = 0  # which attempt at this episode: the planner's random stream (runner.plan_episode)

    @property
    def steps(self) -> int:
        return self.episode_steps or paper_episode_steps(self.env_id)

    def path(self, out: str | os.PathLike) -> Path:
        return run_path(out, self.env_id, self.config.name, self.seed, self.attempt)


def run_path(out: str | os.PathLike, env_id: str, config_name: str, seed: int, attempt: int = 0) -> Path:
    """``{out}/{env_id}_{config_name}_seed{seed}.npz``: the run's demonstration and checkpoint; a
    later attempt at the same episode adds ``_attempt{k}``."""
    return Path(out) / f"{env_id}_{config_name}_seed{seed}{f'_attempt{attempt}' if attempt else ''}.npz"


def describe_run(demo: Demonstration, out: str | os.PathLike) -> str:
    """``EggHandOver-v0 quick seed 0: solved, return 25.74 -> runs/egg/...npz``."""
    verdict = "solved" if demo.solved else "not solved"
    name = demo.config.get("name", "custom")
    attempt = demo.config.get("attempt", 0)
    path = run_path(out, demo.env_id, name, demo.seed, attempt)
    which = f" attempt {attempt}" if attempt else ""
    return f"{demo.env_id} {name} seed {demo.seed}{which}: {verdict}, return {sum(demo.rewards):.2f} -> {path}"


def plan_runs(
    runs: Sequence[Run],
    out: str | os.PathLike,
    threads: int = 0,
    progress: bool = True,
    ray: str | None = None,
    describe: Callable[[Demonstration], str] | None = None,
) -> list[Demonstration]:
    """Plan every run into ``out`` (resuming each from its file), one after another or as Ray tasks.

    ``threads`` is the engine's thread count per run (0: all cores; on Ray at least 1, since a
    task owns its CPUs); ``ray`` is a Ray address (``"local"``, ``"auto"``, ``ray://...``) or None
    for this process. Impossible settings are refused before any run starts anywhere.
    """
    out = Path(out)
    for run in runs:
        run.config.check_episode(run.steps)
    out.mkdir(parents=True, exist_ok=True)
    describe = describe or (lambda demo: describe_run(demo, out))
    if ray is not None:
        threads = max(threads, 1)
    jobs = [
        {
            "env_id": run.env_id,
            "config": run.config,
            "seed": run.seed,
            "episode_steps": run.episode_steps,
            "checkpoint": run.path(out),
            "nthread": threads,
            "progress": progress and ray is None,  # on Ray, one bar over the runs instead
            "attempt": run.attempt,
        }
        for run in runs
    ]
    return map_runs(plan_episode, jobs, threads, ray, describe, desc=f"{len(jobs)} episodes", progress=progress)
