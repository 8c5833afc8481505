"""Compute against success: planners scaled to a few budgets of simulated steps per episode.

Each method is a planner preset scaled to each budget by its population
(:func:`~dexterity.planning.config.scaled_to_budget`), planned on each task and seed as one run
of :func:`~dexterity.planning.runs.plan_episodes`, so an interrupted experiment resumes where it
stopped and a finished run is never planned twice. A method with restarts (``icem+attempts=4``)
splits its budget between its attempts: ``icem+attempts=4`` at 2M plans ``icem@0.5M`` up to four
times, its first attempt the very run of ``icem`` at 0.5M. The summary groups runs by task, method and
budget; the figure puts success rate and mean sum of rewards against the simulated environment
steps each episode actually used (log scale), with the authors' published point beside them.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import re
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.evaluation import columns
from dexterity.experiments.reference import AUTHORS
from dexterity.files import atomic_write_json
from dexterity.overrides import parse_preset_spec
from dexterity.planning.config import budget_label, preset, scaled_to_budget
from dexterity.planning.runner import paper_episode_steps
from dexterity.planning.runs import Attempts, Run, plan_episodes, read_attempts
from dexterity.provenance import library_versions, machine

DEVELOPMENT_TASKS = ("EggHandOver-v0", "PenHandOver-v0", "EggCatchUnderarm-v0")
GENERALISATION_TASKS = (
    "BlockHandOver-v0",
    "EggCatchOverarm-v0",
    "TwoEggCatchUnderArm-v0",
    "HandManipulateBlockFullPaper-v0",
    "HandManipulatePenFullPaper-v0",
)
"""Reported only, never tuned on: the chosen preset runs on them unchanged (75-step episodes for
the last two)."""
GOAL_EPISODE_STEPS = 50  # the goal's budgets are per 50-step episode
BUDGETS = (0.25e6, 0.5e6, 1e6, 2e6)
METHODS = ("quick", "paper", "adaptive", "icem")
TWO_HAND_TRAJECTORIES = 300  # the authors' published two-hand set: 50 + 54 + 50 + 66 + 50 + 30 files


@dataclass(frozen=True)
class Point:
    """One method at one budget on one task, over its seeds."""

    env_id: str
    method: str
    budget: float
    seeds: list[int]
    solved: list[bool]
    returns: list[float]
    sim_steps: list[int]
    seconds: list[float]
    phases: list[dict[str, float | str | None]] = dataclasses.field(default_factory=list)
    attempts: list[int] = dataclasses.field(default_factory=list)
    """Attempts planned at each seed's episode (1 without restarts; the last one solved it if any did)."""

    def __post_init__(self) -> None:
        if not self.attempts:  # a summary written before restarts: one attempt each
            object.__setattr__(self, "attempts", [1] * len(self.seeds))

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.solved))

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def success_interval(self) -> tuple[float, float]:
        """95% Wilson interval of the success rate: what its seeds can and cannot rule out."""
        return wilson_interval(sum(self.solved), len(self.solved))

    def meets_goal(self) -> bool | None:
        """The planning issue's goal: the authors' success rate within 10 points and at least 80% of
        their mean sum of rewards, simulating no more than :func:`goal_sim_steps` per episode. None
        where it cannot be judged: the authors published nothing for the task, or fewer than
        :data:`GOAL_MIN_SEEDS` seeds were run (a rate is measured over seeds, not claimed from a few)."""
        if len(self.solved) < GOAL_MIN_SEEDS:
            return None
        reference = AUTHORS.get(self.env_id)
        if reference is None:
            return None
        return bool(
            np.mean(self.sim_steps) <= goal_sim_steps(self.env_id)
            and self.success_rate >= reference.success_rate - GOAL_RATE_GAP
            and self.mean_return >= GOAL_RETURN_SHARE * reference.mean_return
        )


GOAL_RATE_GAP = 0.10
GOAL_RETURN_SHARE = 0.8
GOAL_MIN_SEEDS = 10  # the confirmation: at least 10 seeds of each development task
GOAL_SIM_STEPS = 2e6  # per 50-step episode: 1/20 of the authors'


def goal_sim_steps(env_id: str) -> float:
    """The goal's budget for one of ``env_id``'s episodes: :data:`GOAL_SIM_STEPS` per 50 control
    steps, so the 75-step in-hand tasks may simulate 3M."""
    return GOAL_SIM_STEPS * paper_episode_steps(env_id) / GOAL_EPISODE_STEPS


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate (written out: scipy for one formula is not
    worth a dependency). Unlike the normal approximation it stays inside [0, 1] and is not empty
    at 0 or n successes, which is where few-seed results sit."""
    if trials < 1:
        raise ValueError(f"a rate needs at least one trial, got {trials}")
    rate = successes / trials
    scale = 1 + z**2 / trials
    centre = (rate + z**2 / (2 * trials)) / scale
    half = z * np.sqrt(rate * (1 - rate) / trials + z**2 / (4 * trials**2)) / scale
    return float(max(centre - half, 0.0)), float(min(centre + half, 1.0))


def frontier_runs(
    tasks: Sequence[str],
    methods: Sequence[str],
    budgets: Sequence[float],
    seeds: Sequence[int],
    overrides: dict[str, object] | None = None,
    episode_steps: int | None = None,
    per_50_steps: bool = False,
) -> list[tuple[Run, str, float]]:
    """Every (run, method, episode budget): budgets outermost so the cheap points finish first,
    then methods, then seeds, tasks innermost, so an experiment stopped part way has planned the
    same seeds on every task (a confirmation cut short is still balanced).

    A method is a preset name, or a preset with overrides spelt as run names spell them
    (``spline+patience=2``); ``overrides`` apply to every method. ``attempts=N`` among them is not a
    planner setting but the most attempts at each episode (:attr:`Run.attempts`), each planned with
    the budget divided by N; their files are the single attempts'. With ``per_50_steps`` a budget
    is per 50 control steps, as the goal states it: a 75-step task's episode gets 1.5 times as
    many, so every task plans with the same population per step (the preset unchanged) rather
    than a thinner one on the longer episodes. A branch replans as many steps on every task, so
    there the first attempt gets what a 50-step episode's would, scaled to its length, and the
    branches of a 75-step episode cost a smaller share of its budget.
    """
    runs = []
    for budget in budgets:
        for method in methods:
            name, own = parse_preset_spec(method)
            settings = {**own, **(overrides or {})}
            attempts = attempts_of(method, settings.pop("attempts", 1))
            tail = settings.pop("restart_tail", 0)
            base = preset(name, **settings)
            shape = {
                env_id: Run(env_id, base, 0, episode_steps, attempts=attempts, restart_tail=tail) for env_id in tasks
            }
            steps = {env_id: run.steps for env_id, run in shape.items()}
            episode_budget = {
                env_id: budget * steps[env_id] / GOAL_EPISODE_STEPS if per_50_steps else budget for env_id in tasks
            }
            # per 50 steps, every task's first attempt plans as a 50-step episode's would, step for step
            shares = {
                env_id: dataclasses.replace(run, episode_steps=GOAL_EPISODE_STEPS).shares
                if per_50_steps
                else run.shares
                for env_id, run in shape.items()
            }
            configs = {
                env_id: scaled_to_budget(base, episode_budget[env_id] / shares[env_id], steps[env_id])
                for env_id in tasks
            }
            runs.extend(
                (
                    Run(env_id, configs[env_id], seed, episode_steps, attempts=attempts, restart_tail=tail),
                    method,
                    episode_budget[env_id],
                )
                for seed in seeds
                for env_id in tasks
            )
    return runs


def run_frontier(
    out: str | os.PathLike,
    tasks: Sequence[str] = DEVELOPMENT_TASKS,
    methods: Sequence[str] = METHODS,
    budgets: Sequence[float] = BUDGETS,
    seeds: Sequence[int] = (0, 1, 2),
    threads: int = 1,
    ray: str | None = None,
    progress: bool = True,
    overrides: dict[str, object] | None = None,
    episode_steps: int | None = None,
    plan: bool = True,
    per_50_steps: bool = False,
) -> list[Point]:
    """Plan every point (resuming), then write ``summary.json`` and ``frontier.png`` into ``out``.

    With ``plan=False`` nothing is planned: the summary and figure hold the runs finished so far
    (an interrupted experiment's state, to look at while the rest waits). The folder's summary
    accumulates: points of other tasks, methods or budgets summarised there before are kept, so
    screening one more method beside a confirmation does not drop the confirmation, and so are the
    runs finished by a call interrupted before it summarised them; the points summarised now replace
    their earlier selves. The returned points are this call's.
    """
    out = Path(out)
    planned = frontier_runs(tasks, methods, budgets, seeds, overrides, episode_steps, per_50_steps)
    if not plan:
        return _summarise_finished(out, [(item, read_attempts(item[0], out)) for item in planned], merge=True)
    episodes = plan_episodes([run for run, _, _ in planned], out, threads, progress, ray)
    points = summarise_points(episodes, [(method, budget) for _, method, budget in planned])
    _write(out, merged_points(merged_points(read_points(out), _unsummarised(out, planned)), points))
    return points


def _unsummarised(out: Path, planned: list[tuple[Run, str, float]]) -> list[Point]:
    """The points of the finished frontier runs in ``out`` other than ``planned``: runs that an
    interrupted call finished but never summarised, which would otherwise stay out of the summary
    until ``--summarise-folder``."""
    names = {run.path(out).name for run, _, _ in planned}
    others = [item for item in folder_runs(out)[0] if item[0].path(out).name not in names]
    finished = [(item, episode) for item in others if (episode := read_attempts(item[0], out)) is not None]
    return summarise_points([episode for _, episode in finished], [(m, budget) for (_, m, budget), _ in finished])


RUN_FILE = re.compile(
    r"(?P<env_id>[^_]+)_(?P<method>.+)@(?P<budget>[0-9.e+-]+)M_seed(?P<seed>[0-9]+)"
    r"((_from(?P<branch>[0-9]+))?_attempt(?P<attempt>[0-9]+))?\.npz"
)
"""A frontier run's file name: ``{task}_{method}@{budget}M_seed{seed}.npz`` (:func:`scaled_to_budget`),
``..._attempt{k}.npz`` for a restart's later attempts, ``..._from{s}_attempt{k}.npz`` for a branch's."""


def folder_runs(out: str | os.PathLike) -> tuple[list[tuple[Run, str, float]], list[str]]:
    """The frontier runs whose files are in ``out``, rebuilt as :func:`frontier_runs` makes them, and
    the names of the files that are none (another kind of run, a preset renamed since).

    A later attempt's file belongs to its first attempt's run; how many attempts a method with
    restarts allows is not in any file name, so :func:`summarise_folder` takes those methods from
    the folder's summary."""
    files: dict[tuple[str, str, float], dict[int, str]] = defaultdict(dict)
    foreign = []
    for path in sorted(Path(out).glob("*.npz")):
        match = RUN_FILE.fullmatch(path.name)
        if match is None:
            foreign.append(path.name)
            continue
        if match["attempt"] is not None:
            continue
        key = (match["env_id"], match["method"], float(match["budget"]) * 1e6)
        files[key][int(match["seed"])] = path.name
    planned = []
    for (env_id, method, budget), names in files.items():
        try:
            runs = frontier_runs([env_id], [method], [budget], sorted(names))
        except ValueError:  # not a task, or not a preset (any more)
            runs = []
        rebuilt = {item[0].path(out).name: item for item in runs}
        planned.extend(rebuilt[name] for name in names.values() if name in rebuilt)
        foreign.extend(name for name in names.values() if name not in rebuilt)
    return planned, sorted(foreign)


def summarise_folder(out: str | os.PathLike) -> tuple[list[Point], dict[str, list[str]]]:
    """Summarise every finished frontier run in ``out`` afresh, whatever planned it; also returns the
    files left out, by why (``unfinished``, ``not a frontier run``), so none is left out without a word."""
    planned, foreign = folder_runs(out)
    planned += _restart_runs(out, planned)
    read = [(item, read_attempts(item[0], out)) for item in planned]
    left_out = {
        "unfinished": [_run_name(item[0], out) for item, episode in read if episode is None],
        "not a frontier run": foreign,
    }
    points = _summarise_finished(Path(out), read, merge=False)
    return points, {why: names for why, names in left_out.items() if names}


def attempts_of(method: str, attempts: object = None) -> int:
    """The most attempts at each episode that ``method`` allows (``icem+attempts=4``: 4; 1 without
    restarts), or that ``attempts`` gives it, checked to be a whole number of at least 1."""
    if attempts is None:
        attempts = parse_preset_spec(method)[1].get("attempts", 1)
    if not isinstance(attempts, int) or isinstance(attempts, bool) or attempts < 1:
        raise ValueError(f"attempts must be a whole number of at least 1, got {attempts!r} in {method!r}")
    return attempts


def _restart_runs(out: str | os.PathLike, planned: list[tuple[Run, str, float]]) -> list[tuple[Run, str, float]]:
    """The runs of the methods with restarts that ``out``'s summary names, on every seed whose first
    attempt is among ``planned``."""
    chains = {(p.env_id, p.method, p.budget) for p in read_points(out) if attempts_of(p.method) > 1}
    runs = []
    for env_id, method, budget in sorted(chains):
        [(first, _, _)] = frontier_runs([env_id], [method], [budget], [0])
        seeds = sorted({run.seed for run, _, _ in planned if run.env_id == env_id and run.config == first.config})
        runs += frontier_runs([env_id], [method], [budget], seeds) if seeds else []
    return runs


def _run_name(run: Run, out: str | os.PathLike) -> str:
    """The first attempt's file name, and the most attempts where the run may restart."""
    return run.path(out).name + (f" (up to {run.attempts} attempts)" if run.attempts > 1 else "")


def _summarise_finished(
    out: Path, read: list[tuple[tuple[Run, str, float], Attempts | None]], merge: bool
) -> list[Point]:
    """The points of the finished runs of ``read`` (each with its demonstration, None while
    unfinished), written into ``out``'s summary and figure (beside its earlier points when
    ``merge``, in their place otherwise)."""
    finished = [(item, episode) for item, episode in read if episode is not None]
    if not finished:
        raise ValueError(f"no finished run of these tasks, methods, budgets and seeds in {out}")
    points = summarise_points([episode for _, episode in finished], [(m, budget) for (_, m, budget), _ in finished])
    _write(out, merged_points(read_points(out), points) if merge else sorted(points, key=_key))
    return points


def _write(out: Path, points: list[Point]) -> None:
    write_summary(out, points)
    plot_frontier(points, out / "frontier.png")


def _key(point: Point) -> tuple[str, str, float]:
    return point.env_id, point.method, point.budget


def read_points(out: str | os.PathLike) -> list[Point]:
    """The points of ``out``'s ``summary.json`` (none where there is none yet)."""
    path = Path(out) / "summary.json"
    if not path.exists():
        return []
    names = {f.name for f in dataclasses.fields(Point)}
    try:
        rows = json.loads(path.read_text())["rows"]
        return [Point(**{k: v for k, v in row.items() if k in names}) for row in rows]
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path} is not a frontier summary ({error}); move it away to start a new one") from None


PER_SEED = tuple(f.name for f in dataclasses.fields(Point) if f.name not in ("env_id", "method", "budget"))
"""The fields of a :class:`Point` that hold one entry per seed."""


def merged_points(earlier: Sequence[Point], now: Sequence[Point]) -> list[Point]:
    """The points of ``earlier`` and ``now``, in task, method, budget order. A point in both keeps
    the seeds of both, ``now``'s where they overlap: a call that plans seed 1 alone must not drop
    seed 0 from the summary."""
    merged = {_key(p): p for p in earlier}
    for point in now:
        old = merged.get(_key(point))
        if old is not None:
            entries = {seed: (old, i) for i, seed in enumerate(old.seeds)}
            entries.update({seed: (point, i) for i, seed in enumerate(point.seeds)})
            chosen = [entries[seed] for seed in sorted(entries)]
            point = dataclasses.replace(point, **{name: [getattr(p, name)[i] for p, i in chosen] for name in PER_SEED})
        merged[_key(point)] = point
    return sorted(merged.values(), key=_key)


@functools.cache
def _task(env_id: str):
    """The task of ``env_id`` (composing its scene takes a while; a summary asks for it per run)."""
    from dexterity.envs.registry import make_planning_env

    return make_planning_env(env_id).task


NEAR_GOAL = 0.05
"""Metres from the goal position within which an object counts as arrived in the goal's hand."""
OUTCOMES = ("solved", "turning", "placing", "dropped", "never arrived")
"""How an episode ends, from its last step: solved; every object within the success distance but
one not turned to within the success angle; every object within :data:`NEAR_GOAL` but not the
success distance; an object that had arrived and is farther than that again; never arrived."""


def _qpos_and_goal(demo: Demonstration, with_reset: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Every step's joint positions and the goal, one row a step (``with_reset``: the reset's state
    first, one row more)."""
    from dexterity.sim.state import state_slices

    states = [demo.initial_state, *demo.states] if with_reset else demo.states
    qpos = np.asarray(states)[:, state_slices(_task(demo.env_id).model)["qpos"]]
    return qpos, np.broadcast_to(demo.goal, (len(qpos), len(demo.goal)))


def pose_errors(demo: Demonstration, with_reset: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Each step's distance (metres) and rotation (radians) of every object from its goal,
    ``(steps, objects)`` each, by the environments' own success measure (``with_reset``: the
    reset's state first, ``(steps + 1, objects)``)."""
    return _task(demo.env_id).pose_errors(*_qpos_and_goal(demo, with_reset))


def heights_above_goal(demo: Demonstration) -> np.ndarray:
    """Each step's height (metres) of every object above its goal position, ``(steps, objects)``,
    negative below it: whether an object held near its goal misses it by sagging or bouncing in the
    palm, or off to one side, where the distance alone cannot tell."""
    from dexterity.envs.rewards import split_poses

    qpos, goal = _qpos_and_goal(demo)
    return split_poses(_task(demo.env_id).achieved_goal(qpos))[..., 2] - split_poses(goal)[..., 2]


def goal_palm_heights(demo: Demonstration) -> tuple[np.ndarray, str]:
    """Each step's height (metres) of the palm of the goal's hand, the one nearest the (first)
    object's goal position at the reset, and that palm's body name: what a held object rides on."""
    import mujoco

    from dexterity.envs.names import hand_body
    from dexterity.envs.rewards import split_poses

    task = _task(demo.env_id)
    data = mujoco.MjData(task.model)
    palms = [task.model.body(hand_body("palm", hand)).id for hand in range(task.n_hands)]

    def positions(qpos: np.ndarray) -> np.ndarray:
        data.qpos[:] = qpos
        mujoco.mj_kinematics(task.model, data)
        return data.xpos[palms].copy()

    reset, *steps = _qpos_and_goal(demo, with_reset=True)[0]
    goal = split_poses(demo.goal)[0, :3]
    nearest = int(np.argmin(np.linalg.norm(positions(reset) - goal, axis=1)))
    heights = np.array([positions(qpos)[nearest, 2] for qpos in steps])
    return heights, task.model.body(palms[nearest]).name


def hold_steadiness(demo: Demonstration) -> dict[str, float | None] | None:
    """How steady the goal's hand holds the object while it is near the goal: over the pairs of
    consecutive steps with every object within :data:`NEAR_GOAL` of its goal (a dropped object lying
    still on the floor would look steady), the medians of the change from one step to the next of
    the objects' height, of the goal's palm's height (:func:`goal_palm_heights`, metres) and of the
    executed action (squared and summed over its dimensions), and the correlation of the objects'
    and the palm's height changes: whether an object bounced in the palm is moved by the palm (None
    where either moves less than a micrometre a step, as a fixed hand's palm does). None for an
    episode with fewer than two such pairs.
    """
    distance, _ = pose_errors(demo)
    near = np.all(distance < NEAR_GOAL, axis=-1)
    pairs = near[:-1] & near[1:]  # step t to t + 1, both near the goal
    if pairs.sum() < 2:
        return None
    objects = np.diff(heights_above_goal(demo), axis=0).mean(axis=-1)[pairs]
    palm = np.diff(goal_palm_heights(demo)[0])[pairs]
    actions = np.square(np.diff(np.asarray(demo.actions), axis=0)).sum(axis=1)[pairs]
    moving = min(objects.std(), palm.std()) > 1e-6
    return {
        "object_height_change": float(np.median(np.abs(objects))),
        "palm_height_change": float(np.median(np.abs(palm))),
        "correlation": float(np.corrcoef(objects, palm)[0, 1]) if moving else None,
        "action_change": float(np.median(actions)),
    }


def axis_errors(demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """Each step's twist about and tilt of every object's own z axis from its goal's (radians,
    ``(steps, objects)`` each; :func:`~dexterity.envs.rotations.twist_and_tilt`)."""
    return _axis_errors(_task(demo.env_id), *_qpos_and_goal(demo))


def _axis_errors(task, qpos: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from dexterity.envs.rewards import split_poses
    from dexterity.envs.rotations import twist_and_tilt

    return twist_and_tilt(split_poses(task.achieved_goal(qpos))[..., 3:], split_poses(goal)[..., 3:])


def phase_costs(demo: Demonstration) -> dict[str, float | str | None]:
    """Simulated steps spent in each phase of a goal task's episode, from what the run recorded.

    ``transfer``: until every object is within :data:`NEAR_GOAL` of its goal position (thrown or
    passed and caught by the goal's hand); ``precision``: from then until the first success;
    ``holding``: the rest. A phase never reached gets the episode's remaining steps in the one
    before it, so the three always add up to the episode's simulated steps.

    ``rotation_at_arrival`` (radians, the worst object's): whether the object arrives already
    turned to its goal, as the authors' episodes do, or must be turned in the hand afterwards,
    which is what the precision phase then pays for. ``best_rotation_after_arrival`` is the
    closest it came later, and ``steps_in_position`` how many steps from arrival on had every
    object within the success test's distance, turned or not. All three are None for an episode
    that never arrives. ``outcome`` is the episode's last step, one of :data:`OUTCOMES`: which of
    the phases an unsolved episode was still in when it ran out of steps. ``twist_at_end`` and
    ``tilt_at_end`` split the last step's rotation of the worst-turned object (:func:`axis_errors`):
    which of the two a "turning" episode failed to correct.
    """
    task = _task(demo.env_id)
    qpos, goal = _qpos_and_goal(demo)  # once: both error measures read the same states
    distance, rotation = task.pose_errors(qpos, goal)
    twist, tilt = _axis_errors(task, qpos, goal)
    worst_at_end = int(np.argmax(rotation[-1]))
    arrived = np.flatnonzero(np.all(distance < NEAR_GOAL, axis=-1))
    worst_rotation = rotation.max(axis=-1)
    in_position = np.all(distance < task.pose_reward.pos_tolerance, axis=-1)
    solved = np.flatnonzero(np.asarray(demo.success) == 1.0)
    steps = np.asarray(demo.plan_sim_steps, dtype=float)
    if task.pose_reward.succeeded(distance[-1], rotation[-1]):
        outcome = "solved"
    elif not len(arrived):
        outcome = "never arrived"
    elif np.any(distance[-1] >= NEAR_GOAL):
        outcome = "dropped"
    else:
        outcome = "turning" if in_position[-1] else "placing"
    t_arrive = int(arrived[0]) if len(arrived) else len(steps)
    t_success = max(int(solved[0]), t_arrive) if len(solved) else len(steps)
    return {
        "transfer": float(steps[:t_arrive].sum()),
        "precision": float(steps[t_arrive:t_success].sum()),
        "holding": float(steps[t_success:].sum()),
        "arrived_at_step": t_arrive if len(arrived) else None,
        "first_success_at_step": int(solved[0]) if len(solved) else None,
        "rotation_at_arrival": float(worst_rotation[t_arrive]) if len(arrived) else None,
        "best_rotation_after_arrival": float(worst_rotation[t_arrive:].min()) if len(arrived) else None,
        "steps_in_position": int(in_position[t_arrive:].sum()) if len(arrived) else None,
        "twist_at_end": float(twist[-1, worst_at_end]),
        "tilt_at_end": float(tilt[-1, worst_at_end]),
        "outcome": outcome,
    }


def summarise_points(episodes: Sequence[Attempts], labels: Sequence[tuple[str, float]]) -> list[Point]:
    """Points of the episodes grouped by task and label: each episode's kept demonstration gives
    its success, return and phases, and all its attempts together its simulated steps and time."""
    groups: dict[tuple[str, str, float], list[Attempts]] = defaultdict(list)
    for episode, (method, budget) in zip(episodes, labels):
        groups[(episode.chosen.env_id, method, budget)].append(episode)
    return [
        Point(
            env_id=env_id,
            method=method,
            budget=budget,
            seeds=[e.chosen.seed for e in group],
            solved=[e.solved for e in group],
            returns=[float(sum(e.chosen.rewards)) for e in group],
            sim_steps=[e.sim_steps for e in group],
            seconds=[e.seconds for e in group],
            phases=[phase_costs(e.chosen) for e in group],
            attempts=[len(e.demos) for e in group],
        )
        for (env_id, method, budget), group in sorted(groups.items())
    ]


def write_summary(out: Path, points: Sequence[Point]) -> dict:
    rows = []
    for p in points:
        reference = AUTHORS.get(p.env_id)
        rows.append(
            {
                **dataclasses.asdict(p),
                "success_rate": p.success_rate,
                "mean_return": p.mean_return,
                "mean_sim_steps": float(np.mean(p.sim_steps)),
                "median_seconds": float(np.median(p.seconds)),
                "success_interval_95": list(p.success_interval),
                "meets_goal": p.meets_goal(),
                "authors_success_rate": None if reference is None else reference.success_rate,
                "authors_mean_return": None if reference is None else reference.mean_return,
                "authors_sim_steps": None if reference is None else reference.sim_steps,
                # the whole published two-hand set planned at this point's cost per episode
                "projected_two_hand_set_hours": TWO_HAND_TRAJECTORIES * float(np.median(p.seconds)) / 3600,
            }
        )
    summary = {
        "experiment": "compute-vs-success frontier",
        "machine": machine(),
        "versions": library_versions(),
        "rows": rows,
    }
    atomic_write_json(out / "summary.json", summary)
    return summary


def outcome_counts(phases: Sequence[dict]) -> str:
    """How many of these episodes' :func:`phase_costs` end in each of :data:`OUTCOMES`, as
    ``"6/1/2/0/1"``; "-" for a summary written before episodes' outcomes were recorded."""
    if not phases or any("outcome" not in phase for phase in phases):
        return "-"
    return "/".join(str(sum(phase["outcome"] == end for phase in phases)) for end in OUTCOMES)


def format_points(points: Sequence[Point]) -> str:
    rows = []
    for p in points:
        ref = AUTHORS.get(p.env_id)
        low, high = p.success_interval
        goal = p.meets_goal()
        rows.append(
            [
                p.env_id,
                p.method,
                budget_label(p.budget),
                f"{sum(p.solved)}/{len(p.solved)}",
                f"{low:.0%}-{high:.0%}",
                f"{p.mean_return:.2f}",
                "-" if ref is None else f"{ref.success_rate:.0%} {ref.mean_return:.1f}",
                "-" if goal is None else ("yes" if goal else "no"),
                f"{np.mean(p.sim_steps):.3g}",
                f"{np.median(p.seconds):.0f}",
                outcome_counts(p.phases),
            ]
        )
    header = ["task", "method", "budget", "solved", "95% CI", "return", "authors", "goal", "sim steps", "s/ep",
              "ends " + "/".join(end.split()[0] for end in OUTCOMES)]  # fmt: skip
    return columns(header, rows)


def _return_share(point: Point) -> str:
    """`` (84%)``: the point's mean return as a share of the authors' on its task; "" where they
    published none."""
    ref = AUTHORS.get(point.env_id)
    return "" if ref is None else f" ({point.mean_return / ref.mean_return:.0%})"


def _authors_cell(env_id: str) -> str:
    """The authors' success rate and mean return on ``env_id``, as the Markdown tables show them."""
    ref = AUTHORS.get(env_id)
    return "-" if ref is None else f"{ref.success_rate:.0%}, {ref.mean_return:.1f}"


def markdown_points(points: Sequence[Point]) -> str:
    """The points as a Markdown table with every seed's return (✓ solved), for a README or an issue:
    a table pasted from here cannot drift from the files, as one typed by hand can."""
    lines = [
        "| task | planner | budget | solved | 95% interval | mean return (of the authors') | per seed, ✓ solved"
        " | median min / episode | M steps / episode | authors |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in points:
        low, high = p.success_interval
        per_seed = ", ".join(
            f"{seed}: {value:.1f}{'✓' if solved else ''}{f' ({n} attempts)' if n > 1 else ''}"
            for seed, value, solved, n in zip(p.seeds, p.returns, p.solved, p.attempts)
        )
        cells = [
            p.env_id.removesuffix("-v0"),
            f"`{p.method}`",
            budget_label(p.budget),
            f"{sum(p.solved)}/{len(p.solved)}",
            f"{low:.0%}-{high:.0%}",
            f"{p.mean_return:.1f}{_return_share(p)}",
            per_seed,
            f"{np.median(p.seconds) / 60:.0f}",
            f"{np.mean(p.sim_steps) / 1e6:.2f}",
            _authors_cell(p.env_id),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def line_label(method: str) -> str:
    """The figure's line of a method: a method with restarts shares one line over its limits
    (``icem+attempts=2`` and ``icem+attempts=4`` are both ``icem, restarts``; with
    ``restart_tail=10``, ``icem, restarts of the last 10 steps``)."""
    if attempts_of(method) == 1:
        return method
    name, settings = parse_preset_spec(method)
    rest = "+".join(part for part in method.split("+")[1:] if not part.startswith(("attempts=", "restart_tail=")))
    tail = settings.get("restart_tail", 0)
    return f"{name}{'+' + rest if rest else ''}, restarts{f' of the last {tail} steps' if tail else ''}"


RATED_SEEDS = 5
"""Seeds a point needs before the figure draws its success interval and count (fewer: a screen)."""
LINE_COLOURS = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")
BASELINES = ("quick", "paper")
"""The issue's two baselines: the figure always draws them as lines of their own."""


def featured_lines(points: Sequence[Point]) -> list[str]:
    """The figure's lines drawn in colour, in the points' order: the baselines and every line with a
    rated point (:data:`RATED_SEEDS` seeds at some budget on some task). A line that was only ever
    screened is drawn as grey markers: twenty screens in twenty colours hide the lines that were
    measured, and the README's tables name each screen."""
    rated = {line_label(p.method) for p in points if len(p.solved) >= RATED_SEEDS}
    lines = dict.fromkeys(line_label(p.method) for p in points)
    return [line for line in lines if line in rated or line in BASELINES]


def featured_table(points: Sequence[Point], tasks: Sequence[str] = DEVELOPMENT_TASKS) -> str:
    """The figure's coloured lines as one Markdown row per method and budget: solved of seeds and
    the share of the authors' return on each of ``tasks``, then what an episode and a solved
    episode cost in simulated steps, the baselines' rows first and the authors' last. The figure in
    numbers, for the README: generated from the summary, so it cannot drift from the files as a
    typed table can."""
    order = {line: (line not in BASELINES, i) for i, line in enumerate(featured_lines(points))}
    rows = {}
    for p in points:
        if p.env_id in tasks and line_label(p.method) in order:
            rows.setdefault((p.method, p.budget), {})[p.env_id] = p
    names = [env_id.removesuffix("-v0") for env_id in tasks]
    lines = [
        "| planner | budget | " + " | ".join(f"{name}: solved, return" for name in names)
        + " | seeds all ran | M steps / episode | median min / episode | M steps / solved episode |",
        "|---|---|" + "---|" * len(tasks) + "---|---|---|---|",
    ]  # fmt: skip
    for (method, budget), by_task in sorted(rows.items(), key=lambda row: (order[line_label(row[0][0])], row[0][1])):
        lines.append(f"| `{method}` | {budget_label(budget)} | " + " | ".join(_featured_cells(by_task, tasks)) + " |")
    cells = [_authors_cell(env_id) for env_id in tasks]
    known = [AUTHORS[env_id] for env_id in tasks if env_id in AUTHORS]
    simulated = sum(ref.sim_steps * ref.episodes for ref in known)
    steps = f"{simulated / sum(ref.episodes for ref in known) / 1e6:.1f}" if known else "-"
    per_solved = f"{simulated / sum(ref.solved for ref in known) / 1e6:.1f}" if known else "-"
    lines.append("| the authors | their budget | " + " | ".join(cells) + f" | - | {steps} | - | {per_solved} |")
    return "\n".join(lines)


def _featured_cells(by_task: dict[str, Point], tasks: Sequence[str]) -> list[str]:
    """One :func:`featured_table` row's cells after its planner and budget. Its costs are over the
    seeds that every task of the row has run, so a task confirmed on more seeds than the others
    does not weigh more in them."""
    cells = [
        "-" if p is None else f"{sum(p.solved)}/{len(p.solved)}, {p.mean_return:.1f}{_return_share(p)}"
        for p in (by_task.get(env_id) for env_id in tasks)
    ]
    common = set.intersection(*(set(p.seeds) for p in by_task.values()))
    if not common:  # its tasks ran different seeds: no costs to compare
        return cells + ["0", "-", "-", "-"]
    episodes = [
        (steps, seconds, solved)
        for p in by_task.values()
        for seed, steps, seconds, solved in zip(p.seeds, p.sim_steps, p.seconds, p.solved)
        if seed in common
    ]
    steps, seconds, solved = (np.array(column) for column in zip(*episodes))
    per_solved = f"{steps.sum() / solved.sum() / 1e6:.2f}" if solved.any() else "none solved"
    return cells + [f"{len(common)}", f"{steps.mean() / 1e6:.2f}", f"{np.median(seconds) / 60:.0f}", per_solved]


def plot_frontier(points: Sequence[Point], path: str | os.PathLike) -> Path:
    """A column per task: success rate (top, with its 95% Wilson interval) and mean sum of rewards
    (bottom) against the mean simulated steps per episode, a line per method, the authors'
    published point as a star, the goal shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(p.env_id for p in points))
    methods = featured_lines(points)
    screens = [p for p in points if line_label(p.method) not in methods]
    fig, axes = plt.subplots(2, len(tasks), figsize=(3.6 * len(tasks), 5.6), squeeze=False)
    for column, env_id in enumerate(tasks):
        success_ax, return_ax = axes[0, column], axes[1, column]
        for k, method in enumerate(methods):
            mine = [p for p in points if p.env_id == env_id and line_label(p.method) == method]
            mine.sort(key=lambda p: p.budget)
            if not mine:
                continue
            # methods nudged apart along x (4% a method, small on a log axis) so that points of equal
            # budget and rate do not hide each other
            nudge = 1.04 ** (k - (len(methods) - 1) / 2)
            steps = np.array([np.mean(p.sim_steps) * nudge for p in mine])
            rates = np.array([p.success_rate for p in mine])
            returns = np.array([p.mean_return for p in mine])
            rated = np.array([len(p.solved) >= RATED_SEEDS for p in mine])
            # the default colours but their grey (the screens'), then tab20's light ones
            colour = LINE_COLOURS[k] if k < len(LINE_COLOURS) else plt.get_cmap("tab20")(2 * (k % 10) + 1)
            success_ax.plot(steps, rates, "-", color=colour, lw=1, alpha=0.6)
            return_ax.plot(steps, returns, "-", color=colour, lw=1, alpha=0.6)
            # a screen's few seeds say little about a rate: a small hollow marker, no interval, no count
            success_ax.plot(steps[~rated], rates[~rated], "o", ms=4, mfc="none", color=colour)
            return_ax.plot(steps[~rated], returns[~rated], "o", ms=4, mfc="none", color=colour)
            spans = np.abs(np.array([p.success_interval for p in mine]).T - rates)[:, rated]  # Wilson 95%
            success_ax.errorbar(steps[rated], rates[rated], yerr=spans, fmt="o", color=colour, capsize=2)
            return_ax.plot(steps[rated], returns[rated], "o", color=colour)
            success_ax.plot([], [], "o-", color=colour, label=method)
            for p, x, counted in zip(mine, steps, rated):
                if counted:
                    success_ax.annotate(f"{sum(p.solved)}/{len(p.solved)}", (x, p.success_rate), fontsize=7,
                                        color=colour, textcoords="offset points", xytext=(5, 2))  # fmt: skip
        here = [p for p in screens if p.env_id == env_id]
        if here:
            label = f"screens of {len({line_label(p.method) for p in screens})} other planners (README)"
            screened = [np.mean(p.sim_steps) for p in here]
            success_ax.plot(screened, [p.success_rate for p in here], "o", ms=3, mfc="none", color="0.6", label=label)
            return_ax.plot(screened, [p.mean_return for p in here], "o", ms=3, mfc="none", color="0.6")
        reference = AUTHORS.get(env_id)
        if reference is not None:
            success_ax.plot([reference.sim_steps], [reference.success_rate], "k*", ms=10, label="authors (published)")
            return_ax.plot([reference.sim_steps], [reference.mean_return], "k*", ms=10)
        success_ax.set_title(env_id.removesuffix("-v0"), fontsize=10)
        success_ax.set_ylim(-0.05, 1.1)
        for ax in (success_ax, return_ax):
            ax.set_xscale("log")
            ax.spines[["top", "right"]].set_visible(False)
        if reference is not None:  # the planning goal: their rate within 10 points, 80% of their return, <= 2M
            most = goal_sim_steps(env_id)
            low = min(success_ax.get_xlim()[0], most / 2)
            for ax, bottom, top in (
                (success_ax, reference.success_rate - GOAL_RATE_GAP, 1.1),
                (return_ax, GOAL_RETURN_SHARE * reference.mean_return, 1.05 * reference.mean_return),
            ):
                right = ax.get_xlim()[1]
                ax.fill_between([low, most], bottom, top, color="0.5", alpha=0.15, lw=0,
                                label="goal (<= 2M steps / 50)" if ax is success_ax else None)  # fmt: skip
                ax.set_xlim(low, right)
        return_ax.set_xlabel("simulated env steps\n/ episode")
    axes[0, 0].set_ylabel("success rate (last step)")
    axes[1, 0].set_ylabel("mean sum of rewards")
    handles = {}  # every method once, whichever column it appears in
    for ax in axes[0]:
        handles.update(zip(*reversed(ax.get_legend_handles_labels())))
    # the methods first, in the figure's order, even one that a task's column lacks
    handles = {label: handles[label] for label in [*(m for m in methods if m in handles), *handles]}
    handles[f"screen (< {RATED_SEEDS} seeds)"] = axes[0, 0].plot([], [], "o", ms=4, mfc="none", color="0.4")[0]
    handles[f"{RATED_SEEDS}+ seeds: solved / run, 95% interval"] = axes[0, 0].plot([], [], "o", color="0.4")[0]
    axes[0, -1].legend(handles.values(), handles.keys(), fontsize=7, frameon=False, loc="center left",
                       bbox_to_anchor=(1.0, 0.5))  # fmt: skip
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path
