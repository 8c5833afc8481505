"""Training runs end to end on PenSpin-v0: files, determinism, exact resume, rollouts past 250 steps."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.rl import read_curves, rollout_policy, td3_preset, train  # noqa: E402
from dexterity.rl.checkpoint import read_file  # noqa: E402

STEPS = 400
# updates start after step 101 (an odd count, 99, at the checkpoint, so that the policy delay's phase
# must be restored); evaluations at 0, 200, 400; a checkpoint at 200 and at the end
CONFIG = td3_preset("tiny", learning_starts=101, eval_every=200, checkpoint_every=200, segment_length=10)


@pytest.fixture(scope="module")
def demos(scdm_data) -> list[Path]:
    return [scdm_data / "penspin_demos"]


@pytest.fixture(scope="module")
def straight(demos, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("straight")
    train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=out, total_steps=STEPS)
    return out


def _same_run(a: Path, b: Path) -> None:
    first, second = read_file(a / "checkpoint.pt"), read_file(b / "checkpoint.pt")
    assert first["meta"]["step"] == second["meta"]["step"] == STEPS
    for key, value in first["policy"].items():
        torch.testing.assert_close(second["policy"][key], value, rtol=0, atol=0, msg=key)
    replay_a, replay_b = first["run"]["replay"], second["run"]["replay"]
    for name in ("actions", "rewards", "dones", "timeouts"):
        torch.testing.assert_close(replay_b[name], replay_a[name], rtol=0, atol=0, msg=name)
    for key, value in replay_a["observations"].items():
        torch.testing.assert_close(replay_b["observations"][key], value, rtol=0, atol=0, msg=key)
    for state in ("actor_optimizer", "critic_optimizer"):
        for k, slot in first[state]["state"].items():
            for name, value in slot.items():
                torch.testing.assert_close(second[state]["state"][k][name], value, rtol=0, atol=0)
    (curve_a,), (curve_b,) = read_curves(a / "curve.csv")["tiny"], read_curves(b / "curve.csv")["tiny"]
    assert [(r.step, r.eval_return, r.spin_steps) for r in curve_a] == [
        (r.step, r.eval_return, r.spin_steps) for r in curve_b
    ]


def test_a_tiny_run_writes_its_files(straight):
    assert {p.name for p in straight.iterdir()} >= {
        "checkpoint.pt",
        "policy.pt",
        "curve.csv",
        "curve.png",
        "summary.json",
    }
    (curve,) = read_curves(straight / "curve.csv")["tiny"]
    assert [r.step for r in curve] == [0, 200, 400] and {r.seed for r in curve} == {7}
    assert curve[0].p_demo == 0.7 and 0 < curve[-1].p_demo < 0.7
    summary = json.loads((straight / "summary.json").read_text())
    assert summary["throughput"]["learning_updates"] == STEPS - CONFIG.learning_starts
    assert summary["throughput"]["gradient_updates_per_second"] > 0
    assert summary["projected_hours_for_10M_steps"] > 0
    assert summary["versions"]["stable-baselines3"] and summary["restart_points"]["count"] == 713
    assert (straight / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_two_runs_with_one_seed_are_identical(straight, demos, tmp_path):
    train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=tmp_path, total_steps=STEPS)
    _same_run(straight, tmp_path)


def test_interrupted_and_resumed_run_is_identical_to_a_straight_one(straight, demos, tmp_path):
    half = train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=tmp_path, total_steps=STEPS // 2)
    assert half.steps == STEPS // 2
    (tmp_path / "curve.csv").write_text((tmp_path / "curve.csv").read_text() + "tiny,999,7,0,0,0,0,0,0,0,0\n")
    resumed = train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=tmp_path, total_steps=STEPS)
    assert resumed.steps == STEPS and [r.step for r in resumed.curve] == [0, 200, 400]
    _same_run(straight, tmp_path)
    again = train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=tmp_path, total_steps=STEPS)
    assert again.steps == STEPS  # a finished run just reports


def test_resume_refuses_another_run(straight, demos):
    with pytest.raises(ValueError, match=re.escape("holds a run with a different seed")):
        train("PenSpin-v0", CONFIG, demos, seed=8, out_dir=straight, total_steps=STEPS)
    with pytest.raises(ValueError, match="different beta"):
        train("PenSpin-v0", CONFIG.with_overrides(beta=1.0), demos, seed=7, out_dir=straight, total_steps=STEPS)
    extended = CONFIG.with_overrides(total_steps=10 * STEPS, checkpoint_every=100, name="renamed")
    assert train("PenSpin-v0", extended, demos, seed=7, out_dir=straight, total_steps=STEPS).steps == STEPS
    with pytest.raises(ValueError, match="already holds a run"):
        train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=straight, resume=False)


def test_a_finished_run_kept_without_its_checkpoint_is_not_trained_again(straight, demos, tmp_path, monkeypatch):
    from dexterity.rl import trainer

    for name in ("summary.json", "curve.csv"):  # what results/ keeps of a run
        (tmp_path / name).write_bytes((straight / name).read_bytes())

    class Trained(Exception):
        pass

    def must_not_train(*args, **kwargs):
        raise Trained

    monkeypatch.setattr(trainer, "_Run", must_not_train)
    kept = train("PenSpin-v0", CONFIG, demos, seed=7, out_dir=tmp_path, total_steps=STEPS)
    recorded = read_file(straight / "checkpoint.pt")["meta"]["curve"]  # the run's own record of its curve
    assert kept.steps == STEPS
    assert [(r.step, r.eval_return, r.spin_steps_max) for r in kept.curve] == [
        (r["step"], r["eval_return"], r["spin_steps_max"]) for r in recorded
    ]
    # another run, or more steps than were trained, must train
    another = ((CONFIG, 8, STEPS), (CONFIG.with_overrides(beta=1.0), 7, STEPS), (CONFIG, 7, 2 * STEPS))
    for config, seed, steps in another:
        with pytest.raises(Trained):
            train("PenSpin-v0", config, demos, seed=seed, out_dir=tmp_path, total_steps=steps)


def test_demo_restarts_need_demonstrations(tmp_path):
    with pytest.raises(ValueError, match="restarts from demonstrations .* but none were given"):
        train("PenSpin-v0", CONFIG, [], seed=0, out_dir=tmp_path)


def test_td3_only_runs_without_demonstrations(tmp_path):
    config = td3_preset("td3-only").with_overrides(**{k: getattr(CONFIG, k) for k in ("hidden_sizes", "batch_size")})
    config = config.with_overrides(learning_starts=50, eval_every=100, eval_episodes=1, checkpoint_every=100)
    result = train("PenSpin-v0", config, [], seed=0, out_dir=tmp_path, total_steps=100)
    assert [r.p_demo for r in result.curve] == [0.0, 0.0]


def test_rollout_runs_past_the_training_episode_length(straight):
    episode = rollout_policy(straight, steps=300)
    assert len(episode.rewards) == 300 and episode.actions.shape == (300, 20) and episode.frames == []
    again = rollout_policy(straight / "checkpoint.pt", steps=300)
    np.testing.assert_array_equal(episode.rewards, again.rewards)


@pytest.mark.render
def test_rollout_frames_and_video(straight, tmp_path):
    pytest.importorskip("imageio")
    episode = rollout_policy(straight, steps=3, render_path=tmp_path / "spin.gif", frames=True, width=64, height=48)
    assert len(episode.frames) == 4 and episode.frames[0].shape == (48, 64, 3)
    assert (tmp_path / "spin.gif").stat().st_size > 0
