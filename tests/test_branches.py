"""Branch restarts: a later attempt takes the first attempt's steps up to its branch step and plans the rest."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import DemonstrationError, load_demonstration
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode
from dexterity.planning.runs import Run, plan_episodes, read_attempts
from dexterity.sim.state import Snapshot, read_state

TINY = preset("quick", horizon=2, iterations=1, population=20, elite_frac=0.1)
STEPS = 5
TAIL = 2  # branches plan steps 3 and 4
TASK = "EggHandOver-v0"


def plan(seed=0, attempt=0, checkpoint=None, branch_of=None, restart_step=0):
    return plan_episode(TASK, TINY, seed, STEPS, checkpoint, 1, False, attempt, branch_of, restart_step)


@pytest.fixture(scope="module")
def first():
    return plan()


def test_a_branch_keeps_the_first_attempts_steps_before_it_and_plans_the_rest_with_its_own_stream(first):
    branch = plan(attempt=1, branch_of=first, restart_step=3)
    for name in ("actions", "states", "rewards", "success", "plan_sim_steps"):
        np.testing.assert_array_equal(np.array(getattr(branch, name)[:3]), np.array(getattr(first, name)[:3]))
    assert branch.steps == STEPS and not np.allclose(branch.actions[3], first.actions[3])
    assert branch.config == {**first.config, "attempt": 1, "restart_step": 3}
    np.testing.assert_array_equal(plan(attempt=1, branch_of=first, restart_step=3).actions, branch.actions)
    other = plan(attempt=2, branch_of=first, restart_step=3)
    assert not np.allclose(other.actions[3], branch.actions[3])  # each branch its own stream


def test_a_branch_replays_in_the_environment_from_its_reset(first):
    """The splice is one episode: its actions, executed from the reset, give its states and rewards."""
    branch = plan(attempt=1, branch_of=first, restart_step=2)
    env = gym.make(TASK).unwrapped
    env.reset(seed=0)
    env.set_state(Snapshot(branch.initial_state, branch.goal, 0))
    for action, state, reward in zip(branch.actions, branch.states, branch.rewards):
        _, r, *_ = env.step(action)
        assert r == reward
        np.testing.assert_array_equal(read_state(env.model, env.data), state)


def test_an_interrupted_branch_resumes_to_the_same_demonstration(first, tmp_path, ctrl_c_at_step):
    whole = plan(attempt=1, branch_of=first, restart_step=2)
    path = tmp_path / "branch.npz"
    with ctrl_c_at_step(3):
        plan(attempt=1, checkpoint=path, branch_of=first, restart_step=2)
    assert load_demonstration(path).steps == 3
    resumed = plan(attempt=1, checkpoint=path, branch_of=first, restart_step=2)
    np.testing.assert_array_equal(resumed.actions, whole.actions)
    np.testing.assert_array_equal(resumed.plan_sim_steps, whole.plan_sim_steps)


def test_a_branch_of_another_episode_or_outside_it_is_refused(first):
    with pytest.raises(DemonstrationError, match="its own episode: the first attempt's seed, reset differ"):
        plan(seed=1, attempt=1, branch_of=first, restart_step=2)
    with pytest.raises(ValueError, match="inside the first attempt's 3 steps"):
        plan(attempt=1, branch_of=dataclasses.replace(first, actions=first.actions[:3]), restart_step=3)  # ended early
    with pytest.raises(ValueError, match="needs a later attempt and the first attempt"):
        plan(attempt=0, branch_of=first, restart_step=2)


def test_branches_are_planned_until_one_solves_each_step_counted_once(tmp_path):
    run = Run(TASK, TINY, 0, STEPS, attempts=3, restart_tail=TAIL)
    [episode] = plan_episodes([run], tmp_path, threads=1, progress=False)
    assert len(episode.demos) == 3 and not episode.solved  # a 20-rollout plan of 5 steps solves nothing
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == [
        f"{TASK}_{TINY.name}_seed0.npz",
        f"{TASK}_{TINY.name}_seed0_from3_attempt1.npz",
        f"{TASK}_{TINY.name}_seed0_from3_attempt2.npz",
    ]
    first, *branches = episode.demos
    assert all(b.config["restart_step"] == 3 for b in branches)
    per_step = [first.plan_sim_steps, *(b.plan_sim_steps[3:] for b in branches)]
    assert (
        episode.sim_steps == sum(sum(steps) for steps in per_step) < sum(sum(d.plan_sim_steps) for d in episode.demos)
    )
    assert [sum(d.rewards) for d in read_attempts(run, tmp_path).demos] == [sum(d.rewards) for d in episode.demos]


@pytest.mark.parametrize("tail", [STEPS, -1, 2.5, True])
def test_a_branch_outside_the_episode_is_refused(tail):
    with pytest.raises(ValueError, match="restart_tail must be a whole number of steps inside the 5-step episode"):
        Run(TASK, TINY, 0, STEPS, attempts=2, restart_tail=tail)


def test_a_branch_without_later_attempts_is_refused():
    with pytest.raises(ValueError, match="restart_tail=2 branches later attempts, and this run allows none"):
        Run(TASK, TINY, 0, STEPS, restart_tail=2)


def test_a_branch_costs_its_share_of_an_attempt():
    assert Run(TASK, TINY, 0, 50, attempts=6, restart_tail=10).shares == 2.0
    assert Run(TASK, TINY, 0, 50, attempts=4).shares == 4.0
    assert Run(TASK, TINY, 0, 75, attempts=4, restart_tail=15).shares == pytest.approx(1.6)


def test_a_method_with_branch_restarts_shares_the_first_attempts_file():
    from dexterity.experiments.frontier import frontier_runs, line_label

    [(single, _, _)] = frontier_runs([TASK], ["icem"], [0.5e6], [3])
    [(branched, _, _)] = frontier_runs([TASK], ["icem+attempts=6+restart_tail=10"], [1e6], [3])
    assert branched.config == single.config and branched.config.name == "icem@0.5M"
    assert (branched.attempts, branched.restart_tail) == (6, 10)
    assert branched.attempt_runs()[0] == single
    assert branched.attempt_runs()[1].path("out").name == f"{TASK}_icem@0.5M_seed3_from40_attempt1.npz"
    assert line_label("icem+attempts=6+restart_tail=10") == "icem, restarts of the last 10 steps"
    # per 50 steps, a 75-step task's first attempt is its run without restarts, as whole restarts' are
    [(long_single, _, _)] = frontier_runs(["HandManipulatePenFullPaper-v0"], ["icem"], [0.5e6], [0], per_50_steps=True)
    [(long, _, budget)] = frontier_runs(
        ["HandManipulatePenFullPaper-v0"], ["icem+attempts=6+restart_tail=10"], [1e6], [0], per_50_steps=True
    )
    assert long.config == long_single.config and long.config.name == "icem@0.75M" and budget == 1.5e6
    assert long.attempt_runs()[1].restart_step == 65
    assert line_label("icem+attempts=2") == "icem, restarts"


def test_a_folders_summary_reads_branch_files_as_their_runs(tmp_path):
    from dexterity.experiments.frontier import run_frontier, summarise_folder

    method = "quick+attempts=2+horizon=2+restart_tail=2"
    [point] = run_frontier(tmp_path, [TASK], [method], [3000], [0], progress=False)  # 50 steps, branch at 48
    first, branch = sorted(tmp_path.glob("*.npz"))
    assert branch.name.endswith("_seed0_from48_attempt1.npz")
    cost = sum(load_demonstration(first).plan_sim_steps) + sum(load_demonstration(branch).plan_sim_steps[48:])
    assert point.sim_steps == [cost] and point.attempts == [2]
    again, left_out = summarise_folder(tmp_path)
    assert [(p.method, p.sim_steps) for p in again][0] == (method, [cost]) and left_out == {}


def test_the_plan_command_plans_branches_and_evaluate_counts_the_episode_once(tmp_path, capsys):
    from dexterity.cli import main

    tiny = ["--set", "horizon=2", "--set", "iterations=1", "--set", "population=20", "--set", "elite_frac=0.1"]
    main(["plan", TASK, *tiny, "--episode-steps", str(STEPS), "--attempts", "2", "--restart-tail", str(TAIL),
          "--out", str(tmp_path), "--threads", "1", "--no-progress"])  # fmt: skip
    assert "(attempt 2 of at most 2," in capsys.readouterr().out
    assert len(list(tmp_path.glob("*_seed0_from3_attempt1.npz"))) == 1
    main(["evaluate", str(tmp_path)])
    header, _, row = capsys.readouterr().out.strip().splitlines()[-3:]
    assert header.split()[-1] == "attempts" and row.split()[-1] == "2" and " 0/1 " in row
    with pytest.raises(SystemExit):
        main(["plan", TASK, "--attempts", "2", "--restart-tail", "50", "--out", str(tmp_path)])
    assert "restart_tail must be a whole number of steps inside the 50-step episode" in capsys.readouterr().err
