"""Open-loop replay of a demonstration: how far the re-simulated path drifts from the record."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexterity.data.demonstration import Demonstration
from dexterity.envs.registry import make_planning_env
from dexterity.sim.state import Snapshot, read_state, state_slices


@dataclass(frozen=True)
class ReplayReport:
    """Per step: ``divergence`` = max |qpos - stored qpos| over hand and object joints."""

    env_id: str
    divergence: np.ndarray
    success: np.ndarray
    recorded_success: np.ndarray
    rewards: np.ndarray

    @property
    def final_success_reproduced(self) -> bool:
        return bool(self.success[-1] == self.recorded_success[-1]) if len(self.success) else True


def compared_qpos(env) -> np.ndarray:
    """qpos indices of hands and objects: goal markers fall freely and hold no information."""
    targets = getattr(env.task, "target_qpos", ())
    return np.setdiff1d(np.arange(env.model.nq), np.concatenate(targets) if targets else [])


def replay(demo: Demonstration) -> ReplayReport:
    env = make_planning_env(demo.env_id)
    env.set_state(Snapshot(demo.initial_state, demo.goal, 0))
    qpos = state_slices(env.model)["qpos"]
    joints = compared_qpos(env)
    divergence, success, rewards = [], [], []
    for action, stored in zip(demo.actions, demo.states):
        _, reward, _, _, info = env.step(action)
        now = read_state(env.model, env.data)[qpos]
        divergence.append(float(np.max(np.abs(now[joints] - stored[qpos][joints]))))
        success.append(info["is_success"])
        rewards.append(reward)
    return ReplayReport(demo.env_id, np.array(divergence), np.array(success), np.array(demo.success), np.array(rewards))
