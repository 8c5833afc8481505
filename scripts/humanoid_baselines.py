"""Humanoid-v5 without a planner: random and zero actions, the floor a planned episode is read against.

    .venv/bin/python scripts/humanoid_baselines.py --out results/humanoid/baselines.json

Gymnasium's own ``Humanoid-v5`` (not ours), 20 seeds each, episodes until it falls or 1000 steps.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from dexterity.files import atomic_write_bytes
from dexterity.provenance import library_versions, machine


def episodes(policy: str, seeds: int) -> dict:
    env = gym.make("Humanoid-v5")
    returns, lengths = [], []
    for seed in range(seeds):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        total, steps, done = 0.0, 0, False
        while not done:
            action = env.action_space.sample() if policy == "random" else np.zeros(env.action_space.shape)
            _, reward, terminated, truncated, _ = env.step(action)
            total, steps, done = total + reward, steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    env.close()
    return {
        "seeds": seeds,
        "median_return": float(np.median(returns)),
        "median_steps_before_falling": float(np.median(lengths)),
        "steps_min_max": [min(lengths), max(lengths)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args()
    results = {policy: episodes(policy, args.seeds) for policy in ("random", "zero")}
    summary = {"machine": machine(), "versions": library_versions(), **results}
    atomic_write_bytes(args.out, (json.dumps(summary, indent=2) + "\n").encode())
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
