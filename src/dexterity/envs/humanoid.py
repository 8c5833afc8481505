"""Gymnasium's ``Humanoid-v5`` as a planning task: the paper's one non-manipulation benchmark.

:class:`HumanoidTask` computes Humanoid-v5's reward (forward velocity of the centre of mass,
healthy bonus, control and contact costs) and termination on batches, for the rollout engine;
:class:`HumanoidPlanningEnv` wraps the real ``Humanoid-v5`` with the state API the closed-loop
runner uses and planner-space actions in [-1, 1]. The planning model is Humanoid-v5's own with
one accelerometer added: a sensor that needs accelerations makes ``mj_step`` compute
``cfrc_ext``, which Gymnasium computes by calling ``mj_rnePostConstraint`` after each step and
the batched engine cannot call. Sensors do not change the physics (a test checks it).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from dexterity.envs.actions import ControlMap, checked_action
from dexterity.sim.state import Snapshot, read_state, write_state

HUMANOID_ID = "Humanoid-v5"


class HumanoidTask:
    """Batched Humanoid-v5 reward, with the constants read from the Gymnasium environment."""

    fields = ("qpos", "qvel", "xipos", "cfrc_ext", "ctrl")
    fields_before = ("xipos",)
    goal_size = 0

    def __init__(self, reference: gym.Env | None = None) -> None:
        env = (reference or gym.make(HUMANOID_ID)).unwrapped
        self.n_substeps = env.frame_skip
        self.dt = env.dt
        self.forward_weight = env._forward_reward_weight
        self.ctrl_cost_weight = env._ctrl_cost_weight
        self.contact_cost_weight = env._contact_cost_weight
        self.contact_cost_range = env._contact_cost_range
        self.healthy_reward = env._healthy_reward
        self.healthy_z = env._healthy_z_range
        self.model = _with_accelerometer(env.fullpath)
        self.body_mass = self.model.body_mass.copy()
        # planner actions in [-1, 1] to Humanoid-v5 actions (its control range, +-0.4)
        self.controls = ControlMap(self.model)

    def mass_centre_xy(self, xipos: np.ndarray) -> np.ndarray:
        return (np.einsum("b,...bj->...j", self.body_mass, xipos) / self.body_mass.sum())[..., :2]

    def healthy(self, qpos: np.ndarray) -> np.ndarray:
        return (self.healthy_z[0] < qpos[..., 2]) & (qpos[..., 2] < self.healthy_z[1])

    def outcome(self, now: Mapping[str, np.ndarray], before: Mapping[str, np.ndarray], goal: Any):
        x_velocity = (self.mass_centre_xy(now["xipos"]) - self.mass_centre_xy(before["xipos"]))[..., 0] / self.dt
        healthy = self.healthy(now["qpos"])
        ctrl_cost = self.ctrl_cost_weight * np.sum(np.square(now["ctrl"]), axis=-1)
        contact = self.contact_cost_weight * np.sum(np.square(now["cfrc_ext"]), axis=(-2, -1))
        contact_cost = np.clip(contact, *self.contact_cost_range)
        reward = self.forward_weight * x_velocity + healthy * self.healthy_reward - ctrl_cost - contact_cost
        return reward, np.zeros_like(reward), (~healthy).astype(np.float64)


def _with_accelerometer(path: str) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(path)
    site = spec.body("torso").add_site(name="dexterity:accelerometer")
    spec.add_sensor(
        name="dexterity:accelerometer",
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=site.name,
    )
    return spec.compile()


class HumanoidPlanningEnv(gym.Env):
    """Humanoid-v5 stepped on the planning model, with actions in [-1, 1] and the state API.

    Steps are Humanoid-v5's own (``mj_step`` with its frame skip, then its reward); the model
    differs from Gymnasium's only by the added sensor, so trajectories are the same.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 67}

    def __init__(
        self, render_mode: str | None = None, width: int = 640, height: int = 480, camera: str | None = None
    ) -> None:
        """``camera``: a camera of the model by name, ``"free"`` for Gymnasium's fixed default view, or
        None for the model's ``"track"`` camera, which follows the centre of mass (a walking
        humanoid leaves the fixed view within a few hundred steps)."""
        self._gym = gym.make(HUMANOID_ID, render_mode=render_mode, width=width, height=height).unwrapped
        self.task = HumanoidTask(self._gym)
        # the Gymnasium env runs on the planning model, so its observations and rendering follow it
        self._gym.model, self._gym.data = self.task.model, mujoco.MjData(self.task.model)
        if render_mode is not None:  # its renderer was built on the model and data just replaced
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            old = self._gym.mujoco_renderer
            camera = "track" if camera is None else camera
            named = None if camera == "free" else camera
            if named is not None and mujoco.mj_name2id(self.task.model, mujoco.mjtObj.mjOBJ_CAMERA, named) < 0:
                raise ValueError(f"Humanoid-v5 has no camera {camera!r}; it has 'track', or 'free' for the fixed view")
            self._gym.mujoco_renderer = MujocoRenderer(
                self.task.model, self._gym.data, old.default_cam_config, width, height, camera_name=named
            )
            old.close()
        self.model, self.render_mode = self.task.model, render_mode
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.model.nu,), dtype=np.float32)
        self.observation_space = self._gym.observation_space
        self.goal = np.zeros(0)
        self._steps = 0

    @property
    def data(self) -> mujoco.MjData:
        return self._gym.data

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observation, info = self._gym.reset(seed=seed, options=options)
        self._steps = 0
        return observation, {**info, "is_success": 0.0}

    def step(self, action: np.ndarray):
        action = checked_action(action, self.action_space.shape)
        observation, reward, terminated, truncated, info = self._gym.step(self.task.controls(action))
        self._steps += 1
        return observation, reward, terminated, truncated, {**info, "is_success": 0.0}

    def is_terminal(self) -> bool:
        """Humanoid-v5 terminates once the torso leaves its healthy height range."""
        return not bool(self.task.healthy(self.data.qpos))

    def get_state(self) -> Snapshot:
        return Snapshot(read_state(self.model, self.data), self.goal, self._steps)

    def set_state(self, snapshot: Snapshot) -> None:
        write_state(self.model, self.data, snapshot.state)
        self._steps = snapshot.step

    def render(self):
        return self._gym.render()

    def close(self) -> None:
        self._gym.close()
