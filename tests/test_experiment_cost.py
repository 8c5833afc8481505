"""``dexterity experiment NAME --estimate``: every run's steps, by hand, and the hours they imply."""

from __future__ import annotations

import pytest

from dexterity.cli import main
from dexterity.experiments.cost import Cost, experiment_costs, format_costs, simulation_rate


def test_the_costs_list_every_run_of_the_figure_at_its_budget():
    costs = experiment_costs("two-hand-tasks", 0.001, seeds=3, rl_budget=0.002)
    planning = [c for c in costs if c.kind == "plan"]
    training = [c for c in costs if c.kind == "train"]
    assert len(planning) == 6 * 2 and len(training) == 6  # six tasks x (TOPDM, MPPI kappa 20); HER new
    assert all(c.runs == 3 for c in costs)
    topdm = next(c for c in planning if (c.env_id, c.method) == ("EggHandOver-v0", "TOPDM"))
    # 11 rollouts x 20 steps x 90 iterations of the N_i 2 schedule (tests/test_experiment_budget.py)
    assert topdm.steps_per_run == 19_800 and topdm.steps == 59_400
    assert {c.steps_per_run for c in training} == {20_000}  # 0.2% of 10M


def test_penspin_counts_its_planners_and_both_learners():
    costs = experiment_costs("penspin", 0.001, seeds=2)
    assert [(c.method, c.kind, c.runs) for c in costs] == [
        ("TOPDM", "plan", 2), ("MPPI", "plan", 2), ("TD3", "train", 2), ("TD3 + demo restarts", "train", 2),
    ]  # fmt: skip


def test_hours_are_steps_over_the_rates():
    costs = [
        Cost("EggHandOver-v0", "TOPDM", "plan", 3, 1_200_000),
        Cost("EggHandOver-v0", "HER new", "train", 2, 36_000),
    ]
    text = format_costs(costs, cores=2, plan_rates={"EggHandOver-v0": 1000.0}, train_rate=100.0)
    # 3.6M steps at 1000/s = 1.0 h; 72k steps at 100/s = 0.2 h; 1.2 core-hours on 2 cores = 0.6 h
    assert "1.00" in text and "0.20" in text
    assert "planning: 1.0 core-hours" in text and "training: 0.2 core-hours" in text
    assert "about 0.6 h on 2 cores" in text
    # on 64 cores the total would take 1.2 / 64 h, but the TOPDM runs take 1/3 h each and are not split
    wide = format_costs(costs, cores=64, plan_rates={"EggHandOver-v0": 1000.0}, train_rate=100.0)
    assert "about 0.3 h on 64 cores" in wide and "the longest run alone takes 0.3 h" in wide
    unknown = format_costs(costs, cores=2, plan_rates={}, train_rate=None)
    assert "?" in unknown and "no training rate" in unknown


def test_the_engine_rate_is_measured_on_this_machine():
    assert simulation_rate("EggHandOver-v0", rows=4, horizon=2, seconds=0.0) > 0


def test_estimate_runs_nothing(tmp_path, capsys):
    main(
        [
            "experiment",
            "action-coupling",
            "--budget",
            "0.001",
            "--seeds",
            "2",
            "--out",
            str(tmp_path / "x"),
            "--estimate",
        ]
    )
    printed = capsys.readouterr().out
    assert "beta 0.7" in printed and "beta 1.0" in printed and "10,000" in printed
    main(["experiment", "action-coupling", "--out", str(tmp_path / "x"), "--estimate", "--cores", "64"])
    assert "on 64 cores" in capsys.readouterr().out
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("name", ["gym-tasks", "ablation", "humanoid", "action-coupling"])
def test_every_experiment_has_a_cost(name):
    assert all(c.steps > 0 for c in experiment_costs(name, 0.002, seeds=1))


def test_no_seeds_is_refused():
    with pytest.raises(ValueError, match="--seeds must be at least 1"):
        experiment_costs("ablation", 0.01, seeds=0)
