"""The paper's presets plan exactly what they planned before the sample-efficiency options existed.

The reference is the demonstrations committed under ``results/``, planned by earlier versions of
this code on other machines: replanning their first control steps from the same seed must give the
same actions, bit for bit, and their stored settings must read back as the same configuration.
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
    pytest.param("topdm-quick-egg/EggHandOver-v0_quick_seed0.npz", 2, marks=pytest.mark.slow),
    pytest.param(
        "ablation-egg/EggHandOver-v0_ablation-mod1+horizon=10+iterations=8+population=200_seed1.npz",
        1,
        marks=pytest.mark.slow,
    ),
    pytest.param(
        "ablation-egg/EggHandOver-v0_mppi-kappa20+horizon=10+iterations=8+population=200_seed0.npz",
        1,
        marks=pytest.mark.slow,
    ),
    # the sample-efficiency path too: icem's episodes stay what they were as options are added
    pytest.param("frontier/EggCatchUnderarm-v0_icem@0.5M_seed0.npz", 2, marks=pytest.mark.slow),
    pytest.param("frontier/PenHandOver-v0_icem+horizon=20@2M_seed0.npz", 1, marks=pytest.mark.slow),  # the first pen
    # planned on a CPU without AVX-512 under MuJoCo 4.1.0; where numpy's AVX-512 kernels scored the
    # rollouts, the first plan moved the receiving hand otherwise (0.37 apart): dexterity.portable.
    # In the default suite, since it is what makes results reproducible on another machine.
    ("frontier/EggHandOver-v0_icem+log_reward_weight=0.1@0.5M_seed0.npz", 1),
]


@pytest.mark.parametrize(("name", "steps"), CASES)
def test_earlier_demonstrations_are_replanned_to_their_last_bits(name, steps):
    demo = load_demonstration(RESULTS / name)
    fields = {f.name for f in dataclasses.fields(PlannerConfig)}
    config = PlannerConfig(**{k: v for k, v in demo.config.items() if k in fields})
    assert {**config.record(), "episode_steps": demo.config["episode_steps"]} == demo.config
    env = make_planning_env(demo.env_id)
    env.reset(seed=demo.seed)
    # a MuJoCo release other than the one that planned the file settles the reset a few 1e-12 apart
    np.testing.assert_allclose(env.get_state().state, demo.initial_state, rtol=0, atol=1e-9)
    with RolloutEngine(env.task, chunk=min(config.population, 1024), nthread=0) as engine:
        planner = Planner(config, engine, demo.config["episode_steps"], _planner_rng(demo.seed))
        for t in range(steps):
            state = demo.initial_state if t == 0 else demo.states[t - 1]
            action, stats = planner.plan(Snapshot(state, demo.goal, t), t)
            # bit for bit on the MuJoCo release that planned the file, on any CPU (dexterity.portable); under
            # another release the physics' last bits differ, while a change to what is drawn or chosen
            # would move an action by far more than 1e-12
            np.testing.assert_allclose(action, demo.actions[t], rtol=0, atol=1e-12)
            assert stats.simulated_steps == demo.plan_sim_steps[t]
