"""Goal sampling and reset rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs.families import FAMILIES, OVERARM_BASE_TZ, OVERARM_HAND_2_RX
from dexterity.envs.goals import SINGLE_HAND_OFFSET, Box, two_box_goal


@pytest.mark.parametrize(
    ("env_id", "family"),
    [
        ("EggHandOver-v0", "hand_over"),
        ("BlockCatchUnderarm-v0", "catch_underarm"),
        ("PenCatchUnderarmHard-v0", "catch_underarm_hard"),
        ("EggCatchOverarm-v0", "catch_overarm"),
    ],
)
def test_goal_lies_in_the_box_farther_from_the_object(env_id, family):
    env = gym.make(env_id).unwrapped
    boxes = FAMILIES[family].goal_boxes
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        goal, start = obs["desired_goal"], obs["achieved_goal"][:3]
        far = int(np.linalg.norm(boxes[1].centre - start) > np.linalg.norm(boxes[0].centre - start))
        assert boxes[far].contains(goal[:3]), (seed, goal[:3])
        assert np.linalg.norm(goal[3:]) == pytest.approx(1.0)


def test_two_objects_get_the_two_boxes():
    env = gym.make("TwoPenCatchUnderArm-v0").unwrapped
    boxes = FAMILIES["two_object_catch"].goal_boxes
    obs, _ = env.reset(seed=4)
    goal = obs["desired_goal"]
    assert goal.shape == (14,)
    # object 1 starts on hand 2 (y 0.35): its goal is in the far box (y 0.90..0.97)
    assert boxes[1].contains(goal[:3]) and boxes[0].contains(goal[7:10])


def test_box_goal_draw_order_positions_then_rotations():
    boxes = (Box(((0, 1), (0, 1), (0, 1))), Box(((5, 6), (5, 6), (5, 6))))
    goal = two_box_goal(np.random.default_rng(0), boxes, np.array([[0.0, 0, 0], [6.0, 6, 6]]))
    rng = np.random.default_rng(0)
    first, second = rng.uniform(boxes[1].low, boxes[1].high), rng.uniform(boxes[0].low, boxes[0].high)
    np.testing.assert_array_equal(goal[:3], first)
    np.testing.assert_array_equal(goal[7:10], second)


def test_single_hand_goal_is_settled_position_plus_offset():
    env = gym.make("HandManipulateBlockFullPaper-v0").unwrapped
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        offset = obs["desired_goal"][:3] - obs["achieved_goal"][:3]
        assert SINGLE_HAND_OFFSET.contains(offset)
        assert obs["achieved_goal"][2] > 0.04  # the object rests on the palm


def test_settle_reset_runs_ten_steps_and_randomises_eggs_not_pens():
    egg = gym.make("EggHandOver-v0").unwrapped
    egg.reset(seed=0)
    assert egg.data.time == pytest.approx(0.4)
    quats = [egg.reset(seed=s)[0]["achieved_goal"][3:] for s in (1, 2)]
    assert not np.allclose(quats[0], quats[1], atol=0.05)
    pen = gym.make("PenHandOver-v0").unwrapped
    pens = [pen.reset(seed=s)[0]["achieved_goal"] for s in (1, 2)]
    np.testing.assert_array_equal(pens[0], pens[1])


def test_overarm_starts_from_the_fixed_throwing_pose():
    env = gym.make("BlockCatchOverarm-v0").unwrapped
    obs, _ = env.reset(seed=0)
    model, data = env.model, env.data
    assert data.time == 0.0
    for suffix in ("", "_2"):
        assert data.qpos[model.joint(f"robot0:base_tz{suffix}").qposadr[0]] == OVERARM_BASE_TZ
    assert data.qpos[model.joint("robot0:base_rx_2").qposadr[0]] == OVERARM_HAND_2_RX
    np.testing.assert_allclose(obs["achieved_goal"][:3], [1.0, -0.2, 0.40267])
