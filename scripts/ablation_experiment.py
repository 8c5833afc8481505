"""The paper's trajectory-optimisation ablation (section 5.3) at the ``quick`` budget.

MPPI (kappa 20), modification 1 only (elites duplicated), modifications 1 + 2 (and carry-over)
and the full TOPDM (1 + 2 + 3, sparse noise: the ``quick`` preset), all with quick's horizon 10,
8 iterations and 200 rollouts, on ``--seeds`` seeds. Episodes run as Ray tasks of one CPU each
(:func:`dexterity.planning.runs.plan_runs`) and resume from their checkpoints, so running the command
again finishes an interrupted experiment; a finished episode is never planned twice.

    .venv/bin/python scripts/ablation_experiment.py --results results/ablation-egg --seeds 2

Writes one demonstration per method and seed, ``summary.json`` (the table, machine, versions)
and ``summary.png`` (success rate and sum of rewards per method, as the paper's Figure 4).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import dexterity  # noqa: F401
from dexterity.cluster import LOCAL
from dexterity.evaluation import format_table, method_of, plot_summary, summarise
from dexterity.files import atomic_write_bytes
from dexterity.interrupts import exit_on_ctrl_c
from dexterity.planning.config import preset
from dexterity.planning.runs import Run, plan_runs
from dexterity.provenance import library_versions, machine

QUICK_BUDGET = {"horizon": 10, "iterations": 8, "population": 200}
# label in the figure -> the preset whose search it runs, at the quick budget
METHODS = {
    "MPPI, kappa 20": "mppi-kappa20",
    "mod. 1 (elites duplicated)": "ablation-mod1",
    "mod. 1+2 (+ carry-over)": "ablation-mod12",
    "TOPDM, mod. 1+2+3 (+ sparse noise)": "quick",
}


def config_of(name: str, budget: dict[str, int]):
    """At quick's own budget the full method is the ``quick`` preset itself (its runs are reused)."""
    if name == "quick":
        return preset("quick") if budget == QUICK_BUDGET else preset("ablation-full", **budget)
    return preset(name, **budget)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, required=True)
    parser.add_argument("--env-id", default="EggHandOver-v0")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--episode-steps", type=int, default=None, help="default: the paper's")
    parser.add_argument("--budget", nargs=3, type=int, metavar=("HORIZON", "ITERATIONS", "POPULATION"))
    parser.add_argument("--ray", default=LOCAL, help="Ray address (default: this machine)")
    args = parser.parse_args(argv)
    budget = dict(zip(QUICK_BUDGET, args.budget)) if args.budget else QUICK_BUDGET
    try:
        if args.seeds < 1:
            raise ValueError("--seeds must be at least 1")
        configs = {label: config_of(name, budget) for label, name in METHODS.items()}
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    runs = [
        Run(args.env_id, config, seed, args.episode_steps) for seed in range(args.seeds) for config in configs.values()
    ]

    def describe(demo) -> str:
        return f"{method_of(demo)} seed {demo.seed}: solved {demo.solved}, return {sum(demo.rewards):.2f}"

    with exit_on_ctrl_c("ablation_experiment", args.results):
        demos = plan_runs(runs, args.results, threads=1, ray=args.ray, describe=describe)
    label_of = {method_of(demo): label for demo, label in zip(demos, [*METHODS] * args.seeds)}
    rows = [dataclasses.replace(row, method=label_of[row.method]) for row in summarise(demos)]
    rows.sort(key=lambda row: list(METHODS).index(row.method))
    print(format_table(rows))
    plot_summary(rows, args.results / "summary.png")
    summary = {
        "experiment": f"TOPDM ablation on {args.env_id} at the budget {budget}",
        "machine": machine(),
        "versions": library_versions(),
        "presets": METHODS,
        "rows": [{**dataclasses.asdict(row), "success_rate": row.success_rate} for row in rows],
    }
    atomic_write_bytes(args.results / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    print(f"-> {args.results / 'summary.png'}, {args.results / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
