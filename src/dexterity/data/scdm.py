"""The one reader of the SCDM authors' published trajectories: pickles and their converted ``.npz``.

This module reads a published file into a *record*, the plain arrays that
``shared/data/scdm/README.md`` describes, and holds the one description and check of a record
(:func:`check_record`). :mod:`dexterity.data.convert` turns records into demonstrations.

The authors of SCDM (Charlesworth & Montana, ICML 2021) published their planner trajectories and
PenSpin demonstrations as joblib pickles that refer to ``mujoco_py.cymj.MjSimState`` and to
joblib's ``NumpyArrayWrapper``. Unpickling such a file runs whatever callables it names, so this
module never unpickles: it walks the opcode stream with :func:`pickletools.genops` and runs a tiny
stack machine that can only build plain data (dicts, lists, tuples, sets, str, bytes, numbers,
bool, None and numeric numpy arrays). Every global the stream names is checked against a short
allow-list *when it is named*, before anything could use it, and even allowed globals are never
imported or called: each one is interpreted by hand (for example ``numpy.dtype('f8', False, True)``
becomes ``numpy.dtype('f8')`` only after the string has been checked to be a plain numeric type).

The files use joblib's array form: ``NumpyArrayWrapper`` is created with NEWOBJ, receives a dict
state (``subclass``, ``shape``, ``order``, ``dtype``, ``allow_mmap``) through BUILD, and the raw
array bytes follow that BUILD directly in the file, outside any opcode. The decoder reads them from
the same stream before it carries on with the next opcode. The plain ``pickle`` forms of numpy
arrays (``_reconstruct`` + BUILD, and protocol 5's ``_frombuffer``) are also understood, so small
test pickles made with :func:`pickle.dumps` can be read too.

Anything else (another global, an opcode that needs code to run, a truncated or corrupt stream)
raises :class:`ScdmFormatError`, which names the file and the offending global or byte offset. So
does a record that does not fit the schema, whichever form it came from.
"""

from __future__ import annotations

import io
import math
import os
import pickletools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexterity.data.demonstration import DemonstrationError

__all__ = [
    "SUFFIXES",
    "ScdmFormatError",
    "check_record",
    "decode_pickle",
    "read_scdm_record",
    "read_scdm_trajectory",
    "record_kind",
]


class ScdmFormatError(DemonstrationError):
    """A published file that cannot be used; the message names the file and the problem.

    A pickle this static decoder does not accept (unknown global, corrupt, truncated), a record
    that does not fit the schema, or (raised by :mod:`dexterity.data.convert` under its other name,
    ``ScdmConversionError``) a record that does not fit the environment it is converted for.
    """


# The only globals a stream may name. Each maps to how the decoder interprets it; none is imported.
_ALLOWED_GLOBALS: dict[tuple[str, str], str] = {
    ("joblib.numpy_pickle", "NumpyArrayWrapper"): "wrapper",
    ("mujoco_py.cymj", "MjSimState"): "simstate",
    ("numpy", "ndarray"): "ndarray",
    ("numpy", "dtype"): "dtype",
    ("numpy.core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy._core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy.core.multiarray", "scalar"): "scalar",
    ("numpy._core.multiarray", "scalar"): "scalar",
    ("numpy.core.numeric", "_frombuffer"): "frombuffer",
    ("numpy._core.numeric", "_frombuffer"): "frombuffer",
}

# MjSimState is a namedtuple of these fields (mujoco-py); it becomes a plain dict of them.
_SIM_STATE_FIELDS = ("time", "qpos", "qvel", "act", "udd_state")

# The fields of a joblib NumpyArrayWrapper's state that the decoder understands.
_WRAPPER_KEYS = {"subclass", "shape", "order", "dtype", "allow_mmap"}

# Plain numeric dtypes only (bool, signed/unsigned int, float, complex): no objects, no records.
_DTYPE_STRING = re.compile(r"^[<>|=]?(?:\?|b1|[iu][1248]|f[248]|c(?:8|16))$")

# Opcodes that only push, pop or regroup data. Everything else that is not handled explicitly
# (INST, OBJ, EXT*, PERSID, BINPERSID, NEXT_BUFFER, READONLY_BUFFER) is refused.
_PUSH_ARG = {
    "NONE", "INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4",
    "FLOAT", "BINFLOAT", "STRING", "BINSTRING", "SHORT_BINSTRING", "BINBYTES", "SHORT_BINBYTES",
    "BINBYTES8", "BYTEARRAY8", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8",
}  # fmt: skip
_PUSH_CONST = {"NEWTRUE": True, "NEWFALSE": False}  # genops gives these no argument
_PUSH_EMPTY = {"EMPTY_LIST": list, "EMPTY_DICT": dict, "EMPTY_TUPLE": tuple, "EMPTY_SET": set}


def _describe(value: Any) -> str:
    """A short, safe description of a decoded value for error messages."""
    if isinstance(value, (_Global, _Obj)):
        return str(value)
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


@dataclass(frozen=True)
class _Global:
    """An allow-listed global, as a name only: it is never imported."""

    module: str
    name: str

    @property
    def kind(self) -> str:
        return _ALLOWED_GLOBALS[(self.module, self.name)]

    def __str__(self) -> str:
        return f"{self.module}.{self.name}"


class _Obj:
    """A placeholder for an object under construction.

    BUILD fills it in place, so every memo reference to it sees the finished value; the final pass
    replaces it with ``value``.
    """

    def __init__(self, kind: str, value: Any = None) -> None:
        self.kind = kind
        self.value = value
        self.built = False

    def __str__(self) -> str:
        return f"<{self.kind} under construction>"


class _Decoder:
    """One pass over one pickle: the opcode loop, the stack, the memo, and the raw array reads."""

    def __init__(self, data: bytes, path: str) -> None:
        self.path = path
        self.stream = io.BytesIO(data)
        self.size = len(data)
        self.stack: list[Any] = []
        self.marks: list[int] = []
        self.memo: dict[int, Any] = {}
        self.pos = 0

    def fail(self, message: str) -> ScdmFormatError:
        return ScdmFormatError(f"{self.path}: {message}")

    # -- stack helpers ---------------------------------------------------------------------------

    def pop(self) -> Any:
        floor = self.marks[-1] if self.marks else 0
        if len(self.stack) <= floor:
            raise self.fail(f"malformed pickle: stack underflow at byte {self.pos}")
        return self.stack.pop()

    def pop_mark(self) -> list[Any]:
        if not self.marks:
            raise self.fail(f"malformed pickle: no MARK on the stack at byte {self.pos}")
        start = self.marks.pop()
        items = self.stack[start:]
        del self.stack[start:]
        return items

    def top(self, expected: type) -> Any:
        if not self.stack or not isinstance(self.stack[-1], expected):
            raise self.fail(f"malformed pickle: expected a {expected.__name__} on the stack at byte {self.pos}")
        return self.stack[-1]

    def key(self, value: Any) -> Any:
        """Dict keys and set items must be plain hashable data (no placeholders hidden in tuples)."""
        if isinstance(value, (tuple, frozenset)):
            for item in value:
                self.key(item)
        elif not isinstance(value, (str, bytes, int, float, complex, type(None))):
            raise self.fail(f"malformed pickle: unsupported dict key or set item at byte {self.pos}")
        return value

    # -- the opcode loop -------------------------------------------------------------------------

    def run(self) -> Any:
        """Interpret opcodes up to STOP and return the finished top-level object."""
        try:
            # genops reads the stream lazily, so the raw array bytes that joblib writes after a
            # wrapper's BUILD can be consumed from the same stream between two opcodes.
            for op, arg, pos in pickletools.genops(self.stream):
                self.pos = pos
                if op.name == "STOP":
                    return self.finish()
                self.step(op.name, arg)
        except ScdmFormatError:
            raise
        except RecursionError:
            raise self.fail("malformed pickle: nesting too deep") from None
        except (ValueError, TypeError, KeyError, IndexError, OverflowError, UnicodeDecodeError) as exc:
            # pickletools raises ValueError on unknown opcodes and on data that ends too early.
            raise self.fail(f"truncated or corrupt pickle near byte {self.stream.tell()}: {exc}") from None
        raise self.fail("truncated or corrupt pickle: the stream ended before STOP")

    def step(self, name: str, arg: Any) -> None:
        stack = self.stack
        if name in _PUSH_ARG:
            stack.append(arg)
        elif name in _PUSH_CONST:
            stack.append(_PUSH_CONST[name])
        elif name in _PUSH_EMPTY:
            stack.append(_PUSH_EMPTY[name]())
        elif name in ("PROTO", "FRAME"):
            pass
        elif name == "MARK":
            self.marks.append(len(stack))
        elif name == "POP":
            if self.marks and self.marks[-1] == len(stack):
                self.marks.pop()
            else:
                self.pop()
        elif name == "POP_MARK":
            self.pop_mark()
        elif name == "DUP":
            stack.append(stack[-1])
        elif name in ("PUT", "BINPUT", "LONG_BINPUT"):
            self.memo[arg] = stack[-1]
        elif name == "MEMOIZE":
            self.memo[len(self.memo)] = stack[-1]
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            if arg not in self.memo:
                raise self.fail(f"malformed pickle: memo key {arg} used before it was set (byte {self.pos})")
            stack.append(self.memo[arg])
        elif name == "LIST":
            stack.append(self.pop_mark())
        elif name == "TUPLE":
            stack.append(tuple(self.pop_mark()))
        elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
            items = [self.pop() for _ in range(int(name[-1]))]
            stack.append(tuple(reversed(items)))
        elif name == "DICT":
            items = self.pop_mark()
            stack.append({self.key(k): v for k, v in zip(items[::2], items[1::2], strict=True)})
        elif name == "FROZENSET":
            stack.append(frozenset(self.key(v) for v in self.pop_mark()))
        elif name == "APPEND":
            value = self.pop()
            self.top(list).append(value)
        elif name == "APPENDS":
            items = self.pop_mark()
            self.top(list).extend(items)
        elif name == "SETITEM":
            value, key = self.pop(), self.pop()
            self.top(dict)[self.key(key)] = value
        elif name == "SETITEMS":
            items = self.pop_mark()
            target = self.top(dict)
            for k, v in zip(items[::2], items[1::2], strict=True):
                target[self.key(k)] = v
        elif name == "ADDITEMS":
            items = self.pop_mark()
            self.top(set).update(self.key(v) for v in items)
        elif name == "GLOBAL":
            module, _, qualname = arg.partition(" ")
            stack.append(self.global_(module, qualname))
        elif name == "STACK_GLOBAL":
            qualname, module = self.pop(), self.pop()
            if not isinstance(module, str) or not isinstance(qualname, str):
                raise self.fail(f"malformed pickle: STACK_GLOBAL needs two strings (byte {self.pos})")
            stack.append(self.global_(module, qualname))
        elif name == "REDUCE":
            args, func = self.pop(), self.pop()
            stack.append(self.call(func, args, "REDUCE"))
        elif name == "NEWOBJ":
            args, cls = self.pop(), self.pop()
            stack.append(self.call(cls, args, "NEWOBJ"))
        elif name == "NEWOBJ_EX":
            kwargs, args, cls = self.pop(), self.pop(), self.pop()
            if kwargs:
                raise self.fail(f"refusing NEWOBJ_EX with keyword arguments for {_describe(cls)} (byte {self.pos})")
            stack.append(self.call(cls, args, "NEWOBJ"))
        elif name == "BUILD":
            state = self.pop()
            self.build(self.top(_Obj), state)
        else:
            raise self.fail(f"refusing opcode {name} at byte {self.pos}: it is not plain data")

    def global_(self, module: str, qualname: str) -> _Global:
        """Refuse any global that is not on the allow-list, at the moment it is named."""
        if (module, qualname) not in _ALLOWED_GLOBALS:
            raise self.fail(
                f"refusing to decode: the pickle references the global {module}.{qualname} (byte {self.pos}), "
                "which is not on the allow-list; nothing was executed"
            )
        return _Global(module, qualname)

    # -- allow-listed constructors, interpreted by hand ------------------------------------------

    def call(self, func: Any, args: Any, opcode: str) -> Any:
        """Interpret REDUCE/NEWOBJ of an allow-listed global on plain arguments."""
        if not isinstance(func, _Global):
            raise self.fail(f"refusing {opcode} of a non-global callable at byte {self.pos}")
        if not isinstance(args, tuple):
            raise self.fail(f"malformed pickle: {opcode} arguments of {func} are not a tuple (byte {self.pos})")
        kind = func.kind
        if kind == "wrapper" and opcode == "NEWOBJ" and args == ():
            return _Obj("wrapper")
        if kind == "simstate" and opcode == "NEWOBJ" and len(args) == len(_SIM_STATE_FIELDS):
            return _Obj("simstate", dict(zip(_SIM_STATE_FIELDS, args, strict=True)))
        if kind == "dtype" and opcode == "REDUCE" and len(args) == 3:
            return _Obj("dtype", self.dtype(args[0]))
        if kind == "reconstruct" and opcode == "REDUCE" and len(args) == 3:
            if not (isinstance(args[0], _Global) and args[0].kind == "ndarray"):
                raise self.fail(f"refusing {func} of a non-ndarray class (byte {self.pos})")
            return _Obj("ndarray")
        if kind == "scalar" and opcode == "REDUCE" and len(args) == 2 and isinstance(args[1], bytes):
            dtype = self.dtype(args[0])
            self.check_bytes(len(args[1]), dtype.itemsize, "numpy scalar")
            return np.frombuffer(args[1], dtype=dtype)[0]
        if kind == "frombuffer" and opcode == "REDUCE" and len(args) == 4:
            buffer, dtype, shape, order = args
            if not isinstance(buffer, (bytes, bytearray)):
                raise self.fail(f"malformed pickle: {func} buffer is not bytes (byte {self.pos})")
            return self.array(bytes(buffer), dtype, shape, order)
        raise self.fail(f"refusing {opcode} of {func} with these arguments (byte {self.pos})")

    def build(self, obj: _Obj, state: Any) -> None:
        """Apply BUILD's state to a placeholder; for joblib wrappers, read the raw array bytes."""
        if obj.built:
            raise self.fail(f"malformed pickle: BUILD applied twice to one {obj.kind} (byte {self.pos})")
        obj.built = True
        if obj.kind == "wrapper":
            obj.value = self.wrapped_array(state)
        elif obj.kind == "ndarray":
            if not (isinstance(state, tuple) and len(state) == 5 and isinstance(state[4], bytes)):
                raise self.fail(f"malformed pickle: unsupported ndarray state (byte {self.pos})")
            _version, shape, dtype, fortran, raw = state
            obj.value = self.array(raw, dtype, shape, "F" if fortran else "C")
        elif obj.kind == "dtype":
            # (version, byteorder, subdescr, names, fields, elsize, alignment, flags[, metadata])
            if not (isinstance(state, tuple) and len(state) in (8, 9) and state[1] in "<>|="):
                raise self.fail(f"malformed pickle: unsupported dtype state (byte {self.pos})")
            if state[2] is not None or state[3] is not None or state[4] is not None:
                raise self.fail(f"refusing a structured or sub-array dtype (byte {self.pos})")
            if state[1] in "<>":
                obj.value = obj.value.newbyteorder(state[1])
        elif obj.kind == "simstate":
            if state not in (None, {}):
                raise self.fail(f"refusing extra MjSimState attributes (byte {self.pos})")
        else:  # pragma: no cover - every _Obj kind is handled above
            raise self.fail(f"malformed pickle: BUILD on {obj.kind} (byte {self.pos})")

    def wrapped_array(self, state: Any) -> np.ndarray:
        """Read the raw bytes that joblib writes right after a NumpyArrayWrapper's BUILD."""
        # joblib >= 0.12 adds "allow_mmap"; later versions add alignment padding, which is refused.
        if not isinstance(state, dict) or not {"subclass", "shape", "order", "dtype"} <= set(state) <= _WRAPPER_KEYS:
            keys = sorted(state) if isinstance(state, dict) else type(state).__name__
            raise self.fail(f"unsupported joblib NumpyArrayWrapper state {keys} (byte {self.pos})")
        subclass = state["subclass"]
        if not (isinstance(subclass, _Global) and subclass.kind == "ndarray"):
            raise self.fail(f"refusing a joblib array of subclass {_describe(subclass)} (byte {self.pos})")
        dtype = self.dtype(state["dtype"])
        count = self.count(state["shape"])
        nbytes = count * dtype.itemsize
        offset = self.stream.tell()
        self.check_bytes(self.size - offset, nbytes, f"joblib array at byte {offset}", at_least=True)
        raw = self.stream.read(nbytes)
        return self.array(raw, dtype, state["shape"], state["order"])

    def dtype(self, value: Any) -> np.dtype:
        """Accept a finished dtype placeholder or a plain numeric type string, nothing else."""
        if isinstance(value, _Obj) and value.kind == "dtype":
            return value.value
        if isinstance(value, np.dtype) and value.kind in "biufc" and value.fields is None and value.shape == ():
            return value
        if isinstance(value, str) and _DTYPE_STRING.match(value):
            return np.dtype(value)
        raise self.fail(f"refusing dtype {_describe(value)}: only plain numeric dtypes are decoded (byte {self.pos})")

    def count(self, shape: Any) -> int:
        if not (isinstance(shape, tuple) and all(type(n) is int and n >= 0 for n in shape)):
            raise self.fail(f"malformed pickle: bad array shape {_describe(shape)} (byte {self.pos})")
        return math.prod(shape)

    def check_bytes(self, have: int, need: int, what: str, at_least: bool = False) -> None:
        if have < need or (have != need and not at_least):
            raise self.fail(f"truncated or corrupt pickle: {what} needs {need} bytes, found {have}")

    def array(self, raw: bytes, dtype: Any, shape: Any, order: Any) -> np.ndarray:
        dtype = self.dtype(dtype)
        count = self.count(shape)
        if order not in ("C", "F"):
            raise self.fail(f"malformed pickle: bad array order {_describe(order)} (byte {self.pos})")
        self.check_bytes(len(raw), count * dtype.itemsize, f"array of shape {shape}")
        flat = np.frombuffer(raw, dtype=dtype, count=count)
        out = flat.reshape(shape[::-1]).T if order == "F" else flat.reshape(shape)
        return out.copy(order="K")

    # -- the final pass --------------------------------------------------------------------------

    def finish(self) -> Any:
        if len(self.stack) != 1 or self.marks:
            raise self.fail(f"malformed pickle: {len(self.stack)} objects left on the stack at STOP")
        trailing = self.size - self.stream.tell()
        if trailing:
            raise self.fail(f"corrupt pickle: {trailing} unexpected bytes after STOP")
        return self.plain(self.stack[0], {})

    def plain(self, value: Any, seen: dict[int, Any]) -> Any:
        """Replace placeholders by their values; shared and cyclic containers stay shared."""
        if id(value) in seen:
            return seen[id(value)]
        if isinstance(value, _Obj):
            if not value.built and value.kind in ("wrapper", "ndarray"):
                raise self.fail(f"malformed pickle: a {value.kind} was never given its data")
            seen[id(value)] = out = self.plain(value.value, seen)
        elif isinstance(value, list):
            seen[id(value)] = out = []
            out.extend(self.plain(v, seen) for v in value)
        elif isinstance(value, dict):
            seen[id(value)] = out = {}
            out.update((k, self.plain(v, seen)) for k, v in value.items())
        elif isinstance(value, tuple):
            out = tuple(self.plain(v, seen) for v in value)
        elif isinstance(value, (set, frozenset)):
            out = type(value)(value)
        elif isinstance(value, bytearray):
            out = bytes(value)
        elif isinstance(value, _Global):
            raise self.fail(f"refusing to return the bare global {value}")
        else:
            out = value
        return out


def decode_pickle(path: str | os.PathLike[str]) -> Any:
    """Return the plain-data tree of a pickle file without unpickling it.

    MjSimState objects become dicts with ``time, qpos, qvel, act, udd_state``; numpy arrays become
    (writable) numpy arrays; everything else is a dict, list, tuple, set, str, bytes, number, bool or
    None. Raises :class:`ScdmFormatError` for any other content or for a damaged file.
    """
    name = os.fspath(path)
    try:
        data = Path(name).read_bytes()
    except OSError as exc:
        raise ScdmFormatError(f"{name}: cannot read the file: {exc}") from exc
    if not data:
        raise ScdmFormatError(f"{name}: empty file, not a pickle")
    return _Decoder(data, name).run()


# ---------------------------------------------------------------------------------- the record
#
# A record is the arrays of one published file, decoded from the original pickle or loaded from its
# converted ``.npz`` (shared/data/scdm/README.md lists them). _SCHEMA is the one description of a
# record and check_record the one check of it; the converter relies on both.


@dataclass(frozen=True)
class _Field:
    """One array of a record: the dtype a pickle's value becomes, the allowed ranks, the length rule."""

    dtype: str
    ranks: tuple[int, ...] = (1,)
    length: str | None = None  # "states", "steps" (actions), or None: not tied to the steps


# the MjSimState fields that a record keeps (act is None and udd_state is {} in every file)
_STATE_FIELDS = {name: _Field("f8", (1,) if name == "time" else (2,), "states") for name in ("time", "qpos", "qvel")}
_STEP_FIELDS = {"actions": _Field("f8", (2,), "steps"), "rewards": _Field("f8", (1,), "steps")}
_SCHEMA: dict[str, dict[str, _Field]] = {
    # T+1 states for T actions
    "prerun": {
        **_STATE_FIELDS,
        **_STEP_FIELDS,
        "success": _Field("f4", (1, 2), "steps"),  # (T,); (T, objects) in the two-object tasks
        "goal": _Field("f8"),  # one 7-number pose per object
        "best_rewards_it": _Field("f8"),
        "best_rewards_it_len": _Field("i8", (1,), "steps"),
    },
    # T states for T actions (the state after the last action was not published)
    "penspin": {**_STATE_FIELDS, "observations": _Field("f8", (2,), "states"), **_STEP_FIELDS},
}

# The files that a folder of published data contributes (see dexterity.data.demonstration.expand_paths).
SUFFIXES = (".pkl", ".npz")
_ZIP_MAGIC = b"PK\x03\x04"  # every .npz is a zip archive


def record_kind(record: Any) -> str:
    """``"prerun"`` (planner trajectory, has planner statistics), ``"penspin"`` (has observations), or ``"unknown"``.

    ``record`` is a record or a decoded pickle: anything that answers ``in`` for its field names.
    """
    if "best_rewards_it" in record:
        return "prerun"
    if "observations" in record:
        return "penspin"
    return "unknown"


def _known_kind(path: str, record: Any) -> str:
    kind = record_kind(record)
    if kind == "unknown":
        keys = sorted(map(str, record))[:20]
        raise ScdmFormatError(f"{path}: neither a TOPDM prerun trajectory nor a PenSpin demonstration; keys {keys}")
    return kind


def check_record(path: str | os.PathLike[str], record: dict[str, np.ndarray]) -> str:
    """Refuse a record whose arrays are missing, of the wrong rank or length, or unusable; return its kind.

    Both forms of a published file, the pickle and the ``.npz``, pass through here, so that a
    hand-edited or foreign file fails with its name and the problem, not deep inside NumPy.
    """
    name = os.fspath(path)

    def fail(reason: str) -> ScdmFormatError:
        return ScdmFormatError(f"{name}: {reason}")

    kind = _known_kind(name, record)
    schema = _SCHEMA[kind]
    missing = [key for key in schema if key not in record]
    if missing:
        raise fail(f"{kind} record lacks {', '.join(missing)}")
    for key, spec in schema.items():
        value = record[key]
        if value.ndim not in spec.ranks or not np.issubdtype(value.dtype, np.number) or value.dtype.kind == "c":
            ranks = " or ".join(map(str, spec.ranks))
            raise fail(f"{key} is not a numeric array of rank {ranks} (shape {value.shape})")
    steps = len(record["actions"])
    counts = {"states": steps + 1 if kind == "prerun" else steps, "steps": steps}
    for key, spec in schema.items():
        if spec.length is not None and len(record[key]) != counts[spec.length]:
            raise fail(f"{key} has {len(record[key])} entries, expected {counts[spec.length]} for {steps} actions")
    if kind == "prerun":
        success = record["success"]
        if success.ndim == 2 and success.shape[1] == 0:
            raise fail("success is stored per object but names no object (shape (T, 0))")
        if not np.isin(success, (0, 1)).all():
            raise fail("success holds values other than 0 and 1")
        iterations = record["best_rewards_it_len"]
        if (
            iterations.dtype.kind not in "iu"
            or (iterations < 0).any()
            or iterations.sum() != len(record["best_rewards_it"])
        ):
            raise fail("best_rewards_it_len does not split best_rewards_it into per-step runs")
    for key in schema:  # every number of a record must be finite
        if not np.isfinite(record[key]).all():
            raise fail(f"{key} holds NaN or inf")
    return kind


def _stack(values: Any, what: str, path: str, spec: _Field) -> np.ndarray:
    """One field of a pickle (a list of per-step arrays or numpy scalars, or one array) as one array.

    Ragged rows and non-numeric content fail here; ranks and lengths are left to :func:`check_record`.
    """
    try:
        if isinstance(values, list):
            values = np.stack([np.asarray(v) for v in values]) if values else np.zeros((0,) * spec.ranks[0])
        if np.asarray(values).dtype.kind == "c":  # a cast to real would drop the imaginary part silently
            raise ValueError("it holds complex numbers")
        return np.asarray(values, dtype=spec.dtype)
    except (ValueError, TypeError) as exc:
        raise ScdmFormatError(f"{path}: field {what!r} is not a numeric array: {exc}") from None


def _goal(path: str, goal: Any) -> Any:
    """The two-object files store one goal pose per object (``object_1``, ``object_2``): flat, in that order."""
    if not isinstance(goal, dict):
        return goal
    names = [f"object_{k}" for k in range(1, len(goal) + 1)]
    if set(goal) != set(names):
        raise ScdmFormatError(f"{path}: field 'goal' has the keys {sorted(map(str, goal))}, expected {names}")
    poses = [_stack(goal[n], f"goal[{n!r}]", path, _Field("f8")) for n in names]
    if any(pose.ndim != 1 for pose in poses):
        raise ScdmFormatError(f"{path}: field 'goal' holds poses that are not flat: {[p.shape for p in poses]}")
    return np.concatenate(poses)


def read_scdm_trajectory(path: str | os.PathLike[str], source: str | None = None) -> dict[str, np.ndarray]:
    """Decode one SCDM pickle into the arrays of its converted ``.npz`` (see data/scdm/README.md).

    A TOPDM prerun trajectory (it has ``best_rewards_it``) gives ``time, qpos, qvel, actions,
    rewards, success, goal, best_rewards_it, best_rewards_it_len, source`` with T+1 states for T
    actions; a PenSpin demonstration (it has ``observations``) gives ``time, qpos, qvel,
    observations, actions, rewards, source`` with T states for T actions. In the two-object tasks
    ``success`` stays per object, (T, 2), and the goal's per-object poses become one flat array.
    ``ag`` and ``init_state_dict`` are dropped, as in the converted files. ``source`` defaults to
    the path as given and is stored as a 0-d unicode array. Raises :class:`ScdmFormatError` on any
    mismatch (see :func:`check_record`).
    """
    name = os.fspath(path)
    tree = decode_pickle(name)
    if not isinstance(tree, dict):
        raise ScdmFormatError(f"{name}: expected a dict at the top of the pickle, found {type(tree).__name__}")
    kind = _known_kind(name, tree)
    # the pickle's names: sim_states holds the state fields, best_rewards_it also gives the run lengths
    fields = [key for key in _SCHEMA[kind] if key not in _STATE_FIELDS and key != "best_rewards_it_len"]
    missing = [key for key in ("sim_states", *fields) if key not in tree]
    if missing:
        raise ScdmFormatError(f"{name}: {kind} pickle lacks the fields {missing}")
    states = tree["sim_states"]
    if not isinstance(states, list) or not all(
        isinstance(s, dict) and s.keys() >= _STATE_FIELDS.keys() for s in states
    ):
        raise ScdmFormatError(f"{name}: 'sim_states' is not a list of MjSimState")

    out = {key: _stack([s[key] for s in states], key, name, spec) for key, spec in _STATE_FIELDS.items()}
    for key in fields:
        spec = _SCHEMA[kind][key]
        if key == "best_rewards_it":
            runs = tree[key]
            runs = [_stack(run, key, name, spec) for run in runs] if isinstance(runs, list) else None
            if runs is None or any(run.ndim != 1 for run in runs):
                raise ScdmFormatError(f"{name}: field 'best_rewards_it' is not a list of per-step lists")
            out[key] = np.concatenate(runs) if runs else np.zeros(0)
            out["best_rewards_it_len"] = np.array([run.size for run in runs], dtype="i8")
        else:
            out[key] = _stack(_goal(name, tree[key]) if key == "goal" else tree[key], key, name, spec)
    out["source"] = np.array(name if source is None else source, dtype=str)
    check_record(name, out)
    return out


def read_scdm_record(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """The checked arrays of one published file, raw pickle or converted ``.npz``, told apart by content.

    A zip archive is read with ``np.load(allow_pickle=False)``; anything else goes to the static
    pickle decoder, which refuses whatever is not plain data. Either way the record passes
    :func:`check_record`. A demonstration file of this project is refused: it is converted already.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            magic = handle.read(len(_ZIP_MAGIC))
    except OSError as error:
        raise ScdmFormatError(f"{path}: cannot read the file: {error}") from None
    if magic != _ZIP_MAGIC:
        return read_scdm_trajectory(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            record = {key: archive[key] for key in archive.files}
    except Exception as error:  # zipfile, zlib and NumPy raise many types for a damaged archive
        raise ScdmFormatError(f"{path}: not a readable .npz file (truncated or corrupt?): {error}") from None
    if "format" in record:
        raise ScdmFormatError(f"{path}: already a converted demonstration (format {str(record['format'])!r})")
    check_record(path, record)
    return record
