"""Is a reached goal a resting pose? Hold the hands still in it and watch the object.

    .venv/bin/python scripts/hold_still.py ../shared/data/scdm/prerun/EggHandOver-v0 \\
        'results/frontier/EggHandOver-v0_icem+horizon=20@2M_seed?.npz'

Each argument is a group (a folder, a file or a quoted glob) of our demonstrations or the authors'
published trajectories. Every episode that succeeds is restored a few steps after its first success
(``--after``), and the action it executed last is then held for ``--steps`` steps: the position
targets stay where they were, so the hands keep still. If the object stays in the goal, holding it
is a matter of doing nothing and a plan only has to find that; if it rolls away, every step of
holding needs its own plan, which is what the planners' budgets after the first success pay for.
Prints, per group: the reward per step while held (median and quartiles over the episodes), how
many of the held steps pass the success test, and the reward the episode itself got over the same
steps.
"""

from __future__ import annotations

import argparse

import numpy as np

from dexterity.data.convert import read_episode_group
from dexterity.data.demonstration import Demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.sim.state import Snapshot


def held_still(demo: Demonstration, start: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Rewards and successes of ``steps`` steps from state ``start`` holding ``actions[start - 1]``."""
    env = make_planning_env(demo.env_id)
    env.set_state(Snapshot(demo.states[start - 1], demo.goal, start))
    rewards, successes = [], []
    for _ in range(steps):
        _, reward, _, _, info = env.step(demo.actions[start - 1])
        rewards.append(reward)
        successes.append(info["is_success"])
    env.close()
    return np.array(rewards), np.array(successes, dtype=bool)


def _median_quartiles(values: np.ndarray) -> str:
    q1, q2, q3 = np.percentile(values, [25, 50, 75])
    return f"{q2:.2f} ({q1:.2f}-{q3:.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("groups", nargs="+", help="folders, files or quoted globs of episodes")
    parser.add_argument("--after", type=int, default=3, help="steps after the first success to start holding")
    parser.add_argument("--steps", type=int, default=10, help="steps to hold still")
    args = parser.parse_args()
    for group in args.groups:
        held, recorded, passed, own_passed = [], [], [], []
        for demo in read_episode_group(group):
            succeeded = np.flatnonzero(np.asarray(demo.success) > 0)
            if len(succeeded) == 0:
                continue
            start = int(succeeded[0]) + 1 + args.after
            if start + args.steps > len(demo.actions):
                continue
            rewards, successes = held_still(demo, start, args.steps)
            held.append(rewards)
            recorded.append(np.asarray(demo.rewards[start : start + args.steps]))
            passed.append(int(successes.sum()))
            own_passed.append(int(np.sum(np.asarray(demo.success[start : start + args.steps]) > 0)))
        if not held:
            print(f"{group}: no episode succeeds early enough to hold for {args.steps} steps")
            continue
        held, recorded = np.array(held), np.array(recorded)
        steps = "  ".join(f"{k + 1}: {_median_quartiles(held[:, k])}" for k in (0, 2, 4, args.steps - 1))
        print(f"{group}: {len(held)} episodes, held from {args.after} steps after the first success")
        print(f"  reward while held, step {steps}")
        print(
            f"  steps that succeed, median of {args.steps}: held {np.median(passed):.0f}, the episode's own "
            f"{np.median(own_passed):.0f}; reward per step, median: held {np.median(held):.2f}, "
            f"the episode's own {np.median(recorded):.2f}"
        )


if __name__ == "__main__":
    main()
