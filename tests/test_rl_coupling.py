"""Action coupling: the arithmetic, the wrapper's MDP, and the critic's view of the executed action."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.coupling import couple  # noqa: E402
from dexterity.rl.agent import CoupledCritic, make_policy  # noqa: E402
from dexterity.rl.config import td3_preset  # noqa: E402
from dexterity.rl.coupling import HAS_PREVIOUS_ACTION, OBSERVATION, PREVIOUS_ACTION, ActionCoupling  # noqa: E402


def test_numpy_and_torch_couple_to_the_same_bits():
    rng = np.random.default_rng(0)
    mu, prev = (rng.uniform(-1, 1, (1000, 20)).astype(np.float32) for _ in range(2))
    has_previous = rng.random(1000) < 0.8
    for beta in (0.7, 0.3, 0.123, 1.0):
        expected = couple(mu, prev, has_previous, beta)
        assert expected.dtype == np.float32
        np.testing.assert_array_equal(expected[~has_previous], mu[~has_previous])
        coupled = couple(torch.from_numpy(mu), torch.from_numpy(prev), torch.from_numpy(has_previous), beta)
        np.testing.assert_array_equal(coupled.numpy(), expected)


@pytest.fixture
def coupled():
    env = ActionCoupling(gym.make("PenSpin-v0"), beta=0.7)
    yield env
    env.close()


def test_wrapper_executes_the_coupled_action_and_observes_it(coupled):
    observation, _ = coupled.reset(seed=0)
    assert set(observation) == {OBSERVATION, PREVIOUS_ACTION, HAS_PREVIOUS_ACTION}
    assert observation[OBSERVATION].dtype == np.float32 and observation[OBSERVATION].shape == (61,)
    np.testing.assert_array_equal(observation[PREVIOUS_ACTION], np.zeros(20, np.float32))
    np.testing.assert_array_equal(observation[HAS_PREVIOUS_ACTION], [0.0])
    rng = np.random.default_rng(1)
    previous = None
    for _ in range(5):
        mu = rng.uniform(-1, 1, 20).astype(np.float32)
        observation, _, _, _, info = coupled.step(mu)
        # the episode's first action is uncoupled (the spec: a_0 = mu_0), the rest 0.7 mu + 0.3 a_prev
        expected = mu if previous is None else (0.7 * mu + 0.3 * previous).astype(np.float32)
        np.testing.assert_allclose(info["executed_action"], expected, rtol=0, atol=1e-7)
        np.testing.assert_array_equal(observation[PREVIOUS_ACTION], info["executed_action"])
        np.testing.assert_array_equal(observation[HAS_PREVIOUS_ACTION], [1.0])
        np.testing.assert_allclose(coupled.unwrapped.data.ctrl, coupled.unwrapped.task.controls(expected), atol=1e-6)
        previous = info["executed_action"]
    observation, _ = coupled.reset()
    np.testing.assert_array_equal(coupled.previous_action, np.zeros(20))
    assert not coupled.has_previous_action and observation[HAS_PREVIOUS_ACTION][0] == 0.0
    mu = np.full(20, 0.5, np.float32)
    np.testing.assert_array_equal(coupled.step(mu)[4]["executed_action"], mu)  # uncoupled again


def test_beta_one_executes_mu():
    env = ActionCoupling(gym.make("PenSpin-v0"), beta=1.0)
    env.reset(seed=0)
    env.step(np.full(20, 0.5, np.float32))
    mu = np.linspace(-1, 1, 20).astype(np.float32)
    np.testing.assert_array_equal(env.step(mu)[4]["executed_action"], mu)


def test_bad_beta_and_goal_environment_are_refused():
    with pytest.raises(ValueError, match=re.escape("beta must lie in (0, 1] (1.0 turns coupling off), got 0.0")):
        ActionCoupling(gym.make("PenSpin-v0"), beta=0.0)
    with pytest.raises(ValueError, match="action coupling needs a flat Box observation"):
        ActionCoupling(gym.make("EggHandOver-v0"), beta=0.7)


def test_critic_reads_observation_previous_action_and_executed_action(coupled):
    policy = make_policy(coupled.observation_space, coupled.action_space, td3_preset("tiny"))
    critic = policy.critic
    assert isinstance(critic, CoupledCritic) and isinstance(policy.critic_target, CoupledCritic)
    assert critic.qf0[0].in_features == 61 + 20 + 20  # (o, a_prev, a)
    rng = np.random.default_rng(2)
    obs = {
        OBSERVATION: torch.from_numpy(rng.normal(size=(4, 61)).astype(np.float32)),
        PREVIOUS_ACTION: torch.from_numpy(rng.uniform(-1, 1, (4, 20)).astype(np.float32)),
        HAS_PREVIOUS_ACTION: torch.tensor([[1.0], [0.0], [1.0], [0.0]]),
    }
    mu = torch.from_numpy(rng.uniform(-1, 1, (4, 20)).astype(np.float32))
    # rows 1 and 3 are first steps: their executed action is mu itself
    executed = 0.7 * mu + 0.3 * obs[PREVIOUS_ACTION]
    executed[[1, 3]] = mu[[1, 3]]
    features = torch.cat([policy.normaliser(obs[OBSERVATION]), obs[PREVIOUS_ACTION], executed], dim=1)
    with torch.no_grad():
        q1, q2 = critic(obs, mu)
        torch.testing.assert_close(q1, critic.qf0(features), rtol=0, atol=0)
        torch.testing.assert_close(q2, critic.qf1(features), rtol=0, atol=0)
        torch.testing.assert_close(critic.q1_forward(obs, mu), q1, rtol=0, atol=0)
