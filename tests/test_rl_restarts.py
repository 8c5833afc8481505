"""Restart points from the authors' PenSpin demonstrations and from this project's demonstration files."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import dexterity  # noqa: E402, F401
from dexterity.data.demonstration import Demonstration  # noqa: E402
from dexterity.rl.restart_points import load_restart_points, points_digest  # noqa: E402
from dexterity.sim.state import Snapshot, read_state, state_size, state_slices  # noqa: E402


@pytest.fixture(scope="module")
def authors_demos(scdm_data) -> Path:
    return scdm_data / "penspin_demos"


def test_every_state_of_the_authors_demos_with_its_previous_action(authors_demos):
    points = load_restart_points([authors_demos], "PenSpin-v0")
    files = sorted(authors_demos.glob("*.npz"))
    records = [np.load(f) for f in files]
    assert len(points) == sum(len(r["qpos"]) for r in records) == 713
    env = gym.make("PenSpin-v0").unwrapped
    start = 0
    for path, record in zip(files, records):
        steps = len(record["qpos"])
        for t in (0, 1, steps // 2, steps - 1):
            point = points[start + t]
            assert point.origin == f"{path.name}[{t}]"
            expected = record["actions"][t - 1] if t else np.zeros(20)
            np.testing.assert_array_equal(point.previous_action, expected)
            assert point.has_previous_action == (t > 0)  # none at a demonstration's first state
            env.set_state(Snapshot(point.state, np.zeros(0), 0))
            np.testing.assert_array_equal(env.data.qpos, record["qpos"][t])
            np.testing.assert_array_equal(env.data.qvel, record["qvel"][t])
            np.testing.assert_array_equal(env.task.observation(env.data.qpos, env.data.qvel), record["observations"][t])
        start += steps
    assert points_digest(points) == points_digest(load_restart_points([*files], "PenSpin-v0"))


def test_an_scdm_trajectory_of_another_environment_is_refused(authors_demos, scdm_data):
    egg = scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"
    if not egg.is_file():
        pytest.skip(f"{egg} is missing")
    with pytest.raises(ValueError, match="an SCDM trajectory of EggHandOver-v0, not of PenSpin-v0"):
        load_restart_points([egg], "PenSpin-v0")


def _project_demo(env_id: str, steps: int = 3) -> Demonstration:
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    model = env.model
    demo = Demonstration(
        env_id=env_id,
        seed=0,
        initial_state=read_state(model, env.data),
        goal=env.goal,
        layout=np.array([model.nq, model.nv, model.nu, state_size(model)]),
    )
    rng = np.random.default_rng(0)
    for _ in range(steps):
        action = rng.uniform(-1, 1, model.nu)
        _, reward, *_ = env.step(action)
        demo.record(action, read_state(model, env.data), reward, 0.0, [reward], 0.0, 1)
    return demo


def test_project_demonstration_file(tmp_path):
    demo = _project_demo("PenSpin-v0")
    path = demo.save(tmp_path / "demo.npz")
    points = load_restart_points([tmp_path], "PenSpin-v0")
    assert len(points) == demo.steps + 1
    np.testing.assert_array_equal(points[0].state, demo.initial_state)
    np.testing.assert_array_equal(points[0].previous_action, np.zeros(20))
    assert not points[0].has_previous_action
    for k in range(demo.steps):
        np.testing.assert_array_equal(points[k + 1].state, demo.states[k])
        np.testing.assert_array_equal(points[k + 1].previous_action, demo.actions[k])
        assert points[k + 1].has_previous_action
    other = _project_demo("HandManipulatePenFullPaper-v0").save(tmp_path / "other" / "pen.npz")
    with pytest.raises(ValueError, match="PenSpin-v0"):
        load_restart_points([other], "PenSpin-v0")
    assert path.is_file()


def test_unusable_paths(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_restart_points([tmp_path / "missing.npz"], "PenSpin-v0")
    with pytest.raises(ValueError, match="no demonstration files"):
        load_restart_points([tmp_path], "PenSpin-v0")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable .npz file"):
        load_restart_points([tmp_path / "junk.npz"], "PenSpin-v0")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="neither a dexterity demonstration nor an SCDM trajectory"):
        load_restart_points([tmp_path / "other.npz"], "PenSpin-v0")


def _with_object_low(demo: Demonstration, steps: tuple[int, ...]) -> Demonstration:
    """The same demonstration with its object moved to 2 cm above the floor after the given actions."""
    env = gym.make(demo.env_id).unwrapped
    z = state_slices(env.model)["qpos"].start + env.task.object_qpos[0][2]
    for k in steps:
        demo.states[k] = demo.states[k].copy()
        demo.states[k][z] = 0.02
    return demo


def test_states_after_the_pen_was_dropped_are_not_restart_points(tmp_path):
    """The single-hand reset is retried until the pen rests on the palm; restarts keep the same rule."""
    dropped = _with_object_low(_project_demo("PenSpin-v0", steps=4), (1, 3))
    points = load_restart_points([dropped.save(tmp_path / "dropped.npz")], "PenSpin-v0")
    assert [p.origin for p in points] == [f"dropped.npz[{t}]" for t in (0, 1, 3)]  # states 2 and 4 left out
    low_egg = _with_object_low(_project_demo("EggHandOver-v0", steps=2), (0,))  # two-hand resets check nothing
    assert len(load_restart_points([low_egg.save(tmp_path / "egg.npz")], "EggHandOver-v0")) == 3
