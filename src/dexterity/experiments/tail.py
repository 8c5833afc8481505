"""An episode's last steps planned again from its recorded state, once per arm: a paired test of an
option that acts only near an episode's end.

``shrink_horizon`` changes nothing until a plan's horizon first passes the time limit (the last
``horizon - 1`` steps). Planning whole episodes to measure it spends most of the compute on steps
it leaves alone, and the episodes' own spread drowns a difference confined to their end. Here each
recorded episode is restored at step ``start`` and its remaining steps are planned again by every
arm from that same state, with the same random stream and the executed action before it, so the
arms differ in the option and in nothing else. A finished file keeps no planner state, so every arm
is warm-started from the actions the episode went on to execute, as a branch restart is
(:func:`~dexterity.planning.branch.start_branch`), with no banked iterations: the arms are compared
with each other, not with the episode as first planned.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.envs.rewards import pose_distances
from dexterity.evaluation import columns
from dexterity.experiments.frontier import NEAR_GOAL
from dexterity.experiments.paired import Pairing, mcnemar_p
from dexterity.files import atomic_write_json
from dexterity.overrides import parse_overrides
from dexterity.planning.branch import start_branch
from dexterity.planning.config import PlannerConfig
from dexterity.planning.planner import Planner
from dexterity.planning.runner import start_run

BASE = "as planned"
"""The arm that replans with the episode's own configuration."""


@dataclass(frozen=True)
class Tail:
    """One arm's replanning of one episode from ``start`` to its end."""

    source: str  # the episode's file name
    env_id: str
    seed: int
    arm: str
    start: int
    rewards: list[float]
    success: list[bool]
    sim_steps: list[int]
    seconds: float
    final_distance: float | None = None  # the worst object's metres from its goal at the end (None: not recorded)
    final_rotation: float | None = None  # and its radians: was the object turned, or dropped?

    @property
    def solved(self) -> bool:
        """Success at the episode's last step, as a trajectory's success is counted."""
        return bool(self.success[-1])


def episode_config(demo: Demonstration) -> PlannerConfig:
    """The planner configuration a demonstration records (every field :meth:`PlannerConfig.record` keeps)."""
    names = {f.name for f in dataclasses.fields(PlannerConfig)}
    return PlannerConfig(**{key: value for key, value in demo.config.items() if key in names})


def arm_config(demo: Demonstration, arm: str) -> PlannerConfig:
    """The episode's configuration with ``arm``'s ``KEY=VALUE+...`` overrides (none for :data:`BASE`)."""
    config = episode_config(demo)
    return config if arm == BASE else config.with_overrides(**parse_overrides(arm.split("+")))


def _tail_rng(seed: int, start: int) -> np.random.Generator:
    """One stream per episode and start, the same for every arm (the pairing), apart from the runner's."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, start)))


@contextlib.contextmanager
def restored_run(
    demo: Demonstration, config: PlannerConfig, start: int, stream: np.random.Generator, nthread: int = 1
) -> Iterator[tuple[object, Planner]]:
    """``(env, planner)`` of ``demo``'s seed, put in the state its step ``start - 1`` left and
    warm-started from its executed actions (:func:`~dexterity.planning.branch.start_branch`), the
    planner drawing from ``stream``'s state; the engine is closed on leaving."""
    env, fresh, engine, planner = start_run(demo.env_id, config, demo.seed, demo.steps, nthread)
    try:
        if not np.array_equal(fresh.goal, demo.goal):
            raise ValueError(f"{demo.env_id} seed {demo.seed} resets to another goal than the episode's")
        planner.rng.bit_generator.state = stream.bit_generator.state
        start_branch(env, planner, demo, start)
        yield env, planner
    finally:
        engine.close()


def worst_pose_errors(observation: dict) -> tuple[float, float]:
    """The worst object's metres and radians from its goal in a goal environment's observation."""
    distance, rotation = pose_distances(observation["achieved_goal"], observation["desired_goal"])
    return float(np.max(distance)), float(np.max(rotation))


def plan_tail(demo: Demonstration, arm: str, start: int, nthread: int = 1) -> Tail:
    """Steps ``start`` to the end of ``demo`` planned again by ``arm`` from the state its step ``start - 1`` left."""
    steps = int(demo.config.get("episode_steps", demo.steps))
    if not 0 < start < steps or demo.steps != steps:
        raise ValueError(f"start must lie inside a finished episode of {steps} steps, got {start} ({demo.steps} done)")
    config = arm_config(demo, arm)
    config.check_episode(steps)
    rewards, success, sim_steps = [], [], []
    with restored_run(demo, config, start, _tail_rng(demo.seed, start), nthread) as (env, planner):
        began = time.perf_counter()
        for t in range(start, steps):
            action, stats = planner.plan(env.get_state(), t)
            observation, reward, _, _, info = env.step(action)
            rewards.append(float(reward))
            success.append(bool(info["is_success"]))
            sim_steps.append(int(stats.simulated_steps))
    final_distance, final_rotation = worst_pose_errors(observation)
    return Tail(
        source="",
        env_id=demo.env_id,
        seed=demo.seed,
        arm=arm,
        start=start,
        rewards=rewards,
        success=success,
        sim_steps=sim_steps,
        seconds=time.perf_counter() - began,
        final_distance=final_distance,
        final_rotation=final_rotation,
    )


def tail_path(out: str | os.PathLike, source: str | os.PathLike, arm: str, start: int) -> Path:
    """``{out}/{episode}@{start}_{arm}.json``: the file one arm's replanning of one episode owns."""
    return Path(out) / f"{Path(source).stem}@{start}_{arm.replace(' ', '-')}.json"


def replan_tail(source: str, arm: str, before_end: int, out: str, nthread: int = 1) -> Tail:
    """:func:`plan_tail` of the episode at ``source`` over its last ``before_end`` steps, kept in
    :func:`tail_path` (a finished arm is read back, not planned again)."""
    demo = load_demonstration(source)
    start = demo.steps - before_end
    path = tail_path(out, source, arm, start)
    if path.exists():
        return Tail(**json.loads(path.read_text()))
    tail = dataclasses.replace(plan_tail(demo, arm, start, nthread), source=Path(source).name)
    atomic_write_json(path, dataclasses.asdict(tail))
    return tail


def read_tails(out: str | os.PathLike) -> list[Tail]:
    """Every arm's replanning kept in ``out``, in file-name order."""
    return [Tail(**json.loads(path.read_text())) for path in sorted(Path(out).glob("*.json"))]


def pair_tails(tails: Sequence[Tail], arm: str, against: str = BASE) -> list[Pairing]:
    """``arm`` against ``against`` per task and over every task (``env_id`` ``"all"``), on the episodes
    both ran: the frontier's :class:`Pairing` with the episodes' sources for seeds."""
    by_key = {(t.source, t.start, t.arm): t for t in tails}
    keys = sorted({(t.env_id, t.source, t.start) for t in tails})
    both = [(e, by_key[(s, st, arm)], by_key[(s, st, against)]) for e, s, st in keys if (s, st, arm) in by_key
            and (s, st, against) in by_key]  # fmt: skip
    groups = sorted({e for e, _, _ in both})
    pairs = []
    for group in [*groups, "all"]:
        chosen = [(a, b) for e, a, b in both if group in (e, "all")]
        if chosen:
            pairs.append(
                Pairing(
                    group,
                    arm,
                    against,
                    [a.source for a, _ in chosen],
                    [a.solved for a, _ in chosen],
                    [b.solved for _, b in chosen],
                    [float(np.sum(a.rewards)) for a, _ in chosen],
                    [float(np.sum(b.rewards)) for _, b in chosen],
                )
            )
    return pairs


def format_tail_ends(tails: Sequence[Tail], arms: Sequence[str]) -> str:
    """How each arm's tails end, of those that recorded it: the median rotation left at the last
    step and how many ended with the object more than :data:`~dexterity.experiments.frontier.NEAR_GOAL`
    from its goal position (dropped, or pushed out of place)."""
    rows = []
    for arm in arms:
        ended = [t for t in tails if t.arm == arm and t.final_rotation is not None]
        if ended:
            rotations = [t.final_rotation for t in ended]
            far = sum(t.final_distance >= NEAR_GOAL for t in ended)
            rows.append([arm, str(len(ended)), f"{np.median(rotations):.2f}", str(far)])
    return columns(["arm", "episodes", "rad left at the end (median)", f"ended {NEAR_GOAL * 100:.0f}+ cm away"], rows)


def format_tail_pairs(pairs: Sequence[Pairing], arm: str, against: str = BASE) -> str:
    """One line per group: episodes, solved by each arm, won-lost, McNemar's p, mean return of the tail."""
    rows = []
    for p in pairs:
        rows.append(
            [
                p.env_id,
                str(len(p.seeds)),
                f"{sum(p.solved)}",
                f"{sum(p.against_solved)}",
                f"{p.wins}-{p.losses}",
                f"{mcnemar_p(p.wins, p.losses):.2f}",
                f"{np.mean(p.returns):.2f}",
                f"{np.mean(p.against_returns):.2f}",
            ]
        )
    header = ["group", "episodes", f"solved: {arm}", f"{against}", "won-lost", "p", "tail return", "against"]
    return columns(header, rows)
