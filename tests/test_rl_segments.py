"""Segments and restarts: the schedule, the draws, truncation flags, episodes kept aside, state round trip."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.rl.coupling import HAS_PREVIOUS_ACTION, PREVIOUS_ACTION, ActionCoupling  # noqa: E402
from dexterity.rl.restart_points import RestartPoint  # noqa: E402
from dexterity.rl.restart_segments import SEGMENT_STREAM, RestartSchedule, SegmentRestarts  # noqa: E402
from dexterity.sim.state import read_state  # noqa: E402

NEVER = RestartSchedule(0.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def points() -> list[RestartPoint]:
    """Six states of a random-action episode, each with the action that led to it."""
    env = gym.make("PenSpin-v0").unwrapped
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    out = []
    for t in range(6):
        action = rng.uniform(-1, 1, 20)
        env.step(action)
        out.append(RestartPoint(read_state(env.model, env.data), action, f"synthetic[{t}]"))
    return out


def make(points, schedule, segment_length=15, episode_steps=250) -> SegmentRestarts:
    return SegmentRestarts(gym.make("PenSpin-v0").unwrapped, points, schedule, segment_length, episode_steps)


class Scripted:
    """A schedule that returns the given kinds in turn, for tests of what each kind does."""

    def __init__(self, kinds: list[str]) -> None:
        self.kinds = iter(kinds)
        self.p_demo = 0.0

    def kind(self, u: float, segments_before: int, steps_before: int) -> str:
        return next(self.kinds)


def test_decay_per_segment_and_per_step():
    per_segment = RestartSchedule(0.7, 0.2, 0.9, "segment")
    per_step = RestartSchedule(0.7, 0.2, 0.9, "step")
    assert per_segment.probabilities(0, 0) == (0.7, 0.2)
    assert per_segment.probabilities(3, 45) == pytest.approx((0.7 * 0.9**3, 0.2 * 0.9**3), rel=1e-15)
    assert per_step.probabilities(3, 45) == pytest.approx((0.7 * 0.9**45, 0.2 * 0.9**45), rel=1e-15)
    assert [per_segment.kind(u, 0, 0) for u in (0.0, 0.69, 0.7, 0.89, 0.9, 0.999)] == [
        "demo",
        "demo",
        "reset",
        "reset",
        "episode",
        "episode",
    ]
    with pytest.raises(ValueError, match="decay_per must be one of segment, step, got 'segments'"):
        RestartSchedule(0.7, 0.2, 0.9, "segments")


def test_segment_kinds_follow_the_seeded_stream_and_decay(points):
    schedule = RestartSchedule(0.5, 0.3, 0.9, "segment")
    env = make(points, schedule, segment_length=1)
    rng = np.random.default_rng(np.random.SeedSequence(11, spawn_key=(SEGMENT_STREAM,)))
    counts = {"demo": 0, "reset": 0, "episode": 0}
    for k in range(30):
        _, info = env.reset(seed=11 if k == 0 else None)
        # by hand: both probabilities decayed once per segment before it, demo first, then reset
        u, p_demo, p_reset = float(rng.random()), 0.5 * 0.9**k, 0.3 * 0.9**k
        expected = "demo" if u < p_demo else "reset" if u < p_demo + p_reset else "episode"
        assert info["segment"] == expected, k
        if expected == "demo":
            assert info["restart_index"] == int(rng.integers(len(points)))
        counts[expected] += 1
        env.step(np.zeros(20))
    assert min(counts.values()) > 0
    assert env.probabilities() == pytest.approx((0.5 * 0.9**30, 0.3 * 0.9**30))

    per_step = make(points, RestartSchedule(0.5, 0.3, 0.9, "step"), segment_length=4)
    per_step.reset(seed=0)
    for _ in range(10):
        per_step.step(np.zeros(20))
    assert per_step.probabilities() == pytest.approx((0.5 * 0.9**10, 0.3 * 0.9**10))


def test_segments_truncate_and_episodes_end_at_their_time_limit(points):
    env = make(points, NEVER, segment_length=15, episode_steps=250)
    _, info = env.reset(seed=0)
    assert info["segment"] == "episode" and info["new_episode"] and not info[HAS_PREVIOUS_ACTION]
    truncations = []
    for t in range(1, 251):
        _, _, terminated, truncated, info = env.step(np.zeros(20))
        assert not terminated and info["episode_step"] == t
        if truncated:
            truncations.append(t)
            _, reset_info = env.reset()
            assert reset_info["new_episode"] == (t == 250)
            assert reset_info[HAS_PREVIOUS_ACTION] == (t != 250)  # a new episode has none
    assert truncations == [*range(15, 250, 15), 250]


def test_demo_restart_loads_the_state_and_its_previous_action(points):
    env = ActionCoupling(make(points, RestartSchedule(1.0, 0.0, 1.0)), beta=0.7)
    for k in range(5):
        observation, info = env.reset(seed=3 if k == 0 else None)
        point = points[info["restart_index"]]
        assert info["segment"] == "demo"
        np.testing.assert_array_equal(read_state(env.unwrapped.model, env.unwrapped.data), point.state)
        np.testing.assert_array_equal(info[PREVIOUS_ACTION], point.previous_action)
        np.testing.assert_array_equal(observation[PREVIOUS_ACTION], point.previous_action.astype(np.float32))
        assert info[HAS_PREVIOUS_ACTION] and observation[HAS_PREVIOUS_ACTION][0] == 1.0
        mu = np.zeros(20, np.float32)
        executed = env.step(mu)[4]["executed_action"]
        np.testing.assert_allclose(executed, 0.3 * point.previous_action, atol=1e-7)


def test_a_restart_at_a_demonstrations_first_state_starts_uncoupled(points):
    env = gym.make("PenSpin-v0").unwrapped
    env.reset(seed=8)
    first = RestartPoint(read_state(env.model, env.data), np.zeros(20), "demo[0]", has_previous_action=False)
    coupled = ActionCoupling(make([first], RestartSchedule(1.0, 0.0, 1.0)), beta=0.7)
    observation, info = coupled.reset(seed=0)
    assert info["segment"] == "demo" and not info[HAS_PREVIOUS_ACTION]
    np.testing.assert_array_equal(observation[PREVIOUS_ACTION], np.zeros(20, np.float32))
    np.testing.assert_array_equal(observation[HAS_PREVIOUS_ACTION], [0.0])
    mu = np.linspace(-1, 1, 20).astype(np.float32)
    np.testing.assert_array_equal(coupled.step(mu)[4]["executed_action"], mu)  # a_0 = mu_0, not 0.7 mu_0
    with pytest.raises(ValueError, match=re.escape("restart point bad[0] has no previous action, but a nonzero")):
        RestartPoint(first.state, np.ones(20), "bad[0]", has_previous_action=False)


def test_fresh_reset_has_no_previous_action(points):
    env = ActionCoupling(make(points, RestartSchedule(0.0, 1.0, 1.0)), beta=0.7)
    env.reset(seed=0)
    env.step(np.ones(20, np.float32))
    observation, info = env.reset()
    assert info["segment"] == "reset" and not info[HAS_PREVIOUS_ACTION]
    np.testing.assert_array_equal(observation[PREVIOUS_ACTION], np.zeros(20, np.float32))
    np.testing.assert_array_equal(observation[HAS_PREVIOUS_ACTION], [0.0])
    mu = np.full(20, -0.5, np.float32)
    np.testing.assert_array_equal(env.step(mu)[4]["executed_action"], mu)


def test_the_episode_continues_after_other_segments(points):
    schedule = Scripted(["episode", "demo", "reset", "episode"])
    env = make(points, schedule, segment_length=3)
    env.reset(seed=0)
    for _ in range(3):
        last_observation, *_ = env.step(np.full(20, 0.25))
    state = read_state(env.unwrapped.model, env.unwrapped.data)
    env.reset()
    env.step(np.zeros(20))
    env.reset()
    env.step(np.zeros(20))
    observation, info = env.reset()
    assert info["segment"] == "episode" and not info["new_episode"] and info[HAS_PREVIOUS_ACTION]
    np.testing.assert_array_equal(observation, last_observation)
    np.testing.assert_array_equal(info[PREVIOUS_ACTION], np.full(20, 0.25))
    np.testing.assert_array_equal(read_state(env.unwrapped.model, env.unwrapped.data), state)
    assert env.step(np.zeros(20))[4]["episode_step"] == 4


def test_state_dict_round_trip_continues_identically(points):
    schedule = RestartSchedule(0.4, 0.3, 0.95)
    first, second = make(points, schedule, segment_length=4), make(points, schedule, segment_length=4)
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 20))

    def run(env, steps):
        out = []
        for action in steps:
            observation, reward, terminated, truncated, info = env.step(action)
            out.append((observation, reward, info["segment"]))
            if terminated or truncated:
                observation, info = env.reset()
                out.append((observation, info["segment"], info[PREVIOUS_ACTION], info[HAS_PREVIOUS_ACTION]))
        return out

    first.reset(seed=4)
    run(first, actions[:17])
    second.reset(seed=99)
    second.load_state_dict(first.state_dict())
    for a, b in zip(run(first, actions[17:]), run(second, actions[17:])):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_bad_settings(points):
    with pytest.raises(ValueError, match=re.escape("p_demo is 0.5 but there are no restart points")):
        make([], RestartSchedule(0.5, 0.0, 1.0))
    with pytest.raises(ValueError, match="segment_length must be at least 1, got 0"):
        make(points, NEVER, segment_length=0)
    bad = RestartPoint(points[0].state, np.zeros(3), "bad[0]")
    with pytest.raises(ValueError, match=re.escape("restart point bad[0] has a previous action of shape (3,)")):
        make([bad], NEVER)
    with pytest.raises(TypeError, match="demonstration restarts need task, data, np_random, get_state, set_state"):
        SegmentRestarts(gym.make("CartPole-v1").unwrapped, [], NEVER, 15, 250)
