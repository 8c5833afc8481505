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


SMALL = {"width": 160, "height": 120}


def small_env(env_id="EggCatchUnderarm-v0", **kwargs):
    env = gym.make(env_id, render_mode="rgb_array", **SMALL, **kwargs).unwrapped
    env.reset(seed=0)
    return env


def test_the_default_camera_is_the_scenes_view_and_a_free_camera_there_sees_the_same():
    from dexterity.envs.names import VIEW_CAMERA

    fixed, free = small_env(), small_env(camera="free")
    assert fixed.render_camera == VIEW_CAMERA and free.render_camera == "free"
    a, b = fixed.render().astype(int), free.render().astype(int)
    assert np.mean(np.abs(a - b)) < 1.0  # the same picture, up to rounding at a few edges
    free.free_camera.azimuth += 90  # the free camera moves; the fixed one cannot
    assert np.mean(np.abs(free.render().astype(int) - a)) > 10


def test_a_camera_given_as_fields_or_by_name():
    from dexterity.envs.scenes import Camera

    env = small_env()
    view = env.family.camera
    above = small_env(camera=Camera(view.lookat, view.distance, view.azimuth, -89.0))
    assert above.render_camera == "free" and above.free_camera.elevation == -89.0
    assert np.mean(np.abs(above.render().astype(int) - env.render().astype(int))) > 10
    named = small_env(camera="view")
    np.testing.assert_array_equal(named.render(), env.render())
    with pytest.raises(ValueError, match="unknown camera 'nope'; this scene has view and 'free'"):
        small_env(camera="nope")


def test_the_floor_fills_the_bottom_of_the_picture_and_the_hands_cast_shadows():
    import mujoco

    from dexterity.envs.names import BACKDROP

    env = small_env("EggHandOver-v0")
    floor = env.model.geom(BACKDROP).id
    with mujoco.Renderer(env.model, SMALL["height"], SMALL["width"]) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(env.data, "view")
        segments = renderer.render()
    bottom = segments[-SMALL["height"] // 5 :]
    assert np.mean((bottom[..., 0] == floor) & (bottom[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)) > 0.5
    lit = env.render().astype(int)
    env.model.light_castshadow[:] = 0
    env.close()  # a new renderer, for the changed model
    assert np.abs(env.render().astype(int) - lit).max(axis=-1).astype(bool).mean() > 0.01  # shadows were drawn
