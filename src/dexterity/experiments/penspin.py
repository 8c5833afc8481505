"""PenSpin (Figure 5) and the action-coupling ablation (Appendix B), at a fraction of the budget.

Figure 5: TOPDM and MPPI plan 250-step episodes (their return is a level, one per seed); TD3 and
TD3 + demonstration restarts learn from ``fraction x 10M`` steps (their warm-up, restart decay and
evaluation spacing compressed alike: :func:`~dexterity.experiments.budget.td3_config`), the restarts drawn from the
TOPDM episodes this experiment planned (or any demonstrations given). Curves are the median over
seeds with a min-max band, as the paper draws them. Appendix B: TD3 + restarts with beta 0.7
against 1.0, every run drawn. Planned episodes resume from their files and training runs from
their checkpoints, so an interrupted experiment continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dexterity.cluster import map_runs
from dexterity.experiments.budget import planner_runs, rl_steps, td3_config
from dexterity.files import atomic_write_bytes, atomic_write_json
from dexterity.planning.runs import plan_runs
from dexterity.provenance import library_versions, machine

ENV_ID = "PenSpin-v0"
FIGURE_5_LEARNERS = {"TD3": "td3-only", "TD3 + demo restarts": "paper"}
APPENDIX_B_LEARNERS = {"beta 0.7": "paper", "beta 1.0": "paper-no-coupling"}
PLANNERS = ("TOPDM", "MPPI")


def _train_job(
    preset_name: str, overrides: dict, demos: list[str], seed: int, out_dir: str, fraction: float, threads: int
):
    """One training run (resumed from its checkpoint if it has one); its evaluation curve."""
    from dexterity.rl import train

    config = td3_config(preset_name, fraction, overrides)
    result = train(ENV_ID, config, demos if config.uses_demonstrations else [], seed, out_dir, torch_threads=threads)
    return [dataclasses.asdict(record) for record in result.curve]


def _train_all(learners: dict[str, str], out: Path, seeds: int, fraction: float, demos, overrides, ray, threads):
    jobs = [
        {
            "preset_name": preset_name,
            "overrides": overrides,
            "demos": [str(d) for d in demos],
            "seed": seed,
            "out_dir": str(out / "td3" / preset_name / f"seed{seed}"),
            "fraction": fraction,
            "threads": max(threads, 1),
        }
        for preset_name in learners.values()
        for seed in range(seeds)
    ]
    curves = map_runs(_train_job, jobs, max(threads, 1), ray, lambda curve: f"trained to step {curve[-1]['step']}")
    by_label: dict[str, list[list[dict]]] = {label: [] for label in learners}
    for job, curve in zip(jobs, curves):
        label = next(label for label, name in learners.items() if name == job["preset_name"])
        by_label[label].append(curve)
    return by_label


def run_penspin(
    out: str | os.PathLike,
    budget: float,
    seeds: int,
    demos: Sequence[str | os.PathLike] | None = None,
    topdm_preset: str | None = None,
    ray: str | None = None,
    threads: int = 1,
    episode_steps: int | None = None,
    planner_overrides: dict[str, object] | None = None,
    td3_overrides: dict[str, object] | None = None,
    progress: bool = True,
    rl_budget: float | None = None,
) -> dict[str, Any]:
    """Figure 5. ``demos``: restart states for TD3 (default: this experiment's TOPDM episodes);
    ``rl_budget``: TD3's fraction of the paper's training steps, when not ``budget``."""
    out = Path(out)
    runs = planner_runs([ENV_ID], PLANNERS, budget, seeds, topdm_preset, planner_overrides, episode_steps)
    planned = plan_runs([run for _, run in runs], out / "episodes", threads, progress, ray)
    planners = {
        method: [float(sum(demo.rewards)) for (m, _), demo in zip(runs, planned) if m == method] for method in PLANNERS
    }
    if demos is None:
        demos = [run.path(out / "episodes") for method, run in runs if method == "TOPDM"]
    rl_budget = budget if rl_budget is None else rl_budget
    learners = _train_all(FIGURE_5_LEARNERS, out, seeds, rl_budget, demos, td3_overrides or {}, ray, threads)
    planner_steps = {m: [int(sum(d.plan_sim_steps)) for (mm, _), d in zip(runs, planned) if mm == m] for m in PLANNERS}
    extra = {
        "planner_returns": planners,
        "planner_sim_steps_per_episode": planner_steps,
        "episode_steps": episode_steps or 250,
    }
    extra["planner_budget_fraction"] = budget
    return _write(out, "penspin", "Figure 5", rl_budget, demos, learners, planners, extra)


def run_action_coupling(
    out: str | os.PathLike,
    budget: float,
    seeds: int,
    demos: Sequence[str | os.PathLike],
    ray: str | None = None,
    threads: int = 1,
    td3_overrides: dict[str, object] | None = None,
) -> dict[str, Any]:
    """Appendix B: TD3 + demonstration restarts with beta 0.7 and 1.0, every run drawn."""
    if not demos:
        raise ValueError("the action-coupling experiment restarts from demonstrations: give --demos")
    out = Path(out)
    learners = _train_all(APPENDIX_B_LEARNERS, out, seeds, budget, demos, td3_overrides or {}, ray, threads)
    return _write(out, "action-coupling", "Appendix B", budget, demos, learners, {}, {})


def _write(out: Path, name: str, figure: str, budget: float, demos, learners, planners, extra) -> dict[str, Any]:
    """``summary.json`` and the figure (``{name}.png``): Figure 5 bands the seeds, Appendix B draws every run."""
    steps = rl_steps(budget)
    summary = {
        "experiment": name,
        "figure": figure,
        "budget_fraction": budget,  # of the paper's training steps
        "train_steps_per_run": steps,
        "paper_train_steps": rl_steps(1.0),
        "demonstrations": [str(d) for d in demos],
        "learners": {label: [_final(curve) for curve in curves] for label, curves in learners.items()},
        **extra,
        "machine": machine(),
        "versions": library_versions(),
    }
    atomic_write_json(out / "summary.json", summary)
    every_run = name == "action-coupling"
    plot_learning(learners, out / f"{name}.png", planners, every_run, title=f"{ENV_ID}, {steps:,} steps per run")
    return summary


def _final(curve: list[dict]) -> dict[str, Any]:
    return {
        "seed": curve[-1]["seed"],
        "steps": curve[-1]["step"],
        "final_eval_return": curve[-1]["eval_return"],
        "best_eval_return": max(r["eval_return"] for r in curve),
        "longest_spin": max(r["spin_steps_max"] for r in curve),
    }


def plot_learning(
    learners: dict[str, list[list[dict]]],
    path: Path,
    planners: dict[str, list[float]],
    every_run: bool,
    title: str,
) -> Path:
    """Evaluation return against training steps: the median with a min-max band over seeds (or
    every run as its own line), planners as levels with the same band across the axis."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexterity.rl.curves import EvalRecord, band

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    colour = 0
    for label, curves in learners.items():
        if every_run:
            for k, curve in enumerate(curves):
                ax.plot([r["step"] for r in curve], [r["eval_return"] for r in curve], color=f"C{colour}",
                        alpha=0.8, label=label if k == 0 else None)  # fmt: skip
        else:
            steps, median, low, high = band([[EvalRecord(**row) for row in curve] for curve in curves], "eval_return")
            ax.plot(steps, median, color=f"C{colour}", label=f"{label} ({len(curves)} seeds)")
            ax.fill_between(steps, low, high, color=f"C{colour}", alpha=0.2, lw=0)
        colour += 1
    right = ax.get_xlim()[1] if learners else 1.0
    for label, returns in planners.items():
        ax.axhline(np.median(returns), color=f"C{colour}", ls="--", label=f"{label} (planned, {len(returns)} seeds)")
        ax.axhspan(min(returns), max(returns), color=f"C{colour}", alpha=0.12, lw=0)
        colour += 1
    ax.set_xlim(0, right)
    ax.set_xlabel("environment steps of training")
    ax.set_ylabel("evaluation return (250 steps)")
    ax.set_title(title + (": every run" if every_run else ": median over seeds, band min to max"), fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())
