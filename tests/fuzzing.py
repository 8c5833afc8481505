"""A seeded fuzzer of the files this project reads: mutate a good file, load it, sort the outcome.

Each mutant is made by one ``numpy.random.Generator`` seeded with ``(seed, index)``, so any
outcome can be reproduced alone. Every kind of file gets the same damage a user's file can have:

=========== ===========================================================================
flip        one to eight bytes XOR-ed with a random nonzero byte
truncate    the file cut at a random length
drop        a key (an array, a dict entry, a JSON field) removed
string      text in place of numbers (an array of strings, a str in place of a tensor)
object      a Python object in place of numbers: one whose unpickling would run
            ``os.system("touch MARKER")``; the marker must never appear
nan         NaN or inf at a random place of a random number array (or JSON number)
short       an array (or list) one element short along a random axis
dtype       numbers of another type (bool, integer, complex, float)
range       a number outside its range (negative counts, actions of 2, success of 0.5)
json        a JSON text replaced by broken, non-object or deeply nested JSON (npz files)
splice      a pickled ``os.system`` call spliced in at an opcode boundary (pickles)
=========== ===========================================================================

A mutant either loads (and what was loaded is then checked to be valid by the test), or is
refused with the project's own error; anything else is a crash, reported with its seed.
"""

from __future__ import annotations

import copy
import io
import json
import os
import pickle
import pickletools
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

NPZ_MUTATIONS = ("flip", "truncate", "drop", "string", "object", "nan", "short", "dtype", "range", "json")
TREE_MUTATIONS = ("flip", "truncate", "drop", "string", "object", "nan", "short", "dtype", "range")
PICKLE_MUTATIONS = (*TREE_MUTATIONS, "splice")


class Exploit:
    """Pickles as a call of ``os.system``: a loader that unpickles it creates the marker file."""

    def __init__(self, marker: Path) -> None:
        self.command = f"touch {marker}"

    def __reduce__(self):
        return (os.system, (self.command,))


@dataclass
class Report:
    """Outcomes by mutation: loaded, refused (the project's error), crashed (anything else)."""

    what: str
    counts: Counter = field(default_factory=Counter)
    crashes: list[str] = field(default_factory=list)

    @property
    def tried(self) -> int:
        return sum(self.counts.values())

    def add(self, mutation: str, outcome: str) -> None:
        self.counts[(mutation, outcome)] += 1

    def table(self) -> str:
        mutations = sorted({m for m, _ in self.counts})
        lines = [f"{self.what}: {self.tried} files"]
        for outcome in ("loaded", "refused", "crashed"):
            total = sum(n for (_, o), n in self.counts.items() if o == outcome)
            parts = ", ".join(f"{m} {self.counts[(m, outcome)]}" for m in mutations if self.counts[(m, outcome)])
            lines.append(f"  {outcome:8s} {total:5d}" + (f"  ({parts})" if parts else ""))
        return "\n".join(lines)


def run_fuzz(
    what: str,
    count: int,
    seed: int,
    make: Callable[[np.random.Generator, str], bytes],
    mutations: Sequence[str],
    load: Callable[[Path], Any],
    check_loaded: Callable[[Any], None],
    errors: tuple[type[BaseException], ...],
    folder: Path,
    suffix: str,
) -> Report:
    """``count`` mutants, each written to ``folder`` and loaded; a mutant that loads must pass ``check_loaded``."""
    report = Report(what)
    for index in range(count):
        rng = np.random.default_rng([seed, index])
        mutation = mutations[index % len(mutations)]
        path = folder / f"mutant{index}{suffix}"
        path.write_bytes(make(rng, mutation))  # outside the try: a fuzzer's own failure is no finding
        try:
            loaded = load(path)
        except errors:
            report.add(mutation, "refused")
        except Exception as error:  # noqa: BLE001 - the point: anything else is a finding
            report.add(mutation, "crashed")
            trace = traceback.format_exception_only(type(error), error)[-1].strip()
            report.crashes.append(f"{what} seed ({seed}, {index}) {mutation}: {trace[:300]}")
        else:
            try:
                check_loaded(loaded)
            except AssertionError as error:
                report.add(mutation, "crashed")
                report.crashes.append(f"{what} seed ({seed}, {index}) {mutation}: loaded but invalid: {error}")
            else:
                report.add(mutation, "loaded")
        finally:
            path.unlink(missing_ok=True)
    return report


# ---------------------------------------------------------------------------------- bytes
def flip(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 9))):
        out[int(rng.integers(len(out)))] ^= int(rng.integers(1, 256))
    return bytes(out)


def truncate(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(len(data)))]


def byte_mutation(data: bytes, rng: np.random.Generator, mutation: str) -> bytes | None:
    if mutation == "flip":
        return flip(data, rng)
    if mutation == "truncate":
        return truncate(data, rng)
    return None


# ---------------------------------------------------------------------------------- values
def _nan(rng: np.random.Generator) -> float:
    return float(rng.choice([np.nan, np.inf, -np.inf]))


def _short(value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if value.ndim == 0:
        return value.reshape(1)[:0]  # a scalar becomes an empty array
    axis = int(rng.integers(value.ndim))
    return np.take(value, np.arange(max(value.shape[axis] - 1, 0)), axis=axis)


def _with_nan(value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    out = np.array(value, dtype=np.float64 if value.dtype.kind != "f" else value.dtype)
    if out.size:
        out.flat[int(rng.integers(out.size))] = _nan(rng)
    return out


def _other_dtype(value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    dtype = str(rng.choice(["bool", "int64", "complex128", "float32", "uint8"]))
    numbers = np.asarray(value, dtype=np.float64) if value.dtype.kind in "biuf" else np.zeros(value.shape)
    with np.errstate(all="ignore"):
        return np.nan_to_num(numbers).astype(dtype)


OUT_OF_RANGE = (-1, -(2**40), 2, 0, 0.5, 1e300)


def _out_of_range(value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    number = OUT_OF_RANGE[int(rng.integers(len(OUT_OF_RANGE)))]
    whole = isinstance(number, int) and value.dtype.kind in "iu"
    out = np.array(value, dtype=value.dtype if whole else np.float64)
    if out.size:
        out.flat[int(rng.integers(out.size))] = number
    return out


BAD_JSON = ("{", '{"a": 1', "[]", "[1, 2]", "null", '"text"', "1e999", "", "[" * 100_000 + "]" * 100_000, "{}")


def mutate_array(value: np.ndarray, rng: np.random.Generator, mutation: str, marker: Path) -> np.ndarray:
    """One array damaged as ``mutation`` says (``json`` breaks a text, or replaces it by other JSON)."""
    if mutation == "string":
        return np.array("hello") if rng.random() < 0.5 else np.full(value.shape, "x", dtype="<U3")
    if mutation == "object":
        return np.array([Exploit(marker), 1.0], dtype=object)
    if mutation == "nan":
        return _with_nan(value, rng)
    if mutation == "short":
        return _short(value, rng)
    if mutation == "dtype":
        return _other_dtype(value, rng)
    if mutation == "range":
        return _out_of_range(value, rng)
    if mutation == "json":
        text = str(value)
        if rng.random() < 0.5 and text:
            return np.array(text[: int(rng.integers(len(text)))])
        return np.array(BAD_JSON[int(rng.integers(len(BAD_JSON)))])
    raise ValueError(mutation)


def npz_bytes(arrays: dict[str, np.ndarray], rng: np.random.Generator) -> bytes:
    buffer = io.BytesIO()
    (np.savez_compressed if rng.random() < 0.5 else np.savez)(buffer, **arrays)
    return buffer.getvalue()


def mutate_npz(
    data: bytes,
    arrays: dict[str, np.ndarray],
    rng: np.random.Generator,
    mutation: str,
    marker: Path,
    keys: Sequence[str] | None = None,
    json_fields: Callable[[dict, np.random.Generator], None] | None = None,
) -> bytes:
    """A damaged copy of an ``.npz`` file; ``keys`` restricts which arrays are damaged.

    ``json_fields(meta, rng)``, where given, damages one field of a JSON key's object instead of
    its whole text (half of the ``json`` mutations).
    """
    damaged = byte_mutation(data, rng, mutation)
    if damaged is not None:
        return damaged
    arrays = dict(arrays)
    keys = list(keys if keys is not None else arrays)
    text_keys = [k for k in keys if arrays[k].dtype.kind == "U"]
    number_keys = [k for k in keys if arrays[k].dtype.kind in "biuf"]
    if mutation == "drop":
        del arrays[str(rng.choice(keys))]
    elif mutation == "json":
        key = str(rng.choice(text_keys))
        if json_fields is not None and rng.random() < 0.5:
            meta = json.loads(str(arrays[key]))
            json_fields(meta, rng)
            arrays[key] = np.array(json.dumps(meta))
        else:
            arrays[key] = mutate_array(arrays[key], rng, "json", marker)
    else:
        key = str(rng.choice(number_keys if mutation in ("nan", "range", "short", "dtype") else keys))
        arrays[key] = mutate_array(arrays[key], rng, mutation, marker)
    return npz_bytes(arrays, rng)


# ---------------------------------------------------------------------------------- trees
def leaf_paths(tree: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path into nested dicts, lists and tuples, its own included (for dropping a branch)."""
    out = [prefix]
    if isinstance(tree, dict):
        for key, value in tree.items():
            out += leaf_paths(value, (*prefix, key))
    elif isinstance(tree, list | tuple):
        for index, value in enumerate(tree):
            out += leaf_paths(value, (*prefix, index))
    return out


def get_path(tree: Any, path: tuple) -> Any:
    for key in path:
        tree = tree[key]
    return tree


def set_path(tree: Any, path: tuple, value: Any) -> Any:
    """``tree`` with the value at ``path`` replaced (tuples are rebuilt); ``_DROP`` removes it from its dict or list."""
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(tree, tuple):
        items = list(tree)
        items[head] = set_path(items[head], rest, value)
        return tuple(items)
    if value is _DROP and not rest:
        del tree[head]
        return tree
    tree[head] = set_path(tree[head], rest, value)
    return tree


_DROP = object()


def mutate_tree(
    tree: Any,
    rng: np.random.Generator,
    mutation: str,
    marker: Path,
    to_array: Callable[[Any], np.ndarray | None],
    from_array: Callable[[np.ndarray, Any], Any],
) -> Any:
    """A damaged deep copy of a tree of dicts, lists, tuples, arrays (or tensors) and plain values.

    ``to_array(leaf)`` gives a leaf's numbers as a NumPy array (None for a leaf that holds none);
    ``from_array(array, like)`` turns an array back into the leaf's kind.
    """
    tree = copy.deepcopy(tree)
    paths = [p for p in leaf_paths(tree) if p]
    if mutation == "drop":
        droppable = [p for p in paths if isinstance(get_path(tree, p[:-1]), dict | list)]
        return set_path(tree, droppable[int(rng.integers(len(droppable)))], _DROP)
    if mutation in ("string", "object"):
        path = paths[int(rng.integers(len(paths)))]
        return set_path(tree, path, "garbage" if mutation == "string" else Exploit(marker))
    numeric = [p for p in paths if to_array(get_path(tree, p)) is not None]
    if mutation == "short":
        numeric += [p for p in paths if isinstance(get_path(tree, p), list | tuple) and get_path(tree, p)]
    path = numeric[int(rng.integers(len(numeric)))]
    leaf = get_path(tree, path)
    if isinstance(leaf, list | tuple) and mutation == "short":
        return set_path(tree, path, type(leaf)(leaf[:-1]))
    array = to_array(leaf)
    if mutation == "nan":
        new = _with_nan(array, rng)
    elif mutation == "short":
        new = _short(array, rng)
    elif mutation == "dtype":
        new = _other_dtype(array, rng)
    elif mutation == "range":
        new = _out_of_range(array, rng)
    else:
        raise ValueError(mutation)
    return set_path(tree, path, from_array(new, leaf))


def plain_to_array(leaf: Any) -> np.ndarray | None:
    """Numbers of a plain leaf (a NumPy array, a Python int or float; not a bool)."""
    if isinstance(leaf, np.ndarray) and leaf.dtype.kind in "biuf":
        return leaf
    if isinstance(leaf, int | float) and not isinstance(leaf, bool):
        return np.array(leaf)
    return None


def plain_from_array(array: np.ndarray, like: Any) -> Any:
    if isinstance(like, np.ndarray):
        return array
    return array.item() if array.size == 1 and array.ndim == 0 else array.tolist()


# ---------------------------------------------------------------------------------- pickles
def opcode_positions(data: bytes) -> list[int]:
    """Where the opcodes of a pickle start, up to the first bytes that are not one (joblib's raw array data)."""
    positions = []
    try:
        for _, _, pos in pickletools.genops(data):
            positions.append(pos)
    except Exception:  # noqa: BLE001 - joblib's raw array bytes are no opcode
        pass
    return positions


def splice_system_call(data: bytes, rng: np.random.Generator, marker: Path) -> bytes:
    """A pickled ``os.system("touch MARKER")`` call inserted before a random opcode of the stream."""
    positions = opcode_positions(data)
    at = positions[int(rng.integers(len(positions)))]
    command = f"touch {marker}".encode()
    calls = [
        b"cos\nsystem\n(S'" + command + b"'\ntR",  # GLOBAL, protocol 0
        b"\x8c\x02os\x8c\x06system\x93\x8c" + bytes([len(command)]) + command + b"\x85R",  # STACK_GLOBAL
        b"cposix\nsystem\n\x8c" + bytes([len(command)]) + command + b"\x85R",
        b"cbuiltins\neval\n\x8c\x0dprint('ran')\x85R",
    ]
    return data[:at] + calls[int(rng.integers(len(calls)))] + data[at:]


def mutate_pickle(data: bytes, tree: Any, rng: np.random.Generator, mutation: str, marker: Path) -> bytes:
    damaged = byte_mutation(data, rng, mutation)
    if damaged is not None:
        return damaged
    if mutation == "splice":  # into the published file, or into the plain pickle of what it holds
        plain = data if rng.random() < 0.5 else pickle.dumps(tree, protocol=int(rng.integers(2, 6)))
        return splice_system_call(plain, rng, marker)
    damaged_tree = mutate_tree(tree, rng, mutation, marker, plain_to_array, plain_from_array)
    return pickle.dumps(damaged_tree, protocol=int(rng.integers(2, 6)))
