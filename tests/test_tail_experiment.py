"""Replanning an episode's last steps: the arms start from one state and one stream and differ only in their option."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexterity.experiments import tail as tail_module
from dexterity.experiments.tail import BASE, Tail, format_tail_ends, pair_tails, plan_tail, read_tails, replan_tail
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode

STEPS = 5
CONFIG = preset("quick", horizon=3, population=20, iterations=2, schedule="constant")


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    path = tmp_path_factory.mktemp("episode") / "EggHandOver-v0_tiny_seed3.npz"
    plan_episode("EggHandOver-v0", CONFIG, seed=3, episode_steps=STEPS, checkpoint=path, progress=False, nthread=1)
    return path


def test_the_arms_share_the_first_step_and_shrinking_rolls_out_only_the_steps_left(episode):
    from dexterity.data.demonstration import load_demonstration

    demo = load_demonstration(episode)
    start = STEPS - CONFIG.horizon  # the first plan's horizon ends with the episode: shrinking changes nothing yet
    base, shrunk = plan_tail(demo, BASE, start), plan_tail(demo, "shrink_horizon=True", start)
    assert base.rewards[0] == shrunk.rewards[0] and base.success[0] == shrunk.success[0]
    # 20 rows x 2 iterations, over 3, 3, 3 steps as planned; over the 3, 2, 1 steps left when shrunk
    assert base.sim_steps == [20 * 2 * 3] * 3
    assert shrunk.sim_steps == [20 * 2 * 3, 20 * 2 * 2, 20 * 2 * 1]
    assert base.rewards[1:] != shrunk.rewards[1:]
    again = plan_tail(demo, BASE, start)  # deterministic: the pairing rests on it
    assert (again.rewards, again.success, again.sim_steps) == (base.rewards, base.success, base.sim_steps)


def test_the_warm_start_is_the_executed_actions_uncoupled(episode):
    from dexterity.coupling import couple_sequence
    from dexterity.data.demonstration import load_demonstration
    from dexterity.planning.branch import warm_start

    demo = load_demonstration(episode)
    actions = np.asarray(demo.actions)
    means = warm_start(demo, CONFIG, 2)  # the plan from step 1: steps 1, 2, 3 of the episode
    assert means.shape == (CONFIG.horizon, actions.shape[1])
    recoupled = couple_sequence(means[None], actions[0][None], np.array([True]), CONFIG.beta)[0]
    # a dimension whose mean was clipped (a jump the coupling could not make) differs from then on
    inside = np.cumprod(np.abs((actions[1:4] - (1 - CONFIG.beta) * actions[0:3]) / CONFIG.beta) <= 1, axis=0) > 0
    assert inside.mean() > 0.5
    np.testing.assert_allclose(recoupled[inside], actions[1:4][inside], atol=1e-12)
    late = warm_start(demo, CONFIG, STEPS - 1)  # steps 3, 4, then past the end: the last action held
    np.testing.assert_array_equal(late[2], np.clip(actions[-1], -1, 1))
    assert warm_start(demo, CONFIG, 1) is None and warm_start(demo, preset("spline"), 2) is None


def test_a_finished_arm_is_read_back_not_planned_again(episode, tmp_path, monkeypatch):
    first = replan_tail(str(episode), "shrink_horizon=True", 2, str(tmp_path))
    assert first.source == episode.name and first.start == STEPS - 2 and len(first.rewards) == 2
    monkeypatch.setattr(tail_module, "plan_tail", lambda *a, **k: pytest.fail("a finished arm was planned again"))
    assert replan_tail(str(episode), "shrink_horizon=True", 2, str(tmp_path)) == first
    assert read_tails(tmp_path) == [first]
    assert json.loads(next(tmp_path.glob("*.json")).read_text())["arm"] == "shrink_horizon=True"


@pytest.mark.parametrize(
    ("arm", "start", "message"),
    [("shrink_horizon=True", 0, "start must lie inside"), ("shrink_horizon=True", STEPS, "start must lie inside"),
     ("shrink-the-horizon=True", 2, "unknown planner setting")],
)  # fmt: skip
def test_impossible_tails_are_refused_with_the_reason(episode, arm, start, message):
    from dexterity.data.demonstration import load_demonstration

    with pytest.raises(ValueError, match=message):
        plan_tail(load_demonstration(episode), arm, start)


def test_pairs_count_each_task_and_all_of_them_on_the_episodes_both_arms_ran():
    def tail(env_id, seed, arm, solved, total):
        return Tail(f"{env_id}_x_seed{seed}.npz", env_id, seed, arm, 40, [total / 2, total / 2], [False, solved],
                    [1, 1], 1.0)  # fmt: skip

    tails = [
        tail("A-v0", 0, BASE, False, 1.0), tail("A-v0", 0, "s", True, 2.0),
        tail("A-v0", 1, BASE, True, 1.0), tail("A-v0", 1, "s", True, 1.0),
        tail("B-v0", 0, BASE, True, 3.0), tail("B-v0", 0, "s", False, 1.0),
        tail("B-v0", 1, BASE, True, 3.0),  # its other arm has not run: left out of the pairing
    ]  # fmt: skip
    pairs = {p.env_id: p for p in pair_tails(tails, "s")}
    assert list(pairs) == ["A-v0", "B-v0", "all"]
    assert (pairs["A-v0"].solved, pairs["A-v0"].against_solved) == ([True, True], [False, True])
    assert (pairs["B-v0"].solved, pairs["B-v0"].against_solved) == ([False], [True])
    assert (pairs["all"].wins, pairs["all"].losses) == (1, 1)
    assert len(pairs["all"].seeds) == 3 and np.mean(pairs["all"].returns) == pytest.approx(4.0 / 3)


def test_the_script_replans_each_arm_once_and_pairs_them(episode, tmp_path, capsys, load_script):
    script = load_script("tail_experiment")
    arguments = ["--results", str(tmp_path), "--episodes", str(episode), "--arms", "shrink_horizon=True",
                 "--before-end", "2"]  # fmt: skip
    assert script.main(arguments) == 0
    assert len(list(tmp_path.glob("*.json"))) == 2  # the episode as planned, and shrunk
    table = [line.split() for line in capsys.readouterr().out.splitlines()]
    assert ["EggHandOver-v0", "1"] in [row[:2] for row in table] and ["all", "1"] in [row[:2] for row in table]
    assert table[-2][:3] == ["as", "planned", "1"] and table[-1][:2] == ["shrink_horizon=True", "1"]  # the ends
    assert script.main(["--results", str(tmp_path), "--arms", "x=1", "--shard", "2/2"]) == 2


def test_a_tail_records_where_its_object_ended_as_its_last_reward_says(episode):
    """EggHandOver's reward is exp(-(20 d_pos + d_rot)) (spec): the last step's reward is the recorded end's."""
    from dexterity.data.demonstration import load_demonstration

    tail = plan_tail(load_demonstration(episode), BASE, STEPS - 2)
    assert tail.final_distance > 0 and tail.final_rotation > 0
    assert tail.rewards[-1] == pytest.approx(np.exp(-(20 * tail.final_distance + tail.final_rotation)), rel=1e-9)


def test_the_ends_table_gives_each_arms_median_rotation_and_its_objects_out_of_place():
    def tail(arm, distance, rotation):
        return Tail("E_x_seed0.npz", "E", 0, arm, 40, [0.0], [False], [1], 1.0, distance, rotation)

    tails = [
        tail(BASE, 0.01, 1.0),
        tail(BASE, 0.2, 3.0),
        tail(BASE, 0.01, 0.5),
        tail("s", 0.01, 0.2),
        Tail("E_x_seed1.npz", "E", 1, "s", 40, [0.0], [False], [1], 1.0),
    ]  # fmt: skip  (the last: not recorded)
    rows = [line.split() for line in format_tail_ends(tails, [BASE, "s"]).splitlines()[1:]]
    assert rows[-2] == ["as", "planned", "3", "1.00", "1"] and rows[-1] == ["s", "1", "0.20", "0"]


def test_the_search_probe_executes_the_very_sequence_its_plan_scored(episode, load_script):
    """The plan's best score is its best rollout's sum of rewards plus its successes (the success
    bonus, tau_scaler 1): executing the reconstructed sequence in the environment must give it back."""
    script = load_script("search_probe")
    for arm in (BASE, "population=30"):
        result = script.probe(str(episode), arm, 2)
        assert len(result.rewards) == CONFIG.horizon and result.arm == arm
        assert sum(result.rewards) + sum(result.success) == pytest.approx(result.best_score, rel=1e-9, abs=1e-12)
        assert result.distinct_first_steps == 0  # quick keeps no elites
    assert result.simulated_steps == 30 * 2 * CONFIG.horizon
    kept = script.probe(str(episode), "population=40+keep_elites=2", 2)
    assert kept.distinct_first_steps in (1, 2)  # two elites kept: they start alike or not
