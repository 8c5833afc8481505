"""Every id of the suite exists, with the dimensions of the original."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dexterity  # noqa: F401 - registers the ids
from dexterity.envs.registry import TASKS, task_spec

SUITE_IDS = (
    [
        f"{o}{base}{s}-v0"
        for base in ("HandOver", "CatchUnderarm", "CatchUnderarmHard", "CatchOverarm")
        for o in ("Egg", "Block", "Pen")
        for s in ("", "Sparse")
    ]
    + [f"Two{o}CatchUnderArm{s}-v0" for o in ("Egg", "Block", "Pen") for s in ("", "Sparse")]
    + ["PenSpin-v0"]
)
PAPER_SINGLE_HAND = [f"HandManipulate{o}FullPaper{s}-v0" for o in ("Block", "Pen") for s in ("", "Sparse")]

# (observation, action, goal, nq, nv) of each family, from the original suite
DIMENSIONS = {
    "HandOver": (109, 40, 7, 62, 60),
    "CatchUnderarm": (133, 52, 7, 74, 72),
    "CatchOverarm": (133, 52, 7, 74, 72),
    "TwoEgg": (146, 52, 14, 88, 84),
    "TwoBlock": (146, 52, 14, 88, 84),
    "TwoPen": (146, 52, 14, 88, 84),
    "HandManipulate": (61, 20, 7, 38, 36),
    "PenSpin": (61, 20, 0, 38, 36),
}


def gymnasium_checker(env) -> None:
    check_env(env, skip_render_check=True)


def stable_baselines3_checker(env) -> None:
    """SB3 takes an environment with ``compute_reward`` for a goal environment and checks it as one."""
    checker = pytest.importorskip("stable_baselines3.common.env_checker")
    checker.check_env(env, warn=True)


CHECKERS = [gymnasium_checker, stable_baselines3_checker]


def expected_dimensions(env_id: str) -> tuple[int, int, int, int, int]:
    return next(dims for key, dims in DIMENSIONS.items() if key in env_id)


def test_all_ids_registered():
    assert len(SUITE_IDS) == 31
    assert set(SUITE_IDS + PAPER_SINGLE_HAND) == set(TASKS)
    for env_id in TASKS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_dimensions_reset_and_step(env_id):
    obs_size, act_size, goal_size, nq, nv = expected_dimensions(env_id)
    env = gym.make(env_id)
    model = env.unwrapped.model
    assert (model.nq, model.nv, model.nu) == (nq, nv, act_size)
    assert env.action_space.shape == (act_size,)
    obs, info = env.reset(seed=0)
    assert "is_success" in info
    flat = obs["observation"] if goal_size else obs
    assert flat.shape == (obs_size,)
    if goal_size:
        assert obs["desired_goal"].shape == obs["achieved_goal"].shape == (goal_size,)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not terminated and not truncated
        assert info["is_success"] in (0.0, 1.0)
    assert env.observation_space.contains(obs)
    expected_limit = 250 if env_id == "PenSpin-v0" else 75
    assert env.spec.max_episode_steps == expected_limit


# both checkers on every id take about 10 s in all: no need for a slow mark and a sample
@pytest.mark.parametrize("checker", CHECKERS)
@pytest.mark.parametrize("env_id", sorted(TASKS))
def test_env_checkers(env_id, checker):
    checker(gym.make(env_id).unwrapped)


def test_episode_is_truncated_by_the_time_limit_only():
    env = gym.make("BlockHandOver-v0", max_episode_steps=4)
    env.reset(seed=1)
    flags = [env.step(np.zeros(40))[2:4] for _ in range(4)]
    assert flags == [(False, False)] * 3 + [(False, True)]


def test_unknown_id_names_the_problem():
    with pytest.raises(ValueError, match="unknown environment id 'EggHandover-v0'"):
        task_spec("EggHandover-v0")
