"""The planner state a run's file carries: declared by the format, validated, read once on resume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexterity.data.demonstration import DemonstrationError, load_demonstration
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode, resume_run, start_run

# every option that adds planner state: kept elites (arrays) and the iteration bank (a number)
LEAN = preset("spline", horizon=3, knots=3, population=40, iterations=2, patience=1, budget_bank=True)
STEPS = 4


def test_a_run_with_kept_elites_and_a_bank_resumes_to_the_same_demonstration(tmp_path, ctrl_c_at_step):
    uninterrupted = plan_episode("EggCatchOverarm-v0", LEAN, seed=1, episode_steps=STEPS, progress=False, nthread=1)
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(2):
        plan_episode("EggCatchOverarm-v0", LEAN, 1, STEPS, checkpoint, nthread=1, progress=False)
    partial = load_demonstration(checkpoint)
    assert partial.steps == 2 and partial.checkpoint["checkpoint_previous_elites"].shape == (LEAN.keep_elites, 3, 52)
    resumed = plan_episode("EggCatchOverarm-v0", LEAN, 1, STEPS, checkpoint, nthread=1, progress=False)
    np.testing.assert_array_equal(resumed.actions, uninterrupted.actions)
    np.testing.assert_array_equal(resumed.plan_sim_steps, uninterrupted.plan_sim_steps)


def test_a_checkpoint_carries_the_last_plans_best_score_that_a_fall_is_measured_from(tmp_path, ctrl_c_at_step):
    persisting = preset("icem", horizon=2, population=100, iterations=2, persist_below=1.0)
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(2):
        plan_episode("PenHandOver-v0", persisting, 3, STEPS, checkpoint, nthread=1, progress=False)
    partial = load_demonstration(checkpoint)
    meta = json.loads(str(partial.checkpoint["checkpoint_planner"]))
    assert meta["previous_score"] == partial.plan_best_scores[-1][-1]  # the best score step 1's plan recorded
    env, fresh, engine, planner = start_run("PenHandOver-v0", persisting, 3, STEPS, 1)
    try:
        resume_run(checkpoint, fresh, planner)
    finally:
        engine.close()
    assert planner.previous_score == partial.plan_best_scores[-1][-1]


@pytest.mark.parametrize("step", [2, 3], ids=["after-a-plans-last-action", "between-a-plans-actions"])
def test_a_run_replanning_every_second_step_resumes_to_the_same_demonstration(tmp_path, ctrl_c_at_step, step):
    every_second = preset("icem", horizon=3, population=100, iterations=2, replan_every=2)
    uninterrupted = plan_episode("PenHandOver-v0", every_second, 3, 5, progress=False, nthread=1)
    assert [len(scores) > 0 for scores in uninterrupted.plan_best_scores] == [True, False, True, False, True]
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(step):
        plan_episode("PenHandOver-v0", every_second, 3, 5, checkpoint, nthread=1, progress=False)
    meta = json.loads(str(load_demonstration(checkpoint).checkpoint["checkpoint_planner"]))
    assert len(meta["pending"]) == step - 2 and meta["offset"] == 4 - step  # what is left of the plan at step 2
    resumed = plan_episode("PenHandOver-v0", every_second, 3, 5, checkpoint, nthread=1, progress=False)
    np.testing.assert_array_equal(resumed.actions, uninterrupted.actions)
    np.testing.assert_array_equal(resumed.plan_sim_steps, uninterrupted.plan_sim_steps)


@pytest.fixture()
def checkpoint_file(tmp_path):
    path = tmp_path / "run.npz"
    plan_episode("EggHandOver-v0", LEAN, 0, 3, path, nthread=1, progress=False)
    return path


def rewrite(path, **changes):
    with np.load(path) as archive:
        arrays = {key: archive[key] for key in archive.files}
    arrays.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del arrays[key]
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"checkpoint_planner": np.array("{not json")}, "not valid JSON"),
        ({"checkpoint_planner": np.array(json.dumps({"rng": {}}))}, "must hold previous_action"),
        ({"checkpoint_previous_best": np.full((3, 40), np.nan)}, "finite"),
        ({"checkpoint_previous_best": np.zeros((3, 7))}, r"not \(knots, 40\)"),
        ({"checkpoint_previous_elites": None}, "against has_elites"),
        ({"checkpoint_planner": None}, "needs both"),
        ({"planner_notes": np.array("hello")}, "planner_notes that format version 1 does not define"),
    ],
)
def test_a_damaged_checkpoint_is_refused_naming_the_field(checkpoint_file, changes, message):
    rewrite(checkpoint_file, **changes)
    with pytest.raises(DemonstrationError, match=message) as error:
        load_demonstration(checkpoint_file)
    assert str(checkpoint_file) in str(error.value)


@pytest.mark.parametrize(
    ("meta", "message"),
    [
        ({"offset": 0}, "offset must be a whole number >= 1"),
        ({"offset": True}, "offset must be a whole number >= 1"),
        ({"pending": [[2.0] * 40]}, "pending must be a list of actions, each 40 finite numbers in"),
        ({"pending": [[0.0] * 39]}, "pending must be a list of actions, each 40 finite numbers in"),
    ],
)
def test_a_damaged_replanning_state_is_refused_naming_the_field(checkpoint_file, meta, message):
    with np.load(checkpoint_file) as archive:
        planner_state = json.loads(str(archive["checkpoint_planner"]))
    rewrite(checkpoint_file, checkpoint_planner=np.array(json.dumps({**planner_state, **meta})))
    with pytest.raises(DemonstrationError, match=message):
        load_demonstration(checkpoint_file)
