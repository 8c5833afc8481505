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
config, versions    ()               JSON: planner configuration; library versions (a run resumed
                                     under others adds them as ``"from step N": {name: version}``)
checkpoint_planner  ()               optional, a planner's resume state, JSON: ``previous_action``
                                     (nu numbers), ``rng`` (NumPy bit-generator state),
                                     ``has_best``, ``has_elites``, ``bank`` (banked iterations);
                                     between two plans (``replan_every``) ``pending`` (the actions
                                     still to execute) and ``offset`` (steps since the last plan)
checkpoint_previous (knots, nu)      optional (with ``checkpoint_planner``): the last plan's best
_best                                decision variables, in [-1, 1]; ``(0,)`` before the first plan
checkpoint_previous (k, knots, nu)   optional (when ``has_elites``): the elites it kept, in [-1, 1]
_elites
=================== ================ ==========================================================

Every number must be finite (``plan_seconds`` may be NaN where unknown, as in files converted from
the SCDM authors' data), and in range where the table gives one: ``actions`` in [-1, 1],
``success`` (and ``success_per_object``) 0 or 1, ``plan_iterations``, ``plan_sim_steps`` and
``plan_seconds`` >= 0, ``layout`` positive (and a MuJoCo model's: nv <= nq, 1 + nq + nv <= nstate),
``goal`` the task's size (7 numbers per object; none for PenSpin and Humanoid). Texts are 0-d
unicode arrays; ``config``, ``versions`` and ``checkpoint_planner`` JSON objects.

Files without the optional keys load as before; a file that has one is validated like the rest,
and a key the format does not list is refused (it would otherwise be dropped on the next save).
A run's file is both its demonstration and, while it is unfinished, its checkpoint: the planner
state rides along so that one atomic write keeps both in step.
"""

from __future__ import annotations

import json
import os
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
_CHECKPOINT_META = {"previous_action": list, "rng": dict, "has_best": bool}  # required; has_elites, bank,
# pending and offset (replan_every, between two plans) optional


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

    def starts_like(self, other: Demonstration) -> bool:
        """Whether both start from the same reset and goal. Another MuJoCo release settles the same
        reset a few 1e-12 apart; another seed's or task's differs by far more than 1e-9."""
        same_state = np.allclose(self.initial_state, other.initial_state, rtol=0, atol=1e-9)
        return same_state and np.array_equal(self.goal, other.goal)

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


@dataclass(frozen=True)
class _Field:
    """What the format table says of one numeric key: integer or real, its shape, its range (all are finite).

    ``shape`` holds numbers and the names of sizes known from the file: ``T`` (steps, from
    ``actions``), ``nu``/``nstate`` (from ``layout``), ``goal`` (the task's) and ``iterations``
    (the sum of ``plan_iterations``). ``nan_unknown``: NaN marks a value not recorded (a converted
    file's ``plan_seconds``); anything else must still be finite and in range.
    """

    integer: bool
    shape: tuple[int | str, ...]
    low: float | None = None
    high: float | None = None
    values: tuple[float, ...] | None = None
    nan_unknown: bool = False


# every numeric key of the format table but layout and version, which are read first, in the order checked
_NUMBERS: dict[str, _Field] = {
    "seed": _Field(True, ()),
    "initial_state": _Field(False, ("nstate",)),
    "goal": _Field(False, ("goal",)),
    "actions": _Field(False, ("T", "nu"), low=-1.0, high=1.0),
    "states": _Field(False, ("T", "nstate")),
    "rewards": _Field(False, ("T",)),
    "success": _Field(False, ("T",), values=(0.0, 1.0)),
    "plan_iterations": _Field(True, ("T",), low=0),
    "plan_best_scores": _Field(False, ("iterations",)),
    "plan_seconds": _Field(False, ("T",), low=0.0, nan_unknown=True),
    "plan_sim_steps": _Field(True, ("T",), low=0),
}
_JSON_OBJECTS = ("config", "versions")


def _read(path: Path) -> dict[str, np.ndarray]:
    """Every array of the archive; whatever goes wrong in NumPy, zipfile or zlib is this file's fault."""
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise _fail(path, f"a single .npy array ({_describe(loaded)}), not an .npz demonstration")
        with loaded as archive:
            return {key: archive[key] for key in archive.files}
    except DemonstrationError:
        raise
    except Exception as error:  # zipfile.BadZipFile, zlib.error, ValueError, EOFError, NotImplementedError, ...
        why = f"{type(error).__name__}: {error}" if str(error) else type(error).__name__
        raise _fail(path, f"not a readable .npz demonstration (truncated or corrupt?): {why}") from None


def _is_text(value: np.ndarray) -> bool:
    return value.dtype.kind == "U" and value.ndim == 0


def _describe(value: np.ndarray) -> str:
    return f"{value.dtype} of shape {value.shape}"


def _text(path: Path, arrays: dict[str, np.ndarray], key: str) -> str:
    value = arrays[key]
    if not _is_text(value):
        raise _fail(path, f"{key} must be a text (a 0-d unicode array), not {_describe(value)}")
    return str(value)


def _json_object(path: Path, text: str, key: str) -> dict:
    try:
        value = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as error:
        raise _fail(path, f"{key} is not valid JSON: {error}") from None
    if not isinstance(value, dict):
        raise _fail(path, f"{key} must hold a JSON object, not a JSON {type(value).__name__}")
    return value


def _integer(path: Path, arrays: dict[str, np.ndarray], key: str) -> int:
    value = arrays[key]
    if value.dtype.kind not in "iu" or value.ndim != 0:
        raise _fail(path, f"{key} must be an integer (a 0-d integer array), not {_describe(value)}")
    return int(value)


ROUNDING = 1e-9
"""How far past a bound a stored number may lie: MPPI's weighted mean of samples clipped to
[-1, 1] can round one ulp beyond it (1 + 2.2e-16), which is no sign of a damaged file."""


def _check_number(path: Path, key: str, value: np.ndarray, spec: _Field, sizes: dict[str, int]) -> None:
    kinds, what = ("iu", "integers") if spec.integer else ("iuf", "numbers")
    if value.dtype.kind not in kinds:
        raise _fail(path, f"{key} must hold {what}, not {value.dtype}")
    shape = tuple(sizes[d] if isinstance(d, str) else d for d in spec.shape)
    if value.shape != shape:
        raise _fail(path, f"{key} has shape {value.shape}, expected {shape}")
    known = value[~np.isnan(value)] if spec.nan_unknown and value.dtype.kind == "f" else value
    if not np.isfinite(known).all():
        raise _fail(path, f"{key} holds {'inf' if spec.nan_unknown else 'NaN or inf'}")
    if spec.values is not None and not np.isin(known, spec.values).all():
        raise _fail(path, f"{key} holds values other than {' and '.join(f'{v:g}' for v in spec.values)}")
    low = None if spec.low is None else spec.low - ROUNDING
    high = None if spec.high is None else spec.high + ROUNDING
    if (low is not None and (known < low).any()) or (high is not None and (known > high).any()):
        where = f"outside [{spec.low:g}, {spec.high:g}]" if spec.high is not None else f"below {spec.low:g}"
        raise _fail(path, f"{key} holds values {where}")


def _goal_size(env_id: str) -> int:
    from dexterity.envs.registry import TASKS

    if env_id not in TASKS:
        return 0  # the other planning environments (Humanoid) have no goal
    family = TASKS[env_id].definition
    return 7 * family.n_objects if family.has_goal else 0


def _check_per_object(path: Path, arrays: dict[str, np.ndarray]) -> None:
    per_object, steps = arrays[PER_OBJECT], len(arrays["actions"])
    if per_object.dtype.kind not in "iuf":
        raise _fail(path, f"{PER_OBJECT} must hold numbers, not {per_object.dtype}")
    if per_object.ndim != 2 or len(per_object) != steps or per_object.shape[1] < 1:
        raise _fail(path, f"{PER_OBJECT} has shape {per_object.shape}, expected ({steps}, objects)")
    if not np.isin(per_object, (0, 1)).all():
        raise _fail(path, f"{PER_OBJECT} holds values other than 0 and 1")
    if not np.array_equal(all_objects_success(per_object), arrays["success"]):
        raise _fail(path, f"success is not 1 exactly where every object succeeds in {PER_OBJECT}")


def load_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every array of a demonstration file, validated; the optional keys (checkpoint, per object) are kept.

    Each key of the format table is checked for its dtype, shape, finiteness and range; a file
    that fails any check, or that NumPy cannot read at all, raises :class:`DemonstrationError`
    naming the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such file")
    arrays = _read(path)
    if "format" in arrays and not (_is_text(arrays["format"]) and str(arrays["format"]) == FORMAT):
        shown = repr(str(arrays["format"])) if _is_text(arrays["format"]) else _describe(arrays["format"])
        raise _fail(path, f"not a dexterity demonstration (format {shown})")
    missing = [k for k in (*_ARRAYS, *_STRINGS, "version", "seed") if k not in arrays]
    if missing:
        raise _fail(path, f"not a dexterity demonstration: missing {', '.join(missing)}")
    version = _integer(path, arrays, "version")
    if version != FORMAT_VERSION:
        raise _fail(path, f"format version {version}; this dexterity reads version {FORMAT_VERSION}")
    from dexterity.envs.registry import PLANNING_ENV_IDS

    env_id = _text(path, arrays, "env_id")
    if env_id not in PLANNING_ENV_IDS:
        raise _fail(path, f"unknown environment id {env_id!r}")
    layout = arrays["layout"]
    _check_number(path, "layout", layout, _Field(True, (4,), low=1), {})
    nq, nv, nu, nstate = (int(x) for x in layout)
    if nv > nq or 1 + nq + nv > nstate:  # a quaternion has 4 positions and 3 velocities; the state holds time, both
        shown = (nq, nv, nu, nstate)
        raise _fail(path, f"layout (nq, nv, nu, nstate) {shown} is no MuJoCo model's (nv <= nq, nq + nv < nstate)")
    actions = arrays["actions"]
    if actions.ndim != 2 or actions.shape[1] != nu:
        raise _fail(path, f"actions has shape {actions.shape}, expected (steps, {nu})")
    sizes = {"T": len(actions), "nu": nu, "nstate": nstate, "goal": _goal_size(env_id)}
    for key, spec in _NUMBERS.items():
        if key == "plan_best_scores":  # a Python sum: no overflow, whatever the file holds
            sizes["iterations"] = sum(arrays["plan_iterations"].tolist())
        _check_number(path, key, arrays[key], spec, sizes)
    for key in _JSON_OBJECTS:
        _json_object(path, _text(path, arrays, key), key)
    if PER_OBJECT in arrays:
        _check_per_object(path, arrays)
    unknown = sorted(set(arrays) - {*_ARRAYS, *_STRINGS, "version", "seed", PER_OBJECT, *CHECKPOINT_KEYS})
    if unknown:
        raise _fail(path, f"holds key(s) {', '.join(unknown)} that format version {FORMAT_VERSION} does not define")
    if any(key in arrays for key in CHECKPOINT_KEYS):
        _check_checkpoint(path, arrays, nu)
    return arrays


def _finite_numbers(values: object, count: int, low: float, high: float) -> bool:
    """``values`` is a list of ``count`` finite JSON numbers (not booleans) in [low, high]."""
    return (
        isinstance(values, list)
        and len(values) == count
        and all(isinstance(x, int | float) and not isinstance(x, bool) and low <= x <= high for x in values)
    )


def _check_checkpoint(path: Path, arrays: dict[str, np.ndarray], nu: int) -> None:
    """The planner's resume state (the ``checkpoint_*`` keys): every field present, typed, shaped and finite."""
    if "checkpoint_planner" not in arrays or "checkpoint_previous_best" not in arrays:
        raise _fail(path, "a checkpoint needs both checkpoint_planner and checkpoint_previous_best")
    meta = _json_object(path, _text(path, arrays, "checkpoint_planner"), "checkpoint_planner")
    if any(not isinstance(meta.get(k), t) for k, t in _CHECKPOINT_META.items()):
        raise _fail(path, f"checkpoint_planner must hold {', '.join(_CHECKPOINT_META)}")
    if not _finite_numbers(meta["previous_action"], nu, -1.0, 1.0):
        raise _fail(path, f"checkpoint_planner's previous_action must be {nu} finite numbers in [-1, 1]")
    if not isinstance(meta.get("has_elites", False), bool):
        raise _fail(path, "checkpoint_planner's has_elites must be true or false")
    for key, default in (("bank", 0), ("offset", 1)):  # each at least its default
        value = meta.get(key, default)
        if not isinstance(value, int) or isinstance(value, bool) or value < default:
            raise _fail(path, f"checkpoint_planner's {key} must be a whole number >= {default}, not {value!r}")
    pending = meta.get("pending", [])
    if not isinstance(pending, list) or not all(_finite_numbers(action, nu, -1.0, 1.0) for action in pending):
        shape = f"each {nu} finite numbers in [-1, 1]"
        raise _fail(path, f"checkpoint_planner's pending must be a list of actions, {shape}")
    try:
        np.random.PCG64().state = meta["rng"]  # the planner's generator: it must take the state
    except (TypeError, ValueError, KeyError, OverflowError, AttributeError) as error:
        raise _fail(path, f"checkpoint_planner's rng is not a NumPy PCG64 state: {error}") from None
    best = arrays["checkpoint_previous_best"]
    if meta["has_best"] != (best.size > 0) or (best.size and (best.ndim != 2 or best.shape[1] != nu)):
        raise _fail(path, f"checkpoint_previous_best has shape {best.shape}, not (knots, {nu}) as has_best says")
    if not best.size and best.shape != (0,):
        raise _fail(path, f"checkpoint_previous_best has shape {best.shape}; without a best plan it is (0,)")
    elites = arrays.get("checkpoint_previous_elites")
    if bool(meta.get("has_elites")) != (elites is not None):
        raise _fail(path, "checkpoint_previous_elites is missing or present against has_elites")
    if elites is not None:
        knots = best.shape[0] if best.size else None  # the elites are plans of the best one's length
        if (
            elites.ndim != 3
            or not len(elites)
            or elites.shape[2] != nu
            or elites.shape[1] != (knots or elites.shape[1])
        ):
            raise _fail(path, f"checkpoint_previous_elites has shape {elites.shape}, not (k, {knots or 'knots'}, {nu})")
    for key in ("checkpoint_previous_best", "checkpoint_previous_elites"):
        if key in arrays and (arrays[key].dtype.kind != "f" or not np.isfinite(arrays[key]).all()):
            raise _fail(path, f"{key} must hold finite floating-point numbers")
        if key in arrays and (np.abs(arrays[key]) > 1.0 + ROUNDING).any():  # samples are clipped to [-1, 1]
            raise _fail(path, f"{key} holds values outside [-1, 1]")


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
