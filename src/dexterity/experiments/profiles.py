"""Distance and rotation from the goal step by step, a group of episodes' median and quartiles.

``scripts/phase_timing.py`` tabulates when episodes arrive and how turned; this draws the same
measure (:func:`~dexterity.experiments.frontier.pose_errors`, the worst object's, from the reset's
state on) as curves, so a planner's episodes and the authors' published ones can be looked at side
by side: whether an object is turned while it is passed, or only in the hand after it arrives.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.experiments.frontier import NEAR_GOAL, pose_errors


def profile_label(demos: Sequence[Demonstration]) -> str:
    """What planned the episodes: the authors (published files) or our planner's configuration name."""
    names = sorted(
        {"authors (published)" if d.config.get("source") == "scdm" else str(d.config.get("name")) for d in demos}
    )
    return " + ".join(names)


def pose_profiles(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray, int]:
    """``(distance, rotation, skipped)``: the worst object's metres and radians from the goal in the
    reset's state and after every step, ``(episodes, steps + 1)`` each, of one task's episodes of the
    commonest length; episodes of another length (a time limit changes how a planner spends it) are
    left out and counted."""
    if not demos:
        raise ValueError("no episodes to profile")
    env_ids = sorted({d.env_id for d in demos})
    if len(env_ids) != 1:
        raise ValueError(f"a profile is of one task's episodes, not of {', '.join(env_ids)}")
    lengths = [d.steps for d in demos]
    steps = max(set(lengths), key=lambda n: (lengths.count(n), -n))
    errors = [pose_errors(d, with_reset=True) for d in demos if d.steps == steps]
    distance = np.stack([d.max(axis=-1) for d, _ in errors])
    rotation = np.stack([r.max(axis=-1) for _, r in errors])
    return distance, rotation, len(demos) - len(errors)


def plot_pose_profiles(groups: Sequence[Sequence[Demonstration]], path: str | Path) -> Path:
    """Each group's distance (log scale) and rotation from the goal per step, median and quartiles,
    a row per task and a colour per planner, with the arrival distance and the success test's 0.1 rad."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(group[0].env_id for group in groups))
    labels = list(dict.fromkeys(profile_label(group) for group in groups))
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.4 * len(tasks)), squeeze=False)
    for group in groups:
        distance, rotation, _ = pose_profiles(group)
        label = profile_label(group)
        colour = f"C{labels.index(label) % 10}"
        row = axes[tasks.index(group[0].env_id)]
        for ax, values in zip(row, (distance, rotation)):
            q25, q50, q75 = np.percentile(values, [25, 50, 75], axis=0)
            states = np.arange(values.shape[1])
            ax.plot(states, q50, color=colour, label=f"{label} ({len(values)})")
            ax.fill_between(states, q25, q75, color=colour, alpha=0.2, linewidth=0)
    for task, row in zip(tasks, axes):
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
