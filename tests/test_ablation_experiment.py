"""The ablation experiment script end to end on a tiny budget: four methods, a table, a figure, resume."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("ray")

from dexterity.data.demonstration import load_demonstration  # noqa: E402


@pytest.fixture
def script(load_script):
    return load_script("ablation_experiment")


def test_tiny_ablation_runs_every_method_once_and_resumes(tmp_path, capsys, script):
    argv = ["--results", str(tmp_path), "--seeds", "1", "--episode-steps", "3", "--budget", "2", "2", "20"]
    assert script.main(argv) == 0
    files = sorted(tmp_path.glob("*.npz"))
    assert [f.name for f in files] == [
        f"EggHandOver-v0_{name}+horizon=2+iterations=2+population=20_seed0.npz"
        for name in ("ablation-full", "ablation-mod1", "ablation-mod12", "mppi-kappa20")
    ]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [row["method"] for row in summary["rows"]] == list(script.METHODS)
    assert all(row["episodes"] == 1 for row in summary["rows"])
    assert len({row["mean_sim_steps"] for row in summary["rows"]}) == 1  # an equal budget for every method
    assert (tmp_path / "summary.png").stat().st_size > 10_000
    # everything finished: nothing is planned again, so every file keeps the planning time it recorded
    recorded = {f.name: load_demonstration(f).plan_seconds for f in files}
    assert script.main(argv) == 0
    assert {f.name: load_demonstration(f).plan_seconds for f in sorted(tmp_path.glob("*.npz"))} == recorded


def test_the_quick_budget_reuses_the_quick_presets_runs(script):
    full = script.config_of("quick", script.QUICK_BUDGET)
    assert full.name == "quick"
    assert full == script.config_of("ablation-full", script.QUICK_BUDGET)  # the same search, by value


def test_bad_seed_count(tmp_path, capsys, script):
    assert script.main(["--results", str(tmp_path), "--seeds", "0"]) == 2
    assert "--seeds must be at least 1" in capsys.readouterr().err
