"""An option that acts only near an episode's end, tested by replanning recorded episodes' last steps.

    .venv/bin/python scripts/tail_experiment.py --results results/tail \\
        --episodes 'results/frontier/*_icem@0.5M_seed*.npz' --arms shrink_horizon=True --before-end 10
    .venv/bin/python scripts/tail_experiment.py --results results/tail --arms shrink_horizon=True --summarise-only

Each episode file is restored at ``before_end`` steps from its end and its remaining steps are planned
again by the episode's own configuration and by each arm (``KEY=VALUE+...`` overrides of it), from the
same state with the same random stream (:mod:`dexterity.experiments.tail`). Every arm of every episode
is kept in its own file in ``--results``, so a stopped run resumes where it was; the table pairs the
arms episode by episode (McNemar's exact test on success at the last step).
"""

from __future__ import annotations

import argparse
import glob
import sys

from dexterity.cluster import map_runs
from dexterity.experiments.tail import BASE, format_tail_ends, format_tail_pairs, pair_tails, read_tails, replan_tail
from dexterity.interrupts import exit_on_ctrl_c


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", required=True)
    parser.add_argument("--episodes", nargs="+", default=[], help="episode files or quoted globs")
    parser.add_argument("--arms", nargs="+", required=True, help="overrides of each episode's configuration")
    parser.add_argument("--before-end", type=int, default=10, help="steps replanned at each episode's end")
    parser.add_argument("--threads", type=int, default=1, help="CPUs per replanning")
    parser.add_argument("--ray", default="none", help="Ray address ('local': this machine); 'none' plans here")
    parser.add_argument("--shard", default="0/1", help="K/N: every N-th episode from the K-th (processes side by side)")
    parser.add_argument("--summarise-only", action="store_true")
    args = parser.parse_args(argv)
    try:
        shard, shards = (int(part) for part in args.shard.split("/"))
        if not 0 <= shard < shards:
            raise ValueError
    except ValueError:
        print(f"error: --shard takes K/N with 0 <= K < N, got {args.shard!r}", file=sys.stderr)
        return 2
    if not args.summarise_only:
        sources = sorted({path for pattern in args.episodes for path in glob.glob(pattern) if path.endswith(".npz")})
        if not sources:
            print("error: --episodes matched no .npz episode file", file=sys.stderr)
            return 2
        # seed-major order, so a run stopped part-way has covered the tasks and planners alike
        sources.sort(key=lambda path: (int(path.rsplit("seed", 1)[1].split(".")[0]), path))
        jobs = [  # a shard replans every arm of its episodes, so its pairs are complete as it goes
            {"source": s, "arm": arm, "before_end": args.before_end, "out": args.results, "nthread": args.threads}
            for s in sources[shard::shards]
            for arm in (BASE, *args.arms)
        ]
        with exit_on_ctrl_c("tail_experiment", args.results):
            map_runs(replan_tail, jobs, args.threads, None if args.ray == "none" else args.ray,
                     describe=lambda t: f"{t.source} from step {t.start}, {t.arm}: solved {t.solved}, tail return"
                     f" {sum(t.rewards):.2f}", desc=f"{len(jobs)} tails")  # fmt: skip
    tails = read_tails(args.results)
    for arm in args.arms:
        print(format_tail_pairs(pair_tails(tails, arm), arm))
    print(format_tail_ends(tails, [BASE, *args.arms]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
