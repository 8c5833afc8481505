"""Experience: what the planner's own solved episodes did, offered to later plans as sequences to try.

Why: every plan searches from its warm start and random noise, and the phases where the budget runs
short (the catch and the hold after it, the pen's turn in the hand) are ones the planner has already
solved on other seeds. An experience file keeps, for each step of some solved demonstrations, where
the objects stood against their goals and the actions executed from there. A plan with
``experience_rows`` replaces that many of its first population's rows with the executed actions of
the nearest states, one per demonstration, so the search sees what worked before at no extra
rollouts; the score decides whether they are kept (as elites) or lost. This is a nearest-neighbour
policy over the planner's own demonstrations, the non-parametric form of seeding a planner with a
learned proposal: nothing is trained, and every proposal is an exact past action sequence.

The state is described by where each object is and how it moves, relative to its goal, in units of
the success test: position offset over 1 cm, rotation (twice the vector part of the relative
quaternion, about the angle for small ones) over 0.1 rad, linear velocity over 1 cm per control
step. The hands are left out: the actions are joint and base position targets, so a sequence that
held an object in one place leads the hand to the same pose from a nearby one.

Files are ``{root}/{name}/{env_id}.npz`` (:func:`experience_path`), built from a folder of
demonstrations by :func:`build_experience` (``scripts/build_experience.py``). Each records the
environment steps its episodes simulated, which is what the experience cost.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.coupling import check_beta
from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.envs.rotations import quat_conjugate, quat_multiply
from dexterity.files import atomic_write
from dexterity.planning.config import EXPERIENCE_NAME
from dexterity.sim.state import state_slices

FORMAT = "dexterity-experience"
FORMAT_VERSION = 1
EXPERIENCE_ROOT = Path("results/experience")
"""Where :func:`experience_path` looks by default, relative to the working directory (the repository's root
for the scripts and the CLI)."""
POSITION_UNIT = 0.01  # metres: the success test's position tolerance
ROTATION_UNIT = 0.1  # radians: its rotation tolerance
VELOCITY_UNIT = 0.01 / 0.04  # metres per second: 1 cm per control step


class ExperienceError(ValueError):
    """An experience file that cannot be used: its path and the reason."""


def experience_path(name: str, env_id: str, root: str | os.PathLike = EXPERIENCE_ROOT) -> Path:
    """The file of the experience set ``name`` for ``env_id``."""
    if not EXPERIENCE_NAME.fullmatch(name):
        raise ValueError(
            f"an experience name is letters, digits, '.', '_' and '-' (it is part of run names), got {name!r}"
        )
    return Path(root) / name / f"{env_id}.npz"


def object_features(task, qpos: np.ndarray, qvel: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Each object's position, rotation and velocity against its goal, ``(..., 9 x objects)`` (module docstring)."""
    objects = len(getattr(task, "object_qpos", ()))
    if not objects or np.shape(goal)[-1] != 7 * objects:
        raise ValueError(
            f"experience places objects against their goal poses, and {type(task).__name__}"
            f" {getattr(getattr(task, 'spec', None), 'family', '')} has no goal pose for each object"
        )
    parts = []
    for k, (pos_index, vel_index) in enumerate(zip(task.object_qpos, task.object_qvel)):
        pose, target = qpos[..., pos_index], goal[..., 7 * k : 7 * k + 7]
        relative = quat_multiply(quat_conjugate(target[..., 3:]), pose[..., 3:])
        sign = np.where(relative[..., :1] < 0, -1.0, 1.0)  # q and -q are one rotation
        parts += [
            (pose[..., :3] - target[..., :3]) / POSITION_UNIT,
            2.0 * sign * relative[..., 1:] / ROTATION_UNIT,
            qvel[..., vel_index[:3]] / VELOCITY_UNIT,
        ]
    return np.concatenate(parts, axis=-1)


def uncouple(actions: np.ndarray, previous: np.ndarray, has_previous: np.ndarray, beta: float) -> np.ndarray:
    """The means ``mu`` (in [-1, 1]) whose coupled sequence from ``previous (N, nu)`` is ``actions (N, tau, nu)``,
    as near as the clip allows: ``mu_s = (a_s - (1 - beta) a_{s-1}) / beta``, the first step against
    ``previous`` where ``has_previous``, itself otherwise (:mod:`dexterity.coupling`)."""
    beta = check_beta(beta)
    before = np.concatenate([previous[:, None], actions[:, :-1]], axis=1)
    means = (actions - (1.0 - beta) * before) / beta
    means[:, 0] = np.where(np.asarray(has_previous)[:, None], means[:, 0], actions[:, 0])
    return np.clip(means, -1.0, 1.0)


@dataclass(frozen=True, eq=False)
class Experience:
    """Solved episodes of one task as ``features (E, T, F)`` of the state before each step and the
    ``actions (E, T, nu)`` executed from it; ``sources`` names the demonstrations and ``sim_steps``
    is what planning them simulated."""

    env_id: str
    features: np.ndarray
    actions: np.ndarray
    sources: tuple[str, ...]
    sim_steps: int

    def __post_init__(self) -> None:
        if self.features.ndim != 3 or self.actions.ndim != 3 or self.features.shape[:2] != self.actions.shape[:2]:
            raise ValueError(
                f"experience needs features (E, T, F) and actions (E, T, nu) of the same episodes and steps, got"
                f" {self.features.shape} and {self.actions.shape}"
            )
        if len(self.sources) != len(self.features):
            raise ValueError(f"{len(self.features)} episodes of experience but {len(self.sources)} sources")
        if not (np.all(np.isfinite(self.features)) and np.all(np.isfinite(self.actions))):
            raise ValueError("experience holds NaN or infinite numbers")

    @property
    def episodes(self) -> int:
        return len(self.features)

    @property
    def digest(self) -> str:
        """A short hash of what the plans draw on: a run records it, so that it never resumes with other
        experience under the same name."""
        content = hashlib.sha256(np.ascontiguousarray(self.features).tobytes())
        content.update(np.ascontiguousarray(self.actions).tobytes())
        return content.hexdigest()[:16]

    def proposals(self, features: np.ndarray, count: int, length: int) -> np.ndarray:
        """``(min(count, episodes), length, nu)`` action sequences: in each episode the step whose
        state lies nearest ``features``, and the actions executed from it on, held at the episode's
        last past its end; the ``count`` episodes whose nearest step lies nearest, nearest first."""
        distance = np.square(self.features - np.asarray(features)[None, None]).sum(axis=2)
        nearest_step = np.argmin(distance, axis=1)
        order = np.argsort(distance[np.arange(self.episodes), nearest_step], kind="stable")[:count]
        steps = self.actions.shape[1]
        taken = np.minimum(nearest_step[order, None] + np.arange(length)[None], steps - 1)
        return self.actions[order[:, None], taken]


def build_experience(demos: Sequence[Demonstration], task, names: Sequence[str]) -> Experience:
    """The experience of ``demos`` (solved episodes of ``task``'s one environment, all of one length),
    ``names`` naming each; refused where they are not."""
    if not demos:
        raise ValueError("experience needs at least one solved demonstration")
    env_ids = sorted({demo.env_id for demo in demos})
    lengths = sorted({demo.steps for demo in demos})
    if len(env_ids) > 1 or len(lengths) > 1:
        raise ValueError(f"experience is of one task and episode length, got {env_ids} and lengths {lengths}")
    unsolved = [name for name, demo in zip(names, demos) if not demo.solved]
    if unsolved:
        raise ValueError(f"experience is built from solved episodes; not solved: {', '.join(unsolved)}")
    model = task.model
    slices = state_slices(model)
    layout = [model.nq, model.nv, model.nu]
    features, actions = [], []
    for name, demo in zip(names, demos):
        if list(demo.layout[:3]) != layout:
            raise ValueError(f"{name} has the layout {list(demo.layout[:3])}, this task's model {layout}")
        before = np.concatenate([np.asarray(demo.initial_state)[None], np.asarray(demo.states)[:-1]])
        features.append(object_features(task, before[:, slices["qpos"]], before[:, slices["qvel"]], demo.goal))
        actions.append(np.asarray(demo.actions))
    cost = sum(int(sum(demo.plan_sim_steps)) for demo in demos)
    return Experience(env_ids[0], np.stack(features), np.stack(actions), tuple(names), cost)


def solved_in_folder(folder: str | os.PathLike, env_id: str, seeds: Sequence[int], steps: int) -> list[Path]:
    """The finished ``steps``-step demonstrations of ``env_id`` in ``folder`` (run file names,
    ``{env_id}_{method}_seed{seed}...npz``) of the given seeds that are solved at the last step, sorted."""
    wanted = {int(seed) for seed in seeds}
    pattern = re.compile(rf"{re.escape(env_id)}_.+_seed(\d+)(_from\d+)?(_attempt\d+)?\.npz")
    found = []
    for path in sorted(Path(folder).glob(f"{env_id}_*.npz")):
        match = pattern.fullmatch(path.name)
        if match is None or int(match[1]) not in wanted:
            continue
        demo = load_demonstration(path)
        if demo.steps == steps and demo.solved:
            found.append(path)
    return found


def save_experience(path: str | os.PathLike, experience: Experience) -> Path:
    arrays = {
        "format": np.array(FORMAT),
        "version": np.array(FORMAT_VERSION),
        "env_id": np.array(experience.env_id),
        "features": experience.features,
        "actions": experience.actions,
        "sources": np.array(json.dumps(list(experience.sources))),
        "sim_steps": np.array(experience.sim_steps),
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda handle: np.savez_compressed(handle, **arrays))


def load_experience(path: str | os.PathLike, env_id: str, nu: int | None = None) -> Experience:
    """The experience in ``path``, checked to be this project's, of ``env_id`` and (unless None) of ``nu`` actions."""
    path = Path(path)
    if not path.is_file():
        where = "" if path.is_absolute() else f" (looked for from the working directory {Path.cwd()})"
        raise ExperienceError(
            f"{path}: no such experience file{where}; build it from solved demonstrations with"
            " scripts/build_experience.py"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except Exception as error:  # a truncated zip, a pickle, not an npz at all
        raise ExperienceError(f"{path}: not a readable experience file ({error})") from error
    if str(arrays.get("format", "")) != FORMAT:
        raise ExperienceError(f"{path}: not an experience file (format {str(arrays.get('format', 'missing'))!r})")
    if int(arrays.get("version", -1)) != FORMAT_VERSION:
        raise ExperienceError(
            f"{path}: experience format version {arrays.get('version')}, this code reads {FORMAT_VERSION}"
        )
    if str(arrays["env_id"]) != env_id:
        raise ExperienceError(f"{path}: experience of {arrays['env_id']}, not of {env_id}")
    try:
        experience = Experience(
            env_id,
            np.asarray(arrays["features"], dtype=np.float64),
            np.asarray(arrays["actions"], dtype=np.float64),
            tuple(json.loads(str(arrays["sources"]))),
            int(arrays["sim_steps"]),
        )
    except (KeyError, ValueError) as error:
        raise ExperienceError(f"{path}: damaged experience file ({error})") from error
    if nu is not None and experience.actions.shape[2] != nu:
        raise ExperienceError(f"{path}: actions of {experience.actions.shape[2]} dimensions, the task has {nu}")
    return experience
