"""TOPDM and MPPI mechanics, determinism, and TOPDM beating the baselines on a precision task."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dexterity.envs.task import N_SUBSTEPS
from dexterity.planning.config import preset
from dexterity.planning.planner import Planner, couple, scores
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot, read_state
from point_mass import GOAL, PointMassTask

EPISODE = 15


def test_coupling_arithmetic():
    means = np.array([[[1.0], [0.0], [-1.0]], [[1.0], [0.0], [-1.0]]])
    previous = np.array([[0.5], [0.0]])
    has_previous = np.array([True, False])
    actions = couple(means, previous, has_previous, beta=0.7)
    first = 0.7 * 1.0 + 0.3 * 0.5
    np.testing.assert_allclose(actions[0, :, 0], [first, 0.3 * first, -0.7 + 0.3 * 0.3 * first])
    # a row without a previous action starts uncoupled
    np.testing.assert_allclose(actions[1, :, 0], [1.0, 0.3, -0.7 + 0.09])
    np.testing.assert_array_equal(couple(means, previous, has_previous, beta=1.0), means)


def test_score_weights_success_bonus_and_divergence():
    config = preset("paper", horizon=3, tau_scaler=2.0)
    rewards = np.array([[1.0, 1.0, 1.0]])
    success = np.array([[0.0, 0.0, 1.0]])
    # s_j = 2^(j+1): rewards 2 + 4 + 8; success at j=2 weighted s_0 = 2
    assert scores(rewards, success, np.array([False]), config)[0] == 14 + 2
    assert scores(rewards, success, np.array([True]), config)[0] == -np.inf
    no_bonus = config.with_overrides(success_bonus=False)
    assert scores(rewards, success, np.array([False]), no_bonus)[0] == 14
    # a termination at step 1 keeps rewards 0 and 1, drops step 2's, when masking is on
    terminated = np.array([[0.0, 1.0, 0.0]])
    masked = no_bonus.with_overrides(mask_after_termination=True)
    assert scores(rewards, success, np.array([False]), masked, terminated)[0] == 2 + 4
    assert scores(rewards, success, np.array([False]), no_bonus, terminated)[0] == 14


def closed_loop(config, seed: int) -> tuple[float, float, np.ndarray]:
    """Plan and execute an episode on the point mass; returns final distance, success, actions."""
    task = PointMassTask()
    data = mujoco.MjData(task.model)
    mujoco.mj_forward(task.model, data)
    with RolloutEngine(task, chunk=256, nthread=1) as engine:
        planner = Planner(config, engine, EPISODE, np.random.default_rng(seed))
        executed = []
        for t in range(EPISODE):
            action, stats = planner.plan(Snapshot(read_state(task.model, data), GOAL, t), t)
            assert np.all(np.diff(stats.best_scores) >= 0) or config.method == "mppi"
            data.ctrl[:] = task.controls(action)
            mujoco.mj_step(task.model, data, nstep=N_SUBSTEPS)
            executed.append(action)
    _, success = task.evaluate(data.qpos, data.qvel, None, GOAL)
    return float(np.linalg.norm(data.qpos[:2] - GOAL)), float(success), np.array(executed)


SMALL = {"horizon": 5, "iterations": 6, "population": 60, "schedule": "constant"}


def test_planner_is_deterministic_under_a_seed():
    config = preset("paper", **SMALL)
    a, b, c = closed_loop(config, 0), closed_loop(config, 0), closed_loop(config, 1)
    np.testing.assert_array_equal(a[2], b[2])
    assert not np.array_equal(a[2], c[2])


def test_topdm_beats_mppi_and_random_shooting_on_a_precision_task():
    """Same rollout budget for all three; TOPDM must be precise where the others are not."""
    seeds = range(3)
    topdm = [closed_loop(preset("paper", **SMALL), seed) for seed in seeds]
    mppi = [closed_loop(preset("mppi", **SMALL), seed) for seed in seeds]
    shooting = preset("random-shooting", horizon=5, population=SMALL["population"] * SMALL["iterations"])
    random = [closed_loop(shooting, seed) for seed in seeds]
    assert all(success == 1.0 for _, success, _ in topdm)
    mean_distance = {
        name: np.mean([d for d, _, _ in runs]) for name, runs in (("topdm", topdm), ("mppi", mppi), ("random", random))
    }
    assert mean_distance["topdm"] < 0.5 * mean_distance["random"]
    assert mean_distance["topdm"] < 0.1 * mean_distance["mppi"]
    assert sum(s for _, s, _ in random) < len(seeds) and sum(s for _, s, _ in mppi) == 0


def test_carry_over_warm_starts_from_the_shifted_best():
    task = PointMassTask()
    data = mujoco.MjData(task.model)
    mujoco.mj_forward(task.model, data)
    config = preset("paper", **SMALL)
    with RolloutEngine(task, chunk=64, nthread=1) as engine:
        planner = Planner(config, engine, EPISODE, np.random.default_rng(0))
        snapshot = Snapshot(read_state(task.model, data), GOAL, 0)
        planner.plan(snapshot, 0)
        best = planner.previous_best.copy()
        populations = planner._initial_populations()
    assert [len(z) for z, _, _ in populations] == [config.population]  # every row carried (carry_frac 1)
    means = populations[0][0]
    # the first tau-1 steps come from best[1:], sparsely perturbed: about 70% of entries exact
    unchanged = np.isclose(means[:, :-1], np.clip(best[1:], -1, 1))
    assert 0.6 < unchanged.mean() < 0.8


def test_planner_state_round_trip_gives_the_same_next_plan():
    task = PointMassTask()
    data = mujoco.MjData(task.model)
    mujoco.mj_forward(task.model, data)
    config = preset("paper", **SMALL)
    snapshot = Snapshot(read_state(task.model, data), GOAL, 0)
    with RolloutEngine(task, chunk=64, nthread=1) as engine:
        planner = Planner(config, engine, EPISODE, np.random.default_rng(5))
        planner.plan(snapshot, 0)
        saved = planner.state_dict()
        first, _ = planner.plan(snapshot, 1)
        other = Planner(config, engine, EPISODE, np.random.default_rng(99))
        other.load_state_dict(saved)
        second, _ = other.plan(snapshot, 1)
    np.testing.assert_array_equal(first, second)


def test_horizon_longer_than_episode_is_refused():
    task = PointMassTask()
    with RolloutEngine(task, chunk=4, nthread=1) as engine, pytest.raises(ValueError, match="longer than the episode"):
        Planner(preset("paper"), engine, 10, np.random.default_rng(0))


def test_the_planner_starts_uncoupled_and_couples_to_the_executed_action_from_then_on():
    task = PointMassTask()
    data = mujoco.MjData(task.model)
    mujoco.mj_forward(task.model, data)
    snapshot = Snapshot(read_state(task.model, data), GOAL, 0)
    config = preset("paper", horizon=3, iterations=1, population=20, schedule="constant", carry_over=False)
    flags = []
    with RolloutEngine(task, chunk=32, nthread=1) as engine:
        planner = Planner(config, engine, 10, np.random.default_rng(0))
        evaluate = planner._evaluate

        def recording(snap, z, previous, has_previous, *steps):
            flags.append(has_previous.copy())
            return evaluate(snap, z, previous, has_previous, *steps)

        planner._evaluate = recording
        planner.plan(snapshot, 0)
        planner.previous_action[:] = 0.0  # an executed action of exactly zero is still one
        planner.plan(snapshot, 1)
    assert [f.tolist() for f in flags] == [[False] * 20, [True] * 20]
    assert planner.state_dict()["has_previous_action"] is True
