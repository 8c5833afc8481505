"""The Gymnasium environments of the suite: one class for the goal tasks, one for PenSpin.

What differs between families is data (:mod:`families`) and the reset rule (:mod:`resets`);
what differs between the two kinds, goal or none, is a class: :class:`GoalHandEnv` has a goal,
a Dict observation and the goal methods (``compute_reward``, ``compute_success``) that HER and
goal-aware checkers look for, and :class:`NoGoalHandEnv` (PenSpin) has none of them, so that no
tool takes it for a goal environment. ``HandEnv(family=...)`` builds the kind of the family.
Rewards, success and observations come from :class:`Task`, the same read-outs the batched
planner uses.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from dexterity.envs.actions import checked_action
from dexterity.envs.goals import single_hand_goal, two_box_goal
from dexterity.envs.names import VIEW_CAMERA
from dexterity.envs.resets import RESET_RULES
from dexterity.envs.scenes import Camera
from dexterity.envs.task import N_SUBSTEPS, Task, TaskSpec
from dexterity.sim.state import Snapshot, read_state, write_state

WARNINGS_UNSTABLE = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)
_UNSTABLE_INDEX = np.array([int(w) for w in WARNINGS_UNSTABLE])
HIDDEN_TARGET_Z = -10.0  # where PenSpin's unused goal marker is drawn: out of view
FREE_CAMERA = "free"
"""``camera="free"``: a free camera that starts at the family's view and can be moved (``env.free_camera``)."""


class OpenGLUnavailableError(RuntimeError):
    """No OpenGL context for offscreen rendering: the GL library or the backend is missing."""


def _offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as error:  # mujoco raises several types for a missing GL context
        raise OpenGLUnavailableError(
            f"no OpenGL context for offscreen rendering ({error}). On a machine without a display, set"
            " MUJOCO_GL=egl (or osmesa) before mujoco is first imported, and install the GL libraries"
            " with scripts/install-system-deps.sh"
        ) from error


class HandEnv(gym.Env):
    """Shadow hand manipulation: hand-over, catching, two objects, single hand and pen spin.

    ``HandEnv(family, object, reward_type)`` returns a :class:`GoalHandEnv` or, for a family
    without a goal (PenSpin), a :class:`NoGoalHandEnv`; both are HandEnvs.

    **Actions** ``Box(-1, 1, (nu,))``: absolute joint targets, ``ctrl = clip(c + a h, lo, hi)``
    with ``c, h`` the centre and half-width of each actuator's range. Layout: [0:20] hand 1,
    [20:40] hand 2, then for moving hands [40:46] hand 2's base (tx, ty, tz, rx, ry, rz) and
    [46:52] hand 1's base.

    **Observations** (goal tasks: Dict with ``observation``, ``achieved_goal``,
    ``desired_goal``): two hands ``[hand1 qpos, hand1 qvel, hand2 qpos, hand2 qvel, per object
    (pos, quat, qvel)]``; one hand ``[hand qpos, hand qvel, object qvel, object pos, quat]``.
    Goals are flat: 7 numbers (pos, quat wxyz) per object. Index by index:
    ``dexterity.envs.layout.observation_layout(family)``, ``docs/observations.md``.

    **Reward** dense ``sum_k exp(-s (m d_pos + d_rot))`` or sparse ``success - 1``; PenSpin
    ``w_x - 15 |z_bottom - z_top|``. ``info["is_success"]`` every step.

    **Episodes** never terminate; the registered time limit truncates. A step whose physics
    became unstable (MuJoCo reset the state after a bad acceleration, or a NaN) is truncated
    with ``info["unstable"] = True`` and the reason in ``info["unstable_reason"]``.

    **State** ``get_state()`` / ``set_state(snapshot)``: the full integration state plus goal
    and step count; steps after a restore are bit-identical to the original run.

    **Rendering** ``render_mode="rgb_array"``, ``width`` x ``height`` pixels, through ``camera``:
    None (the default) the scene's fixed camera ``"view"``, which frames both hands, the objects
    and the goal markers (see :mod:`dexterity.envs.families`); another camera of the model by
    name; ``"free"`` a free camera that starts at the family's view and is moved through
    ``env.free_camera`` (an ``MjvCamera``: ``lookat``, ``distance``, ``azimuth``, ``elevation``); or
    a :class:`~dexterity.envs.scenes.Camera`, a free camera placed there.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    has_goal: ClassVar[bool]  # the kind: set by the two subclasses

    def __new__(
        cls,
        family: str = "hand_over",
        object: str = "egg",  # noqa: A002
        reward_type: str = "dense",
        *args: Any,
        **kwargs: Any,
    ):
        if cls is HandEnv:  # names the problem of a bad family, object or reward type
            cls = GoalHandEnv if TaskSpec(family, object, reward_type).definition.has_goal else NoGoalHandEnv
        return super().__new__(cls)

    def __init__(
        self,
        family: str = "hand_over",
        object: str = "egg",  # noqa: A002 - the name the spec and the ids use
        reward_type: str = "dense",
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str | Camera | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; available: {self.metadata['render_modes']}")
        spec = TaskSpec(family, object, reward_type)
        if spec.definition.has_goal != self.has_goal:
            kind, other = ("a", "GoalHandEnv") if spec.definition.has_goal else ("no", "NoGoalHandEnv")
            raise ValueError(f"family {family!r} has {kind} goal: build it with HandEnv or {other}")
        self.task = Task.from_spec(spec)
        self.model = self.task.model
        self.data = mujoco.MjData(self.model)
        self.family = self.task.spec.definition
        self.render_mode = render_mode
        self.width, self.height = width, height
        self._reset_rule = RESET_RULES[self.family.reset]
        self._goal = np.zeros(self.task.goal_size)
        self._steps = 0
        self._renderer: mujoco.Renderer | None = None
        self._render_data: mujoco.MjData | None = None
        self.render_camera, self.free_camera = self._camera(camera)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.task.action_size,), dtype=np.float32)
        self.observation_space = self._observation_space(
            spaces.Box(-np.inf, np.inf, shape=(self.task.observation_size,), dtype=np.float64)
        )

    # ------------------------------------------------------------------ Gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._reset_rule(self.task, self.data, self.np_random)
        self._goal = self._sample_goal()
        self._steps = 0
        return self._observation(), {"is_success": self._success()}

    def step(self, action: np.ndarray):
        self.data.ctrl[:] = self.task.controls(checked_action(action, self.action_space.shape))
        before = self._warning_counts()
        mujoco.mj_step(self.model, self.data, nstep=N_SUBSTEPS)
        self._steps += 1
        reward, success = self.task.evaluate(self.data.qpos, self.data.qvel, self.data.site_xpos, self._goal)
        info: dict[str, Any] = {"is_success": float(success)}
        reason = self._instability(before)
        if reason:
            info.update(unstable=True, unstable_reason=reason)
        return self._observation(), float(reward), False, bool(reason), info

    # ------------------------------------------------------------------ state for planners
    @property
    def goal(self) -> np.ndarray:
        return self._goal.copy()

    def get_state(self) -> Snapshot:
        return Snapshot(read_state(self.model, self.data), self._goal, self._steps)

    def set_state(self, snapshot: Snapshot) -> None:
        if snapshot.goal.shape != self._goal.shape:
            raise ValueError(f"snapshot goal has shape {snapshot.goal.shape}, this task's goal {self._goal.shape}")
        write_state(self.model, self.data, snapshot.state)
        self._goal = snapshot.goal.copy()
        self._steps = snapshot.step

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return self.render_state(self.data)

    def render_state(self, data: mujoco.MjData) -> np.ndarray:
        """An RGB frame of ``data`` with the goal marker at the goal; ``data`` is not changed."""
        if self._renderer is None:
            self._renderer = _offscreen_renderer(self.model, self.height, self.width)
            self._render_data = mujoco.MjData(self.model)
        scratch = self._render_data
        mujoco.mj_copyData(scratch, self.model, data)
        self._place_targets(scratch.qpos)
        mujoco.mj_forward(self.model, scratch)
        camera = self.free_camera if self.render_camera == FREE_CAMERA else self.render_camera
        self._renderer.update_scene(scratch, camera)
        return self._renderer.render()

    def _camera(self, camera: str | Camera | None) -> tuple[str, mujoco.MjvCamera]:
        """The camera ``render`` uses (a model camera's name or ``"free"``) and the free camera."""
        if isinstance(camera, Camera):
            return FREE_CAMERA, camera.free_camera()
        free = self.family.camera.free_camera()
        if camera is None:
            return VIEW_CAMERA, free
        names = [self.model.camera(i).name for i in range(self.model.ncam)]
        if not isinstance(camera, str) or camera not in (*names, FREE_CAMERA):
            raise ValueError(f"unknown camera {camera!r}; this scene has {', '.join(names)} and {FREE_CAMERA!r}")
        return camera, free

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ what the two kinds do differently
    def _observation_space(self, flat: spaces.Box) -> spaces.Space:
        raise NotImplementedError

    def _sample_goal(self) -> np.ndarray:
        raise NotImplementedError

    def _observation(self):
        raise NotImplementedError

    def _success(self) -> float:
        raise NotImplementedError

    def _place_targets(self, qpos: np.ndarray) -> None:
        """Move the target bodies of a render copy: to the goal, or out of view."""
        raise NotImplementedError

    # ------------------------------------------------------------------ internals
    def _warning_counts(self) -> np.ndarray:
        return self.data.warning.number[_UNSTABLE_INDEX]

    def _instability(self, before: np.ndarray) -> str:
        grown = [w.name for w, b, a in zip(WARNINGS_UNSTABLE, before, self._warning_counts()) if a > b]
        if grown:
            return f"MuJoCo reset the simulation after {', '.join(grown)} at time {self.data.time:.3f}"
        if not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))):
            return "the state holds NaN or inf"
        return ""


class GoalHandEnv(HandEnv):
    """A task with a goal: Dict observations, goal sampling and the goal methods."""

    has_goal = True

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """The step reward for any batch of goals (as HER relabelling calls it)."""
        return self.task.pose_reward.reward(achieved_goal, desired_goal)

    def compute_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        return self.task.pose_reward.success(achieved_goal, desired_goal)

    def _observation_space(self, flat: spaces.Box) -> spaces.Dict:
        goal = spaces.Box(-np.inf, np.inf, shape=(self.task.goal_size,), dtype=np.float64)
        return spaces.Dict({"observation": flat, "achieved_goal": goal, "desired_goal": goal})

    def _sample_goal(self) -> np.ndarray:
        positions = np.array([self.data.qpos[q[:3]] for q in self.task.object_qpos])
        if self.family.goal_boxes is None:
            return single_hand_goal(self.np_random, positions[0])
        return two_box_goal(self.np_random, self.family.goal_boxes, positions)

    def _observation(self) -> dict[str, np.ndarray]:
        return {
            "observation": self.task.observation(self.data.qpos, self.data.qvel),
            "achieved_goal": self.task.achieved_goal(self.data.qpos),
            "desired_goal": self._goal.copy(),
        }

    def _success(self) -> float:
        return float(self.task.pose_reward.success(self.task.achieved_goal(self.data.qpos), self._goal))

    def _place_targets(self, qpos: np.ndarray) -> None:
        for k, address in enumerate(self.task.target_qpos):
            qpos[address] = self._goal[7 * k : 7 * k + 7]


class NoGoalHandEnv(HandEnv):
    """A task without a goal (PenSpin): a flat observation, an empty goal, no goal methods."""

    has_goal = False

    def _observation_space(self, flat: spaces.Box) -> spaces.Box:
        return flat

    def _sample_goal(self) -> np.ndarray:
        return np.zeros(0)

    def _observation(self) -> np.ndarray:
        return self.task.observation(self.data.qpos, self.data.qvel)

    def _success(self) -> float:
        return 0.0

    def _place_targets(self, qpos: np.ndarray) -> None:
        for address in self.task.target_qpos:
            qpos[address[2]] = HIDDEN_TARGET_Z
