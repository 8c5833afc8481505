"""Is a stuck episode's state a dead end, or only beyond its planner's search? One plan from it, bigger.

    .venv/bin/python scripts/search_probe.py --step 30 \\
        results/frontier/EggHandOver-v0_icem@0.5M_seed5_attempt2.npz \\
        --arms population=1000+iterations=20+schedule=constant+patience=0+stop_when_held=False+budget_bank=False

Episodes that end in place but turned 0.2-0.5 rad from their goal often hold that pose for 30
steps while every plan's search, a local one around the last plan's elites, finds nothing better.
Each episode is restored after step ``--step - 1`` (its planner warm-started from the actions it went
on to execute, as a branch restart is) and planned once by its own configuration and by each arm
(``KEY=VALUE+...`` overrides of it), from the same random stream; the plan's best sequence is then
executed open-loop in the environment over its horizon. If a search as wide as the authors' finds
a sequence that succeeds within the horizon where the episode's own does not, the state is not a
dead end and the budget per step is what is missing; if neither does, the grasp is.
Prints, per episode and arm: the simulated steps of the plan, its best score, and over the executed
horizon the closest rotation and distance to the goal and the steps that pass the success test.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass

import numpy as np

from dexterity.coupling import couple_sequence
from dexterity.data.demonstration import load_demonstration
from dexterity.experiments.tail import BASE, arm_config, restored_run, worst_pose_errors
from dexterity.files import atomic_write_json


@dataclass(frozen=True)
class Probe:
    """One plan from a recorded state and its best sequence executed over the horizon."""

    env_id: str
    seed: int
    step: int
    arm: str
    simulated_steps: int
    best_score: float
    rewards: list[float]  # of the executed best sequence, step by step
    success: list[bool]
    rotations: list[float]  # the worst object's, after each executed step
    distances: list[float]
    # how many different first steps the plan's kept elites hold (keep_elites of them; 0 when it
    # keeps none): a search that improves only the later steps ends with its elites agreeing on it
    distinct_first_steps: int

    def line(self) -> str:
        return (f"{self.env_id} seed {self.seed} from step {self.step}, {self.arm}: "
                f"{self.simulated_steps / 1e3:.0f} k steps, best score {self.best_score:.2f}; over "
                f"{len(self.rewards)} steps executed: rotation {self.rotations[0]:.2f} after the first, at best "
                f"{min(self.rotations):.2f} rad, distance at best {min(self.distances) * 100:.1f} cm, "
                f"{sum(self.success)} steps succeed; its kept elites hold "
                f"{self.distinct_first_steps} first steps")  # fmt: skip


def probe(path: str, arm: str, step: int, nthread: int = 1) -> Probe:
    """Plan once at ``step`` of the episode at ``path`` with ``arm`` and execute the plan's best sequence."""
    demo = load_demonstration(path)
    config = arm_config(demo, arm)
    stream = np.random.default_rng(np.random.SeedSequence(demo.seed, spawn_key=(3, step)))
    with restored_run(demo, config, step, stream, nthread) as (env, planner):
        _, stats = planner.plan(env.get_state(), step)
        means = planner.previous_best[None, : config.horizon]
        actions = couple_sequence(means, np.asarray(demo.actions[step - 1])[None], np.array([True]), config.beta)[0]
        rewards, success, rotations, distances = [], [], [], []
        for action in actions:
            observation, reward, _, _, info = env.step(action)
            distance, rotation = worst_pose_errors(observation)
            rewards.append(float(reward))
            success.append(bool(info["is_success"]))
            distances.append(distance)
            rotations.append(rotation)
        elites = planner.previous_elites
        distinct = 0 if elites is None else len(np.unique(elites[:, 0], axis=0))
    return Probe(demo.env_id, demo.seed, step, arm, int(stats.simulated_steps), float(stats.best_scores[-1]),
                 rewards, success, rotations, distances, distinct)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("episodes", nargs="+")
    parser.add_argument(
        "--step", type=int, nargs="+", required=True, help="plan at these steps, each from the state before it"
    )
    parser.add_argument("--arms", nargs="*", default=[], help="overrides of each episode's configuration")
    parser.add_argument(
        "--without-base", action="store_true", help="only the arms, not the episode's own configuration"
    )
    parser.add_argument("--json", help="also write every probe to this file, as a list of objects")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    arms = args.arms if args.without_base else [BASE, *args.arms]
    if not arms:
        parser.error("--without-base needs --arms")
    probes = []
    for path in args.episodes:
        for step in args.step:
            for arm in arms:
                try:
                    probes.append(probe(path, arm, step, args.threads))
                except ValueError as error:
                    print(f"error: {path}, {arm}: {error}", file=sys.stderr)
                    return 2
                print(probes[-1].line(), flush=True)
                if args.json:  # rewritten after every probe, so an interrupted run keeps what it measured
                    atomic_write_json(args.json, [asdict(p) for p in probes])
    return 0


if __name__ == "__main__":
    sys.exit(main())
