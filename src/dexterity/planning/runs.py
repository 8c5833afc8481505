"""Many planned episodes into one folder: the file each run owns, resuming, local or on Ray.

Every caller that plans more than one episode (``dexterity plan``, the demo, the experiments)
goes through :func:`plan_runs` or :func:`plan_episodes`, so a run's file name, which resuming
depends on, has one home: :func:`run_path`. A finished run's file is a complete demonstration;
planning it again loads it and returns at once, and an interrupted one resumes from the checkpoint
its file holds.

Random restarts (:attr:`Run.attempts`): an episode that ends unsolved is planned again from the
same reset with another random stream of the planner, until an attempt solves it or the attempts
run out. Trajectory optimisers restart so because whether a plan finds the throw depends far more on
its samples than on how many there are; a demonstration needs one attempt that works, and the
price, every attempt's simulated steps, is counted (:class:`Attempts`). Attempt 0 is the run
planned without restarts, file and all, so restarts extend finished experiments instead of
repeating them. With :attr:`Run.restart_tail` the later attempts are branches: each takes attempt
0's record up to its last ``restart_tail`` steps and plans only those again
(:mod:`dexterity.planning.branch`), at that fraction of an attempt's price.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from dexterity.cluster import map_runs
from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.planning.config import PlannerConfig
from dexterity.planning.experience import Experience
from dexterity.planning.runner import paper_episode_steps, plan_episode, run_experience


@dataclass(frozen=True)
class Run:
    """One episode to plan: a task, a planner configuration, a seed and an episode length."""

    env_id: str
    config: PlannerConfig
    seed: int
    episode_steps: int | None = None  # None: the paper's for this task
    attempt: int = 0  # which attempt at this episode: the planner's random stream (runner.plan_episode)
    attempts: int = 1  # the most attempts plan_episodes makes at it (random restarts), from attempt 0
    restart_tail: int = 0  # a later attempt replans only the episode's last this many steps; 0: all of it

    def __post_init__(self) -> None:
        if self.attempt < 0 or self.attempts < 1:
            raise ValueError(f"a run needs attempt >= 0 and attempts >= 1, got {self.attempt} and {self.attempts}")
        if self.attempts > 1 and self.attempt:
            raise ValueError(f"restarts begin at attempt 0, not {self.attempt}")
        tail = self.restart_tail
        if isinstance(tail, bool) or not isinstance(tail, int) or tail and not 0 < tail < self.steps:
            raise ValueError(
                f"restart_tail must be a whole number of steps inside the {self.steps}-step episode, got {tail!r}"
            )
        if tail and self.attempts == 1 and not self.attempt:
            raise ValueError(f"restart_tail={tail} branches later attempts, and this run allows none (attempts 1)")

    @property
    def shares(self) -> float:
        """How many whole attempts' worth of steps the episode's attempts may cost: one for each
        attempt, or with branches one for the first and each branch its fraction of the episode."""
        return 1 + (self.attempts - 1) * (self.restart_tail / self.steps if self.restart_tail else 1)

    @property
    def restart_step(self) -> int:
        """The step a later attempt plans from: 0 (the reset), or the first of the last ``restart_tail``."""
        return self.steps - self.restart_tail if self.restart_tail and self.attempt else 0

    def attempt_runs(self) -> list[Run]:
        """The run of each attempt, in order, each a single attempt with its own file."""
        if self.attempts == 1:
            return [self]
        first = dataclasses.replace(self, attempts=1, restart_tail=0)  # the run planned without restarts
        return [first, *(dataclasses.replace(self, attempt=k, attempts=1) for k in range(1, self.attempts))]

    @property
    def steps(self) -> int:
        return self.episode_steps or paper_episode_steps(self.env_id)

    def path(self, out: str | os.PathLike) -> Path:
        return run_path(out, self.env_id, self.config.name, self.seed, self.attempt, self.restart_step)


def run_path(
    out: str | os.PathLike, env_id: str, config_name: str, seed: int, attempt: int = 0, restart_step: int = 0
) -> Path:
    """``{out}/{env_id}_{config_name}_seed{seed}.npz``: the run's demonstration and checkpoint; a
    later attempt at the same episode adds ``_attempt{k}``, a branch from step s ``_from{s}_attempt{k}``."""
    branch = f"_from{restart_step}" if restart_step else ""
    return Path(out) / f"{env_id}_{config_name}_seed{seed}{branch}{f'_attempt{attempt}' if attempt else ''}.npz"


def describe_run(demo: Demonstration, out: str | os.PathLike) -> str:
    """``EggHandOver-v0 quick seed 0: solved, return 25.74 -> runs/egg/...npz``."""
    verdict = "solved" if demo.solved else "not solved"
    name = demo.config.get("name", "custom")
    attempt = demo.config.get("attempt", 0)
    path = run_path(out, demo.env_id, name, demo.seed, attempt, demo.config.get("restart_step", 0))
    which = f" attempt {attempt}" if attempt else ""
    return f"{demo.env_id} {name} seed {demo.seed}{which}: {verdict}, return {sum(demo.rewards):.2f} -> {path}"


@dataclass(frozen=True)
class Attempts:
    """The attempts planned at one episode, in order: they stop at the first that solves it at the
    last step, or after ``limit``."""

    demos: tuple[Demonstration, ...]
    limit: int

    @property
    def solved(self) -> bool:
        return any(demo.solved for demo in self.demos)

    @property
    def chosen(self) -> Demonstration:
        """The demonstration kept: the attempt that solved the episode, else the one of highest return."""
        return next((d for d in self.demos if d.solved), None) or max(self.demos, key=lambda d: sum(d.rewards))

    @property
    def sim_steps(self) -> int:
        """Environment steps simulated by every attempt planned: what the kept demonstration cost. A
        branch's steps before its branch step are its first attempt's, counted once."""
        return sum(int(sum(demo.plan_sim_steps[_own_from(demo) :])) for demo in self.demos)

    @property
    def seconds(self) -> float:
        return sum(float(sum(demo.plan_seconds[_own_from(demo) :])) for demo in self.demos)


def _own_from(demo: Demonstration) -> int:
    """The first step an attempt planned itself: its branch step, or 0."""
    return int(demo.config.get("restart_step", 0))


def describe_attempts(episode: Attempts, out: str | os.PathLike) -> str:
    """:func:`describe_run` of the kept attempt, with what the attempts cost when there were restarts."""
    line = describe_run(episode.chosen, out)
    if episode.limit == 1:
        return line
    planned, steps = len(episode.demos), episode.sim_steps / 1e6
    return f"{line} (attempt {planned} of at most {episode.limit}, {steps:.2f}M steps in all)"


def plan_attempts(
    run: Run, out: str | os.PathLike, nthread: int = 0, progress: bool = True, experience: Experience | None = None
) -> Attempts:
    """Plan one episode's attempts into ``out`` one after another (each resuming from its file) until
    one solves it: one job, since whether attempt k is needed depends on attempt k - 1. ``experience``
    is the run's (:func:`~dexterity.planning.runner.run_experience`), or None to read it where the job runs."""

    def planned(one: Run, first: Demonstration | None) -> Demonstration:
        return plan_episode(
            one.env_id,
            one.config,
            one.seed,
            one.episode_steps,
            one.path(out),
            nthread,
            progress,
            one.attempt,
            first,
            one.restart_step,
            experience,
        )

    return _attempts(run, planned)


def read_attempts(run: Run, out: str | os.PathLike) -> Attempts | None:
    """A run's attempts as its files in ``out`` hold them, read once; None until they are all finished
    (one unplanned or unfinished where an earlier attempt left the episode unsolved)."""

    def finished(one: Run, first: Demonstration | None) -> Demonstration | None:
        path = one.path(out)
        demo = load_demonstration(path) if path.is_file() else None
        return demo if demo is not None and demo.steps == one.steps else None

    return _attempts(run, finished)


def _attempts(run: Run, attempt: Callable[[Run, Demonstration | None], Demonstration | None]) -> Attempts | None:
    """``attempt`` of each of the run's attempts in order (with the first's demonstration, which a
    branch continues), up to the first that solves the episode; None as soon as one gives None."""
    demos: list[Demonstration] = []
    for one in run.attempt_runs():
        demo = attempt(one, demos[0] if demos else None)
        if demo is None:
            return None
        demos.append(demo)
        if demo.solved:
            break
    return Attempts(tuple(demos), run.attempts)


def plan_episodes(
    runs: Sequence[Run],
    out: str | os.PathLike,
    threads: int = 0,
    progress: bool = True,
    ray: str | None = None,
    describe: Callable[[Attempts], str] | None = None,
) -> list[Attempts]:
    """Plan every run into ``out`` (resuming each from its files), one after another or as Ray tasks;
    a run with restarts is one job of all its attempts.

    ``threads`` is the engine's thread count per run (0: all cores; on Ray at least 1, since a
    task owns its CPUs); ``ray`` is a Ray address (``"local"``, ``"auto"``, ``ray://...``) or None
    for this process. Impossible settings are refused before any run starts anywhere.
    """
    out = Path(out)
    for run in runs:
        run.config.check_episode(run.steps)
    out.mkdir(parents=True, exist_ok=True)
    describe = describe or (lambda episode: describe_attempts(episode, out))
    if ray is not None:
        threads = max(threads, 1)
    # read here, once a set and task, and sent with each job, so a worker needs no experience file of its own
    wanted = {(run.env_id, run.config.experience) for run in runs if run.config.experience}
    experiences = {key: run_experience(*key) for key in wanted}
    # on Ray, one bar over the runs instead of one per run
    jobs = [
        {
            "run": run,
            "out": out,
            "nthread": threads,
            "progress": progress and ray is None,
            "experience": experiences.get((run.env_id, run.config.experience)),
        }
        for run in runs
    ]
    return map_runs(plan_attempts, jobs, threads, ray, describe, desc=f"{len(jobs)} episodes", progress=progress)


def plan_runs(
    runs: Sequence[Run],
    out: str | os.PathLike,
    threads: int = 0,
    progress: bool = True,
    ray: str | None = None,
    describe: Callable[[Demonstration], str] | None = None,
) -> list[Demonstration]:
    """:func:`plan_episodes`, returning each run's demonstration (the kept attempt's, with restarts)."""
    kept = None if describe is None else lambda episode: describe(episode.chosen)
    episodes = plan_episodes(runs, out, threads, progress, ray, kept)
    return [episode.chosen for episode in episodes]
