"""One seed, independent streams for every consumer, and the random state of a whole run.

A run's randomness comes from: torch (network initialisation, target policy noise), NumPy's
global generator (SB3's exploration noise and replay sampling), the action space (SB3's random
warm-up actions), the segment draws and the environment's resets (both inside
:class:`~dexterity.rl.restart_segments.SegmentRestarts`, saved with it) and the evaluation resets.
SB3 would seed the action space and the environment with the same number, which gives two
identical PCG64 streams; here each consumer gets a child of one ``SeedSequence`` instead.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3

_CONSUMERS = ("torch", "numpy", "action_space", "env", "evaluation")


@dataclass(frozen=True)
class RunSeeds:
    torch: int
    numpy: int
    action_space: int
    env: int
    evaluation: int


def run_seeds(seed: int) -> RunSeeds:
    children = np.random.SeedSequence(seed).spawn(len(_CONSUMERS))
    return RunSeeds(*(int(child.generate_state(1)[0]) for child in children))


def seed_process(seeds: RunSeeds) -> None:
    """Seed the process-wide generators; before the model is built, whose initial weights draw from torch."""
    random.seed(seeds.numpy)
    np.random.seed(seeds.numpy)
    torch.manual_seed(seeds.torch)


def seed_model(model: TD3, seeds: RunSeeds) -> None:
    """Seed the action space, and the environment through the seed of its first reset."""
    model.action_space.seed(seeds.action_space)
    model.get_env().seed(seeds.env)


def random_state(model: TD3) -> dict[str, Any]:
    """The process-wide generators and the action space's, as plain values and arrays."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(legacy=False),
        "torch": torch.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state,
    }


def set_random_state(model: TD3, state: dict[str, Any]) -> None:
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    np.random.set_state(state["numpy"])
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8))
    model.action_space.np_random.bit_generator.state = state["action_space"]
