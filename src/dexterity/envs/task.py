"""A task bound to its compiled model: index maps resolved once, vectorised read-outs.

:class:`Task` is what the environment's ``step`` and the batched rollout engine both call, on
one state or on a whole batch of them, so that observations, rewards and success can never
disagree between the two.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dexterity.envs.actions import ControlMap
from dexterity.envs.families import FAMILIES, Family
from dexterity.envs.names import HAND_PREFIX, OBJECT, TARGET, free_joint, hand_actuator, hand_suffix, site
from dexterity.envs.rewards import REWARD_TYPES, PoseReward, pen_spin_reward, pose_distances
from dexterity.envs.scenes import BASE_AXES, OBJECTS, build_model

N_SUBSTEPS = 20  # physics steps per environment step (dt = 0.04 s)
SETTLE_STEPS = 10
PEN_SPIN_AXIS = 3  # qvel index, within the pen's free joint, of the angular velocity about local x


def _unknown(kind: str, name: str, known: tuple[str, ...] | list[str]) -> ValueError:
    return ValueError(f"unknown {kind} {name!r}; known: {', '.join(known)}")


@dataclass(frozen=True)
class TaskSpec:
    """What a registered id means: a family, an object and a reward type."""

    family: str
    object: str
    reward_type: str = "dense"

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise _unknown("task family", self.family, list(FAMILIES))
        if self.object not in OBJECTS:
            raise _unknown("object", self.object, OBJECTS)
        if self.object not in self.definition.objects:
            raise ValueError(
                f"family {self.family!r} has no {self.object!r} variant; it has: {', '.join(self.definition.objects)}"
            )
        if self.reward_type not in REWARD_TYPES:
            raise _unknown("reward type", self.reward_type, REWARD_TYPES)
        if not self.definition.has_goal and self.reward_type != "dense":
            raise ValueError(f"family {self.family!r} has only a dense reward")

    @property
    def definition(self) -> Family:
        return FAMILIES[self.family]


def _joint_addresses(model: mujoco.MjModel, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    qpos, qvel = [], []
    for name in names:
        joint = model.joint(name)
        width = {int(mujoco.mjtJoint.mjJNT_FREE): (7, 6), int(mujoco.mjtJoint.mjJNT_BALL): (4, 3)}.get(
            int(model.jnt_type[joint.id]), (1, 1)
        )
        qpos.extend(range(int(model.jnt_qposadr[joint.id]), int(model.jnt_qposadr[joint.id]) + width[0]))
        qvel.extend(range(int(model.jnt_dofadr[joint.id]), int(model.jnt_dofadr[joint.id]) + width[1]))
    return np.array(qpos, dtype=np.intp), np.array(qvel, dtype=np.intp)


def _hand_joints(model: mujoco.MjModel, hand: int, n_hands: int) -> list[str]:
    names = [model.joint(i).name for i in range(model.njnt)]
    robot = [n for n in names if n.startswith(HAND_PREFIX)]
    if n_hands == 1:
        return robot
    second = [n for n in robot if n.endswith(hand_suffix(1))]
    return second if hand == 1 else [n for n in robot if n not in second]


@dataclass
class Task:
    """A :class:`TaskSpec` with its model and every index the read-outs need.

    All read-outs take arrays with any leading batch shape: ``qpos (..., nq)``,
    ``qvel (..., nv)``, ``site_xpos (..., nsite, 3)``, ``goal (..., goal_size)``.
    """

    spec: TaskSpec
    model: mujoco.MjModel = field(repr=False)
    # what the batched rollout engine records (see dexterity.sim.rollout.RolloutTask)
    n_substeps = N_SUBSTEPS
    fields = ("qpos", "qvel", "site_xpos")
    fields_before = ()

    def __post_init__(self) -> None:
        family = self.spec.definition
        model = self.model
        self.n_hands = len(family.layout.hands)
        self.n_objects = family.n_objects
        self.hand_qpos, self.hand_qvel = zip(
            *(_joint_addresses(model, _hand_joints(model, h, self.n_hands)) for h in range(self.n_hands))
        )
        self.object_qpos, self.object_qvel = zip(
            *(_joint_addresses(model, [free_joint(OBJECT, k)]) for k in range(self.n_objects))
        )
        self.target_qpos = tuple(_joint_addresses(model, [free_joint(TARGET, k)])[0] for k in range(self.n_objects))
        self._achieved_index = np.concatenate(self.object_qpos)
        self.goal_size = 7 * self.n_objects if family.has_goal else 0
        self._observation_index = self._build_observation_index()
        self.observation_size = len(self._observation_index)
        self.controls = ControlMap(model)
        # the action dimensions that command moving hand bases (none for fixed hands)
        bases = {hand_actuator(axis.name, h) for h in range(self.n_hands) for axis in BASE_AXES}
        self.base_actuators = np.array([i for i in range(model.nu) if model.actuator(i).name in bases], dtype=int)
        if family.has_goal:
            self.pose_reward = PoseReward(
                self.spec.reward_type, family.pos_weight, family.reward_scale, floor_z=family.floor_z_dropped
            )
        else:
            self.pen_top = model.site(site(OBJECT, "top")).id
            self.pen_bottom = model.site(site(OBJECT, "bottom")).id
            self.pen_spin_dof = int(self.object_qvel[0][PEN_SPIN_AXIS])

    @classmethod
    def from_spec(cls, spec: TaskSpec) -> Task:
        family = spec.definition
        return cls(spec, build_model(family.layout, spec.object))

    def observation_parts(self) -> list[tuple[str, str, np.ndarray]]:
        """The observation in order, as ``(what, "qpos" or "qvel", indices into that array)``.

        Two hands: each hand's qpos then qvel, then per object position, quaternion, linear and
        angular velocity. One hand (gym's order): hand qpos, hand qvel, object velocities, object
        position, quaternion. The observation index and the documented layout
        (:mod:`dexterity.envs.layout`) are both made from this list.
        """
        parts: list[tuple[str, str, np.ndarray]] = []
        for h, (qpos, qvel) in enumerate(zip(self.hand_qpos, self.hand_qvel)):
            hand = f"hand {h + 1}" if self.n_hands > 1 else "hand"
            parts += [(f"{hand} joint positions", "qpos", qpos), (f"{hand} joint velocities", "qvel", qvel)]
        for k, (qpos, qvel) in enumerate(zip(self.object_qpos, self.object_qvel)):
            name = f"object {k + 1}" if self.n_objects > 1 else "object"
            pose = [
                (f"{name} position", "qpos", qpos[:3]),
                (f"{name} orientation (quaternion w x y z)", "qpos", qpos[3:]),
            ]
            velocity = [
                (f"{name} linear velocity (world frame)", "qvel", qvel[:3]),
                (f"{name} angular velocity (body frame)", "qvel", qvel[3:]),
            ]
            parts += pose + velocity if self.n_hands == 2 else velocity + pose
        return parts

    def _build_observation_index(self) -> np.ndarray:
        """Indices into ``concat(qpos, qvel)`` that give the observation in the original order."""
        nq = self.model.nq
        return np.concatenate([index + (nq if kind == "qvel" else 0) for _, kind, index in self.observation_parts()])

    @property
    def action_size(self) -> int:
        return self.model.nu

    def observation(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        return np.concatenate([qpos, qvel], axis=-1)[..., self._observation_index]

    def achieved_goal(self, qpos: np.ndarray) -> np.ndarray:
        return qpos[..., self._achieved_index]

    def pose_errors(self, qpos: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (metres) and rotation (radians) of every object from its goal, ``(..., objects)``
        each: the success test's own measure, so the planner's phase switch and the analyses of
        finished episodes read arrival as the environment scores it."""
        return pose_distances(self.achieved_goal(qpos), goal)

    def evaluate(
        self, qpos: np.ndarray, qvel: np.ndarray, site_xpos: np.ndarray, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(reward, success)`` of the state reached by a step, each of the leading shape.

        ``site_xpos`` is read as MuJoCo leaves it after ``mj_step`` (one substep behind qpos),
        which is how the PenSpin reward was defined and published.
        """
        if self.spec.definition.has_goal:
            return self.pose_reward.evaluate(qpos[..., self._achieved_index], goal)
        reward = pen_spin_reward(
            qvel[..., self.pen_spin_dof], site_xpos[..., self.pen_top, 2], site_xpos[..., self.pen_bottom, 2]
        )
        return reward, np.zeros_like(reward)

    def residual(self, now, goal) -> np.ndarray:
        """:meth:`PoseReward.residual` of the state reached by a step, for the rollout engine."""
        if not self.spec.definition.has_goal:
            raise ValueError(
                f"the {self.spec.family} task has no goal pose, and a pose residual needs one:"
                " plan it with residual_weight 0"
            )
        return self.pose_reward.residual(now["qpos"][..., self._achieved_index], goal)

    def outcome(self, now, before, goal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` for the rollout engine; the suite's episodes never terminate."""
        reward, success = self.evaluate(now["qpos"], now["qvel"], now["site_xpos"], goal)
        return reward, success, np.zeros_like(reward)
