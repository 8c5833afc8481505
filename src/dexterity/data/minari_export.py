"""Export demonstrations as a Minari dataset, offline, for offline-RL libraries that read Minari.

Each :class:`~dexterity.data.demonstration.Demonstration` becomes one episode. Observations are
not stored in a demonstration (only integration states are), so they are recomputed from the
states with the task's own read-outs: ``Task.observation`` and ``Task.achieved_goal`` on the
state's qpos/qvel are exactly what ``HandEnv.step`` returns, because ``step`` calls the same
functions on the same qpos/qvel after ``mj_step`` (the tests check this against a replay).

Minari's conventions are followed: T+1 observations (the initial one and one after each step),
T actions and rewards, ``terminations`` all False (the suite never terminates), ``truncations``
True on the last step only, and ``infos["is_success"]`` with T+1 entries, the first computed from
the initial state with the task's success test (0 for PenSpin, which has none).

Nothing is downloaded or simulated: Minari estimates ``ref_min_score`` with 100 random-policy
episodes only when ``ref_max_score`` or an expert policy is given, and neither is passed, so no
reference scores are stored (``get_normalized_score`` is unavailable for these datasets).
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import mujoco
import numpy as np

from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.sim.state import state_size, state_slices

if TYPE_CHECKING:  # minari is an optional dependency (the "datasets" extra)
    from minari import MinariDataset

__all__ = ["MinariExportError", "episode_buffer", "export_minari"]

DATASETS_PATH_VARIABLE = "MINARI_DATASETS_PATH"


class MinariExportError(ValueError):
    """Demonstrations that cannot be exported together, or a dataset id that cannot be used."""


def _minari():
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as error:
        raise ImportError(
            f"exporting to Minari needs the datasets extra: pip install 'minari[hdf5]>=0.5,<0.6' ({error})"
        ) from error
    return minari, EpisodeBuffer


@contextlib.contextmanager
def _datasets_path(data_path: Path | None) -> Iterator[None]:
    """Point Minari at ``data_path`` for the duration of the call; restore the caller's setting."""
    if data_path is None:
        yield
        return
    previous = os.environ.get(DATASETS_PATH_VARIABLE)
    os.environ[DATASETS_PATH_VARIABLE] = os.fspath(Path(data_path).resolve())
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(DATASETS_PATH_VARIABLE, None)
        else:
            os.environ[DATASETS_PATH_VARIABLE] = previous


def _observations(env: gym.Env, states: np.ndarray, goal: np.ndarray) -> np.ndarray | dict[str, np.ndarray]:
    """What ``env.step`` would return in each state, from the states' qpos and qvel slices."""
    base = env.unwrapped
    slices = state_slices(base.model)
    qpos, qvel = states[:, slices["qpos"]], states[:, slices["qvel"]]
    observation = base.task.observation(qpos, qvel)
    if not base.family.has_goal:
        return observation
    return {
        "observation": observation,
        "achieved_goal": base.task.achieved_goal(qpos),
        "desired_goal": np.tile(np.asarray(goal, dtype=np.float64), (len(states), 1)),
    }


def _initial_success(env: gym.Env, demo: Demonstration) -> float:
    """``info["is_success"]`` of the initial state, as ``env.reset`` reports it."""
    base = env.unwrapped
    if not base.family.has_goal:
        return 0.0
    qpos = np.asarray(demo.initial_state)[state_slices(base.model)["qpos"]]
    return float(base.task.pose_reward.success(base.task.achieved_goal(qpos), demo.goal))


def episode_buffer(env: gym.Env, demo: Demonstration, episode_id: int) -> Any:
    """One Minari ``EpisodeBuffer`` of ``demo`` in ``env`` (see the module docstring)."""
    _, EpisodeBuffer = _minari()
    steps = demo.steps
    states = np.array([demo.initial_state, *demo.states], dtype=np.float64).reshape(steps + 1, -1)
    success = np.array([_initial_success(env, demo), *demo.success], dtype=np.float64)
    return EpisodeBuffer(
        id=episode_id,
        seed=demo.seed if demo.seed >= 0 else None,  # converted data has no seed (-1)
        observations=_observations(env, states, demo.goal),
        actions=np.array(demo.actions, dtype=np.float64).reshape(steps, -1),  # as executed, float64
        rewards=list(np.asarray(demo.rewards, dtype=np.float64)),
        terminations=[False] * steps,
        truncations=[False] * (steps - 1) + [True],
        infos={"is_success": success},
    )


def _algorithm_name(demos: list[Demonstration]) -> str:
    """From each demo's config: the planner and preset, or the data's source."""
    names = set()
    for demo in demos:
        config = demo.config
        if "source" in config:
            names.add(str(config["source"]))
        else:
            names.add(f"{str(config.get('method', 'planner')).upper()} (preset {config.get('name', 'custom')})")
    return " + ".join(sorted(names))


def _next_free_id(dataset_id: str) -> str:
    """The first version of ``dataset_id`` that does not exist yet, to suggest in an error."""
    from minari.dataset.minari_dataset import gen_dataset_id, parse_dataset_id
    from minari.storage import get_dataset_path

    namespace, name, version = parse_dataset_id(dataset_id)
    while get_dataset_path(gen_dataset_id(namespace, name, version)).exists():
        version += 1
    return gen_dataset_id(namespace, name, version)


def _mujoco_requirement() -> str:
    """States are simulator-independent, but replaying them step for step needs this MuJoCo major."""
    major = int(mujoco.__version__.split(".")[0])
    return f"mujoco>={major}.0,<{major + 1}"


def _load(demo_paths: list[Path]) -> list[Demonstration]:
    if not demo_paths:
        raise MinariExportError("no demonstrations to export")
    demos = [load_demonstration(path) for path in demo_paths]
    env_ids = {demo.env_id: path for demo, path in zip(demos, demo_paths)}
    if len(env_ids) > 1:
        listing = ", ".join(f"{env_id} ({path})" for env_id, path in env_ids.items())
        raise MinariExportError(f"a Minari dataset holds one environment, but the demonstrations are from {listing}")
    empty = [str(path) for demo, path in zip(demos, demo_paths) if demo.steps == 0]
    if empty:
        raise MinariExportError(f"demonstrations without steps cannot be episodes: {', '.join(empty)}")
    return demos


def export_minari(
    demo_paths: list[Path],
    dataset_id: str,
    data_path: Path | None = None,
    *,
    description: str | None = None,
    algorithm_name: str | None = None,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
) -> MinariDataset:
    """Build the Minari dataset ``dataset_id`` (``[namespace/]name-vN``) from demonstration files.

    All demonstrations must be of one environment id, which is stored as the dataset's (and the
    evaluation) environment so that ``dataset.recover_environment()`` makes it. ``data_path``
    chooses the datasets root (``MINARI_DATASETS_PATH``) for this call only; by default Minari's
    own setting is used. An existing dataset id is refused, with the next free version suggested.
    """
    minari, _ = _minari()
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.storage import get_dataset_path

    try:
        parse_dataset_id(dataset_id)
    except ValueError as error:
        raise MinariExportError(str(error)) from None
    demos = _load([Path(p) for p in demo_paths])
    env_id = demos[0].env_id
    env = gym.make(env_id)
    model = env.unwrapped.model
    layout = np.array([model.nq, model.nv, model.nu, state_size(model)])
    for demo, path in zip(demos, demo_paths):
        if not np.array_equal(demo.layout, layout):
            raise MinariExportError(f"{path}: made on a model of layout {tuple(demo.layout)}, not {tuple(layout)}")
    algorithm = algorithm_name or _algorithm_name(demos)
    with _datasets_path(data_path):
        target = get_dataset_path(dataset_id)
        if target.exists():
            raise MinariExportError(
                f"the Minari dataset {dataset_id} already exists at {target}; datasets are never overwritten, "
                f"choose a new version, e.g. {_next_free_id(dataset_id)}"
            )
        buffers = [episode_buffer(env, demo, k) for k, demo in enumerate(demos)]
        try:
            return minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=env_id,
                eval_env=env_id,
                algorithm_name=algorithm,
                author=author,
                author_email=author_email,
                code_permalink=code_permalink,
                description=description or f"{len(demos)} demonstrations of {env_id} ({algorithm}), from dexterity",
                requirements=["dexterity", _mujoco_requirement()],
                data_format="hdf5",
            )
        except BaseException:
            shutil.rmtree(target, ignore_errors=True)  # created by this call: leave no half-written dataset
            raise
