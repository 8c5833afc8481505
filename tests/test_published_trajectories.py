"""Compatibility with the authors' published TOPDM trajectories (MuJoCo 2.0, original models).

The one-step error is measured over the hand and object joints; the target marker's free joint
is left out, as it falls under gravity and does not hold the goal (see the data README).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs.task import N_SUBSTEPS

EGG_FILES_FAST = ["success_1", "success_2", "success_21", "failure_1"]


def load_stored_state(env, record, t):
    model, data = env.model, env.data
    mujoco.mj_resetData(model, data)
    data.time, data.qpos[:], data.qvel[:] = record["time"][t], record["qpos"][t], record["qvel"][t]
    mujoco.mj_forward(model, data)


def one_step_errors(env, record, compared: slice) -> np.ndarray:
    errors = []
    for t in range(len(record["actions"])):
        load_stored_state(env, record, t)
        env.data.ctrl[:] = env.task.controls(record["actions"][t])
        mujoco.mj_step(env.model, env.data, nstep=N_SUBSTEPS)
        errors.append(np.max(np.abs(env.data.qpos[compared] - record["qpos"][t + 1][compared])))
    return np.array(errors)


def open_loop_success(env, record) -> bool:
    load_stored_state(env, record, 0)
    for action in record["actions"]:
        env.data.ctrl[:] = env.task.controls(action)
        mujoco.mj_step(env.model, env.data, nstep=N_SUBSTEPS)
    _, success = env.task.evaluate(env.data.qpos, env.data.qvel, env.data.site_xpos, record["goal"])
    return bool(success)


def egg_files(scdm_data: Path, names=None) -> list[Path]:
    folder = scdm_data / "prerun" / "EggHandOver-v0"
    return sorted(folder.glob("*.npz")) if names is None else [folder / f"{n}.npz" for n in names]


@pytest.fixture(scope="module")
def egg_env():
    return gym.make("EggHandOver-v0").unwrapped


def test_stored_rewards_and_success_follow_from_stored_states(egg_env, scdm_data):
    for path in egg_files(scdm_data, EGG_FILES_FAST):
        record = np.load(path)
        reward, success = egg_env.task.evaluate(record["qpos"][1:], record["qvel"][1:], None, record["goal"])
        np.testing.assert_allclose(reward, record["rewards"], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(success, record["success"])


@pytest.fixture(scope="module")
def egg_errors(egg_env, scdm_data) -> dict[str, np.ndarray]:
    """The one-step errors of every published EggHandOver file, by file name (about 10 s)."""
    return {p.stem: one_step_errors(egg_env, np.load(p), np.s_[:55]) for p in egg_files(scdm_data)}


def test_one_step_error_egg_hand_over(egg_errors):
    errors = np.concatenate([egg_errors[name] for name in EGG_FILES_FAST])
    assert np.median(errors) < 1e-12
    assert np.percentile(errors, 95) < 1e-6
    assert errors.max() < 1e-5


def test_one_step_error_of_all_egg_hand_over_files_is_what_the_readme_quotes(egg_errors):
    """README, "Compatibility with the authors' published trajectories": these bounds, over all 54 files."""
    assert len(egg_errors) == 54
    errors = np.concatenate(list(egg_errors.values()))
    assert np.median(errors) < 7e-16
    assert np.percentile(errors, 95) < 3e-8
    assert errors.max() < 2e-7


def test_open_loop_replay_reproduces_every_recorded_outcome_egg_hand_over(egg_env, scdm_data):
    """README: the recorded success in 53 of 53 success files, and the one failure stays a failure."""
    files = egg_files(scdm_data)
    successes = [p for p in files if p.stem.startswith("success")]
    assert len(successes) == 53 and [p.stem for p in files if p not in successes] == ["failure_1"]
    not_reproduced = [p.stem for p in successes if not open_loop_success(egg_env, np.load(p))]
    assert not not_reproduced, f"{53 - len(not_reproduced)} of 53 successes reproduced open loop: not {not_reproduced}"
    assert not open_loop_success(egg_env, np.load(files[0].with_name("failure_1.npz")))


def test_pen_full_paper_rewards_follow_from_stored_states(scdm_data):
    """The modified single-hand pen task: full rotation, 1 cm, and 0 reward once dropped."""
    env = gym.make("HandManipulatePenFullPaper-v0").unwrapped
    files = sorted((scdm_data / "prerun" / "HandManipulatePenFull-v0").glob("*.npz"))
    dropped_seen = 0
    for path in files:
        record = np.load(path)
        reward, success = env.task.evaluate(record["qpos"][1:], record["qvel"][1:], None, record["goal"])
        np.testing.assert_allclose(reward, record["rewards"], rtol=0, atol=1e-14, err_msg=path.name)
        np.testing.assert_array_equal(success, record["success"], err_msg=path.name)
        dropped_seen += int(np.sum(record["qpos"][1:, 26] < 0))
    assert dropped_seen > 0  # the drop rule was exercised


def test_pen_full_paper_one_step_error_is_small(scdm_data):
    env = gym.make("HandManipulatePenFullPaper-v0").unwrapped
    record = np.load(scdm_data / "prerun" / "HandManipulatePenFull-v0" / "success_1.npz")
    errors = one_step_errors(env, record, np.s_[:31])
    # contact-rich pen: MuJoCo 4 and 2.0 differ by ~1e-4 per step (data README: median 1.6e-4)
    assert np.median(errors) < 1e-3


def test_pen_spin_demo_rewards_follow_from_states(scdm_data):
    """PenSpin's reward reads site positions as left by mj_step, one substep behind qpos."""
    env = gym.make("PenSpin-v0").unwrapped
    record = np.load(scdm_data / "penspin_demos" / "example_2.npz")
    observations = env.task.observation(record["qpos"], record["qvel"])
    np.testing.assert_array_equal(observations, record["observations"])
    errors = []
    for t in range(len(record["actions"]) - 1):
        load_stored_state(env, record, t)
        env.data.ctrl[:] = env.task.controls(record["actions"][t])
        mujoco.mj_step(env.model, env.data, nstep=N_SUBSTEPS)
        reward, _ = env.task.evaluate(env.data.qpos, env.data.qvel, env.data.site_xpos, None)
        errors.append(abs(reward - record["rewards"][t]))
    assert np.median(errors) < 0.05
