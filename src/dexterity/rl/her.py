"""The paper's HER baselines: DDPG + hindsight experience replay on the sparse goal tasks.

Stable-Baselines3's ``HerReplayBuffer`` (future strategy, 4 sampled goals) on its DDPG, trained
on a task's sparse variant and evaluated, as the paper does, by the success at the last step and
the sum of the dense variant's rewards. The original HER code explores by taking a uniformly
random action with probability 0.3 ("HER"); the paper's "HER new" sets it to 0. SB3 has no such
option, so :class:`RandomActionDDPG` adds it, and nothing else.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise

from dexterity.files import DamagedFileError, atomic_write_json, read_json_object
from dexterity.validation import is_kind

HER_VARIANTS = {"HER": 0.3, "HER new": 0.0}
"""Method label -> probability of a uniformly random exploratory action."""


class RandomActionDDPG(DDPG):
    """DDPG whose exploratory actions are, with probability ``random_action_prob``, drawn
    uniformly from the action space instead of the policy's action plus noise (HER's random_eps)."""

    def __init__(self, *args, random_action_prob: float = 0.0, **kwargs) -> None:
        if not 0.0 <= random_action_prob <= 1.0:
            raise ValueError(f"random_action_prob must lie in [0, 1], got {random_action_prob}")
        self.random_action_prob = random_action_prob
        super().__init__(*args, **kwargs)
        self._random_actions = np.random.default_rng(self.seed)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.random_action_prob > 0.0:
            replace = self._random_actions.random(n_envs) < self.random_action_prob
            if replace.any():
                buffer_action = buffer_action.copy()
                buffer_action[replace] = self._random_actions.uniform(-1.0, 1.0, (int(replace.sum()), action.shape[-1]))
                action = self.policy.unscale_action(buffer_action)
        return action, buffer_action


@dataclass(frozen=True)
class HerResult:
    """One trained HER agent, evaluated on the dense task."""

    env_id: str
    method: str
    seed: int
    train_steps: int
    episode_steps: int
    success: list[float]  # per evaluation episode: success at the last step
    returns: list[float]  # per evaluation episode: sum of dense rewards
    seconds: float

    @classmethod
    def load(cls, path: str | os.PathLike) -> HerResult:
        """A ``result.json`` written by :func:`train_her`; a damaged one raises :class:`DamagedFileError`."""
        hint = "delete it to train this agent again"
        names = [f.name for f in fields(cls)]
        values = read_json_object(path, names, hint)

        texts = all(is_kind("str", values[k]) for k in ("env_id", "method"))
        counts = all(is_kind("int", values[k]) for k in ("seed", "train_steps", "episode_steps"))
        lists = all(
            isinstance(values[k], list) and all(is_kind("float", x) for x in values[k]) for k in ("success", "returns")
        )
        if set(values) != set(names) or not (texts and counts and lists and is_kind("float", values["seconds"])):
            raise DamagedFileError(f"{path}: not a HER result ({', '.join(names)}, each of its type); {hint}")
        return cls(**values)


def sparse_id(env_id: str) -> str:
    """``EggHandOver-v0`` -> ``EggHandOverSparse-v0``."""
    name, version = env_id.rsplit("-", 1)
    return f"{name}Sparse-{version}"


def train_her(
    env_id: str,
    method: str,
    seed: int,
    train_steps: int,
    episode_steps: int,
    out: str | os.PathLike,
    eval_episodes: int = 10,
    torch_threads: int = 1,
) -> HerResult:
    """Train one HER agent on ``env_id``'s sparse variant and evaluate it on the dense one.

    A finished run's ``result.json`` in ``out`` is returned without training again; an interrupted
    one starts over (SB3 does not checkpoint its HER buffer mid-episode).
    """
    import time

    import torch

    if method not in HER_VARIANTS:
        raise ValueError(f"unknown HER variant {method!r}; known: {', '.join(HER_VARIANTS)}")
    out = Path(out)
    result_file = out / "result.json"
    if result_file.exists():
        return HerResult.load(result_file)
    torch.set_num_threads(torch_threads)
    start = time.perf_counter()
    env = gym.make(sparse_id(env_id), max_episode_steps=episode_steps)
    nu = env.action_space.shape[0]
    model = RandomActionDDPG(
        "MultiInputPolicy",
        env,
        random_action_prob=HER_VARIANTS[method],
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        action_noise=NormalActionNoise(np.zeros(nu), 0.2 * np.ones(nu)),  # HER's noise_eps
        buffer_size=min(1_000_000, max(train_steps, episode_steps)),
        learning_starts=min(1000, max(train_steps // 10, episode_steps)),
        batch_size=256,
        gamma=0.98,
        seed=seed,
        device="cpu",
    )
    model.learn(total_timesteps=train_steps, progress_bar=False)
    success, returns = evaluate_her(model, env_id, episode_steps, eval_episodes, seed)
    result = HerResult(env_id, method, seed, train_steps, episode_steps, success, returns, time.perf_counter() - start)
    atomic_write_json(result_file, asdict(result))
    return result


def evaluate_her(model, env_id: str, episode_steps: int, episodes: int, seed: int) -> tuple[list[float], list[float]]:
    """The deterministic policy on the dense task: last-step success and reward sum per episode."""
    env = gym.make(env_id, max_episode_steps=episode_steps)
    success, returns = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=10_000 + 100 * seed + episode)  # held-out goals, not the training stream
        total, info, done = 0.0, {}, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        success.append(float(info.get("is_success", 0.0)))
        returns.append(total)
    return success, returns
