"""Planner overhead: the share of a planning step spent outside the rollout engine.

Sampling, interpolating knots, coupling, ranking and refilling are Python over whole batches;
they must stay small beside the physics they steer (target < 5% of a planning step) for every
preset, the sample-efficient options included. Each preset plans ``repeats`` consecutive
control steps of EggHandOver-v0 (so carry-over and kept elites are exercised) at its own
population; the median share over steps is reported, measured inside the same steps, so load on
a shared machine hits both parts alike.
"""

from __future__ import annotations

import argparse

import numpy as np

import dexterity  # noqa: F401
from common import write_results
from dexterity.envs.registry import make_planning_env
from dexterity.overrides import parse_preset_spec
from dexterity.planning.config import preset
from dexterity.planning.planner import Planner
from dexterity.sim.rollout import RolloutEngine

ENV_ID = "EggHandOver-v0"
PRESETS = (
    "quick",
    "mppi-kappa20+horizon=10+iterations=8+population=200",  # the paper's MPPI at quick's budget
    "adaptive",
    "icem",
    "spline",
    "icem+horizon=20",  # the 2M candidate of the frontier
    "icem+log_reward_weight=0.1",  # the best confirmed preset (its log rewards go through dexterity.portable)
    "icem+log_reward_weight=0.1+tail_frac=0.5",  # rows started from their parents' states, joined to their prefixes
    # the phase test each plan makes (from the reset: the transfer, planned over 20 steps)
    "icem+residual_until_within=0.05+residual_weight=0.02+transfer_horizon=20",
    # every sample-efficiency option on at once
    "spline+population_decay=1.3+noise_decay=0.8+horizon_noise_growth=1.0+explore_frac=0.1+patience=2+budget_bank=True"
    "+elite_noise_floor=0.1+lookahead=10+log_reward_weight=0.1+residual_weight=0.02+shrink_horizon=True",
)


def overhead(spec: str, repeats: int) -> dict:
    name, overrides = parse_preset_spec(spec)
    config = preset(name, **overrides)
    env = make_planning_env(ENV_ID)
    env.reset(seed=0)
    snapshot = env.get_state()
    shares, step_costs = [], []
    with RolloutEngine(env.task, chunk=min(config.population, 1024)) as engine:
        planner = Planner(config, engine, 50, np.random.default_rng(0))
        for t in range(repeats):
            _, stats = planner.plan(snapshot, 25 + t)  # mid-episode: the schedule's typical iterations
            shares.append(1.0 - stats.rollout_seconds / stats.seconds)
            step_costs.append(stats.seconds / stats.simulated_steps)
    return {
        "preset": spec,
        "population": config.population,
        "overhead_fraction": float(np.median(shares)),
        "shares": shares,
        # wall time per simulated step, all of a plan's work included: comparable between presets
        # only within one run (load moves it), where it shows what an option adds per step it saves
        "seconds_per_sim_step": float(np.median(step_costs)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    args = parser.parse_args()
    repeats = 2 if args.quick else 4
    results = []
    for spec in PRESETS:
        results.append(overhead(spec, repeats))
        result = results[-1]
        print(
            f"{spec:60s} overhead {result['overhead_fraction']:.2%} of a planning step,"
            f" {1e6 * result['seconds_per_sim_step']:.0f} us a simulated step",
            flush=True,
        )
    path = write_results("planner", {"method": __doc__.strip(), "env_id": ENV_ID, "target": 0.05, "presets": results})
    print(f"written {path}")


if __name__ == "__main__":
    main()
