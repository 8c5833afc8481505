"""Stable-Baselines3's TD3 on the coupled MDP: the pieces it needs and the factory that assembles them.

What the replay buffer stores, and why the critic still sees executed actions:

- SB3 stores the policy's output ``mu`` (plus exploration noise, clipped to [-1, 1]) as the
  action, and the observation ``{"observation": o_t, "previous_action": a_{t-1}}``; the next
  observation holds ``a_t`` itself.
- :class:`CoupledCritic` turns every ``mu`` it is given into the executed action
  ``a = beta mu + (1 - beta) a_prev``, with ``a_prev`` taken from the same observation (``a = mu``
  where the observation says there is no previous action: an episode's first step), and its
  networks read ``(o, a_prev, a)``, as the spec requires. For stored transitions this is
  exactly the action the simulator received (:mod:`dexterity.rl.coupling`).
- SB3's unchanged TD3 update then does the rest consistently: the target action is the target
  actor's ``mu'`` plus clipped noise, clipped to [-1, 1], coupled by the target critic with the
  next observation's ``a_prev = a_t``; the actor's loss couples its ``mu`` with ``a_prev``.
  Coupling after clipping keeps every executed action in [-1, 1] without a second clip.
- With ``beta = 1`` the critic is plain TD3's ``Q(o, a_prev, mu)``.

Against the public code (which stores executed actions and couples by hand): the noises are the
same in executed-action space (``beta`` times the noise on ``mu``); the public code clips after
coupling, this after adding noise to ``mu``, which differs only at the bounds. Warm-up actions
are uniform ``mu``, coupled, in both.

The replay buffer keeps full next observations (``optimize_memory_usage=False``) and separate
timeout flags, so a truncated segment bootstraps from its own successor, never from the state
the next segment jumped to (:mod:`dexterity.rl.restart_segments`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.td3.policies import TD3Policy

from dexterity.coupling import couple
from dexterity.rl.config import TD3DemoConfig
from dexterity.rl.coupling import OBSERVATION, PREVIOUS_ACTION, ActionCoupling, observed_has_previous
from dexterity.rl.normaliser import ObservationNormaliser, UpdateNormaliser
from dexterity.rl.restart_points import RestartPoint
from dexterity.rl.restart_segments import RestartSchedule, SegmentRestarts


class CoupledInput(BaseFeaturesExtractor):
    """``(normalised o, a_prev)``: what the actor and the critics read; one normaliser shared by all."""

    def __init__(self, observation_space: spaces.Dict, normaliser: ObservationNormaliser) -> None:
        size = observation_space[OBSERVATION].shape[0] + observation_space[PREVIOUS_ACTION].shape[0]
        super().__init__(observation_space, features_dim=size)
        self.normaliser = normaliser

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.normaliser(observations[OBSERVATION]), observations[PREVIOUS_ACTION]], dim=1)


class CoupledCritic(ContinuousCritic):
    """Twin ``Q(o, a_prev, a)`` of the executed action; called, as SB3 calls critics, with ``mu``."""

    def __init__(self, *args: Any, beta: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.beta = beta

    def executed(self, obs: dict[str, torch.Tensor], mu: torch.Tensor) -> torch.Tensor:
        """The action the environment executes for ``mu`` in the observed states."""
        return couple(mu, obs[PREVIOUS_ACTION], observed_has_previous(obs), self.beta)

    def forward(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return super().forward(obs, self.executed(obs, actions))

    def q1_forward(self, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        return super().q1_forward(obs, self.executed(obs, actions))


class CoupledTD3Policy(TD3Policy):
    """TD3's actor ``mu(o, a_prev)`` and :class:`CoupledCritic` critics, all reading :class:`CoupledInput`."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Any,
        *,
        beta: float,
        normaliser: ObservationNormaliser,
        **kwargs: Any,
    ) -> None:
        self.beta = beta
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            features_extractor_class=CoupledInput,
            features_extractor_kwargs={"normaliser": normaliser},
            share_features_extractor=False,
            **kwargs,
        )
        self.normaliser = normaliser

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> CoupledCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return CoupledCritic(beta=self.beta, **critic_kwargs).to(self.device)

    # mu lives in [-1, 1] already (ActionCoupling checks it). SB3's affine rescaling to the action
    # space's bounds is the identity there only up to rounding, which would make the mu the
    # environment couples differ in the last bit from the mu the buffer stores; use the identity.
    def scale_action(self, action: np.ndarray) -> np.ndarray:
        return action

    def unscale_action(self, scaled_action: np.ndarray) -> np.ndarray:
        return scaled_action


def policy_kwargs(config: TD3DemoConfig, normaliser: ObservationNormaliser) -> dict[str, Any]:
    return {"beta": config.beta, "normaliser": normaliser, "net_arch": list(config.hidden_sizes)}


def make_normaliser(observation_space: spaces.Dict, config: TD3DemoConfig) -> ObservationNormaliser:
    return ObservationNormaliser(
        observation_space[OBSERVATION].shape[0], eps=config.normaliser_eps, clip=config.normaliser_clip
    )


def make_policy(observation_space: spaces.Dict, action_space: spaces.Box, config: TD3DemoConfig) -> CoupledTD3Policy:
    """A fresh policy, for loading a trained one's state dict into (no optimiser state is used)."""
    normaliser = make_normaliser(observation_space, config)
    return CoupledTD3Policy(
        observation_space, action_space, lambda _: config.learning_rate, **policy_kwargs(config, normaliser)
    )


def make_training_env(env_id: str, config: TD3DemoConfig, points: Sequence[RestartPoint]) -> ActionCoupling:
    """``ActionCoupling(SegmentRestarts(raw env))``: the environment data is collected in.

    Code that needs one of the two finds it by type (:func:`find_wrapper`), so that more
    wrappers (a recorder, a monitor) may be added around or between them.
    """
    env = gym.make(env_id)
    episode_steps = env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else None
    if episode_steps is None:
        raise ValueError(f"{env_id} has no time limit; demonstration restarts need the episode length")
    schedule = RestartSchedule(config.p_demo, config.p_reset, config.decay, config.decay_per)
    segments = SegmentRestarts(env.unwrapped, points, schedule, config.segment_length, episode_steps)
    return ActionCoupling(segments, config.beta)


def make_agent(env: gym.Env, config: TD3DemoConfig) -> TD3:
    """SB3 TD3 with ``config``'s hyperparameters on ``env`` (an :class:`ActionCoupling`, possibly wrapped).

    Seeding is the caller's (:mod:`dexterity.rl.seeding`): torch before this call, the action
    space and the environment after it.
    """
    normaliser = make_normaliser(env.observation_space, config)
    venv = UpdateNormaliser(DummyVecEnv([lambda: env]), normaliser)
    size = env.action_space.shape[0]
    return TD3(
        CoupledTD3Policy,
        venv,
        learning_rate=config.learning_rate,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(size), np.full(size, config.exploration_noise)),
        replay_buffer_class=DictReplayBuffer,
        replay_buffer_kwargs={"handle_timeout_termination": True},
        optimize_memory_usage=False,
        policy_delay=config.policy_delay,
        target_policy_noise=config.target_policy_noise,
        target_noise_clip=config.target_noise_clip,
        policy_kwargs=policy_kwargs(config, normaliser),
        device="cpu",
        seed=None,
        verbose=0,
    )


def training_env(model: TD3) -> gym.Env:
    """The single Gymnasium environment inside a model made by :func:`make_agent`, as it was given.

    Find the wrappers in it with :func:`find_wrapper`: other wrappers may sit between them.
    """
    return model.get_env().unwrapped.envs[0]


WrapperT = TypeVar("WrapperT", bound=gym.Wrapper)


def find_wrapper(env: gym.Env, kind: type[WrapperT]) -> WrapperT:
    """The outermost ``kind`` in ``env``'s wrapper chain (``env`` itself included)."""
    current = env
    while isinstance(current, gym.Wrapper):
        if isinstance(current, kind):
            return current
        current = current.env
    raise LookupError(f"no {kind.__name__} in the wrapper chain of {env}")
