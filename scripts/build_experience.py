"""Build an experience set (``dexterity.planning.experience``) from the solved episodes in a results folder.

    .venv/bin/python scripts/build_experience.py --name frontier0-9 --results results/frontier \\
        --tasks EggCatchUnderarm-v0 PenHandOver-v0 --seeds 10

writes ``results/experience/frontier0-9/{task}.npz`` for each task: every finished demonstration of the
task in the folder, of any planner and budget, whose seed is one of the ``--seeds`` from ``--first-seed``
(0) and which is solved at the last step. A planner with ``experience=frontier0-9 experience_rows=K``
then draws on it. Choose seeds apart from those the planner is measured on. What planning the episodes
simulated is printed and kept in the file: it is what the solved episodes cost, not the unsolved ones
planned beside them.
"""

from __future__ import annotations

import argparse

from dexterity.data.demonstration import load_demonstration
from dexterity.envs.registry import task_spec
from dexterity.envs.task import Task
from dexterity.planning.experience import (
    EXPERIENCE_ROOT,
    build_experience,
    experience_path,
    save_experience,
    solved_in_folder,
)
from dexterity.planning.runner import paper_episode_steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--name", required=True, help="the experience set's name")
    parser.add_argument("--results", required=True, help="the folder of demonstrations")
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, required=True, help="how many seeds, from --first-seed")
    parser.add_argument("--root", default=str(EXPERIENCE_ROOT))
    args = parser.parse_args()
    for env_id in args.tasks:
        paths = solved_in_folder(
            args.results, env_id, range(args.first_seed, args.first_seed + args.seeds), paper_episode_steps(env_id)
        )
        task = Task.from_spec(task_spec(env_id))
        experience = build_experience([load_demonstration(p) for p in paths], task, [p.name for p in paths])
        out = save_experience(experience_path(args.name, env_id, args.root), experience)
        print(
            f"{env_id}: {experience.episodes} solved episodes, {experience.sim_steps / 1e6:.2f}M steps simulated"
            f" to plan them -> {out}"
        )


if __name__ == "__main__":
    main()
