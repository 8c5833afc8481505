"""Closed-loop runs: the demonstration they record, checkpoints and exact resume."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import DemonstrationError, load_demonstration
from dexterity.planning import planner as planner_module
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode
from dexterity.sim.state import Snapshot, read_state

TINY = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")
STEPS = 4


def same_demonstration(a, b) -> None:
    for field in ("actions", "states", "rewards", "success", "plan_best_scores", "plan_sim_steps"):
        np.testing.assert_array_equal(np.array(getattr(a, field)), np.array(getattr(b, field)), err_msg=field)
    assert a.config == b.config and a.seed == b.seed and a.env_id == b.env_id


def test_demonstration_replays_in_the_environment(tmp_path):
    demo = plan_episode("EggHandOver-v0", TINY, seed=3, episode_steps=STEPS, progress=False)
    assert demo.steps == STEPS and len(demo.plan_best_scores) == STEPS
    assert demo.plan_sim_steps == [2 * 20 * 2] * STEPS
    assert demo.versions["mujoco"] and demo.config["episode_steps"] == STEPS
    env = gym.make("EggHandOver-v0").unwrapped
    env.reset(seed=3)
    np.testing.assert_array_equal(read_state(env.model, env.data), demo.initial_state)
    env.set_state(Snapshot(demo.initial_state, demo.goal, 0))
    for action, state, reward in zip(demo.actions, demo.states, demo.rewards):
        _, r, *_ = env.step(action)
        assert r == reward
        np.testing.assert_array_equal(read_state(env.model, env.data), state)


def test_same_seed_same_demonstration():
    a = plan_episode("BlockHandOver-v0", TINY, seed=1, episode_steps=3, progress=False)
    b = plan_episode("BlockHandOver-v0", TINY, seed=1, episode_steps=3, progress=False)
    same_demonstration(a, b)


def test_interrupted_run_resumes_to_the_same_demonstration(tmp_path, ctrl_c_at_step):
    uninterrupted = plan_episode("PenCatchUnderarm-v0", TINY, seed=2, episode_steps=STEPS, progress=False)
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(2):
        plan_episode("PenCatchUnderarm-v0", TINY, seed=2, episode_steps=STEPS, checkpoint=checkpoint, progress=False)
    assert load_demonstration(checkpoint).steps == 2  # a valid checkpoint was left behind
    resumed = plan_episode(
        "PenCatchUnderarm-v0", TINY, seed=2, episode_steps=STEPS, checkpoint=checkpoint, progress=False
    )
    same_demonstration(resumed, uninterrupted)
    same_demonstration(load_demonstration(checkpoint), uninterrupted)


def test_checkpoint_of_another_run_is_refused(tmp_path):
    checkpoint = tmp_path / "run.npz"
    plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    with pytest.raises(DemonstrationError, match="seed 0, not 1"):
        plan_episode("EggHandOver-v0", TINY, seed=1, episode_steps=2, checkpoint=checkpoint, progress=False)
    with pytest.raises(DemonstrationError, match="another planner configuration"):
        plan_episode(
            "EggHandOver-v0",
            TINY.with_overrides(beta=0.5),
            seed=0,
            episode_steps=2,
            checkpoint=checkpoint,
            progress=False,
        )


@pytest.mark.parametrize(("shift", "accepted"), [(3e-12, True), (1e-3, False)])
def test_a_checkpoint_settled_by_another_mujoco_release_resumes_and_one_from_another_state_does_not(
    tmp_path, monkeypatch, shift, accepted
):
    import dataclasses

    checkpoint = tmp_path / "run.npz"
    first = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    # MuJoCo 4.1 settles the reset of files planned on 4.0.1 up to 3e-12 apart (the preset regression)
    dataclasses.replace(first, initial_state=first.initial_state + shift).save(checkpoint)
    monkeypatch.setattr(planner_module.Planner, "plan", lambda *args: pytest.fail("a finished run planned again"))
    if accepted:
        again = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
        np.testing.assert_array_equal(again.actions, first.actions)
    else:
        with pytest.raises(DemonstrationError, match="another state than this seed's reset"):
            plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)


def test_a_run_resumed_under_other_libraries_records_them_from_the_step_it_resumed_at(tmp_path, ctrl_c_at_step):
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(1):
        plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    stored = load_demonstration(checkpoint)
    real = stored.versions["mujoco"]
    stored.versions["mujoco"] = "4.0.1-older"  # as if planned so far by another release
    stored.save(checkpoint)
    done = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    assert done.versions["mujoco"] == "4.0.1-older" and done.versions["from step 1"] == {"mujoco": real}
    assert load_demonstration(checkpoint).versions == done.versions
    # resumed under the same libraries, a run's versions stay as they were
    again = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    assert again.versions == done.versions


def test_finished_checkpoint_returns_without_planning(tmp_path, monkeypatch):
    checkpoint = tmp_path / "run.npz"
    first = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)

    def must_not_plan(*args):
        raise AssertionError("a finished run planned again")

    monkeypatch.setattr(planner_module.Planner, "plan", must_not_plan)
    again = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=2, checkpoint=checkpoint, progress=False)
    same_demonstration(first, again)
