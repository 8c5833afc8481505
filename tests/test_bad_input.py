"""Bad input gets a clear error; unstable physics is reported, never silent."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs import HandEnv


@pytest.fixture
def env():
    env = gym.make("EggHandOver-v0").unwrapped
    env.reset(seed=0)
    return env


def test_wrong_action_shape(env):
    with pytest.raises(ValueError, match=r"action has shape \(52,\), expected \(40,\)"):
        env.step(np.zeros(52))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action(env, bad):
    action = np.zeros(40)
    action[3] = bad
    with pytest.raises(ValueError, match=r"non-finite values \(NaN or inf\) at indices \[3\]"):
        env.step(action)


def test_out_of_range_action_is_clipped_to_the_control_range(env):
    env.step(np.full(40, 5.0))
    np.testing.assert_array_equal(env.data.ctrl, env.model.actuator_ctrlrange[:, 1])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"object": "banana"}, "unknown object 'banana'; known: egg, block, pen"),
        ({"reward_type": "shaped"}, "unknown reward type 'shaped'; known: dense, sparse"),
        ({"family": "juggle"}, "unknown task family 'juggle'"),
        ({"family": "pen_spin", "object": "egg"}, "family 'pen_spin' has no 'egg' variant"),
        ({"family": "pen_spin", "object": "pen", "reward_type": "sparse"}, "only a dense reward"),
        ({"render_mode": "human"}, "unknown render_mode 'human'"),
    ],
)
def test_unknown_construction_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HandEnv(**kwargs)


def test_unstable_simulation_is_reported_and_truncates(env):
    env.data.qvel[48:51] = 1e30  # the egg leaves at an absurd speed
    obs, reward, terminated, truncated, info = env.step(np.zeros(40))
    assert info["unstable"] is True
    assert truncated and not terminated
    assert "MuJoCo reset the simulation" in info["unstable_reason"] or "NaN" in info["unstable_reason"]
    assert np.all(np.isfinite(obs["observation"]))
