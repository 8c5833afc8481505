"""The paper's planning figures (2, 3, 4 and Appendix C), one resumable function for all of them.

An experiment is a set of tasks and methods. Planning methods run through
:func:`~dexterity.planning.runs.plan_runs` (one run per task, method and seed, each resuming from
its own file); the HER baselines train one agent per task, variant and seed (a finished agent's
result is kept). Everything runs as Ray tasks with ``ray``, in this process without. The summary
holds every run, the budget next to the paper's and the authors' published numbers; the figure
is laid out as the paper's: success rate and sum of rewards per task and method.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexterity.cluster import map_runs
from dexterity.evaluation import Summary, columns, plot_summary
from dexterity.experiments.budget import PAPER_RL_STEPS, paper_planner, planner_runs, rl_steps
from dexterity.experiments.reference import AUTHORS
from dexterity.files import atomic_write_json
from dexterity.planning.runner import paper_episode_steps
from dexterity.planning.runs import plan_runs
from dexterity.provenance import library_versions, machine

AUTHORS_LABEL = "TOPDM (authors, published)"


@dataclass(frozen=True)
class Experiment:
    """What a figure of the paper compares."""

    name: str
    figure: str
    tasks: tuple[str, ...]
    planners: tuple[str, ...]  # labels of :data:`dexterity.experiments.budget.PLANNERS`
    learners: tuple[str, ...] = ()  # labels of :data:`dexterity.rl.her.HER_VARIANTS`
    note: str = ""
    has_success: bool = True  # False where the task has no success test (Humanoid): no success panel or column
    references: dict[str, float] = field(default_factory=dict)  # published sums of rewards quoted in the text


EXPERIMENTS = {
    "gym-tasks": Experiment(
        "gym-tasks",
        "Figure 2",
        ("HandManipulateBlockFullPaper-v0", "HandManipulatePenFullPaper-v0"),
        ("TOPDM", "MPPI", "MPPI kappa 20"),
        ("HER", "HER new"),
    ),
    "two-hand-tasks": Experiment(
        "two-hand-tasks",
        "Figure 3",
        (
            "EggHandOver-v0",
            "BlockHandOver-v0",
            "PenHandOver-v0",
            "EggCatchUnderarm-v0",
            "EggCatchOverarm-v0",
            "TwoEggCatchUnderArm-v0",
        ),
        ("TOPDM", "MPPI kappa 20"),
        ("HER new",),
    ),
    "ablation": Experiment(
        "ablation",
        "Figure 4",
        ("HandManipulatePenFullPaper-v0", "EggHandOver-v0", "EggCatchUnderarm-v0"),
        ("MPPI", "mod. 1", "mod. 1+2", "TOPDM"),
        note="The text names HandManipulatePenFull among its three ablation tasks and not the other two; "
        "EggHandOver and EggCatchUnderarm stand for a hand-over and a throw.",
    ),
    "humanoid": Experiment(
        "humanoid",
        "Appendix C",
        ("Humanoid-v5",),
        ("TOPDM",),
        note="The paper reports TOPDM at about 15,000 per 1000 steps, almost double the best of PPO, SAC and "
        "SAC with a learned temperature after 10M steps (so about 7,500-8,000); exact RL numbers are not in its text.",
        has_success=False,
        references={"TOPDM (paper)": 15_000.0, "best RL after 10M steps (paper, about)": 7_500.0},
    ),
}


@dataclass(frozen=True)
class MethodResult:
    """One method on one task over its seeds (a HER seed is one agent, evaluated over episodes)."""

    env_id: str
    method: str
    seeds: list[int]
    success: list[float]  # per seed: 0/1 for a planned episode, the evaluation success rate for HER
    returns: list[float]  # per seed: sum of rewards (HER: mean over its evaluation episodes)
    cost: list[int]  # per seed: simulated env steps (planners) or training env steps (HER)
    paper_cost: float  # the paper's steps for this method and task
    seconds: list[float]

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.success))


def experiment(name: str) -> Experiment:
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}") from None


def run_experiment(
    name: str,
    out: str | os.PathLike,
    budget: float,
    seeds: int,
    topdm_preset: str | None = None,
    ray: str | None = None,
    threads: int = 1,
    episode_steps: int | None = None,
    planner_overrides: dict[str, object] | None = None,
    eval_episodes: int = 10,
    progress: bool = True,
    runs: str | os.PathLike | None = None,
    rl_budget: float | None = None,
) -> list[MethodResult]:
    """Run (or finish) every run of experiment ``name`` into ``out``; write the summary and figure.

    ``budget`` is the fraction of the paper's budget for every method (``rl_budget``, when given,
    for the learners instead: training steps cost far more time than simulated ones); ``planner_overrides``
    (``--set``) change every planner before it is scaled to the budget, and ``episode_steps``
    shortens episodes: both are for smoke tests and quick looks, and both are recorded.
    ``runs`` is the folder of planned episodes (default ``out/episodes``): figures given the same
    one plan an episode they share (same task, planner and seed: the ablation's TOPDM columns are
    Figures 2's and 3's) once.
    """
    spec = experiment(name)
    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    out = Path(out)
    episodes = Path(runs) if runs is not None else out / "episodes"
    planned = planner_runs(spec.tasks, spec.planners, budget, seeds, topdm_preset, planner_overrides, episode_steps)
    demos = plan_runs([run for _, run in planned], episodes, threads, progress, ray) if planned else []
    results = [
        _planner_result(spec, planned, demos, env_id, method, budget)
        for env_id in spec.tasks
        for method in spec.planners
    ]
    if spec.learners:
        rl_budget = budget if rl_budget is None else rl_budget
        results += _her_results(spec, out, rl_budget, seeds, episode_steps, eval_episodes, ray, threads)
    write_outputs(spec, out, results, budget, rl_budget, topdm_preset, planner_overrides, episode_steps)
    return results


def _planner_result(spec, planned, demos, env_id, method, budget) -> MethodResult:
    mine = [(run, demo) for (m, run), demo in zip(planned, demos) if m == method and run.env_id == env_id]
    paper = paper_planner(env_id).nominal_sim_steps(paper_episode_steps(env_id))
    return MethodResult(
        env_id=env_id,
        method=method,
        seeds=[run.seed for run, _ in mine],
        success=[float(demo.solved) for _, demo in mine],
        returns=[float(sum(demo.rewards)) for _, demo in mine],
        cost=[int(sum(demo.plan_sim_steps)) for _, demo in mine],
        paper_cost=float(paper),
        seconds=[float(sum(demo.plan_seconds)) for _, demo in mine],
    )


def _her_results(spec, out, budget, seeds, episode_steps, eval_episodes, ray, threads) -> list[MethodResult]:
    from dexterity.rl.her import train_her

    jobs = [
        {
            "env_id": env_id,
            "method": method,
            "seed": seed,
            "train_steps": rl_steps(budget),
            "episode_steps": episode_steps or paper_episode_steps(env_id),
            "out": out / "her" / f"{env_id}_{method.replace(' ', '-')}_seed{seed}",
            "eval_episodes": eval_episodes,
        }
        for env_id in spec.tasks
        for method in spec.learners
        for seed in range(seeds)
    ]
    trained = map_runs(train_her, jobs, max(threads, 1), ray, lambda r: f"{r.env_id} {r.method} seed {r.seed}")
    results = []
    for env_id in spec.tasks:
        for method in spec.learners:
            mine = [r for r in trained if r.env_id == env_id and r.method == method]
            results.append(
                MethodResult(
                    env_id=env_id,
                    method=method,
                    seeds=[r.seed for r in mine],
                    success=[float(np.mean(r.success)) for r in mine],
                    returns=[float(np.mean(r.returns)) for r in mine],
                    cost=[r.train_steps for r in mine],
                    paper_cost=float(PAPER_RL_STEPS),
                    seconds=[r.seconds for r in mine],
                )
            )
    return results


def summary_rows(results: Sequence[MethodResult], with_authors: bool = True) -> list[Summary]:
    """The figure's bars: each method's mean success and return, the authors' published column."""
    rows = [
        Summary(
            env_id=r.env_id,
            method=r.method,
            episodes=len(r.seeds),
            solved=int(round(sum(r.success))),
            mean_return=float(np.mean(r.returns)),
            std_return=float(np.std(r.returns)),
            mean_sim_steps=float(np.mean(r.cost)),
            mean_seconds=float(np.median(r.seconds)),
        )
        for r in results
    ]
    if with_authors:
        for env_id in dict.fromkeys(r.env_id for r in results):
            published = AUTHORS.get(env_id)
            if published is not None:
                rows.append(
                    Summary(
                        env_id,
                        AUTHORS_LABEL,
                        published.episodes,
                        published.solved,
                        published.mean_return,
                        0.0,
                        published.sim_steps,
                        float("nan"),
                    )
                )
    return rows


def format_results(results: Sequence[MethodResult], success: bool = True) -> str:
    """The table the command prints: ours per task and method, our budget beside the paper's
    (``success=False``: a task without a success test shows "-" there)."""
    rows = []
    for r in results:
        ref = AUTHORS.get(r.env_id)
        authors = (
            f"{ref.solved}/{ref.episodes} {ref.mean_return:.1f}" if ref is not None and r.method == "TOPDM" else ""
        )
        rows.append(
            [
                r.env_id,
                r.method,
                f"{r.success_rate:.0%}" if success else "-",
                f"{np.mean(r.returns):.2f} ± {np.std(r.returns):.2f}",
                f"{np.mean(r.cost):.3g}",
                f"{r.paper_cost:.3g}",
                authors,
            ]
        )
    return columns(["task", "method", "success", "return", "our steps", "paper's", "authors"], rows)


def write_outputs(spec, out: Path, results, budget, rl_budget, topdm_preset, planner_overrides, episode_steps) -> None:
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "experiment": spec.name,
        "figure": spec.figure,
        "note": spec.note,
        "budget_fraction": budget,
        "rl_budget_fraction": rl_budget if spec.learners else None,
        "topdm_preset": topdm_preset or "paper",
        "planner_overrides": {k: repr(v) for k, v in (planner_overrides or {}).items()},
        "episode_steps": episode_steps,
        "machine": machine(),
        "versions": library_versions(),
        "results": [{**dataclasses.asdict(r), "success_rate": r.success_rate} for r in results],
        "authors": {t: dataclasses.asdict(AUTHORS[t]) for t in spec.tasks if t in AUTHORS},
    }
    if spec.references:
        summary["paper_reference"] = spec.references
    atomic_write_json(out / "summary.json", summary)
    plot_summary(
        summary_rows(results),
        out / f"{spec.name}.png",
        spec.has_success,
        spec.references,
        _title(spec, budget, rl_budget),
    )


def _title(spec: Experiment, budget: float, rl_budget: float | None) -> str:
    """What the figure's bars cost, against the paper's: the budget is the first thing to read."""
    title = f"{spec.figure}: planners at {budget * 100:.3g}% of the paper's simulated steps"
    if spec.learners:
        title += f", {', '.join(spec.learners)} at {rl_budget * 100:.3g}% of its training steps"
    return title
