"""Learning-curve files and bands, the throughput projection, and the PenSpin experiment script end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from dexterity.rl.config import td3_preset  # noqa: E402
from dexterity.rl.curves import EvalRecord, band, plot_curves, read_curves, write_curves  # noqa: E402
from dexterity.rl.throughput import Throughput  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _row(step: int, seed: int, value: float) -> EvalRecord:
    return EvalRecord(step, seed, value, value - 1, value + 1, value / 10, int(value), 0.7, 0.2, float(step))


def test_band_is_median_min_max_over_the_seeds_that_reached_a_step():
    runs = [[_row(0, 0, 1.0), _row(10, 0, 4.0)], [_row(0, 1, 2.0), _row(10, 1, 6.0)], [_row(0, 2, 9.0)]]
    steps, median, low, high = band(runs, "eval_return")
    np.testing.assert_array_equal(steps, [0, 10])
    np.testing.assert_array_equal(median, [2.0, 5.0])
    np.testing.assert_array_equal(low, [1.0, 4.0])
    np.testing.assert_array_equal(high, [9.0, 6.0])


def test_curves_round_trip_and_plot(tmp_path):
    groups = {"a, with comma": [[_row(0, 0, 1.0), _row(5, 0, 2.0)], [_row(0, 1, 3.0)]], "b": [[_row(0, 0, 4.5)]]}
    write_curves(tmp_path / "c.csv", groups)
    assert read_curves(tmp_path / "c.csv") == groups
    plot_curves(groups, tmp_path / "c.png", "test")
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    (tmp_path / "bad.csv").write_text("step,seed\n0,0\n")
    with pytest.raises(ValueError, match="not a learning curve file, missing columns eval_return"):
        read_curves(tmp_path / "bad.csv")


def test_projection_uses_each_phase_rate():
    throughput = Throughput()
    assert throughput.projected_seconds(td3_preset("paper"), 10_000_000, 250) is None
    throughput.add_training(1000, 0, 1.0)  # warm-up at 1000 steps/s
    throughput.add_training(100, 100, 1.0)  # learning at 100 steps/s
    throughput.add_evaluation(500, 1.0)
    expected = 25_000 / 1000 + (10_000_000 - 25_000) / 100 + (2000 + 1) * 10 * 250 / 500
    assert throughput.projected_seconds(td3_preset("paper"), 10_000_000, 250) == pytest.approx(expected)
    assert (throughput + throughput).learning_updates == 200
    assert Throughput.from_dict({**throughput.to_dict(), **throughput.rates()}) == throughput


def test_experiment_script_with_a_tiny_budget(tmp_path, monkeypatch, scdm_data, load_script):
    script = load_script("penspin_experiment")
    overrides = {
        "hidden_sizes": "(8,8)",
        "batch_size": "8",
        "learning_starts": "40",
        "eval_every": "60",
        "eval_episodes": "1",
        "checkpoint_every": "60",
    }
    argv = ["--results", str(tmp_path), "--total-steps", "360", "--seeds", "2"]
    argv += ["--demos", str(scdm_data / "penspin_demos")]
    argv += [arg for key, value in overrides.items() for arg in ("--set", f"{key}={value}")]
    assert script.main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps_per_run"] == 60 and len(summary["methods"]) == 3
    assert all(len(method["runs"]) == 2 for method in summary["methods"].values())
    assert summary["throughput_all_runs"]["gradient_updates_per_second"] > 0
    assert summary["projected_hours_for_10M_steps_per_run"] > 0
    curves = read_curves(tmp_path / "curves.csv")
    assert set(curves) == set(script.METHODS) and all(len(runs) == 2 for runs in curves.values())
    assert (tmp_path / "penspin.png").is_file() and (tmp_path / "td3" / "seed1" / "policy.pt").is_file()
    assert script.main(["--results", str(tmp_path), "--total-steps", "2"]) == 2

    # our own planner's demonstrations add a fourth method; the three finished ones are not rerun
    from dexterity.planning.config import preset
    from dexterity.planning.runner import plan_episode

    planned = tmp_path / "planned"
    planned.mkdir()
    tiny_planner = preset("paper", horizon=2, iterations=1, population=20, elite_frac=0.1)
    plan_episode("PenSpin-v0", tiny_planner, seed=0, episode_steps=3, progress=False).save(planned / "spin.npz")
    # what a finished run recorded: a rerun would add training seconds and evaluations to it
    finished = (tmp_path / "td3" / "seed1" / "summary.json").read_text()
    argv[argv.index("360")] = "480"
    assert script.main([*argv, "--planner-demos", str(planned)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    ours = summary["methods"]["TD3 + our TOPDM demo restarts, beta 0.7"]
    assert ours["demonstrations"] == str(planned) and len(ours["runs"]) == 2
    assert len(summary["wall_seconds_by_invocation"]) == 2  # the first invocation's time is kept
    assert (tmp_path / "td3" / "seed1" / "summary.json").read_text() == finished
