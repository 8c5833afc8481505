"""A tiny, cheap precision task for planner tests: bring a point mass to rest on a goal point.

It implements what the rollout engine needs of a task (``model``, ``controls``, ``evaluate``,
``goal_size``) on an inline model of two slide joints, so planner tests run in seconds.
"""

from __future__ import annotations

import mujoco
import numpy as np

XML = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" damping="0.5"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.5"/>
      <geom type="sphere" size="0.02" mass="0.2" contype="0" conaffinity="0"/>
      <site name="centre"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrlrange="-1 1"/>
    <motor joint="y" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""
GOAL = np.array([0.25, -0.15])
TOLERANCE = 0.003
MAX_SPEED = 0.1


class PointMassTask:
    goal_size = 2
    n_substeps = 20
    fields = ("qpos", "qvel")
    fields_before = ()

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_string(XML)

    def controls(self, action: np.ndarray) -> np.ndarray:
        return np.clip(action, -1.0, 1.0)

    def evaluate(self, qpos, qvel, site_xpos, goal):
        distance = np.linalg.norm(qpos[..., :2] - goal, axis=-1)
        speed = np.linalg.norm(qvel[..., :2], axis=-1)
        success = ((distance < TOLERANCE) & (speed < MAX_SPEED)).astype(np.float64)
        return np.exp(-20.0 * distance) * np.exp(-speed), success

    def outcome(self, now, before, goal):
        reward, success = self.evaluate(now["qpos"], now["qvel"], None, goal)
        return reward, success, np.zeros_like(reward)
