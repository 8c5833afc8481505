"""Random restarts: later attempts at an episode plan the same reset with another random stream."""

import numpy as np
import pytest

from dexterity.data.demonstration import DemonstrationError
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode
from dexterity.planning.runs import Run, run_path

TINY = preset("quick", horizon=2, iterations=1, population=20, elite_frac=0.1)
STEPS = 3


def plan(attempt=None, checkpoint=None, steps=STEPS):
    extra = {} if attempt is None else {"attempt": attempt}
    return plan_episode("EggHandOver-v0", TINY, 0, steps, checkpoint, nthread=1, progress=False, **extra)


def test_attempt_zero_is_the_episode_as_planned_before():
    default, zero = plan(), plan(attempt=0)
    assert np.array_equal(default.actions, zero.actions)
    assert "attempt" not in zero.config  # files of attempt 0 read as they always have


def test_a_later_attempt_starts_from_the_same_reset_with_another_stream():
    first, second = plan(attempt=0), plan(attempt=1)
    assert np.array_equal(first.initial_state, second.initial_state)
    assert np.array_equal(first.goal, second.goal)
    assert not np.allclose(first.actions[0], second.actions[0])
    assert second.config["attempt"] == 1
    assert np.array_equal(plan(attempt=1).actions, second.actions)  # deterministic


def test_a_checkpoint_of_one_attempt_does_not_resume_another(tmp_path):
    path = tmp_path / "run.npz"
    plan(attempt=1, checkpoint=path, steps=2)
    with pytest.raises(DemonstrationError, match="another planner configuration"):
        plan(attempt=0, checkpoint=path, steps=2)
    with pytest.raises(ValueError, match="attempt must be non-negative"):
        plan(attempt=-1)


def test_later_attempts_own_files_beside_the_first():
    assert run_path("out", "EggHandOver-v0", "icem@0.5M", 3).name == "EggHandOver-v0_icem@0.5M_seed3.npz"
    second = Run("EggHandOver-v0", TINY, 3, attempt=2)
    assert second.path("out").name == f"EggHandOver-v0_{TINY.name}_seed3_attempt2.npz"


def test_unsolved_episodes_are_planned_again_up_to_the_limit_every_attempts_steps_counted(tmp_path):
    from dexterity.planning.runs import plan_episodes, read_attempts

    run = Run("EggHandOver-v0", TINY, 0, STEPS, attempts=3)
    [episode] = plan_episodes([run], tmp_path, threads=1, progress=False)
    assert len(episode.demos) == 3 and not episode.solved  # a 20-rollout plan of 3 steps solves nothing
    assert [d.config.get("attempt", 0) for d in episode.demos] == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == [
        f"EggHandOver-v0_{TINY.name}_seed0.npz",
        f"EggHandOver-v0_{TINY.name}_seed0_attempt1.npz",
        f"EggHandOver-v0_{TINY.name}_seed0_attempt2.npz",
    ]
    returns = [sum(d.rewards) for d in episode.demos]
    assert sum(episode.chosen.rewards) == max(returns)
    assert episode.sim_steps == sum(sum(d.plan_sim_steps) for d in episode.demos) > sum(episode.chosen.plan_sim_steps)
    # attempt 0 is the run planned without restarts
    assert np.array_equal(episode.demos[0].actions, plan(attempt=0).actions)
    again = read_attempts(run, tmp_path)
    assert [sum(d.rewards) for d in again.demos] == returns
    (tmp_path / f"EggHandOver-v0_{TINY.name}_seed0_attempt2.npz").unlink()
    assert read_attempts(run, tmp_path) is None  # an attempt still owed


def test_restarts_stop_at_the_first_attempt_that_solves(tmp_path, monkeypatch):
    from dexterity.data.demonstration import Demonstration
    from dexterity.planning import runs

    planned = []

    def episode(
        env_id, config, seed, episode_steps, checkpoint, nthread, progress, attempt, branch_of, restart_step, experience
    ):
        planned.append(attempt)
        demo = Demonstration(env_id, seed, np.zeros(1), np.zeros(0), np.array([1, 1, 1, 3]))
        demo.record([0.0], [0.0], reward=attempt, success=attempt == 1, best_scores=[0.0], seconds=1.0, sim_steps=10)
        return demo

    monkeypatch.setattr(runs, "plan_episode", episode)
    result = runs.plan_attempts(Run("EggHandOver-v0", TINY, 0, 1, attempts=4), tmp_path)
    assert planned == [0, 1] and result.solved and result.chosen.rewards == [1.0]
    assert result.sim_steps == 20 and result.seconds == 2.0


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"attempts": 0}, "attempts >= 1"), ({"attempt": -1}, "attempt >= 0"), ({"attempt": 1, "attempts": 2}, "begin")],
)
def test_impossible_restarts_are_refused(fields, message):
    with pytest.raises(ValueError, match=message):
        Run("EggHandOver-v0", TINY, 0, **fields)


def test_a_method_with_restarts_divides_its_budget_and_shares_the_single_attempts_files():
    from dexterity.experiments.frontier import frontier_runs

    [(single, _, _)] = frontier_runs(["EggHandOver-v0"], ["icem"], [0.5e6], [3])
    [(restarted, method, budget)] = frontier_runs(["EggHandOver-v0"], ["icem+attempts=4"], [2e6], [3])
    assert (method, budget, restarted.attempts) == ("icem+attempts=4", 2e6, 4)
    assert restarted.config == single.config and restarted.config.name == "icem@0.5M"
    assert restarted.attempt_runs()[0] == single
    with pytest.raises(ValueError, match="attempts must be a whole number"):
        frontier_runs(["EggHandOver-v0"], ["icem+attempts=0.5"], [2e6], [3])


def test_a_folders_summary_keeps_its_restart_points(tmp_path):
    from dexterity.data.demonstration import load_demonstration
    from dexterity.experiments.frontier import run_frontier, summarise_folder

    method = "quick+attempts=2+horizon=2"
    [point] = run_frontier(tmp_path, ["EggHandOver-v0"], [method], [3000], [0], progress=False)
    assert (point.method, point.budget, point.solved, point.attempts) == (method, 3000, [False], [2])
    files = sorted(tmp_path.glob("*.npz"))
    assert [p.name for p in files] == ["EggHandOver-v0_quick+horizon=2@0.0015M_seed0.npz",
                                       "EggHandOver-v0_quick+horizon=2@0.0015M_seed0_attempt1.npz"]  # fmt: skip
    steps = [int(sum(load_demonstration(p).plan_sim_steps)) for p in files]
    assert point.sim_steps == [sum(steps)]
    again, left_out = summarise_folder(tmp_path)
    assert [(p.method, p.budget, p.sim_steps) for p in again] == [
        ("quick+attempts=2+horizon=2", 3000, [sum(steps)]),  # named by the summary, rebuilt from its files
        ("quick+horizon=2", 1500, [steps[0]]),  # attempt 0 alone: the run without restarts
    ]
    assert left_out == {}  # the later attempt's file is its run's, not a stranger's


def test_the_plan_and_evaluate_commands_count_an_episode_once_at_the_cost_of_all_its_attempts(tmp_path, capsys):
    from dexterity.cli import main

    tiny = ["--set", "horizon=2", "--set", "iterations=1", "--set", "population=20", "--set", "elite_frac=0.1"]
    main(["plan", "EggHandOver-v0", *tiny, "--episode-steps", "3", "--attempts", "2", "--out", str(tmp_path),
          "--threads", "1", "--no-progress"])  # fmt: skip
    planned = capsys.readouterr().out
    assert "(attempt 2 of at most 2," in planned
    assert len(list(tmp_path.glob("*_seed0_attempt1.npz"))) == 1
    main(["evaluate", str(tmp_path)])
    evaluated = capsys.readouterr().out
    for table in (planned, evaluated):
        header, _, row = table.strip().splitlines()[-3:]
        assert header.split()[-1] == "attempts" and row.split()[-1] == "2"
        assert " 0/1 " in row  # one episode, not two
    with pytest.raises(SystemExit):
        main(["plan", "EggHandOver-v0", "--attempts", "0", "--out", str(tmp_path)])
    assert "expected a positive whole number, got '0'" in capsys.readouterr().err


def test_a_later_attempt_joins_its_first_and_nothing_else_is_merged():
    from dexterity.data.demonstration import Demonstration
    from dexterity.evaluation import episodes_of, summarise

    def demo(seed, attempt, solved, reward, name="icem@0.5M"):
        config = {"method": "topdm", "name": name, **({"attempt": attempt} if attempt else {})}
        made = Demonstration("EggHandOver-v0", seed, np.zeros(1), np.zeros(0), np.array([1, 1, 1, 3]), config=config)
        made.record([0.0], [0.0], reward, solved, [0.0], 1.0, 100)
        return made

    demos = [demo(0, 1, True, 2.0), demo(0, 0, False, 1.0), demo(1, 0, False, 3.0), demo(1, 0, False, 3.0),
             demo(2, 1, False, 4.0), demo(0, 0, False, 5.0, name="other")]  # fmt: skip
    episodes = episodes_of(demos)
    assert [(e.chosen.seed, len(e.demos), e.solved) for e in episodes] == [
        (0, 2, True),
        (1, 1, False),
        (1, 1, False),
        (0, 1, False),
        (2, 1, False),
    ]  # two copies of one file stay two episodes; a later attempt without its first is one of its own
    assert episodes[0].sim_steps == 200 and episodes[0].chosen.rewards == [2.0]
    [row, other] = summarise(demos)
    assert (row.episodes, row.solved, row.attempts, row.mean_sim_steps) == (4, 1, 5, 125.0)
    assert other.attempts == 0  # no restarts in that method: no column value


def test_points_say_how_many_attempts_each_seed_took_and_older_summaries_read_as_one_each(tmp_path):
    import json

    from dexterity.experiments.frontier import Point, markdown_points, merged_points, read_points, write_summary

    point = Point("EggHandOver-v0", "icem+attempts=4", 2e6, [0, 1], [True, True], [25.0, 20.0],
                  [470_000, 940_000], [600.0, 1200.0], attempts=[1, 2])  # fmt: skip
    assert "0: 25.0✓, 1: 20.0✓ (2 attempts)" in markdown_points([point])
    old = Point("EggHandOver-v0", "icem", 0.5e6, [0], [True], [25.0], [470_000], [600.0], [{}])
    write_summary(tmp_path, [old])
    rows = json.loads((tmp_path / "summary.json").read_text())
    for row in rows["rows"]:
        del row["attempts"]  # as summaries written before restarts are
    (tmp_path / "summary.json").write_text(json.dumps(rows))
    [read] = read_points(tmp_path)
    assert read.attempts == [1]
    more = Point("EggHandOver-v0", "icem", 0.5e6, [1], [False], [3.0], [480_000], [610.0], [{}])
    assert merged_points([read], [more])[0].attempts == [1, 1]


def test_the_figure_draws_one_line_through_a_methods_restart_limits():
    from dexterity.experiments.frontier import line_label

    assert line_label("icem") == "icem" and line_label("icem+attempts=1") == "icem+attempts=1"
    assert line_label("icem+attempts=2") == line_label("icem+attempts=4") == "icem, restarts"
    assert line_label("icem+attempts=3+shrink_horizon=True") == "icem+shrink_horizon=True, restarts"
