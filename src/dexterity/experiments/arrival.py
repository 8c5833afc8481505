"""How turned an object arrives in the goal's hand, step by step, in groups of episodes set side by side.

The frontier's phase table says where our episodes lose their budget (turning the object in the
hand after it has arrived); this compares that with the authors' published trajectories, which
record the same states. An episode's *profile* is its worst object's distance and rotation from
the goal at every step, by the environments' own success measure
(:func:`~dexterity.experiments.frontier.pose_errors`); a group's profiles give the median and
quartiles per step (the figure) and its arrivals the table: when the object came within
:data:`~dexterity.experiments.frontier.NEAR_GOAL` of its goal position, how turned it was then, and
how many steps later it first succeeded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.experiments.frontier import NEAR_GOAL, pose_errors
from dexterity.files import atomic_write_json
from dexterity.provenance import library_versions


@dataclass(frozen=True)
class Group:
    """Episodes of one task and one planner, each with its worst object's distance and rotation per step."""

    label: str
    env_id: str
    distance: np.ndarray  # (episodes, steps + 1) metres, the reset's state first
    rotation: np.ndarray  # (episodes, steps + 1) radians
    success: np.ndarray  # (episodes, steps) 0/1 after each step
    skipped: int  # episodes left out because their length differs from the group's

    @property
    def episodes(self) -> int:
        return len(self.distance)

    def arrivals(self) -> list[int | None]:
        """Each episode's first state within :data:`NEAR_GOAL` of the goal position (None: never)."""
        near = self.distance < NEAR_GOAL
        return [int(np.argmax(row)) if row.any() else None for row in near]

    def summary(self) -> dict[str, object]:
        """The group's row of the table: arrivals, rotation at arrival, steps from arrival to success."""
        arrived = [(e, t) for e, t in enumerate(self.arrivals()) if t is not None]
        at_arrival = np.array([self.rotation[e, t] for e, t in arrived])
        waits = []
        for e, t in arrived:  # steps from the arrival state to the first success at or after it
            later = np.flatnonzero(self.success[e, max(t - 1, 0) :])
            if len(later):
                waits.append(int(later[0]) + max(t - 1, 0) + 1 - t)
        quartiles = np.percentile(at_arrival, [25, 50, 75]).tolist() if len(arrived) else [None] * 3
        return {
            "label": self.label,
            "env_id": self.env_id,
            "episodes": self.episodes,
            "skipped": self.skipped,
            "solved": int(self.success[:, -1].sum()),
            "arrived": len(arrived),
            "arrival_step_median": float(np.median([t for _, t in arrived])) if arrived else None,
            "rotation_at_arrival_quartiles": quartiles,
            "arrived_within_0.3_rad": int((at_arrival < 0.3).sum()),
            "steps_to_success_median": float(np.median(waits)) if waits else None,
            "rotation_at_end_median": float(np.median(self.rotation[:, -1])),
        }


def profile(demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """The worst object's distance and rotation from the goal in the reset's state and after every step."""
    distance, rotation = pose_errors(demo, with_reset=True)
    return distance.max(axis=-1), rotation.max(axis=-1)


def group(label: str, demos: Sequence[Demonstration], steps: int | None = None) -> Group:
    """One group of one task's episodes; those of another length than ``steps`` (by default the
    commonest length) are left out and counted, since a time limit changes how a planner spends it."""
    if not demos:
        raise ValueError(f"group {label!r} has no episodes")
    env_ids = sorted({d.env_id for d in demos})
    if len(env_ids) != 1:
        raise ValueError(f"group {label!r} mixes tasks: {', '.join(env_ids)}")
    lengths = [d.steps for d in demos]
    steps = steps or max(set(lengths), key=lambda n: (lengths.count(n), -n))
    kept = [d for d in demos if d.steps == steps]
    if not kept:
        raise ValueError(f"group {label!r} has no episode of {steps} steps")
    profiles = [profile(d) for d in kept]
    return Group(
        label=label,
        env_id=env_ids[0],
        distance=np.stack([p[0] for p in profiles]),
        rotation=np.stack([p[1] for p in profiles]),
        success=np.stack([np.asarray(d.success, dtype=float) for d in kept]),
        skipped=len(demos) - len(kept),
    )


def format_groups(groups: Sequence[Group]) -> str:
    """The table, a line per group."""
    lines = [
        f"{'task':<20} {'planner':<34} {'solved':>7} {'arrived':>8} {'at step':>8} "
        f"{'rotation at arrival (q25 median q75)':>37} {'<0.3 rad':>9} {'to success':>11}"
    ]
    for g in groups:
        s = g.summary()
        q = s["rotation_at_arrival_quartiles"]
        quart = "-" if q[0] is None else f"{q[0]:.2f} {q[1]:.2f} {q[2]:.2f}"
        step = "-" if s["arrival_step_median"] is None else f"{s['arrival_step_median']:.0f}"
        wait = "-" if s["steps_to_success_median"] is None else f"{s['steps_to_success_median']:.0f}"
        lines.append(
            f"{g.env_id:<20} {g.label:<34} {s['solved']:>3}/{s['episodes']:<3} {s['arrived']:>8} {step:>8} "
            f"{quart:>37} {s['arrived_within_0.3_rad']:>9} {wait:>11}"
        )
    return "\n".join(lines)


def plot_groups(groups: Sequence[Group], path: str | Path) -> Path:
    """Distance and rotation from the goal per step, median and quartiles of each group, one row per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(g.env_id for g in groups))
    labels = list(dict.fromkeys(g.label for g in groups))  # one colour per planner on every row
    colours = {label: f"C{i % 10}" for i, label in enumerate(labels)}
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.4 * len(tasks)), squeeze=False)
    for row, task in zip(axes, tasks):
        for g in (g for g in groups if g.env_id == task):
            steps = np.arange(g.distance.shape[1])
            for ax, values in zip(row, (g.distance, g.rotation)):
                q25, q50, q75 = np.percentile(values, [25, 50, 75], axis=0)
                ax.plot(steps, q50, color=colours[g.label], label=f"{g.label} ({g.episodes})")
                ax.fill_between(steps, q25, q75, color=colours[g.label], alpha=0.2, linewidth=0)
        row[0].axhline(NEAR_GOAL, color="grey", linestyle=":", linewidth=1)
        row[1].axhline(0.1, color="grey", linestyle=":", linewidth=1)
        row[0].set(title=f"{task}: distance from the goal", ylabel="m (median, quartiles)", yscale="log")
        row[1].set(title=f"{task}: rotation from the goal", ylabel="rad (median, quartiles)")
        for ax in row:
            ax.set_xlabel("state (0: after the reset)")
        row[1].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_summary(groups: Sequence[Group], path: str | Path) -> Path:
    """The table as JSON, with the machine and library versions it was read with."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, {"groups": [g.summary() for g in groups], "versions": library_versions()})
    return path
