"""Deterministic-policy episodes of the coupled environment: returns and spin steps.

Used for the learning curve (the environment's own 250-step time limit, 10 episodes from the
same seeded resets at every evaluation, so that evaluations differ only by the policy) and for
:func:`dexterity.rl.policy_rollout.rollout_policy` (any length, optional frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from stable_baselines3.common.policies import BasePolicy

from dexterity.rl.coupling import ActionCoupling
from dexterity.rl.spin import pen_readout, spin_steps


@dataclass
class Episode:
    rewards: np.ndarray
    spin_velocity: np.ndarray
    pen_z: np.ndarray
    actions: np.ndarray
    """Executed (coupled) actions."""
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def total_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def spin_steps(self) -> int:
        return spin_steps(self.spin_velocity, self.pen_z)


@dataclass(frozen=True)
class Evaluation:
    returns: tuple[float, ...]
    spin_steps: tuple[int, ...]

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))

    @property
    def mean_spin_steps(self) -> float:
        return float(np.mean(self.spin_steps))


def run_episode(policy: BasePolicy, env: ActionCoupling, seed: int | None, render: bool = False) -> Episode:
    """One episode with the deterministic policy, until the environment truncates or terminates."""
    observation, _ = env.reset(seed=seed)
    rewards, velocities, heights, actions, frames = [], [], [], [], []
    if render:
        frames.append(env.render())
    done = False
    while not done:
        mu, _ = policy.predict(observation, deterministic=True)
        observation, reward, terminated, truncated, info = env.step(mu)
        spin, z = pen_readout(env)
        rewards.append(reward)
        velocities.append(spin)
        heights.append(z)
        actions.append(info["executed_action"])
        if render:
            frames.append(env.render())
        done = terminated or truncated
    return Episode(np.array(rewards), np.array(velocities), np.array(heights), np.array(actions), frames)


def evaluate(policy: BasePolicy, env_id: str, beta: float, episodes: int, seed: int) -> Evaluation:
    """``episodes`` episodes of the registered time limit; the first reset is seeded, the rest follow on."""
    env = ActionCoupling(gym.make(env_id), beta)
    try:
        runs = [run_episode(policy, env, seed if k == 0 else None) for k in range(episodes)]
    finally:
        env.close()
    return Evaluation(tuple(r.total_return for r in runs), tuple(r.spin_steps for r in runs))
