"""Whether experience proposals (``dexterity.planning.experience``) led, or would have led, the plans of episodes.

    .venv/bin/python scripts/experience_use.py \\
        'results/frontier/EggCatchUnderarm-v0_icem+experience=frontier0-9+*@0.5M_seed1?.npz'

For each episode planned with ``experience_rows``: the plans whose first iteration's best row was an
experience proposal (the proposals are scored again from the recorded state and previous action, as the
plan scored them, and compared with the best score the plan recorded after its first iteration), and
those whose best after the last iteration still was one (the executed action was a proposal's own). A
plan the proposals led and then improved on executed a descendant of one.

    .venv/bin/python scripts/experience_use.py --experience frontier0-9 --rows 8 \\
        'results/frontier/EggCatchUnderarm-v0_icem+log_reward_weight=0.1@0.5M_seed1?.npz'

asks the same of episodes planned without experience, from their own states: the plans whose best, after
all their iterations, that many proposals would have beaten, and so been executed in its place.

Plans whose proposals all score the same are not counted: the object is out of the hands' reach
(dropped, or lying still), every sequence ties, and a tie says nothing. Nothing is planned again: each
step costs the proposals' rollouts.
"""

from __future__ import annotations

import argparse
import glob
from dataclasses import dataclass

import numpy as np

from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.experiments.tail import episode_config
from dexterity.planning.experience import EXPERIENCE_ROOT, experience_path, load_experience
from dexterity.planning.planner import Planner
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot

TIE = 1e-9  # scores this close are one score: the same rollout scored again


@dataclass
class Use:
    """The steps whose plan's best the proposals equalled after its first and its last iteration, or beat
    after its last, and how many plans were not counted (every proposal tied)."""

    first: list[int]
    last: list[int]
    beaten: list[int]
    ties: int


def proposal_use(demo: Demonstration, root: str, experience: str | None = None, rows: int = 0) -> Use:
    """:class:`Use` of ``demo``'s plans by its own experience rows, or by ``rows`` of ``experience``'s."""
    config = episode_config(demo)
    if experience:
        config = config.with_overrides(experience=experience, experience_rows=rows)
    env = make_planning_env(demo.env_id)
    proposals = load_experience(experience_path(config.experience, demo.env_id, root), demo.env_id, env.model.nu)
    engine = RolloutEngine(env.task, chunk=config.experience_rows, nthread=1)
    steps = int(demo.config.get("episode_steps", demo.steps))
    planner = Planner(config, engine, steps, np.random.default_rng(0), proposals)
    firsts, lasts = ([float(scores[i]) for scores in demo.plan_best_scores] for i in (0, -1))
    use = Use([], [], [], 0)
    try:
        for t in range(demo.steps):
            state = demo.initial_state if t == 0 else demo.states[t - 1]
            planner.previous_action = np.zeros(env.model.nu) if t == 0 else np.asarray(demo.actions[t - 1])
            planner.has_previous_action = t > 0
            scores = planner.proposal_scores(Snapshot(state, demo.goal, t), t)
            if np.ptp(scores) <= TIE:
                use.ties += 1
                continue
            best = float(np.max(scores))
            for steps_where, score in ((use.first, firsts[t]), (use.last, lasts[t])):
                if abs(best - score) <= TIE:
                    steps_where.append(t)
            if best > lasts[t] + TIE:
                use.beaten.append(t)
    finally:
        engine.close()
    return use


def listed(steps: list[int]) -> str:
    return f"{len(steps)} ({' '.join(map(str, steps))})" if steps else "0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("patterns", nargs="+", help="demonstration files or quoted globs")
    parser.add_argument("--experience", help="for episodes planned without it: the experience set to propose from")
    parser.add_argument("--rows", type=int, default=8, help="with --experience: how many proposals a plan gets")
    parser.add_argument("--root", default=str(EXPERIENCE_ROOT), help="where the experience sets lie")
    args = parser.parse_args()
    totals = {"plans": 0, "beaten": 0}
    for path in sorted({p for pattern in args.patterns for p in glob.glob(pattern)}):
        demo = load_demonstration(path)
        own = bool(demo.config.get("experience_rows"))
        if not own and not args.experience:
            print(f"{path}: planned without experience rows; pass --experience to ask what they would have done")
            continue
        use = proposal_use(demo, args.root, None if own else args.experience, args.rows)
        counted = demo.steps - use.ties
        totals["plans"] += counted
        totals["beaten"] += len(use.beaten)
        head = f"{demo.env_id} seed {demo.seed}: of {counted} plans counted ({use.ties} tied)"
        if own:
            print(f"{head}, the proposals led {listed(use.first)} and were executed at {listed(use.last)}")
        else:
            print(f"{head}, {args.rows} proposals would have beaten the best of {listed(use.beaten)}")
    if args.experience:
        print(f"in all: the proposals would have beaten the best of {totals['beaten']} of {totals['plans']} plans")


if __name__ == "__main__":
    main()
