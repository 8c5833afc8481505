"""Convert the SCDM authors' published trajectories into this project's :class:`Demonstration` files.

The authors (Charlesworth & Montana, ICML 2021) published TOPDM planner trajectories and PenSpin
demonstrations as pickles of mujoco-py states (MuJoCo 2.0). This module turns either those raw
pickles (read statically by :mod:`dexterity.data.scdm`, never unpickled) or their converted
``.npz`` copies (``shared/data/scdm``, see its README) into demonstrations that the rest of the
project (replay, Minari export, TD3 from demonstrations) reads like its own planner output.

What a converted file holds, and why:

- **States** are rebuilt on *our* model: ``mj_resetData``, then the published time, qpos and
  qvel, ``ctrl = task.controls(action that led into that state)`` (the zero action of the reset
  for the first state), as in the states the planner's runner records, ``mj_forward``, and
  ``read_state``. The original MjSimState has no warm start or controls, so those cannot be
  restored; the warm start is 0. The target marker's free joint is kept as stored: it never held
  the goal (the README explains why), and ``goal`` is what the reward uses.
- **Prerun trajectories** have T+1 states and T actions: ``initial_state`` is state 0 and
  ``states`` are states 1..T; actions, rewards and success are copied; ``goal`` is the published
  goal; the planner's per-iteration best scores become ``plan_best_scores``/``plan_iterations``.
  The two-object files store success per object, (T, 2): ``success`` becomes what the environment
  reports (1 where every object succeeds) and ``success_per_object`` keeps the published flags.
- **PenSpin demonstrations** have T states and T actions, but the state reached by the last
  action was not published. A demonstration needs the state after every action, so the last
  action and its reward are dropped: T-1 steps (``actions[:-1]``, ``states[1:]``,
  ``rewards[:-1]``). PenSpin has no goal and no success (``goal`` empty, success 0).
- Unknown provenance is marked, not invented: ``seed`` -1, ``plan_seconds`` NaN,
  ``plan_sim_steps`` 0, and ``versions["original"]`` names the authors' simulator.

The authors' environment ids map to ours by :data:`ENV_ALIASES`: the single-hand "Full" tasks
are the paper's modified ones (full rotation, 1 cm), registered here as ``...FullPaper-v0``.

Reading a published file and checking its arrays is :mod:`dexterity.data.scdm`'s job
(:func:`read_scdm_record`); this module checks only what depends on the environment.
"""

from __future__ import annotations

import functools
import glob
import os
from pathlib import Path, PurePosixPath

import mujoco
import numpy as np

from dexterity.data.demonstration import (
    Demonstration,
    DemonstrationError,
    all_objects_success,
    expand_paths,
    load_demonstration,
)
from dexterity.data.scdm import SUFFIXES, ScdmFormatError, read_scdm_record, record_kind
from dexterity.envs.registry import TASKS, task_spec
from dexterity.envs.task import Task
from dexterity.provenance import library_versions
from dexterity.sim.state import read_state, state_size

__all__ = [
    "ENV_ALIASES",
    "ScdmConversionError",
    "convert_record",
    "convert_scdm",
    "import_scdm",
    "infer_env_id",
    "read_scdm_record",
    "record_kind",
]

# The authors' environment ids (prerun folder names) and data folder names -> our registered ids.
# Every id registered in TASKS (the two-hand ids, for example) also maps to itself.
_AUTHOR_IDS = {
    "HandManipulatePenFull-v0": "HandManipulatePenFullPaper-v0",
    "HandManipulateBlockFull-v0": "HandManipulateBlockFullPaper-v0",
}
# shared/data/scdm/penspin_demos, and where the authors keep them
_PENSPIN_FOLDERS = ("penspin_demos", "TD3_plus_demos/demonstrations")
ENV_ALIASES: dict[str, str] = {**_AUTHOR_IDS, **dict.fromkeys(_PENSPIN_FOLDERS, "PenSpin-v0")}
ORIGINAL_SIMULATOR = "MuJoCo 2.0 / mujoco-py"
_NOTES = {
    "prerun": (
        "TOPDM trajectory published by the SCDM authors (MuJoCo 2.0, original models). States rebuilt on this "
        "project's model from the published time/qpos/qvel: warm start 0, ctrl = controls of the action that led "
        "into that state (the zero action first). The target joint is as published and does not hold the goal."
    ),
    "penspin": (
        "PenSpin demonstration published by the SCDM authors (MuJoCo 2.0, original model). The state after the "
        "last action was not published, so the last action and reward are dropped (T-1 steps). States rebuilt "
        "on this project's model from the published time/qpos/qvel: warm start 0, ctrl = controls of the action "
        "that led into that state (the zero action first)."
    ),
}
_PER_OBJECT_NOTE = (
    " Success was published per object: success is 1 where every object succeeds (what the environment reports), "
    "success_per_object holds the published flags."
)


# One error for a published file that cannot be used, read or converted (it names the file). The
# old name stays for callers that catch it.
ScdmConversionError = ScdmFormatError


def _fail(path: str | os.PathLike, reason: str) -> ScdmConversionError:
    return ScdmConversionError(f"{os.fspath(path)}: {reason}")


# ---------------------------------------------------------------------------------- environment id


def _alias(name: str) -> str | None:
    if name in TASKS:
        return name
    return ENV_ALIASES.get(name)


def infer_env_id(path: str | os.PathLike, record: dict[str, np.ndarray]) -> str:
    """Our env id from the file's folder (``prerun/<EnvId>/``, ``penspin_demos/``) or its ``source``.

    The folder wins because a user may have sorted files into folders named after our own ids;
    ``source`` (the original repository path) is the fallback for files moved elsewhere.
    """
    candidates = [Path(path).parent.name]
    if "source" in record and record["source"].dtype.kind == "U" and record["source"].shape == ():
        source = PurePosixPath(str(record["source"]).replace("\\", "/"))
        candidates += [source.parent.name, f"{source.parent.parent.name}/{source.parent.name}"]
    for candidate in candidates:
        env_id = _alias(candidate)
        if env_id is not None:
            return env_id
    raise _fail(
        path,
        f"cannot infer the environment id from the folder or the source path (tried {candidates}); "
        f"pass env_id explicitly (known SCDM names: {', '.join(sorted(ENV_ALIASES))})",
    )


@functools.cache
def _task(env_id: str) -> Task:
    """One compiled task per env id: building the model is the slow part of a conversion."""
    return Task.from_spec(task_spec(env_id))


def _check_env(path: Path, record: dict[str, np.ndarray], kind: str, env_id: str, task: Task) -> None:
    model = task.model
    for key, width in (("qpos", model.nq), ("qvel", model.nv), ("actions", model.nu)):
        if record[key].shape[-1] != width:
            raise _fail(
                path,
                f"{key} has width {record[key].shape[-1]}, but {env_id}'s model has {width}; "
                "is this file from another environment?",
            )
    has_goal = task.spec.definition.has_goal
    if (kind == "penspin") == has_goal:
        raise _fail(path, f"a {kind} record cannot be a demonstration of {env_id} (goal task: {has_goal})")
    if kind == "penspin" and len(record["actions"]) < 2:
        raise _fail(path, f"a PenSpin demonstration needs at least 2 states, found {len(record['actions'])}")
    if kind == "prerun" and record["goal"].shape != (task.goal_size,):
        raise _fail(path, f"goal has shape {record['goal'].shape}, {env_id} needs ({task.goal_size},)")
    success = record.get("success")
    if success is not None and success.ndim == 2 and success.shape[1] != task.n_objects:
        raise _fail(path, f"success is stored for {success.shape[1]} objects, {env_id} has {task.n_objects}")
    observed = record.get("observations")
    if observed is not None and not np.array_equal(task.observation(record["qpos"], record["qvel"]), observed):
        raise _fail(path, f"the stored observations do not follow from qpos/qvel in {env_id}'s layout")


# ---------------------------------------------------------------------------------- conversion


def _states(task: Task, record: dict[str, np.ndarray]) -> np.ndarray:
    """Integration states of our model for every published state (see the module docstring)."""
    model = task.model
    data = mujoco.MjData(model)
    actions = record["actions"]
    out = np.empty((len(record["time"]), state_size(model)))
    for t in range(len(out)):
        mujoco.mj_resetData(model, data)
        data.time = record["time"][t]
        data.qpos[:] = record["qpos"][t]
        data.qvel[:] = record["qvel"][t]
        # as in the runner's states: the controls that led into the state (the reset's zero action first)
        data.ctrl[:] = task.controls(actions[t - 1] if t else np.zeros(model.nu))
        mujoco.mj_forward(model, data)
        out[t] = read_state(model, data)
    return out


def convert_record(
    record: dict[str, np.ndarray], env_id: str, source_path: str | os.PathLike, original_path: str | None = None
) -> Demonstration:
    """A :class:`Demonstration` of ``env_id`` from checked published arrays (see :func:`read_scdm_record`)."""

    path = Path(source_path)
    kind = record_kind(record)
    task = _task(env_id)
    _check_env(path, record, kind, env_id, task)
    model = task.model
    states = _states(task, record)
    actions = np.asarray(record["actions"], dtype=np.float64)
    rewards = np.asarray(record["rewards"], dtype=np.float64)
    per_object = np.zeros((0, 0))
    note = _NOTES[kind]
    if kind == "prerun":
        steps = len(actions)
        success = np.asarray(record["success"], dtype=np.float64)
        if success.ndim == 2:
            per_object, success, note = success, all_objects_success(success), note + _PER_OBJECT_NOTE
        goal = np.asarray(record["goal"], dtype=np.float64)
        lengths = record["best_rewards_it_len"]
        best = np.split(np.asarray(record["best_rewards_it"], dtype=np.float64), np.cumsum(lengths)[:-1])
    else:  # the state after the last action is missing: keep T-1 steps
        steps = len(actions) - 1
        actions, rewards = actions[:-1], rewards[:-1]
        success, goal = np.zeros(steps), np.zeros(0)
        best = [np.zeros(0)] * steps
    if original_path is None and "source" in record:
        original_path = str(record["source"])
    return Demonstration(
        env_id=env_id,
        seed=-1,
        initial_state=states[0],
        goal=goal,
        layout=np.array([model.nq, model.nv, model.nu, state_size(model)]),
        config={"source": "scdm", "source_path": str(path), "original_path": original_path, "note": note},
        versions={**library_versions(), "original": ORIGINAL_SIMULATOR},
        actions=list(actions),
        states=list(states[1 : steps + 1]),
        rewards=[float(r) for r in rewards],
        success=[float(s) for s in success],
        plan_best_scores=list(best),
        plan_seconds=[float("nan")] * steps,
        plan_sim_steps=[0] * steps,
        success_per_object=list(per_object),
    )


def _original_path(path: Path, record: dict[str, np.ndarray], env_id: str) -> str:
    """The file's path in the authors' repository (the ``.npz`` files store it; pickles imply it).

    A raw pickle only knows its local path, so the repository path is rebuilt from the env id and
    the file name; this keeps a pickle and its ``.npz`` counterpart converting to the same record.
    """
    source = str(record.get("source", ""))
    if source.startswith("SCDM/"):
        return source
    if record_kind(record) == "penspin":
        return f"SCDM/TD3_plus_demos/demonstrations/{path.stem}.pkl"
    original = {ours: theirs for theirs, ours in _AUTHOR_IDS.items()}.get(env_id, env_id)
    return f"SCDM/TOPDM/prerun_trajectories/{original}/{path.stem}.pkl"


def convert_scdm(path: str | os.PathLike, env_id: str | None = None) -> Demonstration:
    """Convert one published file (raw pickle or converted ``.npz``); ``env_id`` overrides inference."""
    path = Path(path)
    record = read_scdm_record(path)
    if env_id is None:
        env_id = infer_env_id(path, record)
    else:
        env_id = _alias(env_id) or env_id
        if env_id not in TASKS:
            raise _fail(path, f"unknown environment id {env_id!r}; run `dexterity envs` to list them")
    return convert_record(record, env_id, path, _original_path(path, record, env_id))


def read_any_demonstration(path: str | os.PathLike) -> Demonstration:
    """One of our demonstrations as stored, else one of the authors' published files converted.

    For tools that take both (timing, pictures): the error of a file that is neither names both reasons.
    """
    try:
        return load_demonstration(path)
    except DemonstrationError as ours:
        try:
            return convert_scdm(path)
        except DemonstrationError as theirs:
            raise DemonstrationError(
                f"{os.fspath(path)}: neither our demonstration ({ours}) nor a published trajectory ({theirs})"
            ) from None


def read_episode_group(group: str) -> list[Demonstration]:
    """Every episode of one group that the analysis scripts take: a quoted glob, a folder (every
    ``.npz`` and ``.pkl`` below it) or a file, ours or the authors', each read as
    :func:`read_any_demonstration` reads it.

    A glob over a folder of running runs also matches their ``.npz.lock`` files, so a glob keeps
    episode files only; a group the glob matches nothing of is expanded as a path (and its error
    names it).
    """
    matched = sorted(path for path in glob.glob(group) if path.endswith(SUFFIXES))
    return [read_any_demonstration(path) for path in expand_paths(matched or [group], SUFFIXES)]


def import_scdm(paths: list[Path], out_dir: Path, env_id: str | None = None) -> list[Path]:
    """Convert many published files (a folder stands for every ``*.pkl`` and ``*.npz`` below it, at any depth).

    Writes ``<out_dir>/<env_id>/<stem>.npz`` and returns the written paths. Everything is
    converted before anything is written, so a bad file (named in the error) leaves ``out_dir``
    untouched, and two inputs that would write the same output are refused.
    """
    converted: dict[Path, tuple[Path, Demonstration]] = {}
    for source in expand_paths(paths, SUFFIXES, what="SCDM"):
        demo = convert_scdm(source, env_id)
        target = Path(out_dir) / demo.env_id / f"{source.stem}.npz"
        if target in converted:
            raise _fail(source, f"would overwrite the conversion of {converted[target][0]} at {target}")
        converted[target] = (source, demo)
    return [demo.save(target) for target, (_, demo) in converted.items()]
