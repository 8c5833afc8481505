"""The documented observation, goal and action layout agrees with the environments and the published data."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.cli import main
from dexterity.envs.families import FAMILIES
from dexterity.envs.layout import layout_markdown, observation_layout
from dexterity.envs.registry import TASKS
from dexterity.sim.state import Snapshot, read_state

DOCS = Path(__file__).resolve().parents[1] / "docs"

# one registered id per family (the first of the table)
FAMILY_IDS = {spec.family: env_id for env_id, spec in reversed(TASKS.items())}
FREE_QPOS = ("x", "y", "z", "qw", "qx", "qy", "qz")
FREE_QVEL = ("vx", "vy", "vz", "wx", "wy", "wz")


def _address(model: mujoco.MjModel, name: str, array: str) -> int:
    """Where a named entry lives, looked up by joint name in the model alone."""
    joint, _, component = name.partition(" ")
    j = model.joint(joint)
    start = int(model.jnt_qposadr[j.id] if array == "qpos" else model.jnt_dofadr[j.id])
    return start + ((FREE_QPOS if array == "qpos" else FREE_QVEL).index(component) if component else 0)


def _known_state(env) -> None:
    """Every qpos and qvel entry a different, recognisable number."""
    data = env.data
    data.qpos[:] = 0.001 * (1 + np.arange(env.model.nq))
    data.qvel[:] = -0.001 * (1 + np.arange(env.model.nv))


@pytest.mark.parametrize("family", list(FAMILIES))
def test_observation_slices_hold_the_named_joints(family):
    env = gym.make(FAMILY_IDS[family]).unwrapped
    layout = observation_layout(family)
    model = env.model
    goal = np.arange(layout.goal_size, dtype=np.float64) / 7.0
    _known_state(env)
    env.set_state(Snapshot(read_state(model, env.data), goal, 0))
    observation = env._observation()
    flat = observation["observation"] if layout.goal else observation
    space = env.observation_space["observation"] if layout.goal else env.observation_space
    assert flat.shape == (layout.observation_size,) == space.shape
    start = 0
    covered = {"qpos": [], "qvel": []}
    for segment in layout.observation:
        assert segment.start == start, f"{segment.what} starts at {segment.start}, the previous ends at {start}"
        start = segment.stop
        values = flat[segment.start : segment.stop]
        addresses = [_address(model, name, segment.source) for name in segment.names]
        assert list(segment.addresses) == addresses, segment.what
        np.testing.assert_array_equal(values, getattr(env.data, segment.source)[addresses], err_msg=segment.what)
        covered[segment.source] += addresses
    assert start == layout.observation_size
    # every joint but the goal markers' is observed exactly once, positions and velocities
    for array, size in (("qpos", model.nq), ("qvel", model.nv)):
        marker = {
            _address(model, model.joint(j).name, array) + k
            for j in range(model.njnt)
            if model.joint(j).name.startswith("target:")
            for k in range(7 if array == "qpos" else 6)
        }
        assert sorted(covered[array]) == sorted(set(range(size)) - marker), array
    if layout.goal:
        for segment in layout.goal:
            addresses = [_address(model, name, "qpos") for name in segment.names]
            achieved = observation["achieved_goal"][segment.start : segment.stop]
            np.testing.assert_array_equal(achieved, env.data.qpos[addresses], err_msg=segment.what)
        np.testing.assert_array_equal(observation["desired_goal"], goal)
        assert layout.goal_size == env.observation_space["desired_goal"].shape[0]


@pytest.mark.parametrize("family", list(FAMILIES))
def test_hands_objects_and_actuators_are_named_for_what_they_are(family):
    layout = observation_layout(family)
    two_hands = len(FAMILIES[family].layout.hands) == 2
    for segment in layout.observation:
        if segment.what.startswith("hand 2"):
            assert all(n.endswith("_2") for n in segment.names), segment.names
        elif segment.what.startswith("hand"):
            assert all(n.startswith("robot0:") and not n.endswith("_2") for n in segment.names), segment.names
            assert segment.size == (30 if FAMILIES[family].layout.moving_bases else 24)
        elif segment.what.startswith("object 2"):
            assert all(n.startswith("object:joint_2 ") for n in segment.names)
        else:
            assert all(n.startswith("object:joint ") for n in segment.names), segment.names
    env = gym.make(FAMILY_IDS[family]).unwrapped
    assert layout.action[-1].stop == env.action_space.shape[0]
    for segment in layout.action:
        for k, name in enumerate(segment.names):
            assert env.model.actuator(segment.start + k).name == name
            assert name.endswith("_2") == ("hand 2" in segment.what), (segment.what, name)
    assert two_hands == any("hand 2" in s.what for s in layout.observation)


def test_egg_hand_over_layout_is_the_published_models(scdm_data):
    """The data README's EggHandOver-v0 table: hand 1 qpos/qvel 0:24, hand 2 24:48, egg qpos 48:55, qvel 48:54."""
    layout = {s.what: s for s in observation_layout("EggHandOver-v0").observation}
    expected = {
        "hand 1 joint positions": range(0, 24),
        "hand 1 joint velocities": range(0, 24),
        "hand 2 joint positions": range(24, 48),
        "hand 2 joint velocities": range(24, 48),
        "object position": range(48, 51),
        "object orientation (quaternion w x y z)": range(51, 55),
        "object linear velocity (world frame)": range(48, 51),
        "object angular velocity (body frame)": range(51, 54),
    }
    assert {what: list(s.addresses) for what, s in layout.items()} == {k: list(v) for k, v in expected.items()}
    assert [s.what for s in observation_layout("hand_over").goal] == [
        "object goal position",
        "object goal orientation (quaternion w x y z)",
    ]


def test_pen_layout_rebuilds_the_authors_own_observations(scdm_data):
    """The PenSpin demonstrations store the authors' observations: the layout's slices of qpos/qvel give them."""
    record = np.load(scdm_data / "penspin_demos" / "example_2.npz")
    for family in ("pen_spin", "manipulate"):
        layout = observation_layout(family)
        rebuilt = np.empty_like(record["observations"])
        for segment in layout.observation:
            rebuilt[:, segment.start : segment.stop] = record[segment.source][:, list(segment.addresses)]
        np.testing.assert_array_equal(rebuilt, record["observations"], err_msg=family)


def test_docs_are_the_generated_layout():
    assert (DOCS / "observations.md").read_text() == layout_markdown(), (
        "docs/observations.md is stale: dexterity datasets layout --markdown > docs/observations.md"
    )


def test_layout_command(capsys):
    main(["datasets", "layout", "TwoEggCatchUnderArm-v0"])
    out = capsys.readouterr().out
    assert "two_object_catch: TwoEggCatchUnderArm-v0" in out
    assert "[133:136] object 2 position" in out and "qpos[74:77]" in out
    with pytest.raises(SystemExit):
        main(["datasets", "layout", "no_such_family"])
    assert "unknown family or environment id 'no_such_family'" in capsys.readouterr().err
