"""Offscreen rendering on a machine without a display (EGL or OSMesa through Mesa)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.sim.state import read_state

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def env():
    env = gym.make("EggHandOver-v0", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    yield env
    env.close()


def test_rgb_frame_shows_a_scene(env):
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 100


def test_goal_marker_is_drawn_and_rendering_leaves_the_state_alone(env):
    before = read_state(env.model, env.data)
    with_goal = env.render()
    np.testing.assert_array_equal(read_state(env.model, env.data), before)
    env._goal = env._goal + np.array([0, 0, 5.0, 0, 0, 0, 0])  # move the goal out of view
    without_goal = env.render()
    env._goal = env._goal - np.array([0, 0, 5.0, 0, 0, 0, 0])
    changed = np.any(with_goal != without_goal, axis=-1)
    assert 50 < changed.sum() < 0.2 * changed.size  # only the half-transparent egg differs


def test_render_without_mode_warns_and_returns_none():
    env = gym.make("PenSpin-v0").unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
