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
- **PenSpin demonstrations** have T states and T actions, but the state reached by the last
  action was not published. A demonstration needs the state after every action, so the last
  action and its reward are dropped: T-1 steps (``actions[:-1]``, ``states[1:]``,
  ``rewards[:-1]``). PenSpin has no goal and no success (``goal`` empty, success 0).
- Unknown provenance is marked, not invented: ``seed`` -1, ``plan_seconds`` NaN,
  ``plan_sim_steps`` 0, and ``versions["original"]`` names the authors' simulator.

The authors' environment ids map to ours by :data:`ENV_ALIASES`: the single-hand "Full" tasks
are the paper's modified ones (full rotation, 1 cm), registered here as ``...FullPaper-v0``.
"""

from __future__ import annotations

import functools
import os
import zipfile
from pathlib import Path, PurePosixPath

import mujoco
import numpy as np

from dexterity.data.demonstration import Demonstration, DemonstrationError
from dexterity.data.scdm import read_scdm_trajectory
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
_ZIP_MAGIC = b"PK\x03\x04"  # every .npz is a zip archive
_STATE_KEYS = ("time", "qpos", "qvel", "actions", "rewards")
_PRERUN_KEYS = (*_STATE_KEYS, "success", "goal", "best_rewards_it", "best_rewards_it_len")
_PENSPIN_KEYS = (*_STATE_KEYS, "observations")
_RANKS = {"qpos": 2, "qvel": 2, "actions": 2, "observations": 2}  # every other array is 1-d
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


class ScdmConversionError(DemonstrationError):
    """A published trajectory that cannot be converted: the file and the reason."""


def _fail(path: str | os.PathLike, reason: str) -> ScdmConversionError:
    return ScdmConversionError(f"{os.fspath(path)}: {reason}")


# ---------------------------------------------------------------------------------- reading


def record_kind(record: dict[str, np.ndarray]) -> str:
    """``"prerun"`` (planner trajectory, has planner statistics) or ``"penspin"`` (has observations)."""
    if "best_rewards_it" in record:
        return "prerun"
    if "observations" in record:
        return "penspin"
    return "unknown"


def read_scdm_record(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The published arrays of one file, raw pickle or converted ``.npz``, told apart by content.

    A zip archive is read with ``np.load(allow_pickle=False)``; anything else goes to the static
    pickle decoder, which refuses (with :class:`~dexterity.data.scdm.ScdmFormatError`) whatever is
    not plain data. Either way the arrays are checked for consistent shapes before use.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            magic = handle.read(len(_ZIP_MAGIC))
    except OSError as error:
        raise _fail(path, f"cannot read the file: {error}") from None
    if magic == _ZIP_MAGIC:
        try:
            with np.load(path, allow_pickle=False) as archive:
                record = {key: archive[key] for key in archive.files}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
            raise _fail(path, f"not a readable .npz file (truncated or corrupt?): {error}") from None
        if "format" in record:
            raise _fail(path, f"already a converted demonstration (format {str(record['format'])!r})")
    else:
        record = read_scdm_trajectory(path)
    _check_record(path, record)
    return record


def _check_record(path: Path, record: dict[str, np.ndarray]) -> None:
    """Refuse a record whose arrays are missing, of the wrong rank or length, or non-finite.

    The pickle decoder already checks its own output; ``.npz`` files get the same scrutiny here so
    that a hand-edited or foreign archive fails with its name, not deep inside NumPy.
    """
    kind = record_kind(record)
    if kind == "unknown":
        raise _fail(path, f"neither a TOPDM prerun trajectory nor a PenSpin demonstration; keys {sorted(record)}")
    required = _PRERUN_KEYS if kind == "prerun" else _PENSPIN_KEYS
    missing = [k for k in required if k not in record]
    if missing:
        raise _fail(path, f"{kind} record lacks {', '.join(missing)}")
    for key in required:
        rank = _RANKS.get(key, 1)
        if record[key].ndim != rank or not np.issubdtype(record[key].dtype, np.number):
            raise _fail(path, f"{key} is not a numeric array of rank {rank} (shape {record[key].shape})")
    steps = len(record["actions"])
    n_states = steps + 1 if kind == "prerun" else steps
    if kind == "penspin" and steps < 2:
        raise _fail(path, f"a PenSpin demonstration needs at least 2 states, found {steps}")
    per_step = ("rewards", "success", "best_rewards_it_len") if kind == "prerun" else ("rewards", "observations")
    lengths = {"time": n_states, "qpos": n_states, "qvel": n_states, **dict.fromkeys(per_step, steps)}
    for key, length in lengths.items():
        if len(record[key]) != length:
            raise _fail(path, f"{key} has {len(record[key])} entries, expected {length} for {steps} actions")
    if kind == "prerun":
        iterations = record["best_rewards_it_len"]
        if (
            iterations.dtype.kind not in "iu"
            or (iterations < 0).any()
            or iterations.sum() != len(record["best_rewards_it"])
        ):
            raise _fail(path, "best_rewards_it_len does not split best_rewards_it into per-step runs")
    for key in ("time", "qpos", "qvel", "actions"):
        if not np.isfinite(record[key]).all():
            raise _fail(path, f"{key} holds NaN or inf")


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
    if kind == "prerun" and record["goal"].shape != (task.goal_size,):
        raise _fail(path, f"goal has shape {record['goal'].shape}, {env_id} needs ({task.goal_size},)")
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
    if kind == "prerun":
        steps = len(actions)
        success = np.asarray(record["success"], dtype=np.float64)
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
        config={"source": "scdm", "source_path": str(path), "original_path": original_path, "note": _NOTES[kind]},
        versions={**library_versions(), "original": ORIGINAL_SIMULATOR},
        actions=list(actions),
        states=list(states[1 : steps + 1]),
        rewards=[float(r) for r in rewards],
        success=[float(s) for s in success],
        plan_best_scores=list(best),
        plan_seconds=[float("nan")] * steps,
        plan_sim_steps=[0] * steps,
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


def _expand(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.suffix in (".pkl", ".npz") and p.is_file())
            if not found:
                raise _fail(path, "folder holds no .pkl or .npz files")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise _fail(path, "no such file or folder")
    return files


def import_scdm(paths: list[Path], out_dir: Path, env_id: str | None = None) -> list[Path]:
    """Convert many published files (folders expand to their ``*.pkl`` and ``*.npz``).

    Writes ``<out_dir>/<env_id>/<stem>.npz`` and returns the written paths. Everything is
    converted before anything is written, so a bad file (named in the error) leaves ``out_dir``
    untouched, and two inputs that would write the same output are refused.
    """
    converted: dict[Path, tuple[Path, Demonstration]] = {}
    for source in _expand(paths):
        demo = convert_scdm(source, env_id)
        target = Path(out_dir) / demo.env_id / f"{source.stem}.npz"
        if target in converted:
            raise _fail(source, f"would overwrite the conversion of {converted[target][0]} at {target}")
        converted[target] = (source, demo)
    return [demo.save(target) for target, (_, demo) in converted.items()]
