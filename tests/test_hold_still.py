"""scripts/hold_still.py: the hands held still from a published state, checked against MuJoCo driven by hand."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

import dexterity  # noqa: F401
from dexterity.data.convert import read_any_demonstration
from dexterity.envs.task import N_SUBSTEPS


def test_holding_still_steps_the_published_state_with_its_last_action_held(scdm_data, load_script):
    script = load_script("hold_still")
    path = scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"
    record = np.load(path)
    start = int(np.flatnonzero(record["success"])[0]) + 4  # 3 steps after the first success

    rewards, successes = script.held_still(read_any_demonstration(path), start, steps=10)

    # the same ten steps by hand: the record's state `start`, the action of step `start - 1` held
    env = gym.make("EggHandOver-v0").unwrapped
    mujoco.mj_resetData(env.model, env.data)
    env.data.time, env.data.qpos[:], env.data.qvel[:] = (
        record["time"][start],
        record["qpos"][start],
        record["qvel"][start],
    )
    mujoco.mj_forward(env.model, env.data)
    env.data.ctrl[:] = env.task.controls(record["actions"][start - 1])
    expected = []
    for _ in range(10):
        mujoco.mj_step(env.model, env.data, nstep=N_SUBSTEPS)
        expected.append(env.task.evaluate(env.data.qpos, env.data.qvel, env.data.site_xpos, record["goal"]))
    np.testing.assert_allclose(rewards, [float(r) for r, _ in expected], rtol=1e-9)
    np.testing.assert_array_equal(successes, [bool(s) for _, s in expected])
    # and the egg does roll out of the goal when the hands keep still (the authors' own episode
    # passes the success test at each of these steps)
    assert record["success"][start : start + 10].all()
    assert rewards[-1] < 0.6 * rewards[0] and not successes[-1]
