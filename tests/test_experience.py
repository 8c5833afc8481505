"""Experience rows: past solved episodes' executed actions, proposed from the nearest states."""

from __future__ import annotations

import numpy as np
import pytest

from dexterity.coupling import couple_sequence
from dexterity.data.demonstration import Demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.envs.rotations import quat_from_angle_axis
from dexterity.planning.config import preset
from dexterity.planning.experience import (
    Experience,
    ExperienceError,
    build_experience,
    experience_path,
    load_experience,
    object_features,
    save_experience,
    solved_in_folder,
    uncouple,
)
from dexterity.planning.planner import Planner, scores
from dexterity.planning.runner import plan_episode
from dexterity.sim.rollout import RolloutEngine
from dexterity.sim.state import Snapshot, read_state, state_slices

ENV_ID = "EggCatchUnderarm-v0"


def test_features_are_the_objects_offsets_from_their_goals_in_units_of_the_success_test():
    env = make_planning_env(ENV_ID)
    env.reset(seed=0)
    task, goal = env.task, env.goal.copy()
    qpos, qvel = np.zeros(task.model.nq), np.zeros(task.model.nv)
    pose = task.object_qpos[0]
    qpos[pose[:3]] = goal[:3] + [0.02, 0.0, -0.005]  # 2 cm along x, half a centimetre below
    qpos[pose[3:]] = np.array([1.0, 0.0, 0.0, 0.0])
    goal[3:7] = quat_from_angle_axis(0.2, np.array([0.0, 0.0, 1.0]))  # the object is 0.2 rad from its goal about z
    qvel[task.object_qvel[0][:3]] = [0.0, 0.5, 0.0]  # 2 cm a control step (0.04 s)
    features = object_features(task, qpos, qvel, goal)
    assert features.shape == (9,)
    np.testing.assert_allclose(features[:3], [2.0, 0.0, -0.5], atol=1e-12)
    # twice the vector part of the relative quaternion, about the angle: 2 sin(0.1) / 0.1 rad
    np.testing.assert_allclose(features[3:6], [0.0, 0.0, -2 * np.sin(0.1) / 0.1], atol=1e-12)
    np.testing.assert_allclose(features[6:], [0.0, 2.0, 0.0], atol=1e-12)
    flipped = qpos.copy()
    flipped[pose[3:]] *= -1  # the same rotation
    np.testing.assert_allclose(object_features(task, flipped, qvel, goal), features, atol=1e-12)


def test_uncoupled_means_couple_back_to_the_actions():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-0.3, 0.3, size=(4, 6, 5))
    previous = rng.uniform(-0.3, 0.3, size=(4, 5))
    has_previous = np.array([True, False, True, False])
    means = uncouple(actions, previous, has_previous, 0.7)
    np.testing.assert_allclose(couple_sequence(means, previous, has_previous, 0.7), actions, atol=1e-12)
    np.testing.assert_array_equal(means[~has_previous, 0], actions[~has_previous, 0])  # the start is uncoupled
    wide = uncouple(np.ones((1, 2, 1)), -np.ones((1, 1)), np.array([True]), 0.7)
    assert wide[0, 0, 0] == 1.0  # (1 + 0.3) / 0.7 lies past the range: clipped


def experience_of(features: list[list[list[float]]], actions: np.ndarray) -> Experience:
    return Experience(ENV_ID, np.array(features, dtype=float), actions, tuple(f"e{i}" for i in range(len(actions))), 7)


def test_proposals_take_each_episodes_nearest_step_and_the_nearest_episodes_first_held_past_the_end():
    # three episodes of four steps, one feature; action = 10 episode + step, so each is recognisable
    features = [[[0.0], [1.0], [2.0], [3.0]], [[5.0], [6.0], [2.6], [8.0]], [[9.0], [9.5], [9.9], [10.0]]]
    actions = (10 * np.arange(3)[:, None] + np.arange(4)[None]).astype(float)[:, :, None]
    experience = experience_of(features, actions)
    proposals = experience.proposals(np.array([2.5]), count=2, length=3)
    # episode 1's step 2 lies 0.1 away, episode 0's step 2 0.5 away; episode 2 is farther
    np.testing.assert_array_equal(proposals[..., 0], [[12, 13, 13], [2, 3, 3]])
    assert experience.proposals(np.array([2.5]), count=5, length=1).shape == (3, 1, 1)  # no more than there are


def test_an_experience_row_replays_the_episode_it_was_taken_from():
    """From a recorded state, the planner's first population holds that episode's executed actions
    from there on, and rolling that row out gives the rewards the episode recorded (env.step's)."""
    env = make_planning_env(ENV_ID)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    initial, goal = read_state(env.model, env.data), env.goal.copy()
    actions = rng.uniform(-0.3, 0.3, size=(14, env.model.nu))
    states, rewards = [], []
    for action in actions:
        _, reward, *_ = env.step(action)
        states.append(read_state(env.model, env.data))
        rewards.append(reward)
    slices = state_slices(env.model)
    before = np.array([initial, *states[:-1]])
    features = object_features(env.task, before[:, slices["qpos"]], before[:, slices["qvel"]], goal)
    decoy = 0.5 * actions[::-1] + 0.1  # another episode, all of whose states lie far off
    experience = Experience(
        ENV_ID, np.stack([features, np.full_like(features, 100.0)]), np.stack([actions, decoy]), ("a", "b"), 0
    )
    config = preset("icem", population=40, elite_frac=0.1, keep_elites=4, experience="x", experience_rows=2)
    engine = RolloutEngine(env.task, chunk=40, nthread=1)
    planner = Planner(config, engine, 50, np.random.default_rng(5), experience)
    t = 3
    planner.previous_action, planner.has_previous_action = actions[t - 1], True
    snapshot = Snapshot(states[t - 1], goal, t)
    rolled_out = []
    rollout = engine.rollout

    def recorded(snapshot, sequences, **options):
        rolled_out.append(sequences.copy())
        return rollout(snapshot, sequences, **options)

    engine.rollout = recorded
    planner.plan(snapshot, t)
    first = rolled_out[0]  # the first population's coupled actions
    np.testing.assert_allclose(first[-2], actions[t : t + 10], atol=1e-12)  # the nearest: this episode's step t on
    np.testing.assert_allclose(first[-1], decoy[:10], atol=1e-12)  # all its states as far: its first step on
    replayed = rollout(snapshot, first[-2:])
    np.testing.assert_allclose(replayed.rewards[0], rewards[t : t + 10], rtol=0, atol=1e-12)
    engine.rollout = rollout
    planner.previous_action = actions[t - 1]  # the plan moved it on; proposal_scores reads the plan's own
    expected = scores(replayed.rewards, replayed.success, replayed.diverged, config)
    np.testing.assert_array_equal(planner.proposal_scores(snapshot, t), expected)
    engine.close()


def test_without_experience_rows_the_population_is_the_same_random_draws():
    env = make_planning_env(ENV_ID)
    env.reset(seed=0)
    engine = RolloutEngine(env.task, chunk=40, nthread=1)
    config = preset("icem", population=40, elite_frac=0.1, keep_elites=4)
    experience = Experience(ENV_ID, np.zeros((3, 50, 9)), np.zeros((3, 50, env.model.nu)), ("a", "b", "c"), 0)
    plain = Planner(config, engine, 50, np.random.default_rng(2))
    drawing = Planner(
        config.with_overrides(experience="x", experience_rows=3), engine, 50, np.random.default_rng(2), experience
    )
    snapshot = env.get_state()
    ((z_plain, *_),) = plain._initial_populations(snapshot)
    ((z_drawing, *_),) = drawing._initial_populations(snapshot)
    np.testing.assert_array_equal(z_plain[:-3], z_drawing[:-3])
    np.testing.assert_array_equal(z_drawing[-3:], 0.0)  # the episode's zero actions, uncoupled at the start
    engine.close()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"experience_rows": 4}, "set both, or neither"),
        ({"experience": "x"}, "set both, or neither"),
        ({"experience": "x", "experience_rows": -1}, "non-negative"),
        ({"experience": "x", "experience_rows": 4, "knots": 4}, "knots 0"),
        ({"experience": "x", "experience_rows": 40}, "leaves none of the population"),
        ({"experience": "a/b", "experience_rows": 4}, "part of run names"),
    ],
)
def test_impossible_experience_settings_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        preset("icem", population=40, elite_frac=0.1, keep_elites=4, **overrides)


def test_a_planner_with_experience_rows_and_no_experience_is_refused_and_one_without_scores_no_proposals():
    env = make_planning_env(ENV_ID)
    config = preset("icem", population=40, elite_frac=0.1, keep_elites=4, experience="x", experience_rows=2)
    engine = RolloutEngine(env.task, chunk=40, nthread=1)
    with pytest.raises(ValueError, match="pass its Experience"):
        Planner(config, engine, 50, np.random.default_rng(0))
    plain = Planner(config.with_overrides(experience="", experience_rows=0), engine, 50, np.random.default_rng(0))
    with pytest.raises(ValueError, match="experience_rows 0"):
        plain.proposal_scores(env.get_state(), 0)
    engine.close()


def solved_demo(env_id: str, seed: int, steps: int, solved: bool = True) -> Demonstration:
    env = make_planning_env(env_id)
    env.reset(seed=seed)
    model = env.model
    demo = Demonstration(
        env_id,
        seed,
        read_state(model, env.data),
        env.goal,
        np.array([model.nq, model.nv, model.nu, len(read_state(model, env.data))]),
    )
    for t in range(steps):
        env.step(np.zeros(model.nu))
        demo.record(
            np.zeros(model.nu), read_state(model, env.data), 0.5, float(solved and t == steps - 1), [1.0], 0.1, 100
        )
    return demo


def test_experience_files_round_trip_and_foreign_or_missing_ones_are_named(tmp_path):
    demos = [solved_demo(ENV_ID, 0, 3), solved_demo(ENV_ID, 1, 3)]
    env = make_planning_env(ENV_ID)
    experience = build_experience(demos, env.task, ["a.npz", "b.npz"])
    assert experience.features.shape == (2, 3, 9) and experience.sim_steps == 600
    path = save_experience(experience_path("set", ENV_ID, tmp_path), experience)
    assert path == tmp_path / "set" / f"{ENV_ID}.npz"
    loaded = load_experience(path, ENV_ID, env.model.nu)
    np.testing.assert_array_equal(loaded.actions, experience.actions)
    assert loaded.sources == ("a.npz", "b.npz") and loaded.digest == experience.digest
    with pytest.raises(ExperienceError, match="not of PenHandOver-v0"):
        load_experience(path, "PenHandOver-v0", env.model.nu)
    with pytest.raises(ExperienceError, match="the task has 7"):
        load_experience(path, ENV_ID, 7)
    with pytest.raises(ExperienceError, match="build_experience.py"):
        load_experience(tmp_path / "none.npz", ENV_ID, env.model.nu)
    demo_file = demos[0].save(tmp_path / "demo.npz")
    with pytest.raises(ExperienceError, match="not an experience file"):
        load_experience(demo_file, ENV_ID, env.model.nu)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ExperienceError, match="not a readable experience file"):
        load_experience(tmp_path / "junk.npz", ENV_ID, env.model.nu)
    with pytest.raises(ValueError, match="not solved: c.npz"):
        build_experience([solved_demo(ENV_ID, 2, 3, solved=False)], env.task, ["c.npz"])
    with pytest.raises(ValueError, match="one task"):
        build_experience([demos[0], solved_demo("EggHandOver-v0", 0, 3)], env.task, ["a", "d"])


def test_only_the_solved_finished_episodes_of_the_chosen_seeds_are_gathered(tmp_path):
    solved_demo(ENV_ID, 0, 3).save(tmp_path / f"{ENV_ID}_quick@0.5M_seed0.npz")
    solved_demo(ENV_ID, 1, 3, solved=False).save(tmp_path / f"{ENV_ID}_quick@0.5M_seed1.npz")
    solved_demo(ENV_ID, 2, 3).save(tmp_path / f"{ENV_ID}_icem@1M_seed2_attempt1.npz")
    solved_demo(ENV_ID, 3, 3).save(tmp_path / f"{ENV_ID}_icem@1M_seed3.npz")  # a seed not asked for
    solved_demo(ENV_ID, 2, 2).save(tmp_path / f"{ENV_ID}_paper@1M_seed2.npz")  # unfinished
    found = solved_in_folder(tmp_path, ENV_ID, range(3), 3)
    assert [p.name for p in found] == [f"{ENV_ID}_icem@1M_seed2_attempt1.npz", f"{ENV_ID}_quick@0.5M_seed0.npz"]


def test_a_run_with_experience_records_its_digest_and_is_deterministic(tmp_path, monkeypatch):
    env = make_planning_env(ENV_ID)
    experience = build_experience([solved_demo(ENV_ID, 0, 4)], env.task, ["a.npz"])
    save_experience(experience_path("tiny", ENV_ID, tmp_path / "results" / "experience"), experience)
    monkeypatch.chdir(tmp_path)
    config = preset("icem", horizon=3, iterations=2, population=20, elite_frac=0.1, keep_elites=2).with_overrides(
        experience="tiny", experience_rows=2
    )
    first = plan_episode(ENV_ID, config, seed=0, episode_steps=4, progress=False)
    again = plan_episode(ENV_ID, config, seed=0, episode_steps=4, progress=False, nthread=2)
    assert first.config["experience_digest"] == experience.digest
    np.testing.assert_array_equal(np.array(first.actions), np.array(again.actions))
    with pytest.raises(ExperienceError, match="no such experience file"):
        plan_episode(ENV_ID, config.with_overrides(experience="other"), seed=0, episode_steps=4, progress=False)


def test_experience_of_a_task_without_goal_poses_is_refused():
    env = make_planning_env("PenSpin-v0")
    env.reset(seed=0)
    qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
    with pytest.raises(ValueError, match="no goal pose for each object"):
        object_features(env.task, qpos, qvel, env.goal)


def test_each_job_carries_its_experience_so_a_worker_needs_no_file(tmp_path, monkeypatch):
    """The experience is read once where the runs are sent from; a job run in another directory (a Ray
    worker's) plans with it as a run that read the file itself does."""
    from dexterity.planning import runs

    env = make_planning_env(ENV_ID)
    experience = build_experience([solved_demo(ENV_ID, 0, 4)], env.task, ["a.npz"])
    save_experience(experience_path("tiny", ENV_ID, tmp_path / "results" / "experience"), experience)
    config = preset("icem", horizon=3, iterations=2, population=20, elite_frac=0.1, keep_elites=2).with_overrides(
        experience="tiny", experience_rows=2
    )
    jobs = []
    monkeypatch.setattr(runs, "map_runs", lambda function, sent, *args, **kwargs: jobs.extend(sent) or [])
    monkeypatch.chdir(tmp_path)
    runs.plan_episodes([runs.Run(ENV_ID, config, 0, 4)], tmp_path / "sent", progress=False)
    reference = plan_episode(ENV_ID, config, seed=0, episode_steps=4, progress=False)
    elsewhere = tmp_path / "worker"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # no results/experience here
    (job,) = jobs
    assert job["experience"].digest == experience.digest
    planned = runs.plan_attempts(**job).chosen
    np.testing.assert_array_equal(np.array(planned.actions), np.array(reference.actions))
    assert planned.config["experience_digest"] == experience.digest
    with pytest.raises(ValueError, match="names none"):
        plan_episode(ENV_ID, preset("quick", horizon=3), episode_steps=4, progress=False, experience=experience)
