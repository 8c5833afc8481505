"""The batched engine equals a plain sequential env.step loop, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs.humanoid import HumanoidPlanningEnv
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot, read_state


def sequential(env, snapshot, actions):
    """The slow, obvious reference: set_state, then env.step for every action."""
    rewards, success, states = np.empty(actions.shape[:2]), np.empty(actions.shape[:2]), []
    for i, row in enumerate(actions):
        env.set_state(snapshot)
        row_states = []
        for s, action in enumerate(row):
            _, rewards[i, s], _, _, info = env.step(action)
            success[i, s] = info["is_success"]
            row_states.append(read_state(env.model, env.data))
        states.append(row_states)
    return rewards, success, np.array(states)


@pytest.mark.parametrize(
    ("env_id", "chunk", "nthread"),
    [
        ("EggHandOver-v0", 4, 1),
        ("PenCatchUnderarm-v0", 3, 2),
        ("TwoBlockCatchUnderArm-v0", 16, 0),
        ("PenSpin-v0", 2, 2),
    ],
)
def test_engine_equals_sequential_env_steps(env_id, chunk, nthread):
    env = gym.make(env_id).unwrapped
    env.reset(seed=2)
    env.step(env.action_space.sample())
    snapshot = env.get_state()
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 3, env.action_space.shape[0]))
    with RolloutEngine(env.task, chunk=chunk, nthread=nthread) as engine:
        result = engine.rollout(snapshot, actions, record_states=True)
        assert engine.steps_simulated == 15
    rewards, success, states = sequential(env, snapshot, actions)
    np.testing.assert_array_equal(result.rewards, rewards)
    np.testing.assert_array_equal(result.success, success)
    np.testing.assert_array_equal(result.states, states)
    assert not result.diverged.any()


def rolled_with_states(env_id: str, reset_seed: int, action_seed: int, rows: int, steps: int, chunk: int = 2):
    """``(env, snapshot, actions, result)``: uniform random actions rolled out from a reset, states
    and residuals recorded."""
    env = gym.make(env_id).unwrapped
    env.reset(seed=reset_seed)
    snapshot = env.get_state()
    actions = np.random.default_rng(action_seed).uniform(-1, 1, (rows, steps, env.action_space.shape[0]))
    with RolloutEngine(env.task, chunk=chunk, nthread=1) as engine:
        result = engine.rollout(snapshot, actions, record_states=True, residuals=True)
    return env, snapshot, actions, result


@pytest.mark.parametrize("env_id", ["EggCatchUnderarm-v0", "TwoEggCatchUnderArm-v0"])
def test_residuals_are_each_steps_distances_from_success_in_tolerances(env_id):
    env, snapshot, actions, result = rolled_with_states(env_id, reset_seed=1, action_seed=2, rows=3, steps=4)
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine:
        plain = engine.rollout(snapshot, actions)
    np.testing.assert_array_equal(result.rewards, plain.rewards)  # asking for residuals changes nothing else
    assert plain.residuals is None
    # the reference: each object's pose read from the recorded qpos, turned with MuJoCo's own quaternions
    expected = np.zeros((3, 4))
    for k, address in enumerate(env.task.object_qpos):
        goal = env.goal[7 * k : 7 * k + 7]
        for i, j in np.ndindex(3, 4):
            q = result.states[i, j, 1 : 1 + env.model.nq][address]
            relative, conjugate = np.zeros(4), np.zeros(4)
            mujoco.mju_negQuat(conjugate, goal[3:])
            mujoco.mju_mulQuat(relative, q[3:], conjugate)
            d_rot = 2 * np.arccos(np.clip(relative[0], -1, 1))
            expected[i, j] += np.linalg.norm(q[:3] - goal[:3]) / 0.01 + d_rot / 0.1
    np.testing.assert_allclose(result.residuals, expected, rtol=1e-9)


def test_a_task_without_a_goal_pose_has_no_residual_and_says_so():
    env = gym.make("PenSpin-v0").unwrapped
    env.reset(seed=0)
    with RolloutEngine(env.task, chunk=1, nthread=1) as engine:
        with pytest.raises(ValueError, match="has no goal pose, and a pose residual needs one"):
            engine.rollout(env.get_state(), np.zeros((1, 1, 20)), residuals=True)


def test_results_do_not_depend_on_thread_count_or_chunking():
    env = gym.make("BlockCatchOverarm-v0").unwrapped
    env.reset(seed=0)
    snapshot = env.get_state()
    actions = np.random.default_rng(3).uniform(-1, 1, (7, 2, 52))
    results = []
    for chunk, nthread in ((7, 1), (2, 2), (3, 0)):
        with RolloutEngine(env.task, chunk=chunk, nthread=nthread) as engine:
            results.append(engine.rollout(snapshot, actions))
    for other in results[1:]:
        np.testing.assert_array_equal(other.rewards, results[0].rewards)


def test_diverged_rows_are_marked():
    env = gym.make("EggHandOver-v0").unwrapped
    env.reset(seed=0)
    state = env.get_state().state.copy()
    qvel_start = 1 + env.model.nq  # time, qpos, then qvel in the integration state
    state[qvel_start + 48 : qvel_start + 51] = 1e30  # the egg flies off at an absurd speed
    exploding = Snapshot(state, env.goal, 0)
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine:
        result = engine.rollout(exploding, np.zeros((2, 2, 40)))
        healthy = engine.rollout(env.get_state(), np.zeros((2, 2, 40)))
    assert result.diverged.all()
    assert not healthy.diverged.any()


@pytest.mark.parametrize(
    ("shape", "message"),
    [((4, 3, 52), r"actions must be \(N, tau, 40\), got shape \(4, 3, 52\)"), ((4, 40), "actions must be")],
)
def test_bad_actions_are_refused(shape, message):
    env = gym.make("EggHandOver-v0").unwrapped
    env.reset(seed=0)
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine, pytest.raises(ValueError, match=message):
        engine.rollout(env.get_state(), np.zeros(shape))


def test_foreign_snapshot_and_nan_are_refused():
    env = gym.make("EggHandOver-v0").unwrapped
    env.reset(seed=0)
    other = gym.make("PenSpin-v0").unwrapped
    other.reset(seed=0)
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine:
        with pytest.raises(ValueError, match="another environment"):
            engine.rollout(other.get_state(), np.zeros((1, 1, 40)))
        bad = np.zeros((1, 1, 40))
        bad[0, 0, 0] = np.nan
        with pytest.raises(ValueError, match="NaN or inf"):
            engine.rollout(env.get_state(), bad)
    with pytest.raises(ValueError, match="chunk must be at least 1"):
        RolloutEngine(env.task, chunk=0)


@pytest.mark.parametrize(("chunk", "nthread"), [(4, 2), (6, 1)])
def test_rows_started_part_way_equal_the_whole_rollout_and_count_only_their_steps(chunk, nthread):
    env, snapshot, actions, whole = rolled_with_states(
        "EggCatchUnderarm-v0", reset_seed=2, action_seed=1, rows=6, steps=5
    )
    begins = np.array([0, 1, 2, 4, 5, 3])  # the fifth row starts after its last step: nothing to simulate
    starts = np.array([snapshot.state if b == 0 else whole.states[i, b - 1] for i, b in enumerate(begins)])
    with RolloutEngine(env.task, chunk=chunk, nthread=nthread) as engine:
        part = engine.rollout(snapshot, actions, True, True, starts=starts, start_steps=begins)
        assert engine.steps_simulated == 5 + 4 + 3 + 1 + 0 + 2
    simulated = np.arange(5)[None] >= begins[:, None]
    for name in ("rewards", "success", "residuals", "states"):
        np.testing.assert_array_equal(getattr(part, name)[simulated], getattr(whole, name)[simulated])
    assert np.isnan(part.rewards[~simulated]).all() and np.isnan(part.states[~simulated]).all()
    assert not part.success[~simulated].any() and not part.diverged.any()


def test_part_way_starts_are_checked():
    env, snapshot, actions, whole = rolled_with_states(
        "EggCatchUnderarm-v0", reset_seed=2, action_seed=1, rows=6, steps=5
    )
    starts, begins = whole.states[:, 0], np.ones(6, dtype=int)
    cases = [
        ({"starts": starts}, "starts and start_steps go together"),
        ({"starts": starts[:3], "start_steps": begins}, r"starts must be \(N, \d+\) for 6 rows"),
        ({"starts": starts, "start_steps": begins + 0.0}, "start_steps must be 6 integers"),
        ({"starts": starts, "start_steps": begins * 6}, r"start_steps must lie in \[0, 5\]"),
        ({"starts": np.where(np.arange(starts.shape[1]) == 3, np.nan, starts), "start_steps": begins}, "NaN or inf"),
    ]
    with RolloutEngine(env.task, chunk=6, nthread=1) as engine:
        for kwargs, message in cases:
            with pytest.raises(ValueError, match=message):
                engine.rollout(snapshot, actions, **kwargs)


def test_a_task_that_reads_the_state_before_each_step_cannot_start_part_way():
    env = HumanoidPlanningEnv()
    env.reset(seed=0)
    snapshot = env.get_state()
    with RolloutEngine(env.task, chunk=1, nthread=1) as engine, pytest.raises(ValueError, match="xipos"):
        engine.rollout(snapshot, np.zeros((1, 2, 17)), starts=snapshot.state[None], start_steps=np.ones(1, dtype=int))
