"""The sample-efficiency options: each changes what it says and nothing else."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from dexterity.envs.humanoid import HumanoidPlanningEnv
from dexterity.planning.config import PRESETS, SAMPLE_EFFICIENCY, PlannerConfig, preset, scaled_to_budget
from dexterity.planning.planner import Planner, action_changes, couple, scores
from dexterity.planning.runner import plan_episode
from dexterity.sim.rollout import RolloutEngine, RolloutResult
from dexterity.sim.state import Snapshot
from test_crash_safety import same_demonstration
from test_planner import closed_loop

NU = 3
SNAPSHOT = Snapshot(np.zeros(4), np.zeros(3), 0)


class ScriptedEngine:
    """Rollouts whose reward and success a test decides, recording how many rows each call had."""

    def __init__(self, reward=lambda call, actions: 0.0, success=0.0):
        self.task = SimpleNamespace(model=SimpleNamespace(nu=NU))
        self.reward, self.success, self.rows = reward, success, []

    def rollout(self, snapshot, actions, record_states=False, residuals=False):
        n, horizon, _ = actions.shape
        self.rows.append(n)
        rewards = np.broadcast_to(
            np.asarray(self.reward(len(self.rows), actions), dtype=float).reshape(-1, 1), (n, horizon)
        )
        zeros = np.zeros((n, horizon))
        return RolloutResult(rewards.copy(), zeros + self.success, zeros > 0, np.zeros(n, dtype=bool))


def planner(engine, seed: int = 0, **settings) -> Planner:
    config = preset("paper", horizon=4, population=40, elite_frac=0.1, schedule="constant", **settings)
    return Planner(config, engine, 10, np.random.default_rng(seed))


def test_population_decays_per_iteration_down_to_two_per_elite():
    engine = ScriptedEngine(reward=lambda call, actions: -np.abs(actions).sum(axis=(1, 2)))
    _, stats = planner(engine, iterations=4, population_decay=2.0).plan(SNAPSHOT, 0)
    assert engine.rows == [40, 20, 10, 8]  # 40 / 2^i, never below 2 x 4 elites
    assert stats.simulated_steps == (40 + 20 + 10 + 8) * 4


def test_nominal_budget_counts_what_an_episode_simulates():
    config = preset("spline", horizon=3, knots=3, population=40, iterations=2, population_decay=1.5)
    demo = plan_episode("EggHandOver-v0", config, seed=0, episode_steps=5, progress=False, nthread=1)
    assert sum(demo.plan_sim_steps) == config.nominal_sim_steps(5)


def test_scaling_to_a_budget_changes_only_the_population():
    quick = preset("quick")
    scaled = scaled_to_budget(quick, 0.5e6, 50)
    # quick plans 792,000 steps with 200 rollouts, so 0.5M steps take about 126
    assert scaled.population == 126 and scaled.name == "quick@0.5M"
    assert scaled.with_overrides(population=200, name="quick") == quick


def test_a_typed_budget_below_what_the_smallest_plan_simulates_is_refused_with_the_least():
    quick = preset("quick")
    smallest = quick.with_overrides(population=11, iterations=1)  # 5% of 11 rows keeps one elite
    least = smallest.nominal_sim_steps(50)
    assert 50 * 10 * 11 <= least < 3 * 50 * 10 * 11  # one iteration of 11 rows a step, more early on
    with pytest.raises(ValueError, match=f"0.5 simulated steps .* least quick .*: {least:,} \\(11 rollouts, N_i 1\\)"):
        scaled_to_budget(quick, 0.5, 50, strict=True)  # 0.5 typed for 0.5e6
    assert scaled_to_budget(quick, least / 1.4, 50, strict=True).nominal_sim_steps(50) == least  # within half
    assert scaled_to_budget(quick, 0.5, 50) == scaled_to_budget(quick, least, 50)  # not strict: the floor


def test_lookahead_rolls_the_best_rows_out_again_and_chooses_by_the_longer_score():
    seen = []

    def reward(call, actions):
        seen.append(actions.copy())
        # over the horizon a positive first action dimension pays; past it a negative one does
        return (1.0 if actions.shape[1] == 4 else -1.0) * actions[:, :, 0].mean(axis=1)

    engine = ScriptedEngine(reward=reward)
    action, stats = planner(engine, iterations=2, lookahead=3).plan(SNAPSHOT, 0)
    short, long = seen[:2]
    assert engine.rows == [40, 8, 40, 8]  # each iteration: the population, then twice its 4 elites
    assert long.shape == (8, 4 + 3, NU) and stats.simulated_steps == 2 * (40 * 4 + 8 * 7)
    # the rows looked ahead are the horizon's 8 best, their first 4 steps as they were rolled out
    np.testing.assert_array_equal(np.sort(long[:, :4, 0].mean(axis=1)), np.sort(short[:, :, 0].mean(axis=1))[-8:])
    # elites come from the longer score: the second population holds the first's 4 best by it, unchanged
    second = seen[2]
    for elite in long[np.argsort(long[:, :, 0].mean(axis=1))[:4], :4]:
        assert any(np.array_equal(elite, row) for row in second)
    # the executed action is the first of the sequence that scored best over the longer window
    every_long = np.concatenate([long, seen[3]])
    np.testing.assert_array_equal(action, every_long[np.argmin(every_long[:, :, 0].mean(axis=1)), 0])
    assert not np.array_equal(action, short[np.argmax(short[:, :, 0].mean(axis=1)), 0])


def test_a_lookahead_episode_simulates_its_nominal_budget():
    config = preset("icem", horizon=2, lookahead=2, population=100, iterations=2, patience=0, stop_when_held=False,
                    budget_bank=False)  # fmt: skip
    demo = plan_episode("EggHandOver-v0", config, seed=0, episode_steps=5, progress=False, nthread=1)
    assert sum(demo.plan_sim_steps) == config.nominal_sim_steps(5)
    with pytest.raises(ValueError, match="horizon 2 and lookahead 4 is longer than the episode"):
        plan_episode("EggHandOver-v0", config.with_overrides(lookahead=4), seed=0, episode_steps=5, progress=False)


def test_a_shrinking_horizon_rolls_out_only_the_steps_left_and_skips_a_lookahead_past_the_end():
    lengths = []
    engine = ScriptedEngine(reward=lambda call, actions: lengths.append(actions.shape[1]) or 0.0)
    shrinking = planner(engine, iterations=1, lookahead=3, shrink_horizon=True)  # horizon 4 of a 10-step episode
    for t in (0, 5, 6, 8, 9):
        shrinking.plan(SNAPSHOT, t)
    # t=5: 5 steps left, the horizon's 4 and 1 of the lookahead; from t=6 nothing is left to look ahead to
    assert lengths == [4, 7, 4, 5, 4, 2, 1]
    assert engine.rows == [40, 8, 40, 8, 40, 40, 40]
    kept = []
    planner(ScriptedEngine(reward=lambda call, actions: kept.append(actions.shape[1]) or 0.0), iterations=1).plan(
        SNAPSHOT, 9
    )
    assert kept == [4]  # off by default: the paper's planner rolls out its whole horizon to the end


def test_a_shrinking_horizon_saves_the_steps_past_the_episode_end_from_the_nominal_budget():
    config = preset("paper", iterations=1, schedule="constant", carry_over=False)  # horizon 20, 1000 rollouts
    assert config.nominal_sim_steps(50) == 1000 * 20 * 50
    # the last 20 control steps roll out 20, 19, ..., 1 steps: 30 x 20 + 210 = 810 per row
    assert config.with_overrides(shrink_horizon=True).nominal_sim_steps(50) == 1000 * 810
    demo_config = preset("icem", horizon=3, lookahead=2, shrink_horizon=True, population=100, iterations=2,
                         patience=0, stop_when_held=False, budget_bank=False)  # fmt: skip
    demo = plan_episode("EggHandOver-v0", demo_config, seed=0, episode_steps=5, progress=False, nthread=1)
    assert sum(demo.plan_sim_steps) == demo_config.nominal_sim_steps(5)


def test_log_rewards_rank_far_rollouts_by_their_distance_and_add_exactly_the_weighted_exponent():
    # two rollouts 30 cm from the goal over 3 steps, one turned 0.2 rad from it, one 2.0 rad
    exponents = np.array([[20 * 0.3 + 0.2] * 3, [20 * 0.3 + 2.0] * 3])
    rewards, success, live = np.exp(-exponents), np.zeros((2, 3)), np.zeros(2, dtype=bool)
    paper = scores(rewards, success, live, preset("paper", horizon=3))
    assert paper[0] - paper[1] < 0.01  # e^-6.2 against e^-8: the reward barely tells them apart
    weighted = scores(rewards, success, live, preset("paper", horizon=3, log_reward_weight=0.1))
    np.testing.assert_allclose(weighted, [3 * np.exp(-6.2) - 0.1 * 3 * 6.2, 3 * np.exp(-8.0) - 0.1 * 3 * 8.0])
    assert weighted[0] - weighted[1] == pytest.approx(0.1 * 3 * 1.8 + paper[0] - paper[1])
    # a diverged row (its rewards meaningless, here NaN) still scores -inf, and raises nothing
    rewards[1] = np.nan
    diverged = np.array([False, True])
    assert scores(rewards, success, diverged, preset("paper", horizon=3, log_reward_weight=0.1))[1] == -np.inf


def test_the_final_success_weight_adds_exactly_the_last_steps_success_and_reranks_a_late_loss():
    # over a 10-step horizon ending at the episode's last step: one rollout succeeds at steps 0-8 and
    # loses the goal at the last, the other succeeds at the last step only
    success = np.zeros((2, 10))
    success[0, :9], success[1, 9] = 1.0, 1.0
    rewards, live = np.full((2, 10), 0.5), np.zeros(2, dtype=bool)
    paper = scores(rewards, success, live, preset("paper", horizon=10), final_column=9)
    np.testing.assert_allclose(paper, [5 + 9, 5 + 1])  # the paper's score prefers the late loss
    config = preset("paper", horizon=10, final_success_weight=10.0)
    np.testing.assert_allclose(scores(rewards, success, live, config, final_column=9), [14, 6 + 10])
    # the weight counts the step named as the episode's last, and nothing while it lies past the horizon
    np.testing.assert_allclose(scores(rewards, success, live, config, final_column=5), [14 + 10, 6])
    np.testing.assert_allclose(scores(rewards, success, live, config, final_column=10), [14, 6])
    np.testing.assert_allclose(scores(rewards, success, live, config), [14, 6])


@pytest.mark.parametrize(("t", "extra"), [(0, 0.0), (5, 0.0), (6, 3.0), (9, 3.0)])
def test_a_plan_adds_the_final_success_weight_only_once_its_horizon_reaches_the_episodes_end(t, extra):
    # 4-step plans in a 10-step episode, every rollout succeeding at every step: the plan at step 6
    # is the first whose horizon holds step 9
    p = planner(ScriptedEngine(success=1.0), iterations=2, final_success_weight=3.0)
    _, stats = p.plan(SNAPSHOT, t)
    assert stats.best_scores[-1] == pytest.approx(4 + extra)  # the success bonus of its 4 steps, and the weight


def test_log_rewards_refuse_rewards_that_have_no_log():
    rewards = np.array([[0.5, -1.0, 0.5]])
    with pytest.raises(ValueError, match="needs non-negative rewards .* reach -1"):
        scores(rewards, np.zeros((1, 3)), np.array([False]), preset("paper", horizon=3, log_reward_weight=0.1))


def test_log_rewards_rank_a_dropped_object_below_any_kept_one_and_later_drops_above_earlier_ones():
    # a dense reward is 0 once the object is dropped: rows kept 2 m away, dropped at the last step, at the first
    rewards = np.array([[np.exp(-40.0)] * 3, [0.9, 0.9, 0.0], [0.0, 0.0, 0.0]])
    weighted = scores(
        rewards, np.zeros((3, 3)), np.zeros(3, dtype=bool), preset("paper", horizon=3, log_reward_weight=0.1)
    )
    log_tiny = np.log(np.finfo(np.float64).tiny)  # -708.4: the smallest normal double's log stands for log 0
    np.testing.assert_allclose(
        weighted, [3 * np.exp(-40.0) - 0.1 * 3 * 40, 1.8 + 0.1 * (2 * np.log(0.9) + log_tiny), 0.3 * log_tiny]
    )
    assert weighted[0] > weighted[1] > weighted[2]


def test_a_pen_spin_plan_with_log_rewards_is_refused_with_the_reason():
    config = preset("quick", horizon=2, population=20, iterations=1, log_reward_weight=0.1)
    with pytest.raises(ValueError, match="needs non-negative rewards"):
        plan_episode("PenSpin-v0", config, seed=0, episode_steps=2, progress=False, nthread=1)


def test_action_changes_are_the_squared_step_changes_from_the_action_executed_before():
    actions = np.array([[[0.5, 0.0], [0.5, 0.3], [-0.5, 0.3]], [[1.0, 1.0], [1.0, 1.0], [0.0, 1.0]]])
    previous, has_previous = np.array([[0.1, 0.1], [0.9, 0.9]]), np.array([True, False])
    np.testing.assert_allclose(
        action_changes(actions, previous, has_previous),
        [[0.4**2 + 0.1**2, 0.3**2, 1.0**2], [0.0, 0.0, 1.0**2]],  # the episode's start compares with nothing
    )


def test_the_action_rate_subtracts_exactly_its_weighted_sum_and_ranks_the_steady_hold_first():
    # two rollouts over 3 steps: one a little further from the goal but steady, one closer but jittering
    rewards, success, live = np.array([[0.6] * 3, [0.62] * 3]), np.zeros((2, 3)), np.zeros(2, dtype=bool)
    changes = np.array([[0.5] * 3, [10.0] * 3])
    paper = scores(rewards, success, live, preset("paper", horizon=3))
    assert paper[1] > paper[0]
    config = preset("paper", horizon=3, action_rate_weight=0.01, tau_scaler=2.0)
    weighted = scores(rewards, success, live, config, changes=changes)
    step_weights = np.array([2.0, 4.0, 8.0])
    np.testing.assert_allclose(weighted, rewards @ step_weights - 0.01 * changes @ step_weights)
    assert weighted[0] > weighted[1]
    with pytest.raises(ValueError, match="action_rate_weight needs the rollouts' action changes"):
        scores(rewards, success, live, config)


def test_a_plan_with_the_action_rate_scores_each_rollout_by_its_own_action_changes():
    seen = []
    engine = ScriptedEngine(reward=lambda call, actions: seen.append(actions.copy()) or 0.0)
    p = planner(engine, iterations=2, action_rate_weight=0.5)
    p.previous_action, p.has_previous_action = np.full(NU, 0.2), True
    _, stats = p.plan(SNAPSHOT, 3)
    rolled = np.concatenate(seen)  # every reward is 0: the best rollout is the steadiest one
    steadiest = action_changes(rolled, np.full((len(rolled), NU), 0.2), np.ones(len(rolled), dtype=bool)).sum(1)
    assert stats.best_scores[-1] == pytest.approx(-0.5 * steadiest.min())


def test_the_action_rate_steadies_the_executed_actions_and_still_reaches_the_goal():
    small = {"horizon": 3, "iterations": 2, "population": 40, "schedule": "constant", "elite_frac": 0.1}
    free = closed_loop(preset("paper", **small), 0)
    distance, success, steady = closed_loop(preset("paper", action_rate_weight=0.03, **small), 0)
    assert np.square(np.diff(steady, axis=0)).sum() < 0.5 * np.square(np.diff(free[2], axis=0)).sum()
    assert success == 1.0 and distance < 0.01
    # weighed far above the reward, steadiness is all the plan keeps: the point mass never sets off
    assert closed_loop(preset("paper", action_rate_weight=1.0, **small), 0)[0] > 3.0


def test_the_base_actuators_are_the_specs_moving_base_commands():
    from dexterity.envs.registry import make_planning_env

    # spec: 52 actions for moving hands, [40:46] hand 2's base and [46:52] hand 1's; none for fixed hands
    np.testing.assert_array_equal(make_planning_env("EggCatchUnderarm-v0").task.base_actuators, np.arange(40, 52))
    assert make_planning_env("EggHandOver-v0").task.base_actuators.size == 0


def test_an_action_rate_on_the_bases_counts_only_their_commands():
    seen = []
    engine = ScriptedEngine(reward=lambda call, actions: seen.append(actions.copy()) or 0.0)
    engine.task.base_actuators = np.array([2])
    p = planner(engine, iterations=2, action_rate_weight=0.5, action_rate_dims="bases")
    _, stats = p.plan(SNAPSHOT, 0)
    rolled = np.concatenate(seen)[..., 2:]
    steadiest = action_changes(rolled, np.zeros((len(rolled), 1)), np.zeros(len(rolled), dtype=bool)).sum(1)
    assert stats.best_scores[-1] == pytest.approx(-0.5 * steadiest.min())
    with pytest.raises(ValueError, match="has no hand bases"):
        planner(ScriptedEngine(), action_rate_weight=0.5, action_rate_dims="bases")


def test_an_action_rate_on_the_bases_leaves_fixed_hand_plans_as_they_were():
    config = preset("icem", log_reward_weight=0.1, horizon=2, population=100, iterations=2)
    rated = config.with_overrides(action_rate_weight=0.1, action_rate_dims="bases")
    for env_id, same in (("EggHandOver-v0", True), ("EggCatchUnderarm-v0", False)):
        plain, steadied = (
            plan_episode(env_id, c, seed=0, episode_steps=4, progress=False, nthread=1) for c in (config, rated)
        )
        assert np.array_equal(plain.actions, steadied.actions) is same, env_id


def test_residuals_subtract_exactly_their_weighted_sum_and_rank_the_turned_egg_below_the_placed_one():
    # a caught egg held 3 steps: in place but turned 1.5 rad, or 3 cm out and turned 0.2 rad
    d_pos, d_rot = np.array([[0.0] * 3, [0.03] * 3]), np.array([[1.5] * 3, [0.2] * 3])
    rewards = np.exp(-0.2 * (50 * d_pos + d_rot))  # the catch's reward
    residuals = d_pos / 0.01 + d_rot / 0.1
    success, live = np.zeros((2, 3)), np.zeros(2, dtype=bool)
    paper = scores(rewards, success, live, preset("paper", horizon=3))
    weighted = scores(rewards, success, live, preset("paper", horizon=3, residual_weight=0.02), residuals=residuals)
    np.testing.assert_allclose(weighted, paper - 0.02 * np.array([3 * 15.0, 3 * 5.0]))
    assert paper[0] > paper[1]  # the reward prefers the egg in place, however turned
    assert weighted[1] > weighted[0]  # 5 tolerances from success rank above 15
    diverged = np.array([False, True])
    residuals[1] = np.nan
    assert (
        scores(rewards, success, diverged, preset("paper", horizon=3, residual_weight=0.02), None, residuals)[1]
        == -np.inf
    )
    with pytest.raises(ValueError, match="needs the rollouts' residuals"):
        scores(rewards, success, live, preset("paper", horizon=3, residual_weight=0.02))


def test_a_pen_spin_plan_with_a_residual_is_refused_with_the_reason():
    config = preset("quick", horizon=2, population=20, iterations=1, residual_weight=0.02)
    with pytest.raises(ValueError, match="no goal pose"):
        plan_episode("PenSpin-v0", config, seed=0, episode_steps=2, progress=False, nthread=1)


def _plans(snapshot, **settings) -> tuple[np.ndarray, list]:
    """The first plan's action and best scores from ``snapshot`` of EggHandOver-v0, on the same stream."""
    from dexterity.envs.registry import make_planning_env
    from dexterity.sim.rollout import RolloutEngine

    config = preset("icem", **{"horizon": 3, "population": 100, "iterations": 2, **settings})
    env = make_planning_env("EggHandOver-v0")
    with RolloutEngine(env.task, chunk=100, nthread=1) as engine:
        action, stats = Planner(config, engine, 10, np.random.default_rng(0)).plan(snapshot, 0)
    return action, stats.best_scores


def _passed_and_arrived() -> tuple[Snapshot, Snapshot]:
    """EggHandOver-v0's reset (the egg passed: far from its goal) and the same state with the egg
    moved 3 cm from its goal position (arrived, by 5 cm)."""
    from dexterity.envs.registry import make_planning_env
    from dexterity.sim.state import state_slices

    env = make_planning_env("EggHandOver-v0")
    env.reset(seed=0)
    passed = env.get_state()  # the reset: the egg lies in the first hand, far from the goal in the second
    egg_position = state_slices(env.model)["qpos"].start + env.task.object_qpos[0][:3]  # in the state vector
    assert np.linalg.norm(passed.state[egg_position] - passed.goal[:3]) > 0.05
    state = passed.state.copy()
    # the egg 3 cm from the goal position, as it was turned: arrived by 5 cm, not by 2 cm
    state[egg_position] = passed.goal[:3] + [0.03, 0.0, 0.0]
    return passed, Snapshot(state, passed.goal, 0)


GATES = {
    "residual-while-passed": ("residual_weight", "residual_until_within", True),
    "log-reward-once-arrived": ("log_reward_weight", "log_reward_from_within", False),
}


@pytest.mark.parametrize(("weight", "gate", "while_passed"), GATES.values(), ids=GATES)
def test_a_gated_score_term_counts_in_its_phase_only(weight, gate, while_passed):
    passed, arrived = _passed_and_arrived()
    for snapshot, counted in ((passed, while_passed), (arrived, not while_passed)):
        action, best = _plans(snapshot, **{weight: 0.5, gate: 0.05})
        same_action, same_best = _plans(snapshot, **{weight: 0.5 if counted else 0.0})
        np.testing.assert_array_equal(action, same_action)
        np.testing.assert_array_equal(best, same_best)
    # within 2 cm the egg 3 cm away has not arrived: it is planned as a passed egg, and the term
    # would change its scores
    tighter, _ = _plans(arrived, **{weight: 0.5, gate: 0.02})
    np.testing.assert_array_equal(tighter, _plans(arrived, **{weight: 0.5 if while_passed else 0.0})[0])
    assert not np.array_equal(_plans(arrived, **{weight: 0.5})[1], _plans(arrived)[1])


TRANSFER = {"residual_weight": 0.5, "residual_until_within": 0.05, "transfer_horizon": 5}


def test_the_log_reward_and_the_residual_keep_their_own_phases_when_both_are_gated():
    passed, arrived = _passed_and_arrived()
    both = {"log_reward_weight": 0.5, "log_reward_from_within": 0.05, **TRANSFER}
    for snapshot, same in ((passed, {"horizon": 5, "residual_weight": 0.5}), (arrived, {"log_reward_weight": 0.5})):
        action, best = _plans(snapshot, **both)
        same_action, same_best = _plans(snapshot, **same)
        np.testing.assert_array_equal(action, same_action)
        np.testing.assert_array_equal(best, same_best)


def test_the_transfer_is_planned_over_its_own_horizon_and_the_arrival_over_the_shorter_one():
    passed, arrived = _passed_and_arrived()
    for snapshot, same in ((passed, {"horizon": 5, "residual_weight": 0.5}), (arrived, {})):
        action, best = _plans(snapshot, **TRANSFER)
        same_action, same_best = _plans(snapshot, **same)
        np.testing.assert_array_equal(action, same_action)
        np.testing.assert_array_equal(best, same_best)


def test_warm_starts_are_cut_or_padded_when_the_plans_horizon_changes():
    from dexterity.envs.registry import make_planning_env
    from dexterity.sim.rollout import RolloutEngine

    passed, arrived = _passed_and_arrived()
    config = preset("icem", horizon=3, population=100, iterations=2, **TRANSFER)
    env = make_planning_env("EggHandOver-v0")
    with RolloutEngine(env.task, chunk=100, nthread=1) as engine:
        p = Planner(config, engine, 10, np.random.default_rng(0))
        assert p.knot_counts == (3, 5)
        for first, then, steps in ((passed, arrived, 3), (arrived, passed, 5)):
            p.plan(first, 0)
            assert p.previous_elites.shape == (5, 8 - steps, env.task.model.nu)  # the other phase's horizon
            p._use_horizon(p._scoring_config(then))
            kept = p._initial_populations()[0][0][:5]  # the next plan's kept elites, unperturbed
            reached = min(7 - steps, steps)  # a 5-step plan fills a 3-step one; a 3-step one 2 of 5 steps
            np.testing.assert_array_equal(kept[:, :reached], p.previous_elites[:, 1 : reached + 1])
            assert kept.shape[1] == steps and not np.any(np.all(kept[:, reached:] == 0.0, axis=-1))
    with pytest.raises(ValueError, match="transfer_horizon 5 is longer than the episode"):
        Planner(config, engine, 4, np.random.default_rng(0))


def test_a_run_checkpointed_during_the_transfer_resumes_to_the_uninterrupted_demonstration(tmp_path, ctrl_c_at_step):
    config = preset("icem", horizon=2, population=100, iterations=2, **{**TRANSFER, "transfer_horizon": 3})
    run = {"episode_steps": 4, "progress": False, "nthread": 1}
    uninterrupted = plan_episode("EggHandOver-v0", config, seed=1, **run)
    checkpoint = tmp_path / "run.npz"
    with ctrl_c_at_step(2):
        plan_episode("EggHandOver-v0", config, seed=1, checkpoint=checkpoint, **run)
    same_demonstration(plan_episode("EggHandOver-v0", config, seed=1, checkpoint=checkpoint, **run), uninterrupted)


def test_patience_stops_a_plan_that_no_longer_improves():
    engine = ScriptedEngine()  # every sequence scores the same
    _, stats = planner(engine, iterations=10, patience=2).plan(SNAPSHOT, 0)
    assert stats.iterations == 3 and len(engine.rows) == 3  # one improvement, then two without


def test_a_plan_stops_once_its_best_rollout_holds_the_goal():
    engine = ScriptedEngine(success=1.0)
    _, stats = planner(engine, iterations=10, stop_when_held=True).plan(SNAPSHOT, 0)
    assert stats.iterations == 1


def test_saved_iterations_are_spent_by_a_plan_still_improving():
    calls = {"score": 0.0}

    def reward(call, actions):
        return calls["score"] + call  # later calls score higher: the plan keeps improving

    engine = ScriptedEngine()
    p = planner(engine, iterations=6, patience=1, budget_bank=True)
    _, first = p.plan(SNAPSHOT, 0)  # constant scores: stops after 2 of 6, banking 4
    assert first.iterations == 2 and p.bank == 4
    engine.reward = reward
    _, second = p.plan(SNAPSHOT, 1)
    assert second.iterations == 6 + 4 and p.bank == 0


def test_a_falling_plan_is_not_stopped_by_patience_and_draws_on_the_bank():
    engine = ScriptedEngine()  # every sequence scores 0: no plan ever improves after its first iteration
    p = planner(engine, iterations=6, patience=1, budget_bank=True, persist_below=1.0)
    _, first = p.plan(SNAPSHOT, 0)  # no earlier plan to fall from: stops after 2 of 6 and banks 4
    assert first.iterations == 2 and p.bank == 4 and p.previous_score == 0.0
    p.previous_score = 1.5  # the last plan expected 1.5; this one's best, 0, is more than 1.0 below
    _, second = p.plan(SNAPSHOT, 1)
    assert second.iterations == 6 + 4 and p.bank == 0  # its whole schedule and the bank, though not improving
    p.previous_score, p.bank = 0.9, 3  # 0 is less than 1.0 below 0.9: not falling, so it plans as before
    _, third = p.plan(SNAPSHOT, 2)
    assert third.iterations == 2 and p.bank == 3 + 4


def test_a_falling_plan_draws_persist_draw_times_its_schedule_and_an_improving_one_once():
    engine = ScriptedEngine()  # constant scores: no plan improves after its first iteration
    p = planner(engine, iterations=4, patience=1, budget_bank=True, persist_below=1.0, persist_draw=3)
    p.bank, p.previous_score = 20, 1.5  # falling: its 4 iterations and up to 3 x 4 more from the bank
    _, falling = p.plan(SNAPSHOT, 1)
    assert falling.iterations == 4 + 12 and p.bank == 20 - 12
    p.bank, p.previous_score = 5, 1.5  # a bank smaller than the draw is spent whole
    _, short = p.plan(SNAPSHOT, 2)
    assert short.iterations == 4 + 5 and p.bank == 0

    def rising(call, actions):
        return call  # every iteration scores higher: improving, never falling from a low previous score

    improving = planner(
        ScriptedEngine(reward=rising), iterations=4, patience=1, budget_bank=True, persist_below=1.0, persist_draw=3
    )
    improving.bank, improving.previous_score = 20, -100.0
    _, stats = improving.plan(SNAPSHOT, 1)
    assert stats.iterations == 4 + 4 and improving.bank == 20 - 4  # the improving plan's draw stays once


def test_the_last_plans_best_score_is_part_of_the_planners_state():
    engine = ScriptedEngine()
    settings = {"iterations": 6, "patience": 1, "budget_bank": True, "persist_below": 1.0}
    p = planner(engine, **settings)
    p.plan(SNAPSHOT, 0)
    p.previous_score = 1.5
    restored = planner(engine, **settings)
    restored.load_state_dict(p.state_dict())
    assert restored.previous_score == 1.5 and restored.plan(SNAPSHOT, 1)[1].iterations == 6 + 4  # it falls


def test_a_plan_that_does_not_fall_plans_as_without_persistence():
    # every plan of these episodes is within 1e9 of the last: the option never acts
    base = preset("icem", horizon=3, population=100, iterations=3, log_reward_weight=0.1)
    run = {"seed": 2, "episode_steps": 4, "progress": False, "nthread": 1}
    with_it = plan_episode("EggCatchUnderarm-v0", base.with_overrides(persist_below=1e9), **run)
    same_demonstration(with_it, plan_episode("EggCatchUnderarm-v0", base, **run))


def test_kept_elites_start_the_next_plan_unperturbed_and_shifted():
    engine = ScriptedEngine(reward=lambda call, actions: -np.abs(actions - 0.5).sum(axis=(1, 2)))
    p = planner(engine, iterations=3, keep_elites=3, knots=3, interpolation="linear")
    p.plan(SNAPSHOT, 0)
    elites = p.previous_elites.copy()
    assert elites.shape == (3, 3, NU)
    carried = p._initial_populations()[0][0]
    # knots at steps 0, 1.5, 3 move to 1, 2.5 (read off the old linear curve); the last knot is fresh
    for row, elite in zip(carried[:3], elites):
        for u in range(NU):
            np.testing.assert_allclose(row[:2, u], np.interp([1.0, 2.5], [0.0, 1.5, 3.0], elite[:, u]))
    shifted_parents = np.resize(np.arange(3), len(carried))[3:]
    perturbed = ~np.isclose(carried[3:, :2], carried[shifted_parents, :2])
    assert 0.15 < perturbed.mean() < 0.45  # the other rows are copies with sparse noise (f_n 0.3)


@pytest.mark.parametrize("fill", ["fresh", "hold"])
def test_a_shifted_sequence_holds_its_last_action_or_draws_a_fresh_one_at_the_step_it_brings_in(fill):
    engine = ScriptedEngine(reward=lambda call, actions: -np.abs(actions - 0.5).sum(axis=(1, 2)))
    p = planner(engine, iterations=3, keep_elites=3, shift_fill=fill)
    p.plan(SNAPSHOT, 0)
    elites = p.previous_elites.copy()
    rng_state = p.rng.bit_generator.state
    carried = p._initial_populations()[0][0]
    p.rng.bit_generator.state = rng_state
    fresh = np.clip(p.config.sigma_init * p.rng.standard_normal(carried.shape), -1.0, 1.0)  # the draw it starts from
    np.testing.assert_array_equal(carried[:3, :-1], elites[:, 1:])  # the kept elites, shifted by one step
    np.testing.assert_array_equal(carried[:3, -1], elites[:, -1] if fill == "hold" else fresh[:3, -1])
    copies = carried[3:, -1]
    if fill == "hold":  # the perturbed copies perturb the held step too, sparsely
        parents = elites[np.resize(np.arange(3), len(carried))[3:], -1]
        assert 0.15 < (~np.isclose(copies, parents)).mean() < 0.45
    else:
        np.testing.assert_array_equal(copies, fresh[3:, -1])


def test_a_held_spline_repeats_the_old_curves_end_past_its_horizon():
    engine = ScriptedEngine(reward=lambda call, actions: -np.abs(actions - 0.5).sum(axis=(1, 2)))
    p = planner(engine, iterations=3, keep_elites=3, knots=3, interpolation="linear", shift_fill="hold")
    p.plan(SNAPSHOT, 0)
    elites = p.previous_elites.copy()
    carried = p._initial_populations()[0][0]
    for row, elite in zip(carried[:3], elites):
        for u in range(NU):  # knots at steps 0, 1.5, 3 move to 1, 2.5 and 4, past the old end at 3
            np.testing.assert_allclose(row[:, u], np.interp([1.0, 2.5, 4.0], [0.0, 1.5, 3.0], elite[:, u]))


def test_held_warm_starts_from_a_plan_of_another_horizon_are_cut_or_padded_with_its_last_step():
    p = planner(ScriptedEngine(), shift_fill="hold")  # 4-step plans
    longer, shorter = np.arange(6.0).reshape(1, 6, 1), np.arange(3.0).reshape(1, 3, 1)
    cut, known = p._shifted(np.repeat(longer, NU, axis=2))
    np.testing.assert_array_equal(cut[0, :, 0], [1, 2, 3, 4])
    padded, known_too = p._shifted(np.repeat(shorter, NU, axis=2))
    np.testing.assert_array_equal(padded[0, :, 0], [1, 2, 2, 2])
    assert known.all() and known_too.all()


def _squared_distance(actions: np.ndarray) -> np.ndarray:
    """Per row: how far a sequence is from every action at 0.3, a smooth optimum."""
    return ((actions - 0.3) ** 2).sum(axis=(1, 2))


def _rolled_populations(**settings) -> list[np.ndarray]:
    """Every population a plan rolled out, uncoupled (beta 1) so that its actions are its sequences."""
    rolled = []

    def reward(call, actions):
        rolled.append(actions.copy())
        return -_squared_distance(actions)

    planner(ScriptedEngine(reward=reward), iterations=3, beta=1.0, **settings).plan(SNAPSHOT, 0)
    return rolled


def test_the_elites_mean_replaces_one_perturbed_copy_and_nothing_else():
    plain, with_mean = _rolled_populations(), _rolled_populations(elite_mean=True)
    np.testing.assert_array_equal(plain[0], with_mean[0])  # the first population is drawn as before
    for before, after in zip(with_mean, with_mean[1:]):
        elites = before[np.argsort(_squared_distance(before), kind="stable")[:4]]
        np.testing.assert_allclose(after[4], elites.mean(axis=0))  # row 4 follows the 4 elites
    # with the same random stream, every other row is what the plan without the mean rolls out
    # from the same elites: the second population's (the first refill's) elites are shared
    np.testing.assert_array_equal(np.delete(plain[1], 4, axis=0), np.delete(with_mean[1], 4, axis=0))


def test_the_elites_mean_finds_a_smooth_optimum_closer_than_their_perturbed_copies():
    def best_after(seed: int, **settings) -> float:
        engine = ScriptedEngine(reward=lambda call, actions: -_squared_distance(actions))
        p = planner(engine, seed, iterations=12, beta=1.0, **settings)
        return p.plan(SNAPSHOT, 0)[1].best_scores[-1]

    plain = [best_after(seed) for seed in range(5)]
    with_mean = [best_after(seed, elite_mean=True) for seed in range(5)]
    assert np.median(with_mean) > np.median(plain)
    assert sum(m > p for m, p in zip(with_mean, plain)) >= 4


@pytest.mark.parametrize(
    ("settings", "expected_scale"),
    [
        ({"noise_decay": 0.5}, lambda iteration, knot: 0.1 * 0.5**iteration),
        ({"horizon_noise_growth": 1.0}, lambda iteration, knot: 0.1 * (1 + knot / 3)),
    ],
)
def test_noise_scale_anneals_over_iterations_and_grows_along_the_horizon(settings, expected_scale):
    p = planner(ScriptedEngine(), sigma_noise=0.1, noise_frac=1.0, **settings)
    for iteration in (0, 3):
        noise = p._perturb(np.zeros((40_000, 4, NU)), iteration)
        for knot in range(4):
            assert noise[:, knot].std() == pytest.approx(expected_scale(iteration, knot), rel=0.03)


def test_elite_noise_follows_the_elites_spread_between_its_floor_and_sigma_n():
    p = planner(ScriptedEngine(), sigma_noise=0.2, noise_frac=1.0, elite_noise_floor=0.1)
    # knot 0: the elites agree (floor, 0.1 x 0.2); knot 1: spread 0.05; knots 2, 3: wider than sigma_n
    spread = np.array([[0.0] * NU, [0.05] * NU, [0.2] * NU, [0.9] * NU])
    noise = p._perturb(np.zeros((40_000, 4, NU)), spread=spread)
    for knot, expected in enumerate((0.02, 0.05, 0.2, 0.2)):
        assert noise[:, knot].std() == pytest.approx(expected, rel=0.03)


def test_elite_noise_reads_the_spread_of_each_iterations_elites():
    rolled = []

    def reward(call, actions):
        rolled.append(actions.copy())
        return -np.abs(actions - 0.3).sum(axis=(1, 2))

    p = planner(ScriptedEngine(reward=reward), iterations=2, beta=1.0, noise_frac=1.0, elite_noise_floor=0.5)
    spreads = []
    perturb = p._perturb

    def recording(z, iteration=0, knots=slice(None), spread=None):
        spreads.append(spread)
        return perturb(z, iteration, knots, spread)

    p._perturb = recording
    p.plan(SNAPSHOT, 0)
    # uncoupled (beta 1), the first iteration's actions are its sequences: its 4 best rows (elite
    # fraction 0.1 of 40) are the elites whose spread the one refill reads
    first = rolled[0]
    elites = first[np.argsort(np.abs(first - 0.3).sum(axis=(1, 2)))[:4]]
    (spread,) = spreads
    np.testing.assert_allclose(spread, elites.std(axis=0))


def test_elite_noise_with_floor_one_plans_exactly_as_fixed_noise():
    small = {"horizon": 5, "iterations": 4, "population": 60, "schedule": "constant", "keep_elites": 3}
    fixed = closed_loop(preset("paper", **small), 0)
    floored = closed_loop(preset("paper", elite_noise_floor=1.0, **small), 0)
    np.testing.assert_array_equal(fixed[2], floored[2])
    assert not np.array_equal(fixed[2], closed_loop(preset("paper", elite_noise_floor=0.1, **small), 0)[2])


def test_explore_fraction_draws_wide_samples():
    p = planner(ScriptedEngine(), sigma_noise=0.01, sigma_init=0.2, noise_frac=1.0, explore_frac=0.25)
    noise = p._perturb(np.zeros((20_000, 4, NU)))
    wide = noise.std(axis=(1, 2)) > 0.05
    assert wide.mean() == pytest.approx(0.25, abs=0.02)
    assert noise[wide].std() == pytest.approx(0.2, rel=0.05) and noise[~wide].std() == pytest.approx(0.01, rel=0.05)


def test_noise_scale_range_gives_each_row_a_log_uniform_scale():
    p = planner(ScriptedEngine(), sigma_noise=0.1, noise_frac=1.0, noise_scale_range=4.0)
    noise = p._perturb(np.zeros((4000, 200, NU)))  # many entries a row: each row's spread is sharp
    # one factor per row: the row's entries are sigma_n x factor x N(0, 1), so its spread is the factor
    log_factor = np.log(noise.std(axis=(1, 2)) / 0.1)
    quartiles = np.quantile(log_factor, [0.25, 0.5, 0.75])
    np.testing.assert_allclose(quartiles, np.log(4.0) * np.array([-0.5, 0.0, 0.5]), atol=0.05)
    assert np.log(4.0) - 0.1 < -log_factor.min() < np.log(4.0) + 0.1  # from a quarter of sigma_n
    assert np.log(4.0) - 0.1 < log_factor.max() < np.log(4.0) + 0.1  # to four times it
    early, late = np.log(noise[:, :100].std(axis=(1, 2))), np.log(noise[:, 100:].std(axis=(1, 2)))
    assert np.corrcoef(early, late)[0, 1] > 0.95  # one scale over a row's steps (a factor per entry: about 0)


def test_coloured_sparse_noise_picks_whole_action_dimensions():
    p = planner(ScriptedEngine(), noise_exponent=2.0, noise_frac=0.3)
    noise = p._perturb(np.zeros((2000, 4, NU)))
    touched = np.abs(noise) > 0
    assert np.all(touched.all(axis=1) | ~touched.any(axis=1))  # per (row, dimension): all steps or none
    assert touched.any(axis=1).mean() == pytest.approx(0.3, abs=0.03)


def test_tail_only_sequences_keep_their_parents_knots_before_a_random_one():
    p = planner(ScriptedEngine(), tail_frac=0.5)
    kept = p._tails_only(np.zeros((20_000, 4, NU)), np.ones((20_000, 4, NU)))
    assert np.all(kept == kept[:, :, :1])  # per (row, knot): all action dimensions kept or none
    first_changed = np.argmax(kept[:, :, 0], axis=1)  # each row keeps a prefix, then changes to the end
    assert np.all(kept[:, :, 0] == (np.arange(4)[None] >= first_changed[:, None]))
    tail = first_changed > 0
    assert tail.mean() == pytest.approx(0.5, abs=0.02)
    counts = np.bincount(first_changed[tail], minlength=4)[1:]  # uniform over knots 1-3, never past the last
    np.testing.assert_allclose(counts / tail.sum(), 1 / 3, atol=0.02)


class WholeRollouts(Planner):
    """The reference for ``tail_frac``: every row rolled out whole from the snapshot, nothing inherited."""

    def _rollout_from_parents(self, snapshot, actions, residuals, *parents):
        return self._rollout(snapshot, actions, record_states=True, residuals=residuals), actions.shape[
            0
        ] * actions.shape[1]


@pytest.mark.parametrize(
    "settings",
    [{"log_reward_weight": 0.1}, {"residual_weight": 0.02}, {"action_rate_weight": 0.01, "shift_fill": "hold"}],
    ids=["log", "residual", "action-rate"],
)
def test_rows_started_from_their_parents_states_plan_exactly_as_whole_rollouts_for_fewer_steps(settings):
    env = gym.make("EggCatchUnderarm-v0").unwrapped
    env.reset(seed=0)
    config = preset("icem", horizon=6, population=100, iterations=4, tail_frac=0.5, patience=0, stop_when_held=False,
                    budget_bank=False, **settings)  # fmt: skip
    plans = []
    with RolloutEngine(env.task, chunk=64, nthread=1) as engine:
        for kind in (Planner, WholeRollouts):
            p = kind(config, engine, 50, np.random.default_rng(0))
            steps = []
            for t in range(2):
                action, stats = p.plan(env.get_state(), t)
                steps.append((action, stats))
            plans.append(steps)
    for (action, stats), (whole_action, whole_stats) in zip(*plans):
        np.testing.assert_array_equal(action, whole_action)
        np.testing.assert_array_equal(stats.best_scores, whole_stats.best_scores)
        assert stats.iterations == whole_stats.iterations
        # each refilled population: 5 elite copies free, the 95 perturbed half whole, half from step 1-5
        assert whole_stats.simulated_steps == 600 * stats.iterations
        assert 0.85 < (stats.simulated_steps - 600) / ((stats.iterations - 1) * 95 * 4.5) < 1.15


def test_tail_budget_counts_free_elite_copies_and_the_expected_tail():
    config = preset("paper", horizon=4, population=40, elite_frac=0.1, schedule="constant", iterations=2,
                    carry_over=False, tail_frac=0.5)  # fmt: skip
    # iteration 0: 40 x 4; iteration 1: 4 elite copies free, 36 perturbed, half whole (4), half 3, 2 or 1
    assert config.nominal_sim_steps(1) == 40 * 4 + 36 * (0.5 * 4 + 0.5 * 2)
    episode = preset("icem", horizon=4, population=100, iterations=3, tail_frac=0.5, patience=0,
                     stop_when_held=False, budget_bank=False)  # fmt: skip
    demo = plan_episode("EggHandOver-v0", episode, seed=0, episode_steps=5, progress=False, nthread=1)
    assert sum(demo.plan_sim_steps) == pytest.approx(episode.nominal_sim_steps(5), rel=0.03)
    assert sum(demo.plan_sim_steps) < 0.8 * episode.with_overrides(tail_frac=0.0).nominal_sim_steps(5)


def test_elites_per_first_step_passes_over_rows_whose_first_step_enough_elites_hold():
    p = planner(ScriptedEngine(), elites_per_first_step=1)
    z = np.zeros((6, 4, NU))
    z[:, 0, 0] = [0.1, 0.1, 0.2, 0.1, 0.3, 0.2]  # three first steps; rows 0, 1 and 3 share one
    z[:, 1:, 1] = np.arange(6)[:, None]  # the later steps all differ
    row_scores = np.array([6.0, 5.0, 4.0, 3.0, 2.0, 1.0])
    np.testing.assert_array_equal(p._elites(z, row_scores, 3), [0, 2, 4])  # rows 1 and 3 passed over
    np.testing.assert_array_equal(p._elites(z, row_scores, 4), [0, 2, 4, 1])  # too few first steps left
    two = planner(ScriptedEngine(), elites_per_first_step=2)
    np.testing.assert_array_equal(two._elites(z, row_scores, 3), [0, 1, 2])
    uncapped = planner(ScriptedEngine())
    np.testing.assert_array_equal(uncapped._elites(z, row_scores, 3), [0, 1, 2])


def test_tail_only_plans_capped_at_one_elite_per_first_step_keep_searching_the_executed_step():
    env = gym.make("EggCatchUnderarm-v0").unwrapped
    env.reset(seed=0)
    settings = {"horizon": 6, "population": 100, "iterations": 4, "tail_frac": 1.0, "patience": 0,
                "stop_when_held": False, "budget_bank": False}  # fmt: skip
    first_steps = {}
    with RolloutEngine(env.task, chunk=64, nthread=1) as engine:
        for cap in (0, 1):
            p = Planner(preset("icem", elites_per_first_step=cap, **settings), engine, 50, np.random.default_rng(0))
            first_steps[cap] = seen = []
            chosen = p._elites

            def counted(z, row_scores, n, chosen=chosen, seen=seen):
                kept = chosen(z, row_scores, n)
                seen.append(len(np.unique(z[kept, 0], axis=0)))  # the first steps the elites hold
                return kept

            p._elites = counted
            p.plan(env.get_state(), 0)
    # every row perturbed only after its first step: uncapped, the elites soon share their parents'
    # few first steps; capped, each of the 5 elites holds its own
    assert min(first_steps[0]) < 5 and first_steps[1] == [5] * len(first_steps[1])


def test_a_task_that_reads_the_state_before_each_step_is_refused_tail_only_sequences():
    env = HumanoidPlanningEnv()
    with RolloutEngine(env.task, chunk=2, nthread=1) as engine, pytest.raises(ValueError, match="tail_frac 0"):
        Planner(preset("humanoid", tail_frac=0.5), engine, 50, np.random.default_rng(0))


@pytest.mark.parametrize("interpolation", ["zero", "linear", "cubic"])
def test_one_knot_per_step_plans_exactly_as_the_per_step_search(interpolation):
    small = {"horizon": 5, "iterations": 4, "population": 60, "schedule": "constant"}
    per_step = closed_loop(preset("paper", **small), 0)
    knotted = closed_loop(preset("paper", knots=5, interpolation=interpolation, **small), 0)
    np.testing.assert_array_equal(per_step[2], knotted[2])


def test_options_are_off_in_every_preset_of_the_paper():
    for name, config in PRESETS.items():
        if name not in ("spline", "adaptive", "icem"):
            assert not config.uses_sample_efficiency_options, name
            assert not set(config.record()) & set(SAMPLE_EFFICIENCY), name  # their files read as before
    assert {"knots", "interpolation", "noise_exponent", "keep_elites"} <= set(PRESETS["spline"].record())
    assert (
        PRESETS["adaptive"].with_overrides(patience=0, stop_when_held=False, budget_bank=False, name="quick")
        == PRESETS["quick"]
    )  # quick's search, only the budget adapts


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"knots": 30}, "knots must lie in"),
        ({"knots": 2, "interpolation": "cubic"}, "needs 3 knots"),
        ({"interpolation": "quintic"}, "interpolation must be one of"),
        ({"noise_exponent": -1.0}, "noise_exponent"),
        ({"population_decay": 0.5}, "population_decay must be at least 1"),
        ({"noise_decay": 0.0}, "noise_decay"),
        ({"elite_noise_floor": 1.5}, "elite_noise_floor must lie in"),
        ({"explore_frac": 1.5}, "explore_frac"),
        ({"noise_scale_range": 0.5}, "noise_scale_range must be at least 1"),
        ({"method": "mppi", "noise_scale_range": 2.0}, "apply to TOPDM only"),
        ({"budget_bank": True}, "budget_bank needs patience"),
        ({"persist_below": 1.0}, "persist_below keeps falling plans from stopping early: it needs patience > 0"),
        ({"persist_below": -1.0, "patience": 3}, "persist_below must be non-negative"),
        (
            {"persist_below": 1.0, "patience": 3, "budget_bank": True, "persist_draw": 0},
            "persist_draw must be at least 1",
        ),
        ({"persist_below": 1.0, "patience": 3, "persist_draw": 3}, "it needs persist_below > 0 and budget_bank"),
        ({"budget_bank": True, "patience": 3, "persist_draw": 3}, "it needs persist_below > 0 and budget_bank"),
        ({"method": "mppi", "persist_below": 1.0, "patience": 3}, "apply to TOPDM only"),
        ({"keep_elites": 3, "carry_over": False}, "needs carry_over"),
        ({"keep_elites": 500}, "exceeds the elites"),
        ({"method": "mppi", "knots": 4}, "apply to TOPDM only"),
        ({"lookahead": -1}, "lookahead must be non-negative"),
        ({"shift_fill": "zero"}, "shift_fill must be one of fresh, hold"),
        ({"final_success_weight": -1.0}, "final_success_weight must be non-negative"),
        ({"method": "mppi", "final_success_weight": 10.0}, "apply to TOPDM only"),
        ({"method": "mppi", "shift_fill": "hold"}, "apply to TOPDM only"),
        ({"log_reward_weight": -0.1}, "log_reward_weight must be non-negative"),
        ({"residual_weight": -0.1}, "residual_weight must be non-negative"),
        ({"residual_weight": 0.02, "residual_until_within": -0.05}, "residual_until_within must be non-negative"),
        ({"residual_until_within": 0.05}, "needs residual_weight > 0"),
        ({"log_reward_weight": 0.1, "log_reward_from_within": -0.05}, "log_reward_from_within must be non-negative"),
        ({"log_reward_from_within": 0.05}, "needs log_reward_weight > 0"),
        ({"transfer_horizon": -1}, "transfer_horizon must be non-negative"),
        ({"transfer_horizon": 20, "residual_weight": 0.02}, "needs it above 0"),
        ({"transfer_horizon": 20, "knots": 4, **{"residual_weight": 0.02, "residual_until_within": 0.05}}, "knots 0"),
        ({"method": "mppi", "residual_weight": 0.02}, "apply to TOPDM only"),
        ({"method": "mppi", "shrink_horizon": True}, "apply to TOPDM only"),
        ({"method": "mppi", "log_reward_weight": 0.1}, "apply to TOPDM only"),
        ({"method": "mppi", "lookahead": 5}, "apply to TOPDM only"),
        ({"method": "mppi", "elite_mean": True}, "apply to TOPDM only"),
        ({"action_rate_weight": -0.01}, "action_rate_weight must be non-negative"),
        ({"method": "mppi", "action_rate_weight": 0.01}, "apply to TOPDM only"),
        ({"action_rate_weight": 0.01, "action_rate_dims": "fingers"}, "action_rate_dims must be one of all, bases"),
        ({"action_rate_dims": "bases"}, "it needs action_rate_weight > 0"),
        ({"tail_frac": 1.5}, r"tail_frac must lie in \[0, 1\]"),
        ({"elites_per_first_step": -1}, "elites_per_first_step must be non-negative"),
        ({"method": "mppi", "elites_per_first_step": 1}, "apply to TOPDM only"),
        ({"tail_frac": 0.5, "knots": 4}, r"needs one knot per step \(knots 0\)"),
        ({"tail_frac": 0.5, "lookahead": 2}, "and no lookahead"),
        ({"tail_frac": 0.5, "horizon": 1}, "needs a horizon of 2 or more"),
        ({"method": "mppi", "tail_frac": 0.5}, "apply to TOPDM only"),
        ({"replan_every": 0}, "replan_every must be at least 1"),
        ({"replan_every": 21}, "executes more actions than a plan of horizon 20 holds"),
        ({"method": "mppi", "replan_every": 2}, "apply to TOPDM only"),
    ],
)
def test_impossible_option_settings_are_refused_with_the_reason(settings, message):
    with pytest.raises(ValueError, match=message):
        PlannerConfig(**settings)


@functools.cache
def one_thread_plan(config: PlannerConfig):
    return plan_episode("PenHandOver-v0", config, seed=4, episode_steps=4, progress=False, nthread=1)


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize(
    "config",
    [
        preset("spline", horizon=4, knots=3, population=40, iterations=2, patience=1, budget_bank=True),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, shrink_horizon=True),
        preset("icem", horizon=3, population=100, iterations=2, residual_weight=0.02, residual_until_within=0.05),
        preset("icem", horizon=3, population=100, iterations=2, **{**TRANSFER, "transfer_horizon": 4}),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, elite_mean=True),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, log_reward_from_within=0.05),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, shift_fill="hold"),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, final_success_weight=10.0),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, action_rate_weight=0.01),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, tail_frac=0.5),
        preset("icem", horizon=3, population=100, iterations=2, tail_frac=0.5, elites_per_first_step=1),
        preset("icem", horizon=3, population=100, iterations=2, log_reward_weight=0.1, replan_every=2),
    ],
    ids=[
        "spline",
        "icem+log+shrink",
        "icem+residual-until-arrival",
        "icem+transfer-horizon",
        "icem+log+mean",
        "icem+log-from-arrival",
        "icem+log+hold",
        "icem+log+final-success",
        "icem+log+action-rate",
        "icem+log+tail",
        "icem+tail+first-step-cap",
        "icem+log+replan-every-2",
    ],
)
def test_sample_efficient_plans_are_deterministic_at_any_thread_count(config, threads):
    reference = one_thread_plan(config)  # planned once for both thread counts: at 1 the test repeats it
    demo = plan_episode("PenHandOver-v0", config, seed=4, episode_steps=4, progress=False, nthread=threads)
    np.testing.assert_array_equal(demo.actions, reference.actions)
    np.testing.assert_array_equal(demo.plan_sim_steps, reference.plan_sim_steps)


def test_replanning_every_k_steps_plans_at_those_steps_and_executes_each_plans_first_k_actions():
    k, steps = 3, 8
    config = preset("icem", horizon=4, population=100, iterations=2, replan_every=k, patience=0, stop_when_held=False,
                    budget_bank=False)  # fmt: skip
    assert config.planned_steps(steps) == [0, 3, 6]
    env = gym.make("PenHandOver-v0").unwrapped
    env.reset(seed=2)
    with RolloutEngine(env.task, chunk=64, nthread=1) as engine:
        p = Planner(config, engine, steps, np.random.default_rng(0))
        executed, planned = [], {}
        for t in range(steps):
            before = (p.previous_action.copy(), p.has_previous_action)
            action, stats = p.plan(env.get_state(), t)
            if stats.iterations:
                # the plan's best sequence, coupled from the action before it, is what the next k steps execute
                planned[t] = couple(p.previous_best[None], before[0][None], np.array([before[1]]), config.beta)[0]
                assert stats.simulated_steps == config.population * config.horizon * stats.iterations
            else:
                assert stats.simulated_steps == 0 and len(stats.best_scores) == 0
            executed.append(action)
            env.step(action)
    assert sorted(planned) == [0, 3, 6]
    for t, sequence in planned.items():
        np.testing.assert_array_equal(np.array(executed[t : t + k]), sequence[: min(k, steps - t)])


def test_a_plan_made_k_steps_after_the_last_moves_its_sequences_k_steps_on():
    p = planner(ScriptedEngine(), replan_every=2)
    parents = np.arange(2 * p.knots * NU, dtype=np.float64).reshape(2, p.knots, NU)
    p.offset = 2
    moved, known = p._shifted(parents)
    np.testing.assert_array_equal(moved, parents[:, 2:])
    np.testing.assert_array_equal(known, np.arange(p.knots) < p.knots - 2)
    p.offset = 1
    once, known_once = p._shifted(parents)
    np.testing.assert_array_equal(once, parents[:, 1:])
    assert known_once.sum() == p.knots - 1


def test_replanning_every_k_steps_counts_one_plan_every_k_steps_in_the_budget():
    config = preset("paper", horizon=4, population=40, elite_frac=0.1, schedule="constant", iterations=3,
                    carry_over=False, replan_every=2)  # fmt: skip
    # plans at steps 0, 2 and 4 of a 5-step episode, each 3 iterations of 40 rollouts of 4 steps
    assert config.nominal_sim_steps(5) == 3 * 3 * 40 * 4
    short = config.with_overrides(shrink_horizon=True, horizon=3, replan_every=3)
    # steps 0 and 3; the plan at 3 rolls out the 2 steps left and executes them
    assert short.planned_steps(5) == [0, 3]
    assert short.nominal_sim_steps(5) == 3 * 40 * 3 + 3 * 40 * 2
