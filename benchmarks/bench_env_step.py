"""Overhead of ``env.step`` over the physics it runs (raw ``mj_step`` with 20 substeps).

For each scene family, the same model, state and controls are stepped both ways, interleaved
in one run, many repeats; the overhead is the median over repeats of ``env / raw - 1`` (target
< 15%), so that load changes on a shared machine hit both sides of each ratio alike.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import mujoco
import numpy as np

import dexterity  # noqa: F401
from common import FAMILIES, median_seconds, write_results
from dexterity.envs.task import N_SUBSTEPS


def measure(env_id: str, steps: int, repeats: int) -> dict:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    start = env.get_state()
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, env.action_space.shape[0]))
    controls = env.task.controls(actions)
    model, data = env.model, env.data

    def with_env():
        env.set_state(start)
        for action in actions:
            env.step(action)

    def raw():
        env.set_state(start)
        for ctrl in controls:
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data, nstep=N_SUBSTEPS)

    env_times, raw_times = [], []
    for _ in range(repeats):  # interleaved, so both see the same machine load
        env_times.append(median_seconds(with_env, 1)[0])
        raw_times.append(median_seconds(raw, 1)[0])
    env_s, raw_s = float(np.median(env_times)), float(np.median(raw_times))
    ratios = np.array(env_times) / np.array(raw_times)
    return {
        "env_id": env_id,
        "steps": steps,
        "repeats": repeats,
        "env_steps_per_second": steps / env_s,
        "raw_steps_per_second": steps / raw_s,
        "overhead": float(np.median(ratios)) - 1.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--quick", action="store_true", help="5 repeats")
    args = parser.parse_args()
    if args.quick:
        args.repeats = 5
    rows = {family: measure(env_id, args.steps, args.repeats) for family, env_id in FAMILIES.items()}
    print(f"{'family':22s} {'env steps/s':>12s} {'raw steps/s':>12s} {'overhead':>9s}")
    for family, row in rows.items():
        env_sps, raw_sps = row["env_steps_per_second"], row["raw_steps_per_second"]
        print(f"{family:22s} {env_sps:12.0f} {raw_sps:12.0f} {row['overhead']:9.1%}")
    path = write_results("env_step", {"method": __doc__.strip(), "families": rows})
    print(f"written {path}")


if __name__ == "__main__":
    main()
