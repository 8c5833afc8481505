"""Running observation normaliser, held inside the policy so that a saved policy carries it.

``normalise(o) = clip((o - mean) / max(std, eps), -clip, clip)`` with the running mean and
standard deviation of every observation the agent acted on during training (eps 0.01, clip 5,
as the public code). The statistics are merged exactly in float64 (Chan et al.'s parallel
update), so the order of updates cannot drift them. Only the environment's observation is
normalised; the previous action is already in [-1, 1] and goes to the networks as it is.

The replay buffer keeps raw observations; every batch is normalised with the current
statistics when it is used, as in the public code.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from dexterity.rl.coupling import OBSERVATION


class ObservationNormaliser(torch.nn.Module):
    """Running mean/std of ``size``-vectors as module buffers (saved with the policy's state dict)."""

    def __init__(self, size: int, eps: float = 0.01, clip: float = 5.0) -> None:
        super().__init__()
        if size < 1 or eps <= 0 or clip <= 0:
            raise ValueError(f"normaliser needs size >= 1, eps > 0 and clip > 0, got {size}, {eps}, {clip}")
        self.size, self.eps, self.clip = int(size), float(eps), float(clip)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(size, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: np.ndarray | torch.Tensor) -> None:
        """Merge a batch of observations ``(n, size)`` (or one ``(size,)``) into the statistics."""
        x = torch.as_tensor(batch, dtype=torch.float64).reshape(-1, self.size)
        n = x.shape[0]
        if n == 0:
            return
        batch_mean = x.mean(dim=0)
        batch_m2 = ((x - batch_mean) ** 2).sum(dim=0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * (n / total)
        self.m2 += batch_m2 + delta**2 * (self.count * n / total)
        self.count.copy_(total)

    def std(self) -> torch.Tensor:
        """Running standard deviation, floored at ``eps`` (1 before any update)."""
        if self.count == 0:
            return torch.ones(self.size, dtype=torch.float64)
        return torch.sqrt(self.m2 / self.count).clamp(min=self.eps)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        mean, std = self.mean.to(observation.dtype), self.std().to(observation.dtype)
        return ((observation - mean) / std).clamp(-self.clip, self.clip)


class UpdateNormaliser(VecEnvWrapper):
    """Feeds every observation the agent will act on (after reset and after each step) to the normaliser.

    After a segment ends this is the first observation of the next segment, not the terminal
    one: the statistics describe the states actions are chosen in, as in the public code.
    """

    def __init__(self, venv: VecEnv, normaliser: ObservationNormaliser) -> None:
        super().__init__(venv)
        self.normaliser = normaliser

    def reset(self):
        observations = self.venv.reset()
        self.normaliser.update(observations[OBSERVATION])
        return observations

    def step_wait(self):
        observations, rewards, dones, infos = self.venv.step_wait()
        self.normaliser.update(observations[OBSERVATION])
        return observations, rewards, dones, infos
