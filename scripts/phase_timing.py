"""When episodes reach their goal: the step the object arrives near it, and the step it first succeeds.

    .venv/bin/python scripts/phase_timing.py ../shared/data/scdm/prerun/EggHandOver-v0 \\
        'results/frontier/EggHandOver-v0_icem@0.5M_seed*.npz'

Each argument is a group (a folder, a file or a quoted glob) of our demonstrations or the
authors' published trajectories. For each group: how many episodes arrive (every object within
5 cm of its goal position) and succeed, and the median and quartiles of the arrival step, the
first-success step and the steps between them, and how far the object is turned from its goal
when it arrives (radians, median and quartiles), how many of the arrivals ever come within the
success test's 0.1 rad, how many steps after arriving the objects spend within its 1 cm, and
what share of the simulated steps each phase cost (median over the episodes that recorded their
steps; the authors' files do not), and how the episodes end: how many are solved at the last step,
in position but not turned, near but not in position, dropped after arriving, or never arrived,
and for those that end in position but not turned, how much of the rotation left is a twist
about the object's own axis (the pen's long axis) and how much a tilt of that axis.
Comparing a planner's groups against the authors' says which phase of the task a smaller budget
fails in.

    .venv/bin/python scripts/phase_timing.py --steps 'results/frontier/EggCatchUnderarm-v0_icem@0.5M_seed1.npz'

prints one episode step by step instead: how far its object is from the goal, how high above it
(negative below: an object bounced or sagging in the palm swings in height) and how turned from
it, the reward, and what the plan at that step expected (the best score over its horizon after
the first and the last iteration), how many iterations it ran and what it simulated. A plan whose
best score falls step after step while the object is still held foresaw losing it.

    .venv/bin/python scripts/phase_timing.py --plot results/frontier/phase-profiles.png \\
        ../shared/data/scdm/prerun/EggHandOver-v0 'results/frontier/EggHandOver-v0_icem@0.5M_seed?.npz'

also draws every group's distance and rotation from the goal step by step (median and quartiles,
a row per task): whether the object is turned while it is passed or only in the hand afterwards.

    .venv/bin/python scripts/phase_timing.py --steadiness \\
        'results/frontier/EggCatchUnderarm-v0_icem+horizon=20@2M_seed?.npz'

prints instead, per group, how steady the goal's hand holds the object after it arrives: how much
the object's height and the goal's palm's height change from one step to the next, how correlated
the two changes are (an egg bounced by a jittering palm), and how much the executed action changes.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dexterity.data.convert import read_any_demonstration, read_episode_group
from dexterity.experiments.frontier import (
    OUTCOMES,
    axis_errors,
    heights_above_goal,
    hold_steadiness,
    outcome_counts,
    phase_costs,
    pose_errors,
)
from dexterity.experiments.profiles import plot_pose_profiles


def _quartiles(values: list[float], digits: int = 0) -> str:
    if not values:
        return "-"
    q1, q2, q3 = np.percentile(values, [25, 50, 75])
    return f"{q2:.{digits}f} ({q1:.{digits}f}-{q3:.{digits}f})"


def _budget_shares(phases: list[dict]) -> str:
    """Median percent of an episode's simulated steps spent before arrival, between arrival and the
    first success, and after it: which phase a budget goes to, as the planner recorded it."""
    names = ("transfer", "precision", "holding")
    spent = np.array([[p[name] for name in names] for p in phases], dtype=float).reshape(-1, len(names))
    spent = spent[spent.sum(axis=1) > 0]
    if not len(spent):
        return "-"
    share = np.median(100 * spent / spent.sum(axis=1, keepdims=True), axis=0)
    return "/".join(f"{value:.0f}" for value in share)


def _twist_and_tilt(phases: list[dict]) -> str:
    """Median twist and tilt at the last step of the episodes that ended in position but not
    turned: whether the hand failed to roll the object about its own axis or to tilt that axis."""
    ends = [(p["twist_at_end"], p["tilt_at_end"]) for p in phases if p["outcome"] == "turning"]
    if not ends:
        return "-"
    twist, tilt = np.median(ends, axis=0)
    return f"{twist:.2f}/{tilt:.2f} of {len(ends)}"


def print_steps(path: str) -> None:
    """One episode's trace, a line per control step (the worst object's distance and rotation)."""
    demo = read_any_demonstration(path)
    distances, rotations = pose_errors(demo)
    worst = np.argmax(rotations, axis=-1)[:, None]  # the twist and tilt columns are this object's
    twist, tilt = (np.take_along_axis(error, worst, axis=-1)[:, 0] for error in axis_errors(demo))
    distance, rotation = distances.max(axis=-1), rotations.max(axis=-1)
    farthest = np.argmax(distances, axis=-1)[:, None]  # the height column is this object's
    height = np.take_along_axis(heights_above_goal(demo), farthest, axis=-1)[:, 0]
    print(f"{path}: return {sum(demo.rewards):.2f}, solved {demo.solved}")
    print(
        "step     cm  dz cm    rad  twist   tilt  reward  success  plan's best score (first -> last iteration)"
        "  iterations  sim steps"
    )
    for t in range(len(demo.rewards)):
        scores = np.asarray(demo.plan_best_scores[t]) if len(demo.plan_best_scores) > t else np.empty(0)
        expected = f"{scores[0]:9.3f} -> {scores[-1]:9.3f}" if len(scores) else "-"
        simulated = demo.plan_sim_steps[t] if len(demo.plan_sim_steps) > t else "-"
        print(
            f"{t:4d} {100 * distance[t]:6.1f} {100 * height[t]:+6.1f} {rotation[t]:6.2f} {twist[t]:6.2f} {tilt[t]:6.2f}"
            f" {demo.rewards[t]:7.3f} {demo.success[t]:8.0f}"
            f"  {expected:>43s}  {len(scores):10d}  {simulated:>9}"
        )


def print_steadiness(groups: list[str]) -> None:
    """Per group, the median and quartiles over its episodes of :func:`hold_steadiness`'s medians."""
    print(
        f"{'group':60s} {'episodes':>8s} {'arrive':>6s}  object dz cm/step  palm dz cm/step  correlation"
        "  action change/step"
    )
    for group in groups:
        demos = read_episode_group(group)
        held = [h for h in map(hold_steadiness, demos) if h is not None]
        cm = {name: [100 * h[name] for h in held] for name in ("object_height_change", "palm_height_change")}
        correlations = [h["correlation"] for h in held if h["correlation"] is not None]
        print(
            f"{group[-60:]:60s} {len(demos):8d} {len(held):6d}  {_quartiles(cm['object_height_change'], 2):>17s}"
            f"  {_quartiles(cm['palm_height_change'], 2):>15s}  {_quartiles(correlations, 2):>11s}"
            f"  {_quartiles([h['action_change'] for h in held], 1):>18s}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("groups", nargs="+", help="folders, files or quoted globs, one group each")
    parser.add_argument("--steps", action="store_true", help="trace each given episode step by step")
    parser.add_argument("--steadiness", action="store_true", help="how steady the goal's hand holds each group")
    parser.add_argument("--plot", metavar="PNG", help="also draw each group's distance and rotation per step")
    args = parser.parse_args(argv)
    if args.steps:
        for path in args.groups:
            print_steps(path)
        return 0
    if args.steadiness:
        print_steadiness(args.groups)
        return 0
    print(
        f"{'group':60s} {'episodes':>8s} {'arrive':>6s} {'succeed':>7s}  arrival step  first success  between"
        "  rad at arrival  ever within 0.1 rad  steps within 1 cm  sim steps % transfer/precision/holding"
        f"  ends {'/'.join(OUTCOMES)}  turning ends: twist/tilt rad"
    )
    read = []
    for group in args.groups:
        demos = read_episode_group(group)
        read.append(demos)
        phases = [phase_costs(demo) for demo in demos]
        arrived = [p["arrived_at_step"] for p in phases if p["arrived_at_step"] is not None]
        solved = [p["first_success_at_step"] for p in phases if p["first_success_at_step"] is not None]
        between = [
            p["first_success_at_step"] - p["arrived_at_step"]
            for p in phases
            if p["first_success_at_step"] is not None and p["arrived_at_step"] is not None
        ]
        turned = [p["rotation_at_arrival"] for p in phases if p["rotation_at_arrival"] is not None]
        in_position = [p["steps_in_position"] for p in phases if p["steps_in_position"] is not None]
        shares = _budget_shares(phases)
        ends = outcome_counts(phases)
        turned_later = sum(p["best_rotation_after_arrival"] < 0.1 for p in phases if p["arrived_at_step"] is not None)
        print(
            f"{group[-60:]:60s} {len(phases):8d} {len(arrived):6d} {len(solved):7d}  {_quartiles(arrived):>12s}"
            f"  {_quartiles(solved):>13s}  {_quartiles(between):>7s}  {_quartiles(turned, 2):>14s}"
            f"  {turned_later:>5d} of {len(arrived)}  {_quartiles(in_position):>15s}  {shares:>15s}  {ends:>10s}"
            f"  {_twist_and_tilt(phases):>12s}"
        )
    if args.plot:
        print(f"figure -> {plot_pose_profiles(read, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
