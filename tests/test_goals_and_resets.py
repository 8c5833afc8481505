"""Goal sampling and reset rules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs.goals import Box, two_box_goal

# the spec's numbers (../shared/spec/environments.md), written out here so that a wrong table in the
# code cannot agree with itself: goal boxes 1 and 2 as (x, y, z) ranges, in the world frame
SPEC_GOAL_BOXES = {
    "hand_over": (((0.96, 1.04), (0.81, 0.89), (0.20, 0.26)), ((0.96, 1.04), (0.60, 0.68), (0.20, 0.26))),
    "catch_underarm": (((0.9, 1.1), (0.33, 0.50), (0.1, 0.4)), ((0.9, 1.1), (0.85, 1.02), (0.1, 0.4))),
    "catch_underarm_hard": (((0.97, 1.03), (0.08, 0.15), (0.15, 0.35)), ((0.97, 1.03), (1.20, 1.27), (0.15, 0.35))),
    "two_object_catch": (((0.97, 1.03), (0.38, 0.45), (0.15, 0.35)), ((0.97, 1.03), (0.90, 0.97), (0.15, 0.35))),
    "catch_overarm": (((0.9, 1.1), (-0.05, 0.05), (0.4, 0.5)), ((0.9, 1.1), (1.25, 1.35), (0.4, 0.5))),
}
SPEC_SINGLE_HAND_OFFSET = ((-0.04, 0.04), (-0.06, 0.02), (0.0, 0.06))  # goal = settled position + U(these)
SPEC_OVERARM_BASE_TZ, SPEC_OVERARM_HAND_2_RX = -0.0983158, -0.438  # the fixed throwing pose


def in_box(ranges, point) -> bool:
    return all(low <= x <= high for (low, high), x in zip(ranges, point))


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
    boxes = SPEC_GOAL_BOXES[family]
    centres = [np.mean(box, axis=1) for box in boxes]
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        goal, start = obs["desired_goal"], obs["achieved_goal"][:3]
        far = int(np.linalg.norm(centres[1] - start) > np.linalg.norm(centres[0] - start))
        assert in_box(boxes[far], goal[:3]), (seed, goal[:3])
        assert np.linalg.norm(goal[3:]) == pytest.approx(1.0)


def test_two_objects_get_the_two_boxes():
    env = gym.make("TwoPenCatchUnderArm-v0").unwrapped
    boxes = SPEC_GOAL_BOXES["two_object_catch"]
    obs, _ = env.reset(seed=4)
    goal = obs["desired_goal"]
    assert goal.shape == (14,)
    # object 1 starts on hand 2 (y 0.35): its goal is in the far box (y 0.90..0.97)
    assert in_box(boxes[1], goal[:3]) and in_box(boxes[0], goal[7:10])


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
        assert in_box(SPEC_SINGLE_HAND_OFFSET, offset), (seed, offset)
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
        assert data.qpos[model.joint(f"robot0:base_tz{suffix}").qposadr[0]] == SPEC_OVERARM_BASE_TZ
    assert data.qpos[model.joint("robot0:base_rx_2").qposadr[0]] == SPEC_OVERARM_HAND_2_RX
    np.testing.assert_allclose(obs["achieved_goal"][:3], [1.0, -0.2, 0.40267])
