"""Every experiment of the paper end to end at a tiny budget, resumed without redoing a run."""

from __future__ import annotations

import json

import pytest

from dexterity.evaluation import summary_figure
from dexterity.experiments.figures import AUTHORS_LABEL, EXPERIMENTS, run_experiment, summary_rows
from dexterity.planning import planner as planner_module

TINY = {"budget": 1e-5, "seeds": 1, "episode_steps": 2, "planner_overrides": {"horizon": 2}, "eval_episodes": 1}
# 50 training steps of the paper's 10M (HER learns from step 5): unlike the planners' budget, to tell them apart
TINY_RL = {**TINY, "rl_budget": 5e-6}


def methods_of(spec) -> list[str]:
    return [*spec.planners, *spec.learners]


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_experiment_runs_end_to_end_and_resumes_without_redoing_runs(name, tmp_path, monkeypatch):
    spec = EXPERIMENTS[name]
    results = run_experiment(name, tmp_path, progress=False, **TINY_RL)
    assert [(r.env_id, r.method) for r in results] == [
        *((t, m) for t in spec.tasks for m in spec.planners),
        *((t, m) for t in spec.tasks for m in spec.learners),
    ]
    assert all(len(r.seeds) == 1 and r.cost[0] > 0 for r in results)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["budget_fraction"] == 1e-5 and summary["figure"] == spec.figure
    assert summary["rl_budget_fraction"] == (5e-6 if spec.learners else None)
    assert all(r.cost == [50] for r in results if r.method in spec.learners)
    assert len(summary["results"]) == len(results)
    assert (tmp_path / f"{name}.png").stat().st_size > 0

    def must_not_run(*args, **kwargs):
        raise AssertionError("a finished run was redone")

    monkeypatch.setattr(planner_module.Planner, "plan", must_not_run)
    if spec.learners:
        from dexterity.rl import her

        monkeypatch.setattr(her.RandomActionDDPG, "learn", must_not_run)
    again = run_experiment(name, tmp_path, progress=False, **TINY_RL)
    assert [(r.returns, r.cost, r.seconds) for r in again] == [(r.returns, r.cost, r.seconds) for r in results]


def test_figures_given_one_runs_folder_plan_the_episodes_they_share_once(tmp_path, monkeypatch):
    calls = []
    plan = planner_module.Planner.plan

    def counted(self, *args, **kwargs):
        calls.append(self.config.name)
        return plan(self, *args, **kwargs)

    monkeypatch.setattr(planner_module.Planner, "plan", counted)
    tiny = {**TINY_RL, "planner_overrides": {"horizon": 1}, "episode_steps": 1}  # one plan per episode
    two_hand = run_experiment("two-hand-tasks", tmp_path / "fig3", progress=False, runs=tmp_path / "runs", **tiny)
    assert len(calls) == 6 * 2  # six tasks, TOPDM and MPPI kappa 20
    calls.clear()
    ablation = run_experiment("ablation", tmp_path / "fig4", progress=False, runs=tmp_path / "runs", **tiny)
    # of its 3 tasks x 4 methods, TOPDM on EggHandOver and EggCatchUnderarm were Figure 3's
    assert len(calls) == 3 * 4 - 2
    mine = {(r.env_id, r.method): r.returns for r in ablation}
    theirs = {(r.env_id, r.method): r.returns for r in two_hand}
    assert mine[("EggHandOver-v0", "TOPDM")] == theirs[("EggHandOver-v0", "TOPDM")]
    assert not (tmp_path / "fig4" / "episodes").exists()


def test_figure_has_the_papers_panels_and_the_authors_column(tmp_path):
    results = run_experiment("ablation", tmp_path, progress=False, **TINY)
    rows = summary_rows(results)
    assert {r.method for r in rows} == {"MPPI", "mod. 1", "mod. 1+2", "TOPDM", AUTHORS_LABEL}
    authors = [r for r in rows if r.method == AUTHORS_LABEL]
    # the spec's table of published trajectories: EggHandOver 53/54 (26.6), HandManipulatePenFull 89/107 (44.3)
    assert {(r.env_id, r.solved, r.episodes, r.mean_return) for r in authors} >= {
        ("EggHandOver-v0", 53, 54, 26.6),
        ("HandManipulatePenFullPaper-v0", 89, 107, 44.3),
    }
    figure = summary_figure(rows)
    success_axis, return_axis = figure.axes
    assert success_axis.get_ylabel() == "success rate (last step)"
    assert return_axis.get_ylabel().startswith("sum of rewards")
    assert [t.get_text() for t in success_axis.get_xticklabels()] == sorted(
        t.removesuffix("-v0") for t in EXPERIMENTS["ablation"].tasks
    )


def test_unknown_experiment_is_named(tmp_path):
    with pytest.raises(ValueError, match="unknown experiment 'figure-9'"):
        run_experiment("figure-9", tmp_path, 0.01, 1)


def test_humanoid_figure_has_no_success_panel_and_draws_the_papers_quoted_scores(tmp_path):
    spec = EXPERIMENTS["humanoid"]
    results = run_experiment("humanoid", tmp_path, progress=False, **TINY)
    figure = summary_figure(summary_rows(results), spec.has_success, spec.references)
    (return_axis,) = figure.axes
    assert return_axis.get_ylabel().startswith("sum of rewards")
    levels = {
        line.get_label(): line.get_ydata()[0]
        for line in return_axis.get_lines()
        if not line.get_label().startswith("_")
    }
    # Appendix C: TOPDM about 15,000 per 1000 steps, almost double the best RL (so about 7,500)
    assert levels == {"TOPDM (paper)": 15_000.0, "best RL after 10M steps (paper, about)": 7_500.0}
    assert {t.get_text() for t in return_axis.get_legend().get_texts()} >= {"TOPDM", "TOPDM (paper)"}
    assert json.loads((tmp_path / "summary.json").read_text())["paper_reference"] == spec.references
