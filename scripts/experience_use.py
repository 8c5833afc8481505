"""Whether the experience rows (``dexterity.planning.experience``) led the plans of finished episodes.

    .venv/bin/python scripts/experience_use.py \\
        'results/frontier/EggCatchUnderarm-v0_icem+experience=frontier0-9+*@0.5M_seed1?.npz'

For each episode planned with ``experience_rows``, the plans whose first iteration's best row was an
experience proposal (the proposals are scored again from the recorded state and previous action, as the
plan scored them, and compared with the best score the plan recorded after its first iteration), and
those whose best after the last iteration still was one (the executed action was a proposal's own). A
plan the proposals led and then improved on executed a descendant of one. Plans whose proposals all score
the same are not counted: the object is out of the hands' reach (dropped, or lying still), every sequence
ties, and a tie says nothing. Nothing is planned again: each step costs the proposals' rollouts.
"""

from __future__ import annotations

import argparse
import glob

import numpy as np

from dexterity.data.demonstration import load_demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.experiments.tail import episode_config
from dexterity.planning.experience import EXPERIENCE_ROOT, experience_path, load_experience
from dexterity.planning.planner import Planner
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot


def led_plans(demo, root: str) -> tuple[list[int], list[int], int]:
    """The steps whose plan's best after its first iteration, and after its last, was an experience proposal,
    and how many plans were not counted (all proposals tied)."""
    config = episode_config(demo)
    env = make_planning_env(demo.env_id)
    experience = load_experience(experience_path(config.experience, demo.env_id, root), demo.env_id, env.model.nu)
    engine = RolloutEngine(env.task, chunk=config.experience_rows, nthread=1)
    steps = int(demo.config.get("episode_steps", demo.steps))
    planner = Planner(config, engine, steps, np.random.default_rng(0), experience)
    firsts, lasts = ([float(scores[i]) for scores in demo.plan_best_scores] for i in (0, -1))
    led, executed, ties = [], [], 0
    try:
        for t in range(demo.steps):
            state = demo.initial_state if t == 0 else demo.states[t - 1]
            planner.previous_action = np.zeros(env.model.nu) if t == 0 else np.asarray(demo.actions[t - 1])
            planner.has_previous_action = t > 0
            proposed = planner.proposal_scores(Snapshot(state, demo.goal, t), t)
            if np.ptp(proposed) <= 1e-9:  # every sequence scores the same: the object is out of the hands' reach
                ties += 1
                continue
            best = float(np.max(proposed))
            if np.isclose(best, firsts[t], rtol=0, atol=1e-9):
                led.append(t)
            if np.isclose(best, lasts[t], rtol=0, atol=1e-9):
                executed.append(t)
    finally:
        engine.close()
    return led, executed, ties


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("patterns", nargs="+", help="demonstration files or quoted globs")
    parser.add_argument("--root", default=str(EXPERIENCE_ROOT), help="where the experience sets lie")
    args = parser.parse_args()
    for path in sorted({p for pattern in args.patterns for p in glob.glob(pattern)}):
        demo = load_demonstration(path)
        if not demo.config.get("experience_rows"):
            print(f"{path}: planned without experience rows")
            continue
        led, executed, ties = led_plans(demo, args.root)
        print(
            f"{demo.env_id} seed {demo.seed}: the proposals led {len(led)} of {demo.steps} plans (steps"
            f" {' '.join(map(str, led)) or 'none'}), were executed unchanged at {len(executed)};"
            f" {ties} plans not counted (every proposal tied: the object out of reach)"
        )


if __name__ == "__main__":
    main()
