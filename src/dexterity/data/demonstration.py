"""The demonstration file: one planned (or recorded) episode, versioned ``.npz``.

Plain arrays only (``numpy.load`` with ``allow_pickle=False`` reads it), validated on load so
that a truncated, corrupt or foreign file gives a :class:`DemonstrationError` naming the
problem, never a failure deep inside NumPy.

=================== ================ ==========================================================
key                 shape            meaning
=================== ================ ==========================================================
format              ()               ``"dexterity-demonstration"``
version             ()               format version (:data:`FORMAT_VERSION`)
env_id              ()               registered environment id
seed                ()               seed of ``env.reset`` and the planner
initial_state       (nstate,)        ``mjSTATE_INTEGRATION`` of the first state
goal                (goal,)          desired goal (empty for PenSpin)
actions             (T, nu)          executed environment actions
states              (T, nstate)      integration state after each step
rewards, success    (T,)             reward and ``info["is_success"]`` of each step
success_per_object  (T, k)           optional: each of the k objects' success; ``success`` is 1
                                     where all are (converted two-object SCDM files hold it)
plan_best_scores    (sum iters,)     planner's best score after each iteration, all steps
plan_iterations     (T,)             iterations per step (split ``plan_best_scores`` by it)
plan_seconds        (T,)             wall time of each step's planning
plan_sim_steps      (T,)             environment steps simulated for each step's plan
layout              (4,)             nq, nv, nu, nstate of the model (checked on load)
config, versions    ()               JSON: planner configuration; library versions
checkpoint_planner  ()               optional, a planner's resume state, JSON: ``previous_action``
                                     (nu numbers), ``rng`` (NumPy bit-generator state),
                                     ``has_best``, ``has_elites``, ``bank`` (banked iterations)
checkpoint_previous (knots, nu)      optional (with ``checkpoint_planner``): the last plan's best
_best                                decision variables; ``(0,)`` before the first plan
checkpoint_previous (k, knots, nu)   optional (when ``has_elites``): the elites it kept
_elites
=================== ================ ==========================================================

Files without the optional keys load as before; a file that has one is validated like the rest,
and a key the format does not list is refused (it would otherwise be dropped on the next save).
A run's file is both its demonstration and, while it is unfinished, its checkpoint: the planner
state rides along so that one atomic write keeps both in step.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexterity.files import atomic_write

FORMAT = "dexterity-demonstration"
FORMAT_VERSION = 1
_ARRAYS = (
    "initial_state",
    "goal",
    "actions",
    "states",
    "rewards",
    "success",
    "plan_best_scores",
    "plan_iterations",
    "plan_seconds",
    "plan_sim_steps",
    "layout",
)
_STRINGS = ("format", "env_id", "config", "versions")
PER_OBJECT = "success_per_object"  # an optional key
CHECKPOINT_KEYS = ("checkpoint_planner", "checkpoint_previous_best", "checkpoint_previous_elites")
_CHECKPOINT_META = {"previous_action": list, "rng": dict, "has_best": bool}


class DemonstrationError(ValueError):
    """A demonstration file that cannot be used: its path and the reason."""


@dataclass
class Demonstration:
    env_id: str
    seed: int
    initial_state: np.ndarray
    goal: np.ndarray
    layout: np.ndarray
    config: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    actions: list[np.ndarray] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    success: list[float] = field(default_factory=list)
    plan_best_scores: list[np.ndarray] = field(default_factory=list)
    plan_seconds: list[float] = field(default_factory=list)
    plan_sim_steps: list[int] = field(default_factory=list)
    # optional: each object's success at each step; empty where not recorded (see the format table)
    success_per_object: list[np.ndarray] = field(default_factory=list)
    # optional: the planner's resume state (the ``checkpoint_*`` keys of the format table)
    checkpoint: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def solved(self) -> bool:
        """Success at the last step, the paper's criterion."""
        return bool(self.success) and self.success[-1] == 1.0

    def record(self, action, state, reward, success, best_scores, seconds, sim_steps) -> None:
        self.actions.append(np.asarray(action, dtype=np.float64))
        self.states.append(np.asarray(state, dtype=np.float64))
        self.rewards.append(float(reward))
        self.success.append(float(success))
        self.plan_best_scores.append(np.asarray(best_scores, dtype=np.float64))
        self.plan_seconds.append(float(seconds))
        self.plan_sim_steps.append(int(sim_steps))

    def arrays(self) -> dict[str, np.ndarray]:
        nu, nstate = int(self.layout[2]), int(self.layout[3])
        optional = {}
        if self.success_per_object:
            optional[PER_OBJECT] = np.array(self.success_per_object, dtype=np.float64).reshape(self.steps, -1)
        optional.update(self.checkpoint)
        return {
            "format": np.array(FORMAT),
            "version": np.array(FORMAT_VERSION),
            "env_id": np.array(self.env_id),
            "seed": np.array(self.seed),
            "initial_state": np.asarray(self.initial_state, dtype=np.float64),
            "goal": np.asarray(self.goal, dtype=np.float64),
            "actions": np.array(self.actions, dtype=np.float64).reshape(-1, nu),
            "states": np.array(self.states, dtype=np.float64).reshape(-1, nstate),
            "rewards": np.array(self.rewards, dtype=np.float64),
            "success": np.array(self.success, dtype=np.float64),
            "plan_best_scores": np.concatenate(self.plan_best_scores) if self.plan_best_scores else np.zeros(0),
            "plan_iterations": np.array([len(b) for b in self.plan_best_scores], dtype=np.int64),
            "plan_seconds": np.array(self.plan_seconds, dtype=np.float64),
            "plan_sim_steps": np.array(self.plan_sim_steps, dtype=np.int64),
            "layout": np.asarray(self.layout, dtype=np.int64),
            "config": np.array(json.dumps(self.config, sort_keys=True)),
            "versions": np.array(json.dumps(self.versions, sort_keys=True)),
            **optional,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically: a crash mid-write leaves the previous file intact."""
        return atomic_write(path, lambda handle: np.savez_compressed(handle, **self.arrays()))


def _fail(path: Path, reason: str) -> DemonstrationError:
    return DemonstrationError(f"{path}: {reason}")


def all_objects_success(per_object: np.ndarray) -> np.ndarray:
    """Success of a step as the environment reports it, from each object's: 1 where every object succeeds."""
    return np.all(np.asarray(per_object) == 1, axis=-1).astype(np.float64)


def _check_per_object(path: Path, arrays: dict[str, np.ndarray]) -> None:
    per_object, steps = arrays[PER_OBJECT], len(arrays["actions"])
    if per_object.ndim != 2 or len(per_object) != steps or per_object.shape[1] < 1:
        raise _fail(path, f"{PER_OBJECT} has shape {per_object.shape}, expected ({steps}, objects)")
    if not np.isin(per_object, (0, 1)).all():
        raise _fail(path, f"{PER_OBJECT} holds values other than 0 and 1")
    if not np.array_equal(all_objects_success(per_object), arrays["success"]):
        raise _fail(path, f"success is not 1 exactly where every object succeeds in {PER_OBJECT}")


def load_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every array of a demonstration file, validated; extra keys (checkpoints) are kept."""
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such file")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise _fail(path, f"not a readable .npz demonstration (truncated or corrupt?): {error}") from None
    missing = [k for k in (*_ARRAYS, *_STRINGS, "version", "seed") if k not in arrays]
    if "format" in arrays and str(arrays["format"]) != FORMAT:
        raise _fail(path, f"not a dexterity demonstration (format {str(arrays['format'])!r})")
    if missing:
        raise _fail(path, f"not a dexterity demonstration: missing {', '.join(missing)}")
    version = int(arrays["version"])
    if version != FORMAT_VERSION:
        raise _fail(path, f"format version {version}; this dexterity reads version {FORMAT_VERSION}")
    from dexterity.envs.registry import PLANNING_ENV_IDS

    env_id = str(arrays["env_id"])
    if env_id not in PLANNING_ENV_IDS:
        raise _fail(path, f"unknown environment id {env_id!r}")
    nq, nv, nu, nstate = (int(x) for x in arrays["layout"])
    steps = len(arrays["actions"])
    expected = {
        "initial_state": (nstate,),
        "actions": (steps, nu),
        "states": (steps, nstate),
        "rewards": (steps,),
        "success": (steps,),
        "plan_iterations": (steps,),
        "plan_seconds": (steps,),
        "plan_sim_steps": (steps,),
        "plan_best_scores": (int(arrays["plan_iterations"].sum()) if arrays["plan_iterations"].size else 0,),
    }
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise _fail(path, f"{key} has shape {arrays[key].shape}, expected {shape}")
    for key in ("initial_state", "actions", "states"):
        if not np.isfinite(arrays[key]).all():
            raise _fail(path, f"{key} holds NaN or inf")
    if PER_OBJECT in arrays:
        _check_per_object(path, arrays)
    unknown = sorted(set(arrays) - {*_ARRAYS, *_STRINGS, "version", "seed", PER_OBJECT, *CHECKPOINT_KEYS})
    if unknown:
        raise _fail(path, f"holds key(s) {', '.join(unknown)} that format version {FORMAT_VERSION} does not define")
    if any(key in arrays for key in CHECKPOINT_KEYS):
        _check_checkpoint(path, arrays, nu)
    return arrays


def _check_checkpoint(path: Path, arrays: dict[str, np.ndarray], nu: int) -> None:
    if "checkpoint_planner" not in arrays or "checkpoint_previous_best" not in arrays:
        raise _fail(path, "a checkpoint needs both checkpoint_planner and checkpoint_previous_best")
    try:
        meta = json.loads(str(arrays["checkpoint_planner"]))
    except json.JSONDecodeError as error:
        raise _fail(path, f"checkpoint_planner is not valid JSON: {error}") from None
    if not isinstance(meta, dict) or any(not isinstance(meta.get(k), t) for k, t in _CHECKPOINT_META.items()):
        raise _fail(path, f"checkpoint_planner must hold {', '.join(_CHECKPOINT_META)}")
    previous = np.asarray(meta["previous_action"], dtype=object)
    if previous.shape != (nu,) or not all(isinstance(x, int | float) and np.isfinite(x) for x in previous):
        raise _fail(path, f"checkpoint_planner's previous_action must be {nu} finite numbers")
    best = arrays["checkpoint_previous_best"]
    if meta["has_best"] != (best.size > 0) or (best.size and (best.ndim != 2 or best.shape[1] != nu)):
        raise _fail(path, f"checkpoint_previous_best has shape {best.shape}, not (knots, {nu}) as has_best says")
    elites = arrays.get("checkpoint_previous_elites")
    if bool(meta.get("has_elites")) != (elites is not None):
        raise _fail(path, "checkpoint_previous_elites is missing or present against has_elites")
    if elites is not None and (elites.ndim != 3 or elites.shape[2] != nu):
        raise _fail(path, f"checkpoint_previous_elites has shape {elites.shape}, not (k, knots, {nu})")
    for key in ("checkpoint_previous_best", "checkpoint_previous_elites"):
        if key in arrays and (arrays[key].dtype.kind != "f" or not np.isfinite(arrays[key]).all()):
            raise _fail(path, f"{key} must hold finite floating-point numbers")


def load_demonstration(path: str | os.PathLike, model=None) -> Demonstration:
    """Read a demonstration; with ``model``, also check it was made on that model's layout."""
    arrays = load_arrays(path)
    layout = arrays["layout"]
    if model is not None:
        from dexterity.sim.state import state_size

        actual = np.array([model.nq, model.nv, model.nu, state_size(model)])
        if not np.array_equal(actual, layout):
            raise _fail(
                Path(path), f"made on a model of layout (nq, nv, nu, nstate) {tuple(layout)}, not {tuple(actual)}"
            )
    best = (
        np.split(arrays["plan_best_scores"], np.cumsum(arrays["plan_iterations"])[:-1])
        if len(arrays["actions"])
        else []
    )
    return Demonstration(
        env_id=str(arrays["env_id"]),
        seed=int(arrays["seed"]),
        initial_state=arrays["initial_state"],
        goal=arrays["goal"],
        layout=layout,
        config=json.loads(str(arrays["config"])),
        versions=json.loads(str(arrays["versions"])),
        actions=list(arrays["actions"]),
        states=list(arrays["states"]),
        rewards=[float(x) for x in arrays["rewards"]],
        success=[float(x) for x in arrays["success"]],
        plan_best_scores=list(best),
        plan_seconds=[float(x) for x in arrays["plan_seconds"]],
        plan_sim_steps=[int(x) for x in arrays["plan_sim_steps"]],
        success_per_object=list(arrays.get(PER_OBJECT, [])),
        checkpoint={key: arrays[key] for key in CHECKPOINT_KEYS if key in arrays},
    )


def expand_paths(
    paths: Sequence[str | os.PathLike], suffixes: Iterable[str] = (".npz",), what: str = "demonstration"
) -> list[Path]:
    """Files as given; a folder stands for every file below it, at any depth, whose name ends in one of ``suffixes``.

    The one folder expander of the project: demonstrations (``.npz``) for the commands that read
    them, published SCDM files (``.pkl``, ``.npz``) for the converter. A folder's files are sorted.
    A path that does not exist, or a folder that holds no such file, is a :class:`DemonstrationError`
    that names it; ``what`` says in that message what was looked for.
    """
    suffixes = (suffixes,) if isinstance(suffixes, str) else tuple(suffixes)
    patterns = " or ".join(f"*{suffix}" for suffix in suffixes)
    files: list[Path] = []
    for item in map(Path, paths):
        if item.is_dir():
            found = sorted(p for p in item.rglob("*") if p.name.endswith(suffixes) and p.is_file())
            if not found:
                raise _fail(item, f"the folder holds no {what} files ({patterns}) at any depth")
            files.extend(found)
        elif item.is_file():
            files.append(item)
        else:
            raise _fail(item, f"{what} path does not exist")
    if not files:
        raise DemonstrationError(f"no {what} files ({patterns}) given")
    return files
