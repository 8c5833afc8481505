"""Seeded determinism and the snapshot API that planners rely on."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.sim.state import read_state

IDS = ["EggHandOver-v0", "PenCatchUnderarm-v0", "TwoEggCatchUnderArm-v0", "PenSpin-v0"]


def run(env, seed, steps=5):
    env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = []
    for _ in range(steps):
        _, reward, *_ = env.step(env.action_space.sample())
        trace.append((read_state(env.unwrapped.model, env.unwrapped.data), reward))
    return trace


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_full_state(env_id):
    a, b = run(gym.make(env_id), 7), run(gym.make(env_id), 7)
    for (sa, ra), (sb, rb) in zip(a, b):
        np.testing.assert_array_equal(sa, sb)
        assert ra == rb
    c = run(gym.make(env_id), 8)
    assert not np.array_equal(a[-1][0], c[-1][0])


@pytest.mark.parametrize("env_id", IDS)
def test_state_round_trip_is_bit_identical(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
    snapshot = env.get_state()
    actions = rng.uniform(-1, 1, (6, *env.action_space.shape))
    first = [env.step(a) for a in actions]
    after_first = read_state(env.model, env.data)
    env.step(actions[0])  # wander off, then come back
    env.set_state(snapshot)
    assert env.get_state() == snapshot
    second = [env.step(a) for a in actions]
    np.testing.assert_array_equal(read_state(env.model, env.data), after_first)
    for (o1, r1, *_), (o2, r2, *_) in zip(first, second):
        assert r1 == r2
        flat1 = o1["observation"] if isinstance(o1, dict) else o1
        flat2 = o2["observation"] if isinstance(o2, dict) else o2
        np.testing.assert_array_equal(flat1, flat2)


def test_snapshot_is_immutable_and_independent_of_the_simulation():
    env = gym.make("BlockHandOver-v0").unwrapped
    env.reset(seed=0)
    snapshot = env.get_state()
    kept = snapshot.state.copy()
    with pytest.raises(ValueError):
        snapshot.state[0] = 1.0
    with pytest.raises(AttributeError):
        snapshot.step = 3  # type: ignore[misc]
    env.step(np.ones(40))
    np.testing.assert_array_equal(snapshot.state, kept)
    assert snapshot.goal.shape == (7,) and snapshot.step == 0


def test_snapshot_from_another_environment_is_refused():
    one_hand = gym.make("PenSpin-v0").unwrapped
    one_hand.reset(seed=0)
    two_hands = gym.make("EggHandOver-v0").unwrapped
    two_hands.reset(seed=0)
    with pytest.raises(ValueError, match="goal has shape"):
        two_hands.set_state(one_hand.get_state())
    block = gym.make("BlockCatchUnderarm-v0").unwrapped
    with pytest.raises(ValueError, match="another environment"):
        block.set_state(two_hands.get_state())


def test_model_and_data_are_exposed():
    env = gym.make("EggCatchUnderarm-v0")
    assert env.unwrapped.model.nq == 74
    assert env.unwrapped.data.qpos.shape == (74,)
