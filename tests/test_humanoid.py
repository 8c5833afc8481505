"""Humanoid-v5 through the same engine and planner (the paper's non-manipulation benchmark)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.replay import replay
from dexterity.envs.humanoid import HumanoidPlanningEnv
from dexterity.planning.config import preset
from dexterity.planning.runner import paper_episode_steps, plan_episode
from dexterity.sim.rollout import RolloutEngine


def test_planning_env_steps_exactly_as_gymnasium_humanoid():
    reference = gym.make("Humanoid-v5").unwrapped
    env = HumanoidPlanningEnv()
    np.testing.assert_array_equal(reference.reset(seed=3)[0], env.reset(seed=3)[0])
    for action in np.random.default_rng(0).uniform(-1, 1, (25, 17)):
        expected = reference.step(env.task.controls(action))
        actual = env.step(action)
        np.testing.assert_array_equal(expected[0], actual[0])
        assert expected[1:3] == actual[1:3]


def test_engine_matches_the_environment_reward_and_termination():
    """Bit-identical, with the contact cost set aside (see below)."""
    env = HumanoidPlanningEnv()
    # Gymnasium computes the contact cost from cfrc_ext after mj_step (mj_rnePostConstraint); the
    # batch reads cfrc_ext from MuJoCo's sensor stage, which differs while contacts push
    env.task.contact_cost_weight = env._gym._contact_cost_weight = 0.0
    env.reset(seed=0)
    actions = np.random.default_rng(1).uniform(-1, 1, (40, 17))
    for action in actions[:3]:
        env.step(action)
    snapshot = env.get_state()
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine:
        result = engine.rollout(snapshot, np.stack([actions[3:]] * 2))
    env.set_state(snapshot)
    steps = [env.step(a) for a in actions[3:]]
    np.testing.assert_array_equal(result.rewards[0], [s[1] for s in steps])
    np.testing.assert_array_equal(result.terminated[0], [s[2] for s in steps])
    assert result.terminated[0].any() and not result.terminated[0, 0]  # both cases seen
    np.testing.assert_array_equal(result.rewards[0], result.rewards[1])


def test_contact_cost_term():
    task = HumanoidPlanningEnv().task
    now = {
        "qpos": np.zeros((1, 24)),
        "xipos": np.zeros((1, 14, 3)),
        "ctrl": np.zeros((1, 17)),
        "cfrc_ext": np.full((1, 14, 6), 100.0),
    }
    now["qpos"][0, 2] = 1.4
    reward, _, terminated = task.outcome(now, {"xipos": now["xipos"]}, None)
    assert reward[0] == 5.0 - min(5e-7 * 14 * 6 * 100.0**2, 10.0) and not terminated[0]


def test_humanoid_closed_loop_and_replay():
    assert paper_episode_steps("Humanoid-v5") == 1000
    config = preset("humanoid", population=51, iterations=2, horizon=8)
    demo = plan_episode("Humanoid-v5", config, seed=0, episode_steps=10, progress=False, nthread=1)
    assert demo.steps == 10 and sum(demo.rewards) > 10 * 4.0  # alive bonus 5 per step, still standing
    report = replay(demo)
    assert report.divergence.max() == 0.0
    np.testing.assert_array_equal(report.rewards, demo.rewards)


def test_a_fallen_humanoid_is_terminal():
    env = HumanoidPlanningEnv()
    env.reset(seed=0)
    assert not env.is_terminal()
    env.data.qpos[2] = 0.5
    assert env.is_terminal()


@pytest.mark.render
def test_rendering_shows_the_planning_state_from_a_camera_that_follows_the_body():
    import mujoco

    from dexterity.sim.state import Snapshot, state_slices

    env = HumanoidPlanningEnv(render_mode="rgb_array", width=96, height=72)
    env.reset(seed=0)
    first = env.render()
    for _ in range(10):
        env.step(np.full(env.action_space.shape, 0.5))
    # frames come from the state the planner sets, not from Gymnasium's own (stale) data
    assert np.abs(first.astype(int) - env.render()).mean() > 1.0
    track = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    assert env._gym.mujoco_renderer.camera_id == track
    snapshot = env.get_state()
    env.set_state(snapshot)  # positions recomputed from the state, as for the moved one
    before = env.data.cam_xpos[track].copy()
    moved = snapshot.state.copy()
    moved[state_slices(env.model)["qpos"].start] += 3.0  # the root 3 m along x
    env.set_state(Snapshot(moved, snapshot.goal, snapshot.step))
    assert env.data.cam_xpos[track] - before == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    env.close()
    with pytest.raises(ValueError, match="no camera 'side'"):
        HumanoidPlanningEnv(render_mode="rgb_array", camera="side")
