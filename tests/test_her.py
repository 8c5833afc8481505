"""HER baselines: the original random-action probability, added to SB3's DDPG and nothing else."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from dexterity.rl.her import HER_VARIANTS, RandomActionDDPG, sparse_id


def sampled_actions(probability: float, draws: int = 400) -> np.ndarray:
    model = RandomActionDDPG("MlpPolicy", gym.make("Pendulum-v1"), random_action_prob=probability, seed=0)
    model._last_obs = model.env.reset()
    model.num_timesteps = 10  # past learning_starts 0: the policy acts, no action noise given
    return np.array(
        [model._sample_action(learning_starts=0, action_noise=None, n_envs=1)[0][0, 0] for _ in range(draws)]
    )


def test_probability_zero_is_plain_ddpg():
    actions = sampled_actions(0.0)
    assert np.all(actions == actions[0])  # the deterministic policy at one observation, every time


def test_probability_one_draws_uniformly_over_the_action_space():
    actions = sampled_actions(1.0)
    # Pendulum's torque lies in [-2, 2]: uniform has mean 0 and standard deviation 4 / sqrt(12)
    assert actions.min() >= -2.0 and actions.max() <= 2.0
    assert abs(actions.mean()) < 0.2 and actions.std() == pytest.approx(4 / np.sqrt(12), rel=0.1)


def test_the_original_probability_replaces_about_three_in_ten_actions():
    actions = sampled_actions(HER_VARIANTS["HER"], draws=2000)
    policy_action = sampled_actions(0.0, draws=1)[0]
    assert np.mean(actions != policy_action) == pytest.approx(0.3, abs=0.03)


def test_variants_and_ids():
    assert HER_VARIANTS == {"HER": 0.3, "HER new": 0.0}  # the paper, section 5.1
    assert sparse_id("HandManipulateBlockFullPaper-v0") == "HandManipulateBlockFullPaperSparse-v0"
    with pytest.raises(ValueError, match="random_action_prob must lie in"):
        RandomActionDDPG("MlpPolicy", gym.make("Pendulum-v1"), random_action_prob=1.5)
