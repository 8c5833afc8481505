"""The paper's presets plan exactly what they planned before the sample-efficiency options existed.

The reference is the demonstrations committed under ``results/``, planned by earlier versions of
this code: replanning their first control steps from the same seed must give the same actions,
bit for bit, and their stored settings must read back as the same configuration.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dexterity.data.demonstration import load_demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.planning.config import PlannerConfig
from dexterity.planning.planner import Planner
from dexterity.planning.runner import _planner_rng
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot

RESULTS = Path(__file__).resolve().parents[1] / "results"
CASES = [
    ("topdm-quick-egg/EggHandOver-v0_quick_seed0.npz", 2),
    ("ablation-egg/EggHandOver-v0_ablation-mod1+horizon=10+iterations=8+population=200_seed1.npz", 1),
    ("ablation-egg/EggHandOver-v0_mppi-kappa20+horizon=10+iterations=8+population=200_seed0.npz", 1),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "steps"), CASES)
def test_earlier_demonstrations_are_replanned_bit_for_bit(name, steps):
    demo = load_demonstration(RESULTS / name)
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    config = PlannerConfig(**{k: v for k, v in demo.config.items() if k in fields})
    assert {**config.record(), "episode_steps": demo.config["episode_steps"]} == demo.config
    env = make_planning_env(demo.env_id)
    env.reset(seed=demo.seed)
    np.testing.assert_array_equal(env.get_state().state, demo.initial_state)
    with RolloutEngine(env.task, chunk=min(config.population, 1024), nthread=0) as engine:
        planner = Planner(config, engine, demo.config["episode_steps"], _planner_rng(demo.seed))
        for t in range(steps):
            state = demo.initial_state if t == 0 else demo.states[t - 1]
            action, stats = planner.plan(Snapshot(state, demo.goal, t), t)
            np.testing.assert_array_equal(action, demo.actions[t])
            assert stats.simulated_steps == demo.plan_sim_steps[t]
