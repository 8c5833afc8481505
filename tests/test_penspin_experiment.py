"""Figure 5 and Appendix B end to end at a tiny budget, resumed without redoing a run."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from dexterity.experiments.penspin import run_action_coupling, run_penspin  # noqa: E402
from dexterity.planning import planner as planner_module  # noqa: E402

TD3_TINY = {
    "hidden_sizes": (8, 8),
    "batch_size": 8,
    "learning_starts": 40,
    "eval_every": 60,
    "eval_episodes": 1,
    "checkpoint_every": 60,
}
BUDGET = 6e-6  # 60 training steps of the paper's 10M


def test_penspin_figure_trains_from_its_own_planned_episodes_and_resumes(tmp_path, monkeypatch):
    arguments = dict(
        budget=BUDGET / 2,  # the planners' (as small as they go); TD3's is rl_budget
        rl_budget=BUDGET,
        seeds=2,
        episode_steps=3,
        planner_overrides={"horizon": 2},
        td3_overrides=TD3_TINY,
        progress=False,
    )
    summary = run_penspin(tmp_path, **arguments)
    assert set(summary["planner_returns"]) == {"TOPDM", "MPPI"}
    assert all(len(r) == 2 for r in summary["planner_returns"].values())
    assert summary["train_steps_per_run"] == 60 and summary["paper_train_steps"] == 10_000_000
    assert summary["budget_fraction"] == BUDGET and summary["planner_budget_fraction"] == BUDGET / 2
    assert {label: [r["steps"] for r in runs] for label, runs in summary["learners"].items()} == {
        "TD3": [60, 60],
        "TD3 + demo restarts": [60, 60],
    }
    assert all("TOPDM" not in d or "pen-spin" in d for d in summary["demonstrations"])  # its own TOPDM runs
    assert (tmp_path / "penspin.png").stat().st_size > 0

    def must_not_run(*args, **kwargs):
        raise AssertionError("a finished run was redone")

    monkeypatch.setattr(planner_module.Planner, "plan", must_not_run)
    from stable_baselines3 import TD3

    monkeypatch.setattr(TD3, "learn", must_not_run)  # a finished run loads its checkpoint and stops
    again = run_penspin(tmp_path, **arguments)
    assert again["learners"] == summary["learners"] and again["planner_returns"] == summary["planner_returns"]


def test_action_coupling_draws_both_betas(tmp_path, scdm_data):
    summary = run_action_coupling(tmp_path, BUDGET, 1, [scdm_data / "penspin_demos"], td3_overrides=TD3_TINY)
    assert list(summary["learners"]) == ["beta 0.7", "beta 1.0"]
    assert json.loads((tmp_path / "summary.json").read_text())["figure"] == "Appendix B"
    with pytest.raises(ValueError, match="give --demos"):
        run_action_coupling(tmp_path, BUDGET, 1, [])
