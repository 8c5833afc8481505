"""The compute-vs-success frontier at a tiny budget: every point planned once, summarised, drawn."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexterity.experiments.frontier import (
    GENERALISATION_TASKS,
    Point,
    featured_lines,
    featured_table,
    format_points,
    frontier_runs,
    goal_palm_heights,
    hold_steadiness,
    markdown_points,
    phase_costs,
    run_frontier,
    wilson_interval,
)
from dexterity.planning import planner as planner_module


def test_runs_are_scaled_to_each_budget_and_named_after_it():
    runs = frontier_runs(["EggHandOver-v0"], ["quick", "paper"], [0.25e6, 1e6], [0, 1])
    assert [(run.config.name, run.seed) for run, _, _ in runs] == [
        ("quick@0.25M", 0), ("quick@0.25M", 1), ("paper@0.25M", 0), ("paper@0.25M", 1),
        ("quick@1M", 0), ("quick@1M", 1), ("paper@1M", 0), ("paper@1M", 1),
    ]  # fmt: skip
    for run, _, budget in runs:
        assert abs(run.config.nominal_sim_steps(50) - budget) < 0.05 * budget


def test_a_stopped_confirmation_has_planned_the_same_seeds_on_every_task():
    runs = frontier_runs(["EggHandOver-v0", "PenHandOver-v0"], ["icem"], [0.5e6], [3, 4, 5])
    assert [(run.env_id, run.seed) for run, _, _ in runs] == [
        ("EggHandOver-v0", 3), ("PenHandOver-v0", 3),
        ("EggHandOver-v0", 4), ("PenHandOver-v0", 4),
        ("EggHandOver-v0", 5), ("PenHandOver-v0", 5),
    ]  # fmt: skip
    for run, _, budget in runs:
        assert abs(run.config.nominal_sim_steps(50) - budget) < 0.05 * budget


def test_budgets_per_50_steps_keep_the_population_per_step_on_longer_episodes():
    """The goal's budgets are per 50-step episode: the 75-step in-hand tasks get 1.5 times as many
    steps per episode and so the same population per step as the hand-overs, not two thirds of it."""
    runs = frontier_runs(GENERALISATION_TASKS, ["icem"], [0.5e6], [0], per_50_steps=True)
    by_task = {run.env_id: (run, budget) for run, _, budget in runs}
    assert {run.steps for run, _ in by_task.values()} == {50, 75}
    for run, budget in by_task.values():
        assert budget == 0.5e6 * run.steps / 50
        assert abs(run.config.nominal_sim_steps(run.steps) - budget) < 0.05 * budget
        assert run.config.population == by_task["BlockHandOver-v0"][0].config.population
    assert by_task["HandManipulatePenFullPaper-v0"][0].config.name == "icem@0.75M"
    thinner = {run.env_id: run for run, _, _ in frontier_runs(GENERALISATION_TASKS, ["icem"], [0.5e6], [0])}
    assert thinner["HandManipulatePenFullPaper-v0"].config.population < thinner["BlockHandOver-v0"].config.population


def test_frontier_end_to_end_resumes_without_replanning(tmp_path, monkeypatch):
    arguments = dict(
        tasks=["EggHandOver-v0"],
        methods=["quick", "spline+knots=2+interpolation=linear"],
        budgets=[300, 600],
        seeds=[0],
        progress=False,
        overrides={"horizon": 2},
        episode_steps=2,
    )
    points = run_frontier(tmp_path, **arguments)
    spline = "spline+knots=2+interpolation=linear"
    assert [(p.method, p.budget) for p in points] == [("quick", 300), ("quick", 600), (spline, 300), (spline, 600)]
    assert all(p.sim_steps[0] > 0 and len(p.returns) == 1 for p in points)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [row["authors_success_rate"] for row in summary["rows"]] == [53 / 54] * 4  # the spec's table
    assert (tmp_path / "frontier.png").stat().st_size > 0
    assert "spline+knots=2+interpolation=linear" in format_points(points)
    # two steps never bring the egg from hand to hand: every episode ends never having arrived
    assert [line.split()[-1] for line in format_points(points).splitlines()[-4:]] == ["0/0/0/0/1"] * 4

    def must_not_plan(*args, **kwargs):
        raise AssertionError("a finished run was planned again")

    monkeypatch.setattr(planner_module.Planner, "plan", must_not_plan)
    again = run_frontier(tmp_path, **arguments)
    assert [(p.returns, p.sim_steps, p.seconds) for p in again] == [(p.returns, p.sim_steps, p.seconds) for p in points]
    # summarising only: a budget never planned is left out, nothing is planned
    finished = run_frontier(tmp_path, **{**arguments, "budgets": [300, 600, 900]}, plan=False)
    assert [(p.method, p.budget) for p in finished] == [(p.method, p.budget) for p in points]


def test_phases_split_an_episodes_cost_at_arrival_and_first_success():
    from pathlib import Path

    from dexterity.data.demonstration import load_demonstration
    from dexterity.experiments.frontier import phase_costs

    # session 1's quick episode: first success at step 23 (README), 792,000 simulated steps in all
    demo = load_demonstration(Path(__file__).parents[1] / "results/topdm-quick-egg/EggHandOver-v0_quick_seed0.npz")
    phases = phase_costs(demo)
    assert phases["first_success_at_step"] == 23
    assert phases["arrived_at_step"] <= 23
    assert phases["transfer"] + phases["precision"] + phases["holding"] == 792_000
    assert phases["holding"] == sum(demo.plan_sim_steps[23:])


def test_the_rotation_at_arrival_is_the_specs_angle_at_the_first_step_within_5_cm(scdm_data):
    import dataclasses

    import mujoco
    import numpy as np

    from dexterity.data.convert import read_any_demonstration
    from dexterity.experiments.frontier import _task, phase_costs
    from dexterity.sim.state import state_slices

    # one of the authors' published EggHandOver trajectories, a reference this code did not make
    demo = read_any_demonstration(scdm_data / "prerun/EggHandOver-v0/success_1.npz")
    model = _task("EggHandOver-v0").model
    address = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "object:joint")]
    pose = np.asarray(demo.states)[:, state_slices(model)["qpos"]][:, address : address + 7]
    position = np.linalg.norm(pose[:, :3] - demo.goal[:3], axis=1)
    # the spec: d_rot = 2 arccos(clip(w(q_a conj(q_g)))), and w of that product is the dot product
    angle = 2 * np.arccos(np.clip(pose[:, 3:] @ demo.goal[3:], -1, 1))
    arrival = int(np.flatnonzero(position < 0.05)[0])
    phases = phase_costs(demo)
    assert phases["arrived_at_step"] == arrival
    assert phases["rotation_at_arrival"] == pytest.approx(angle[arrival], abs=1e-9)
    assert phases["best_rotation_after_arrival"] == pytest.approx(angle[arrival:].min(), abs=1e-9)
    assert phases["best_rotation_after_arrival"] < 0.1  # a success: it was turned to its goal
    assert phases["steps_in_position"] == int(np.sum(position[arrival:] < 0.01))

    # the same states against a goal a metre above the hands: the object never arrives
    unreachable = dataclasses.replace(demo, goal=demo.goal + np.array([0, 0, 1.0, 0, 0, 0, 0]))
    never = phase_costs(unreachable)
    assert never["arrived_at_step"] is None
    assert never["rotation_at_arrival"] is None and never["best_rotation_after_arrival"] is None
    assert never["steps_in_position"] is None
    assert never["outcome"] == "never arrived"


@pytest.mark.parametrize(
    ("path", "metres", "radians", "outcome"),
    [
        # the authors' trajectories, their last step by the spec's d_pos and d_rot (hand-computed)
        ("EggHandOver-v0/success_1", None, None, "solved"),
        ("EggHandOver-v0/failure_1", 0.0068, 0.110, "turning"),  # in its 1 cm, 0.01 rad short
        ("HandManipulatePenFull-v0/failure_14", 0.0280, 0.022, "placing"),  # turned, 2.8 cm away
        ("HandManipulatePenFull-v0/failure_16", 0.4174, 1.328, "dropped"),
    ],
)
def test_an_episode_ends_in_the_phase_its_last_step_is_in(scdm_data, path, metres, radians, outcome):
    import mujoco
    import numpy as np

    from dexterity.data.convert import read_any_demonstration
    from dexterity.experiments.frontier import _task, phase_costs
    from dexterity.sim.state import state_slices

    demo = read_any_demonstration(scdm_data / "prerun" / f"{path}.npz")
    if metres is not None:
        model = _task(demo.env_id).model
        address = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "object:joint")]
        pose = np.asarray(demo.states)[-1, state_slices(model)["qpos"]][address : address + 7]
        assert np.linalg.norm(pose[:3] - demo.goal[:3]) == pytest.approx(metres, abs=1e-4)
        assert 2 * np.arccos(np.clip(pose[3:] @ demo.goal[3:], -1, 1)) == pytest.approx(radians, abs=1e-3)
        phases = phase_costs(demo)
        # the tilt is the angle between the object's z axis and the goal's (MuJoCo rotates them), and
        # a tilt after a twist compose to the whole rotation: cos(d/2) = cos(twist/2) cos(tilt/2)
        axes = [np.zeros(3), np.zeros(3)]
        for axis, q in zip(axes, (pose[3:], demo.goal[3:7])):
            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), q)
        assert phases["tilt_at_end"] == pytest.approx(np.arccos(np.clip(axes[0] @ axes[1], -1, 1)), abs=1e-9)
        composed = np.cos(phases["twist_at_end"] / 2) * np.cos(phases["tilt_at_end"] / 2)
        assert composed == pytest.approx(np.cos(radians / 2), abs=1e-3)
    assert phase_costs(demo)["outcome"] == outcome


def test_wilson_interval_matches_the_hand_computed_bounds():
    # z = 1.96: 7/10 -> (0.3968, 0.8922); 0/3 -> (0, 0.5615); 10/10 -> (0.7225, 1)
    assert wilson_interval(7, 10) == pytest.approx((0.3968, 0.8922), abs=1e-4)
    assert wilson_interval(0, 3) == pytest.approx((0.0, 0.5615), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    with pytest.raises(ValueError, match="at least one trial"):
        wilson_interval(0, 0)


@pytest.mark.parametrize(
    ("env_id", "solved", "mean_return", "expected"),
    [
        ("EggHandOver-v0", 9, 21.3, True),  # authors 53/54 = 98.1% and 26.6: needs >= 88.1% and >= 21.28
        ("EggHandOver-v0", 8, 30.0, False),  # 80% is more than 10 points below
        ("EggHandOver-v0", 10, 21.2, False),  # below 80% of their return
        ("PenSpin-v0", 10, 99.0, None),  # nothing published to compare with
    ],
)
def test_the_goal_is_the_authors_rate_within_ten_points_and_four_fifths_of_their_return(
    env_id, solved, mean_return, expected
):
    point = Point(env_id, "icem", 0.5e6, list(range(10)), [True] * solved + [False] * (10 - solved),
                  [mean_return] * 10, [1] * 10, [1.0] * 10)  # fmt: skip
    assert point.meets_goal() is expected


def test_phase_timing_counts_the_authors_egg_hand_overs_as_the_data_readme_does(scdm_data, capsys, load_script):
    script = load_script("phase_timing")
    assert script.main([str(scdm_data / "prerun" / "EggHandOver-v0")]) == 0
    row = capsys.readouterr().out.splitlines()[1].split()
    # 54 files: success_1..53 and failure_1, which "does reach success at earlier steps" (data README)
    assert row[1:4] == ["54", "54", "54"]
    assert row[-5] == "-"  # the authors' files record no simulated steps per control step
    # ends: 53 solved at the last step; failure_1 is in position at the end, not turned (below), and
    # the last column splits its rotation left into twist and tilt
    assert row[-4] == "53/1/0/0/0" and row[-2:] == ["of", "1"]


def test_phase_timing_splits_the_simulated_steps_at_arrival_and_first_success(capsys, load_script):
    from pathlib import Path

    import numpy as np

    from dexterity.data.demonstration import load_demonstration

    script = load_script("phase_timing")
    # session 1's quick episode: first success at step 23
    path = Path(__file__).resolve().parents[1] / "results/topdm-quick-egg/EggHandOver-v0_quick_seed0.npz"
    assert script.main([str(path)]) == 0
    shares = capsys.readouterr().out.splitlines()[1].split()[-3]  # then how it ends, and "-": it ends solved
    demo = load_demonstration(path)
    steps = np.asarray(demo.plan_sim_steps, dtype=float)
    arrival = script.phase_costs(demo)["arrived_at_step"]  # tested against the spec above
    expected = [steps[:arrival].sum(), steps[arrival:23].sum(), steps[23:].sum()]
    assert shares == "/".join(f"{100 * s / steps.sum():.0f}" for s in expected)


def test_phase_timing_reads_the_episodes_a_glob_matches_and_not_the_lock_files_beside_them(
    tmp_path, capsys, load_script
):
    import shutil
    from pathlib import Path

    source = Path(__file__).resolve().parents[1] / "results/topdm-quick-egg/EggHandOver-v0_quick_seed0.npz"
    shutil.copy(source, tmp_path / source.name)
    (tmp_path / "EggHandOver-v0_quick_seed1.npz.lock").write_text("pid 1\nhost elsewhere\n")  # a run going on
    assert load_script("phase_timing").main([str(tmp_path / "EggHandOver-v0_quick*")]) == 0
    assert capsys.readouterr().out.splitlines()[1].split()[1:4] == ["1", "1", "1"]  # one episode, arrived, solved


def test_summarising_a_folder_without_finished_runs_says_so(tmp_path):
    with pytest.raises(ValueError, match="no finished run"):
        run_frontier(tmp_path, tasks=["EggHandOver-v0"], methods=["quick"], budgets=[1e5], seeds=[0], plan=False)


def test_a_folders_summary_keeps_the_points_of_earlier_calls(tmp_path):
    tiny = dict(tasks=["EggHandOver-v0"], seeds=[0], progress=False, overrides={"horizon": 2}, episode_steps=2)
    run_frontier(tmp_path, methods=["quick"], budgets=[300], **tiny)
    run_frontier(tmp_path, methods=["paper"], budgets=[300], **tiny)  # a screen beside the first
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert [(r["method"], r["seeds"]) for r in rows] == [("paper", [0]), ("quick", [0])]
    # more seeds of a point replace it, not add a second
    run_frontier(tmp_path, methods=["quick"], budgets=[300], **{**tiny, "seeds": [0, 1]})
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert [(r["method"], r["seeds"]) for r in rows] == [("paper", [0]), ("quick", [0, 1])]


def test_a_summary_that_is_not_the_frontiers_is_named(tmp_path):
    (tmp_path / "summary.json").write_text('{"experiment": "gym-tasks", "results": []}')
    with pytest.raises(ValueError, match="is not a frontier summary"):
        run_frontier(tmp_path, tasks=["EggHandOver-v0"], methods=["quick"], budgets=[300], seeds=[0],
                     progress=False, overrides={"horizon": 2}, episode_steps=2)  # fmt: skip


@pytest.mark.parametrize(
    ("env_id", "sim_steps", "expected"),
    [
        ("EggHandOver-v0", 2.0e6, True),  # at the goal's 2M per 50-step episode
        ("EggHandOver-v0", 2.1e6, False),  # the authors' rate and return, but past the budget
        ("HandManipulatePenFullPaper-v0", 2.9e6, True),  # 75-step episodes: 3M
        ("HandManipulatePenFullPaper-v0", 3.1e6, False),
    ],
)
def test_the_goal_holds_only_within_two_million_steps_per_fifty_control_steps(env_id, sim_steps, expected):
    from dexterity.experiments.reference import AUTHORS

    reference = AUTHORS[env_id]
    point = Point(env_id, "paper", 2e6, list(range(10)), [True] * 10, [reference.mean_return] * 10,
                  [int(sim_steps)] * 10, [1.0] * 10)  # fmt: skip
    assert point.meets_goal() is expected


def test_the_goal_is_not_judged_from_fewer_than_ten_seeds():
    # one solved EggHandOver seed at the authors' return would pass every other test of the goal
    one = Point("EggHandOver-v0", "adaptive", 0.5e6, [0], [True], [26.6], [1], [1.0])
    assert one.meets_goal() is None
    assert "-" in format_points([one]).splitlines()[-1].split()


def test_the_markdown_table_lists_every_seed_and_the_share_of_the_authors_return():
    # EggHandOver: the authors solve 53 of 54 (98%) with a mean return of 26.6
    point = Point("EggHandOver-v0", "icem+log_reward_weight=0.1", 0.5e6, [3, 4], [False, True], [17.0, 29.1],
                  [400_000, 480_000], [540.0, 720.0])  # fmt: skip
    header, rule, row = markdown_points([point]).splitlines()
    assert header.count("|") == rule.count("|") == row.count("|") == 11
    assert row.split(" | ")[1:] == [
        "`icem+log_reward_weight=0.1`", "0.5M", "1/2", "9%-91%", "23.1 (87%)", "3: 17.0, 4: 29.1✓", "10", "0.44",
        "98%, 26.6 |",
    ]  # fmt: skip
    assert row.startswith("| EggHandOver |")


def test_a_summary_keeps_the_seeds_of_earlier_calls_when_a_call_plans_other_seeds():
    from dexterity.experiments.frontier import merged_points

    def point(seeds, returns, method="icem"):
        n = len(seeds)
        return Point("EggHandOver-v0", method, 1e6, seeds, [r > 20 for r in returns], returns, [10] * n, [1.0] * n,
                     [{"transfer": float(s)} for s in seeds])  # fmt: skip

    earlier = [point([0, 1], [18.0, 5.0]), point([0], [3.0], method="quick")]
    (icem, quick) = merged_points(earlier, [point([2, 1], [25.0, 31.0])])
    assert icem.seeds == [0, 1, 2]
    assert icem.returns == [18.0, 31.0, 25.0]  # seed 1 replanned: the newer run's
    assert icem.solved == [False, True, True] and icem.phases == [{"transfer": s} for s in (0.0, 1.0, 2.0)]
    assert (quick.seeds, quick.returns) == ([0], [3.0])  # a point the call did not touch is kept


def test_the_script_plans_the_generalisation_tasks_with_budgets_per_50_steps(monkeypatch, load_script):
    script = load_script("frontier_experiment")
    asked = {}

    def fake_run_frontier(out, tasks, methods, budgets, seeds, threads, ray, plan, per_50_steps):
        asked.update(tasks=list(tasks), seeds=list(seeds), per_50_steps=per_50_steps, plan=plan)
        return []

    monkeypatch.setattr(script, "run_frontier", fake_run_frontier)
    argv = ["--results", "unused", "--methods", "icem", "--budgets", "5e5", "--seeds", "3"]
    assert script.main([*argv, "--generalisation"]) == 0
    assert asked == dict(tasks=list(GENERALISATION_TASKS), seeds=[0, 1, 2], per_50_steps=True, plan=True)
    assert script.main(argv) == 0
    assert asked["tasks"] == ["EggHandOver-v0", "PenHandOver-v0", "EggCatchUnderarm-v0"]
    assert asked["per_50_steps"] is False
    with pytest.raises(SystemExit):  # the suite names its own tasks: asking for others too is a mistake
        script.main([*argv, "--generalisation", "--tasks", "EggHandOver-v0"])


def test_phase_timing_traces_an_episode_step_by_step(scdm_data, capsys, load_script):
    script = load_script("phase_timing")
    assert script.main(["--steps", str(scdm_data / "prerun/EggHandOver-v0/failure_1.npz")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "solved False" in lines[0]
    steps = [line.split() for line in lines[2:]]
    assert [int(row[0]) for row in steps] == list(range(50))
    # the last step as hand-computed from the spec above: 0.68 cm from the goal, 0.58 of them above
    # it (the file's qpos, object position at indices 48-50, minus its goal), and 0.11 rad
    assert steps[-1][1:4] == ["0.7", "+0.6", "0.11"]
    # the authors' N_i 40 schedule: about 2.5 N_i = 100 iterations at the first step (spec)
    assert steps[0][-2] == "100"


CATCH_FILE = "results/frontier/EggCatchUnderarm-v0_icem+horizon=20@2M_seed0.npz"


def test_the_goals_palm_is_the_hand_the_spec_passes_the_object_to(scdm_data):
    from pathlib import Path

    from dexterity.data.convert import read_any_demonstration
    from dexterity.data.demonstration import load_demonstration

    # spec scenes: the hand-over's object starts on hand 1, the underarm catch's on hand 2
    hand_over = read_any_demonstration(scdm_data / "prerun/EggHandOver-v0/success_1.npz")
    heights, palm = goal_palm_heights(hand_over)
    assert palm == "robot0:palm_2" and heights.shape == (50,)
    catch = load_demonstration(Path(__file__).resolve().parents[1] / CATCH_FILE)
    assert goal_palm_heights(catch)[1] == "robot0:palm"
    # hand-over hands are fixed: the palm's height moves by rounding alone, too little to correlate with
    held = hold_steadiness(hand_over)
    assert held["palm_height_change"] < 1e-6 and held["correlation"] is None
    arrival = phase_costs(hand_over)["arrived_at_step"]  # success_1 keeps the egg near its goal from then on
    actions = np.asarray(hand_over.actions)
    by_hand = [sum((actions[t + 1, i] - actions[t, i]) ** 2 for i in range(40)) for t in range(arrival, 49)]
    assert held["action_change"] == pytest.approx(np.median(by_hand))


def test_a_hold_frozen_at_arrival_is_perfectly_steady():
    import dataclasses
    from pathlib import Path

    from dexterity.data.demonstration import load_demonstration

    catch = load_demonstration(Path(__file__).resolve().parents[1] / CATCH_FILE)
    moving = hold_steadiness(catch)
    assert moving["palm_height_change"] > 0.005 and moving["object_height_change"] > 0.005  # ~1 cm a step
    arrival = phase_costs(catch)["arrived_at_step"]
    frozen = dataclasses.replace(
        catch,
        states=[*catch.states[:arrival], *[catch.states[arrival]] * (50 - arrival)],
        actions=[*catch.actions[:arrival], *[catch.actions[arrival]] * (50 - arrival)],
    )
    assert hold_steadiness(frozen) == {
        "object_height_change": 0.0,
        "palm_height_change": 0.0,
        "correlation": None,
        "action_change": 0.0,
    }
    never = dataclasses.replace(catch, states=[catch.initial_state] * 50)  # the egg never leaves the thrower
    assert hold_steadiness(never) is None
    # an egg dropped after two steps near the goal counts those two steps only, not the floor's stillness
    dropped = dataclasses.replace(catch, states=[*catch.states[: arrival + 3], *[catch.initial_state] * (47 - arrival)])
    assert hold_steadiness(dropped)["object_height_change"] > 0.005


def test_phase_timing_tells_how_steady_each_group_holds(scdm_data, capsys, load_script):
    script = load_script("phase_timing")
    assert script.main(["--steadiness", str(scdm_data / "prerun/EggHandOver-v0")]) == 0
    row = capsys.readouterr().out.splitlines()[1].split()
    assert row[1:3] == ["54", "54"] and row[-3] == "-"  # every file arrives; a fixed palm correlates with nothing


def test_a_run_that_an_interrupted_call_finished_joins_the_summary_of_the_next_call(tmp_path):
    import shutil
    from pathlib import Path

    # the call that planned this episode was stopped after it finished and before it summarised
    name = "PenHandOver-v0_icem+log_reward_weight=0.1@0.5M_seed1.npz"
    shutil.copy(Path(__file__).resolve().parents[1] / "results/frontier" / name, tmp_path / name)
    run_frontier(tmp_path, ["EggHandOver-v0"], ["quick"], [300], [0], progress=False, overrides={"horizon": 2},
                 episode_steps=2)  # fmt: skip
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert [(r["env_id"], r["method"], r["seeds"]) for r in rows] == [
        ("EggHandOver-v0", "quick", [0]),
        ("PenHandOver-v0", "icem+log_reward_weight=0.1", [1]),
    ]
    assert rows[1]["solved"] == [True] and round(rows[1]["returns"][0], 2) == 12.22  # as its log printed


def test_a_folder_is_summarised_afresh_from_its_files_naming_what_it_leaves_out(tmp_path, ctrl_c_at_step):
    import shutil
    from pathlib import Path

    from dexterity.experiments.frontier import frontier_runs, summarise_folder, write_summary
    from dexterity.planning.runs import plan_runs

    results = Path(__file__).resolve().parents[1] / "results/frontier"
    log = "PenHandOver-v0_icem+log_reward_weight=0.1@0.5M_seed{}.npz"
    finished = ["EggHandOver-v0_quick@0.25M_seed0.npz", log.format(0), log.format(1)]
    for name in [*finished, "EggHandOver-v0_lean@0.5M_seed0.npz"]:  # lean: the spline preset's name before
        shutil.copy(results / name, tmp_path / name)
    shutil.copy(results / finished[0], tmp_path / "notes.npz")
    [(stopped, _, _)] = frontier_runs(["EggHandOver-v0"], ["quick"], [2e4], [0])
    with ctrl_c_at_step(1):  # its checkpoint holds step 0 of 50
        plan_runs([stopped], tmp_path, 1, False)
    stale = Point("EggHandOver-v0", "paper", 1e6, [0], [False], [10.3], [1], [1.0])  # its file is gone
    write_summary(tmp_path, [stale])

    points, left_out = summarise_folder(tmp_path)
    assert [(p.env_id, p.method, p.budget, p.seeds) for p in points] == [
        ("EggHandOver-v0", "quick", 0.25e6, [0]),
        ("PenHandOver-v0", "icem+log_reward_weight=0.1", 0.5e6, [0, 1]),
    ]
    # the episodes' own outcomes, as their logs printed them when they finished
    assert points[0].solved == [False] and round(points[0].returns[0], 2) == 19.93
    assert points[1].solved == [True, True] and [round(r, 2) for r in points[1].returns] == [19.88, 12.22]
    assert left_out == {
        "unfinished": ["EggHandOver-v0_quick@0.02M_seed0.npz"],
        "not a frontier run": ["EggHandOver-v0_lean@0.5M_seed0.npz", "notes.npz"],
    }
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert [(r["method"], r["seeds"]) for r in rows] == [("quick", [0]), ("icem+log_reward_weight=0.1", [0, 1])]


def test_pose_profiles_of_published_eggs_follow_from_their_stored_states(scdm_data):
    """Against the data README's formula on the stored qpos (the egg's free joint is qpos 48:55),
    from the reset's state on; the stored reward of step t is then exp(-(20 d + r)) of state t + 1."""
    from dexterity.data.convert import convert_scdm
    from dexterity.experiments.profiles import pose_profiles, profile_label

    folder = scdm_data / "prerun" / "EggHandOver-v0"
    demos = [convert_scdm(folder / f"{name}.npz") for name in ("success_3", "success_21", "failure_1")]
    distance, rotation, skipped = pose_profiles(demos)
    assert skipped == 1 and distance.shape == (2, 51)  # success_21 has 75 steps (data README)
    record = np.load(folder / "success_3.npz")
    quat = record["qpos"][:, 51:55] / np.linalg.norm(record["qpos"][:, 51:55], axis=1, keepdims=True)
    goal = record["goal"]
    relative_w = quat @ (goal[3:] / np.linalg.norm(goal[3:]))  # the w of q * conj(q_goal)
    assert distance[0] == pytest.approx(np.linalg.norm(record["qpos"][:, 48:51] - goal[:3], axis=1), abs=1e-12)
    assert rotation[0] == pytest.approx(2 * np.arccos(np.clip(relative_w, -1, 1)), abs=1e-9)
    assert np.exp(-(20 * distance[0, 1:] + rotation[0, 1:])) == pytest.approx(record["rewards"], abs=1e-9)
    assert profile_label(demos) == "authors (published)"


def test_pose_profiles_refuse_no_episodes_and_mixed_tasks(scdm_data):
    from dexterity.data.convert import convert_scdm
    from dexterity.experiments.profiles import pose_profiles

    with pytest.raises(ValueError, match="no episodes"):
        pose_profiles([])
    egg = convert_scdm(scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz")
    pen = convert_scdm(scdm_data / "prerun" / "HandManipulatePenFull-v0" / "success_1.npz")
    with pytest.raises(ValueError, match="one task's episodes"):
        pose_profiles([egg, pen])


def test_phase_timing_plot_draws_the_groups(scdm_data, tmp_path, capsys, load_script):
    from pathlib import Path

    script = load_script("phase_timing")
    ours = Path(__file__).resolve().parents[1] / "results/topdm-quick-egg/EggHandOver-v0_quick_seed0.npz"
    figure = tmp_path / "profiles.png"
    authors = scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"
    assert script.main(["--plot", str(figure), str(authors), str(ours)]) == 0
    assert f"figure -> {figure}" in capsys.readouterr().out
    assert figure.stat().st_size > 10_000


def test_the_figure_draws_in_colour_the_baselines_and_the_lines_rated_on_enough_seeds():
    def point(method, seeds, env_id="EggHandOver-v0"):
        n = len(seeds)
        return Point(env_id, method, 0.5e6, seeds, [True] * n, [20.0] * n, [10] * n, [1.0] * n)

    ten, two = list(range(10)), [0, 1]
    points = [
        point("icem+lookahead=10", two),  # a screen: grey markers
        point("paper", [0]),  # a baseline, on one seed
        point("icem", two),
        point("icem", ten, "PenHandOver-v0"),  # rated on one task is rated on all
        point("icem+attempts=2", ten),  # restarts share a line
        point("icem+attempts=4", two),
        point("icem+log_reward_weight=0.1", ten[:4]),  # 4 seeds: still a screen
    ]
    assert featured_lines(points) == ["paper", "icem", "icem, restarts"]


def test_the_featured_table_gives_each_coloured_line_a_row_per_budget_and_the_authors_last():
    def point(method, env_id, budget, solved, returns, sim_steps, seconds):
        n = len(solved)
        return Point(env_id, method, budget, list(range(n)), solved, returns, sim_steps, seconds)

    points = [
        point("icem", "EggHandOver-v0", 0.5e6, [True, False] + [False] * 3, [20.0, 10.0] + [15.0] * 3,
              [400_000, 600_000] + [500_000] * 3, [60.0, 180.0] + [180.0] * 3),
        point("icem", "PenHandOver-v0", 0.5e6, [False] * 5, [5.0] * 5, [500_000] * 5, [180.0, 240.0] + [300.0] * 3),
        point("icem", "EggCatchUnderarm-v0", 0.5e6, [False] * 5 + [True] * 2, [30.0] * 7,  # two more seeds
              [500_000] * 5 + [1_000_000] * 2, [180.0] * 5 + [900.0] * 2),
        point("icem+lookahead=10", "EggHandOver-v0", 0.5e6, [True], [25.0], [500_000], [600.0]),  # a screen
        point("quick", "EggHandOver-v0", 0.25e6, [False], [2.0], [250_000], [300.0]),
        point("icem", "BlockHandOver-v0", 0.5e6, [True] * 5, [22.0] * 5, [500_000] * 5, [60.0] * 5),  # not asked
    ]  # fmt: skip
    header, rule, quick, icem, authors = featured_table(points).splitlines()
    assert header.startswith("| planner | budget | EggHandOver: solved, return | PenHandOver: solved, return |")
    assert rule.count("|") == header.count("|")
    # by hand: quick none solved; icem 15.0 of the authors' 26.6 (56%), 5.0 of 21.1 (24%) and 30.0 of
    # 41.9 (72%); its costs over seeds 0-4, which all three tasks ran: 15 episodes of 0.5 M on
    # average, a median 180 s (3 min; ten of the fifteen took 180 s), one solved for 7.5 M simulated
    assert quick == "| `quick` | 0.25M | 0/1, 2.0 (8%) | - | - | 1 | 0.25 | 5 | none solved |"
    assert icem == "| `icem` | 0.5M | 1/5, 15.0 (56%) | 0/5, 5.0 (24%) | 2/7, 30.0 (72%) | 5 | 0.50 | 3 | 7.50 |"
    # the authors over the three tasks' published episodes: (42.1 x 54 + 40.6 x 50 + 47.8 x 66) M over
    # 170 episodes and 160 solved
    assert authors == "| the authors | their budget | 98%, 26.6 | 86%, 21.1 | 97%, 41.9 | - | 43.9 | - | 46.6 |"
    apart = [  # two tasks on different seeds: nothing to cost in common
        Point("EggHandOver-v0", "quick", 0.5e6, [0], [True], [25.0], [500_000], [600.0]),
        Point("PenHandOver-v0", "quick", 0.5e6, [1], [False], [3.0], [500_000], [600.0]),
    ]
    assert (
        featured_table(apart).splitlines()[2]
        == "| `quick` | 0.5M | 1/1, 25.0 (94%) | 0/1, 3.0 (14%) | - | 0 | - | - | - |"
    )


def test_the_script_prints_the_featured_table_on_request(monkeypatch, load_script, capsys):
    script = load_script("frontier_experiment")
    points = [Point("EggHandOver-v0", "quick", 0.5e6, [0], [True], [25.0], [500_000], [600.0])]
    monkeypatch.setattr(script, "run_frontier", lambda *args, **kwargs: points)
    assert script.main(["--results", "unused", "--summarise-only", "--featured"]) == 0
    row = capsys.readouterr().out.splitlines()[2]
    assert row == "| `quick` | 0.5M | 1/1, 25.0 (94%) | - | - | 1 | 0.50 | 10 | 0.50 |"
    with pytest.raises(SystemExit):  # one table at a time
        script.main(["--results", "unused", "--summarise-only", "--featured", "--markdown"])
