"""Compute-vs-success frontier of the planners (the sample-efficient planning issue).

    .venv/bin/python scripts/frontier_experiment.py --results results/frontier --seeds 3
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier-screen \\
        --methods adaptive spline+knots=0 --budgets 0.5e6 --seeds 1
    .venv/bin/python scripts/frontier_experiment.py --results results/generalisation \\
        --generalisation --methods icem --budgets 0.5e6 --seeds 3
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier \\
        --methods icem+attempts=4 --budgets 2e6 --seeds 10
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier --summarise-folder --markdown
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier --summarise-folder --featured
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier \\
        --paired icem+log_reward_weight=0.1@0.5M icem@0.5M
    .venv/bin/python scripts/frontier_experiment.py --results results/frontier-avx512 \\
        --paired icem+log_reward_weight=0.1@0.5M icem+log_reward_weight=0.1@0.5M --against-results results/frontier

Plans every task x method x budget x seed as Ray tasks of ``--threads`` CPUs on this machine (or
``--ray ADDRESS``), resuming every run from its file, then writes ``summary.json`` and
``frontier.png`` into ``--results`` and prints the table. ``--summarise-folder`` plans nothing: it
summarises every finished run in the folder afresh. ``--paired`` plans nothing either: it compares
two of the summary's points on the seeds both have run (``--against-results``: the second from another
folder). ``--markdown`` prints the table seed by seed
in Markdown, as the README's tables are, and ``--featured`` a row per method and budget of the
figure's coloured lines, the README's frontier table. ``attempts=N`` in a method restarts each
unsolved episode up to N attempts in all, splitting the budget between them (``icem+attempts=4``
at 2M plans ``icem@0.5M`` up to 4 times; its first attempts are the runs of ``icem`` at 0.5M).
"""

from __future__ import annotations

import argparse
import sys

from dexterity.cluster import LOCAL
from dexterity.experiments.frontier import (
    BUDGETS,
    DEVELOPMENT_TASKS,
    GENERALISATION_TASKS,
    METHODS,
    featured_table,
    format_points,
    markdown_points,
    read_points,
    run_frontier,
    summarise_folder,
)
from dexterity.experiments.paired import format_pairings, paired
from dexterity.interrupts import exit_on_ctrl_c


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", required=True)
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--tasks", nargs="+", default=list(DEVELOPMENT_TASKS))
    which.add_argument(
        "--generalisation",
        action="store_true",
        help=f"the tasks reported only ({', '.join(GENERALISATION_TASKS)}), budgets per 50 steps",
    )
    parser.add_argument(
        "--per-50-steps",
        action="store_true",
        help="budgets per 50 control steps, as the goal states them (75-step episodes get 1.5x)",
    )
    parser.add_argument(
        "--methods", nargs="+", default=list(METHODS), help="presets, or preset+KEY=VALUE... (attempts=N: restarts)"
    )
    parser.add_argument("--budgets", nargs="+", type=float, default=list(BUDGETS), help="env steps per episode")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="CPUs per run")
    parser.add_argument("--ray", default=LOCAL, help="Ray address; 'none' plans in this process")
    parser.add_argument("--summarise-only", action="store_true", help="plan nothing: summarise the finished runs")
    parser.add_argument(
        "--summarise-folder",
        action="store_true",
        help="plan nothing: summarise every finished run in --results afresh, whatever methods and budgets",
    )
    parser.add_argument(
        "--paired",
        nargs=2,
        metavar=("METHOD", "AGAINST"),
        help="plan nothing: compare two points of the summary (method or method@budget) on their common seeds",
    )
    parser.add_argument(
        "--against-results",
        metavar="FOLDER",
        help="with --paired: read AGAINST from this results folder (the same preset planned again elsewhere)",
    )
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument("--markdown", action="store_true", help="print the points as a Markdown table, seed by seed")
    shown.add_argument(
        "--featured",
        action="store_true",
        help="print the figure's coloured lines as a Markdown table, a row per method and budget",
    )
    args = parser.parse_args(argv)
    show = markdown_points if args.markdown else featured_table if args.featured else format_points
    if args.against_results and not args.paired:
        parser.error("--against-results needs --paired")
    if args.paired:
        other = args.against_results
        try:
            against = read_points(other) if other else None
            print(format_pairings(paired(read_points(args.results), *args.paired, against, other or "")))
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        return 0
    if args.summarise_folder:
        try:
            points, left_out = summarise_folder(args.results)
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print(show(points))
        for why, names in left_out.items():
            print(f"left out, {why}: {', '.join(names)}")
        return 0
    if args.generalisation:
        args.tasks, args.per_50_steps = list(GENERALISATION_TASKS), True
    try:
        with exit_on_ctrl_c("frontier_experiment", args.results):
            points = run_frontier(
                args.results,
                args.tasks,
                args.methods,
                args.budgets,
                range(args.first_seed, args.first_seed + args.seeds),
                args.threads,
                None if args.ray == "none" else args.ray,
                plan=not args.summarise_only,
                per_50_steps=args.per_50_steps,
            )
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(show(points))
    return 0


if __name__ == "__main__":
    sys.exit(main())
