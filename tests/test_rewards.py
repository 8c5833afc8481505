"""Reward and success formulas against hand-computed cases."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.envs import GoalHandEnv, HandEnv, NoGoalHandEnv
from dexterity.envs.names import OBJECT, free_joint
from dexterity.envs.rewards import PoseReward, pen_spin_reward, pose_distances
from dexterity.envs.rotations import quat_from_angle_axis, quat_multiply, rotation_distance, twist_and_tilt

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def pose(pos, quat=IDENTITY):
    return np.concatenate([np.asarray(pos, float), quat])


def test_rotation_distance_is_the_angle_without_double_cover_folding():
    q = quat_from_angle_axis(0.3, np.array([0.0, 0.0, 2.0]))
    assert rotation_distance(q, IDENTITY) == pytest.approx(0.3, abs=1e-12)
    # -q is the same rotation, but the original formula puts it 2 pi - 0.3 away
    assert rotation_distance(-q, IDENTITY) == pytest.approx(2 * np.pi - 0.3, abs=1e-12)
    # relative rotation: distance between a*b and a is the angle of b
    a = quat_from_angle_axis(1.1, np.array([1.0, -1.0, 0.5]))
    b = quat_from_angle_axis(0.7, np.array([0.0, 1.0, 0.0]))
    assert rotation_distance(quat_multiply(a, b), a) == pytest.approx(0.7, abs=1e-12)


def test_pose_distances_batch():
    achieved = np.stack([pose([1, 0, 0]), pose([0, 3, 4])])
    d_pos, d_rot = pose_distances(achieved, pose([0, 0, 0]))
    np.testing.assert_allclose(d_pos[:, 0], [1.0, 5.0])
    np.testing.assert_allclose(d_rot[:, 0], [0.0, 0.0], atol=1e-7)


@pytest.mark.parametrize(
    ("offset", "angle", "success"),
    [(0.0099, 0.099, 1.0), (0.0101, 0.0, 0.0), (0.0, 0.101, 0.0), (0.0, 0.0, 1.0)],
)
def test_success_thresholds(offset, angle, success):
    reward = PoseReward("sparse", 20.0, 1.0)
    goal = pose([1.0, 0.5, 0.2])
    achieved = pose([1.0 + offset, 0.5, 0.2], quat_from_angle_axis(angle, np.array([0.0, 1.0, 0.0])))
    assert reward.success(achieved, goal) == success
    assert reward.reward(achieved, goal) == success - 1.0


def test_dense_hand_over_and_catch_constants():
    goal = pose([0, 0, 0])
    achieved = pose([0.02, 0, 0], quat_from_angle_axis(0.5, np.array([1.0, 0.0, 0.0])))
    assert PoseReward("dense", 20.0, 1.0).reward(achieved, goal) == pytest.approx(np.exp(-(20 * 0.02 + 0.5)))
    assert PoseReward("dense", 50.0, 0.2).reward(achieved, goal) == pytest.approx(np.exp(-0.2 * (50 * 0.02 + 0.5)))


# dense reward constants of the spec (../shared/spec/environments.md): exp(-k (m d_pos + d_rot)) per object
SPEC_DENSE = {
    "EggHandOver-v0": (20.0, 1.0),
    "BlockCatchUnderarm-v0": (50.0, 0.2),
    "PenCatchUnderarmHard-v0": (50.0, 0.2),
    "EggCatchOverarm-v0": (50.0, 0.2),
    "TwoBlockCatchUnderArm-v0": (50.0, 0.2),
    "HandManipulateBlockFullPaper-v0": (20.0, 1.0),
}


@pytest.mark.parametrize("env_id", sorted(SPEC_DENSE))
def test_each_familys_step_reward_is_the_specs_formula_by_hand(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.random.default_rng(0).uniform(-1, 1, env.action_space.shape))
    m, k = SPEC_DENSE[env_id]
    achieved, desired = obs["achieved_goal"].reshape(-1, 7), obs["desired_goal"].reshape(-1, 7)
    d_pos = np.sqrt(np.sum((achieved[:, :3] - desired[:, :3]) ** 2, axis=1))
    # w of q_a * conj(q_g) is the dot product of the two quaternions
    d_rot = 2 * np.arccos(np.clip(np.sum(achieved[:, 3:] * desired[:, 3:], axis=1), -1, 1))
    assert reward == pytest.approx(np.sum(np.exp(-k * (m * d_pos + d_rot))), rel=1e-12)


def test_two_objects_sum_dense_and_need_both_for_success():
    reward = PoseReward("dense", 50.0, 0.2)
    goal = np.concatenate([pose([0, 0, 0]), pose([1, 1, 1])])
    both_there = goal.copy()
    one_off = np.concatenate([pose([0, 0, 0]), pose([1.1, 1, 1])])
    assert reward.reward(both_there, goal) == pytest.approx(2.0)
    assert reward.reward(one_off, goal) == pytest.approx(1.0 + np.exp(-0.2 * 50 * 0.1))
    assert reward.success(both_there, goal) == 1.0
    assert reward.success(one_off, goal) == 0.0
    sparse = PoseReward("sparse", 50.0, 0.2)
    np.testing.assert_array_equal(sparse.reward(np.stack([both_there, one_off]), goal), [0.0, -1.0])


def test_residual_counts_each_objects_distances_in_units_of_the_success_tolerances():
    catch = PoseReward("dense", 50.0, 0.2)  # pos_tolerance 0.01, rot_tolerance 0.1
    goal = np.concatenate([pose([0, 0, 0]), pose([1, 1, 1])])
    turned = quat_from_angle_axis(0.3, np.array([1.0, 2.0, -1.0]))
    achieved = np.stack(
        [
            np.concatenate([pose([0.03, 0, 0.04]), pose([1, 1, 1])]),  # 5 cm out: 5 tolerances
            np.concatenate([pose([0, 0, 0]), pose([1, 1, 1], turned)]),  # 0.3 rad turned: 3 tolerances
            np.concatenate([pose([0.01, 0, 0]), pose([1, 1, 1.0], quat_from_angle_axis(0.1, np.array([0, 0, 1.0])))]),
        ]
    )
    np.testing.assert_allclose(catch.residual(achieved, goal), [5.0, 3.0, 2.0])
    # 1 cm and 0.1 rad weigh alike in the residual; the catch's reward weighs the 1 cm as much as 0.5 rad
    one_cm, tenth_rad = pose([0.01, 0, 0]), pose([0, 0, 0], quat_from_angle_axis(0.1, np.array([0, 1.0, 0])))
    single = PoseReward("dense", 50.0, 0.2)
    assert single.residual(one_cm, pose([0, 0, 0])) == pytest.approx(single.residual(tenth_rad, pose([0, 0, 0])))
    assert single.reward(one_cm, pose([0, 0, 0])) == pytest.approx(np.exp(-0.2 * 0.5))


def test_dropped_object_scores_zero_when_a_floor_is_set():
    reward = PoseReward("dense", 20.0, 1.0, floor_z=0.0)
    goal = pose([1, 1, 0.1])
    assert reward.reward(pose([1, 1, -0.01]), goal) == 0.0
    assert reward.reward(pose([1, 1, 0.01]), goal) == pytest.approx(np.exp(-20 * 0.09))


def test_pen_spin_reward():
    assert pen_spin_reward(np.array(3.0), np.array(0.2), np.array(0.25)) == pytest.approx(3.0 - 15 * 0.05)


def test_compute_reward_is_vectorised_and_equals_step_reward():
    env = gym.make("TwoEggCatchUnderArm-v0").unwrapped
    obs, _ = env.reset(seed=3)
    obs, reward, *_ = env.step(env.action_space.sample())
    batch_achieved = np.stack([obs["achieved_goal"]] * 5)
    batch_desired = np.stack([obs["desired_goal"]] * 5)
    rewards = env.compute_reward(batch_achieved, batch_desired, [{}] * 5)
    assert rewards.shape == (5,)
    np.testing.assert_array_equal(rewards, reward)


def test_only_goal_tasks_have_the_goal_methods():
    """Tools (SB3's check_env, HER) take an environment with compute_reward for a goal environment."""
    spin = gym.make("PenSpin-v0").unwrapped
    assert isinstance(spin, NoGoalHandEnv) and isinstance(spin, HandEnv)
    assert not hasattr(spin, "compute_reward") and not hasattr(spin, "compute_success")
    egg = gym.make("EggHandOver-v0").unwrapped
    assert isinstance(egg, GoalHandEnv) and hasattr(egg, "compute_reward") and hasattr(egg, "compute_success")
    assert type(HandEnv(family="pen_spin", object="pen")) is NoGoalHandEnv
    assert type(HandEnv()) is GoalHandEnv  # the default task, EggHandOver
    with pytest.raises(ValueError, match="family 'pen_spin' has no goal: build it with HandEnv or NoGoalHandEnv"):
        GoalHandEnv(family="pen_spin", object="pen")
    with pytest.raises(ValueError, match="family 'hand_over' has a goal"):
        NoGoalHandEnv(family="hand_over")


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_twist_and_tilt_split_a_rotation_into_a_roll_about_the_objects_own_axis_and_a_tilt_of_it(sign):
    goal = quat_from_angle_axis(1.1, [0.3, -0.5, 0.8])  # any goal: the split is in the goal's own frame
    roll, tilt_x, tilt_y = (
        quat_from_angle_axis(a, axis) for a, axis in ((0.7, [0, 0, 1]), (0.4, [1, 0, 0]), (0.25, [0, 1, 0]))
    )
    cases = {  # the rotation from the goal, in its frame -> (twist, tilt) by construction
        "rolled only": (roll, 0.7, 0.0),
        "tilted only": (tilt_x, 0.0, 0.4),
        "tilted, then rolled about its own axis": (quat_multiply(tilt_y, roll), 0.7, 0.25),
        "rolled past a half turn": (quat_from_angle_axis(2 * np.pi - 0.3, [0, 0, 1]), 0.3, 0.0),
    }
    for name, (relative, twist, tilt) in cases.items():
        achieved = sign * quat_multiply(goal, relative)  # either sign is the same orientation
        got = twist_and_tilt(achieved, goal)
        np.testing.assert_allclose(got, (twist, tilt), atol=1e-12, err_msg=name)
    # the tilt is the angle between the object's z axis and the goal's
    achieved = quat_multiply(goal, quat_multiply(tilt_y, roll))
    z_axis = []
    for q in (achieved, goal):  # MuJoCo's own rotation of a vector, an independent reference
        z_axis.append(np.zeros(3))
        mujoco.mju_rotVecQuat(z_axis[-1], np.array([0.0, 0.0, 1.0]), q)
    assert twist_and_tilt(achieved, goal)[1] == pytest.approx(np.arccos(np.dot(*z_axis)), abs=1e-9)


def test_task_pose_errors_read_each_objects_free_joint_against_its_goal():
    """The planner's arrival test and the frontier's analyses call ``Task.pose_errors``: a state with
    the first egg 5 cm from its goal and the second turned 0.3 rad in place reads so, in a batch."""
    task = gym.make("TwoEggCatchUnderArm-v0").unwrapped.task
    yawed = quat_from_angle_axis(1.0, np.array([0, 0, 1.0]))
    goal = np.concatenate([pose([0.9, 0.1, 0.3]), pose([1.0, -0.2, 0.35], yawed)])
    turned = quat_multiply(goal[10:14], quat_from_angle_axis(0.3, np.array([1.0, 2.0, -1.0])))
    qpos = np.zeros((2, task.model.nq))
    first, second = (task.model.joint(free_joint(OBJECT, i)).qposadr[0] for i in range(2))
    for row in qpos:
        row[first : first + 7], row[second : second + 7] = goal[:7], goal[7:]
    qpos[1, first : first + 3] += [0.03, 0.0, -0.04]
    qpos[1, second + 3 : second + 7] = turned
    distance, rotation = task.pose_errors(qpos, goal)
    np.testing.assert_allclose(distance, [[0.0, 0.0], [0.05, 0.0]], atol=1e-12)
    np.testing.assert_allclose(rotation, [[0.0, 0.0], [0.0, 0.3]], atol=1e-6)
