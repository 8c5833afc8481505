"""PenSpin: plain TD3 vs TD3 + demonstration restarts, with (beta 0.7) and without (beta 1.0) coupling.

With ``--planner-demos``, a fourth method restarts from this project's own TOPDM demonstrations
instead of the authors' (beta 0.7).

The experiment of the paper's Figure 4 (TD3 vs TD3 + demo restarts) and Appendix B (beta 0.7 vs
1.0), scaled to a total budget of environment steps shared equally by every run (3 methods x
``--seeds`` seeds). The paper trains 10 seeds for 10M steps each; a budget that fits an hour of
a 2-core machine gives each run about 1% of that, so expect the early part of the curves only.

    .venv/bin/python scripts/penspin_experiment.py --results results/penspin --total-steps 600000

Everything goes under ``--results``: one run folder per method and seed (checkpoint, policy,
curve; see :mod:`dexterity.rl.trainer`), ``curves.csv`` (every evaluation of every run),
``penspin.png`` (median and min/max band over seeds, as Figure 5) and ``summary.json`` (machine,
versions, per-run results, throughput, and the projected wall time of the paper's 10M steps).
Running the same command again resumes interrupted runs and skips finished ones.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dexterity  # noqa: F401
from dexterity.files import atomic_write_json, read_json_object
from dexterity.interrupts import exit_on_ctrl_c
from dexterity.overrides import parse_overrides
from dexterity.provenance import library_versions, machine
from dexterity.rl import PRESETS, td3_preset, train
from dexterity.rl.curves import EvalRecord, plot_curves, read_curves, write_curves
from dexterity.rl.throughput import Throughput
from dexterity.rl.trainer import CURVE_CSV, PAPER_TOTAL_STEPS, SUMMARY, read_summary

ENV_ID = "PenSpin-v0"
EPISODE_STEPS = 250
PAPER_SEEDS = 10
DEFAULT_DEMOS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "scdm" / "penspin_demos"
# label in the plot -> (run folder, preset, demonstrations: the authors' or our planner's)
METHODS = {
    "TD3": ("td3", "td3-only", "authors"),
    "TD3 + demo restarts, beta 0.7": ("td3-demos-beta0.7", "paper", "authors"),
    "TD3 + demo restarts, beta 1.0": ("td3-demos-beta1.0", "paper-no-coupling", "authors"),
}
PLANNER_DEMOS_METHOD = {"TD3 + our TOPDM demo restarts, beta 0.7": ("td3-planner-demos-beta0.7", "paper", "planner")}


def methods(args: argparse.Namespace) -> dict[str, tuple[str, str, str]]:
    return {**METHODS, **(PLANNER_DEMOS_METHOD if args.planner_demos else {})}


log = logging.getLogger("penspin_experiment")


@dataclass(frozen=True)
class Job:
    """One method and seed."""

    preset: str
    overrides: dict[str, Any]
    seed: int
    out_dir: Path
    demos: Path
    steps: int
    threads: int


def run(job: Job) -> Path:
    """Train (or resume) one run; in a process of its own when there are several workers."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", force=True)
    config = td3_preset(job.preset, **job.overrides)
    demos = [job.demos] if config.uses_demonstrations else []
    train(ENV_ID, config, demos, job.seed, job.out_dir, job.steps, torch_threads=job.threads)
    return job.out_dir


def _run_record(seed: int, rows: list[EvalRecord], summary: dict[str, Any]) -> dict[str, Any]:
    return {
        "seed": seed,
        "steps": summary["step"],
        "final_eval_return": rows[-1].eval_return,
        "best_eval_return": max(r.eval_return for r in rows),
        "final_spin_steps": rows[-1].spin_steps,
        "best_spin_steps": max(r.spin_steps for r in rows),
        "longest_spin_of_any_episode": max(r.spin_steps_max for r in rows),
        "throughput": Throughput.from_dict(summary["throughput"]).rates(),
        "projected_hours_for_10M_steps": summary["projected_hours_for_10M_steps"],
    }


def earlier_wall_seconds(results: Path) -> list[float]:
    """Wall time of the earlier invocations that this one resumes or extends (from their summary)."""
    path = results / "summary.json"
    if not path.is_file():
        return []
    summary = read_json_object(path, ("wall_seconds",), "delete it to start the experiment's timing afresh")
    return summary.get("wall_seconds_by_invocation", [summary["wall_seconds"]])


def summarise(args: argparse.Namespace, steps: int, wall_seconds: list[float]) -> None:
    """Combined curves, the Figure 5 plot and the summary, from every run folder written so far."""
    groups: dict[str, list[list[EvalRecord]]] = {}
    results: dict[str, Any] = {}
    total = Throughput()
    for label, (folder, preset_name, source) in methods(args).items():
        groups[label], records = [], []
        for seed in range(args.seeds):
            run_dir = args.results / folder / f"seed{seed}"
            if not (run_dir / SUMMARY).is_file():
                continue
            (runs,) = read_curves(run_dir / CURVE_CSV).values()
            summary = read_summary(run_dir / SUMMARY)
            groups[label].append(runs[0])
            records.append(_run_record(seed, runs[0], summary))
            total = total + Throughput.from_dict(summary["throughput"])
        results[label] = {
            "preset": preset_name,
            "demonstrations": str(args.planner_demos if source == "planner" else args.demos),
            "config": td3_preset(preset_name, **args.overrides).to_dict(),
            "runs": records,
        }
    write_curves(args.results / "curves.csv", groups)
    plot_curves(groups, args.results / "penspin.png", f"{ENV_ID}, {steps:,} steps per run")
    projected = total.projected_seconds(PRESETS["paper"], PAPER_TOTAL_STEPS, EPISODE_STEPS)
    atomic_write_json(
        args.results / "summary.json",
        {
            "experiment": f"{ENV_ID}: TD3 vs TD3 + demonstration restarts (beta 0.7 and 1.0)",
            "total_step_budget": args.total_steps,
            "steps_per_run": steps,
            "seeds": args.seeds,
            "overrides": {key: repr(value) for key, value in args.overrides.items()},
            "demonstrations": str(args.demos),
            "workers": args.workers,
            "torch_threads_per_run": args.threads,
            "wall_seconds": sum(wall_seconds),
            "wall_seconds_by_invocation": wall_seconds,
            "machine": machine(),
            "versions": library_versions(),
            "methods": results,
            "throughput_all_runs": {**total.to_dict(), **total.rates()},
            "projected_hours_for_10M_steps_per_run": None if projected is None else projected / 3600,
            "projected_days_for_the_papers_experiment": None
            if projected is None
            else projected * PAPER_SEEDS * len(METHODS) / args.workers / 86400,
            "projection": (
                "one run of 10M steps at the rates measured here (for the networks and batch size of these"
                " runs), with the paper's 25k warm-up steps and 10 evaluation episodes every 5k steps; the"
                f" paper's experiment is {PAPER_SEEDS} seeds of each of the {len(METHODS)} methods,"
                f" {args.workers} run(s) at a time"
            ),
        },
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", type=Path, required=True, help="folder for every output")
    parser.add_argument("--total-steps", type=int, required=True, help="env steps of all runs together, split equally")
    parser.add_argument("--seeds", type=int, default=2, help="seeds per method (default 2)")
    parser.add_argument("--demos", type=Path, default=DEFAULT_DEMOS, help="demonstration file or folder")
    parser.add_argument("--planner-demos", type=Path, help="our planner's PenSpin demonstrations: adds a method")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="config")
    parser.add_argument("--workers", type=int, default=1, help="runs in parallel, one process each (default 1)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    try:
        args.overrides = parse_overrides(args.overrides)
        for _, preset_name, _ in methods(args).values():
            td3_preset(preset_name, **args.overrides)
        if min(args.seeds, args.workers, args.threads) < 1:
            raise ValueError("--seeds, --workers and --threads must be at least 1")
        runs = len(methods(args)) * args.seeds
        steps = args.total_steps // runs
        if steps < 1:
            raise ValueError(f"--total-steps {args.total_steps} leaves no step for each of {runs} runs")
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    jobs = [
        Job(
            preset_name,
            args.overrides,
            seed,
            args.results / folder / f"seed{seed}",
            args.planner_demos if source == "planner" else args.demos,
            steps,
            args.threads,
        )
        for seed in range(args.seeds)
        for folder, preset_name, source in methods(args).values()
    ]
    log.info("%d runs of %d steps each into %s", len(jobs), steps, args.results)
    earlier = earlier_wall_seconds(args.results)
    started = time.perf_counter()
    with exit_on_ctrl_c("penspin_experiment", args.results):
        if args.workers == 1:
            for job in jobs:
                run(job)
                summarise(args, steps, [*earlier, time.perf_counter() - started])
        else:
            with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                for _ in pool.imap_unordered(run, jobs):
                    summarise(args, steps, [*earlier, time.perf_counter() - started])
    log.info("done: %s", args.results / "summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
