"""Learning curves: one CSV row per evaluation, and the paper's Figure 5 style plot.

The plot shows, per group of runs (a method over several seeds), the median over seeds and a
band from the minimum to the maximum, of the evaluation return and of the spin steps
(:mod:`dexterity.rl.spin`), against environment steps. Both files are rewritten atomically, so
a reader never sees half a file while training goes on.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexterity.files import DamagedFileError, atomic_write_bytes


@dataclass(frozen=True)
class EvalRecord:
    """One evaluation of one run."""

    step: int
    seed: int
    eval_return: float
    """Mean return over the evaluation episodes."""
    eval_return_min: float
    eval_return_max: float
    spin_steps: float
    """Mean over the episodes of the longest run of spinning steps."""
    spin_steps_max: int
    p_demo: float
    """Demo-restart probability of the next segment at this step."""
    p_reset: float
    wall_seconds: float
    """Wall time of the run so far, evaluations included."""


CURVE_FIELDS = tuple(f.name for f in dataclasses.fields(EvalRecord))
_TYPES = {f.name: f.type for f in dataclasses.fields(EvalRecord)}


def write_curves(path: str | os.PathLike, groups: Mapping[str, Sequence[Sequence[EvalRecord]]]) -> Path:
    """Rows of every run as CSV, with a leading ``method`` column naming each run's group."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["method", *CURVE_FIELDS])
    for method, runs in groups.items():
        for run in runs:
            writer.writerows([method, *(getattr(row, name) for name in CURVE_FIELDS)] for row in run)
    return atomic_write_bytes(path, buffer.getvalue().encode())


# what a damaged curve file means for the run that wrote it
CURVE_HINT = "a run's curve.csv is rewritten from its checkpoint.pt when the run resumes"


def read_curves(path: str | os.PathLike) -> dict[str, list[list[EvalRecord]]]:
    """The groups of :func:`write_curves`: per method, one list of rows per seed.

    A file that is not such a table (missing columns, a short or extra cell, a value that is not a
    finite number, an integer column holding a fraction) raises :class:`DamagedFileError` naming
    the file and the row.
    """
    path = Path(path)

    def fail(reason: str) -> DamagedFileError:
        return DamagedFileError(f"{path}: {reason}; {CURVE_HINT}")

    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise fail("no such learning curve file") from None
    except UnicodeDecodeError as error:
        raise fail(f"not a text file (corrupt?): {error}") from None
    runs: dict[str, dict[int, list[EvalRecord]]] = {}
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        missing = {"method", *CURVE_FIELDS} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"not a learning curve file, missing columns {', '.join(sorted(missing))}")
        for raw in reader:
            row = EvalRecord(**{k: _cell(raw, k, reader.line_num) for k in CURVE_FIELDS})
            runs.setdefault(raw["method"], {}).setdefault(row.seed, []).append(row)
    except (csv.Error, ValueError) as error:
        raise fail(str(error)) from None
    return {method: list(by_seed.values()) for method, by_seed in runs.items()}


def _cell(raw: dict, name: str, line: int) -> int | float:
    """One value of a curve row: a finite number, whole where the column is an integer."""
    if None in raw or any(value is None for value in raw.values()):
        raise ValueError(f"line {line} has {'more' if None in raw else 'fewer'} cells than the header")
    value = float(raw[name])  # ValueError names the text
    if not math.isfinite(value) or (_TYPES[name] == "int" and value % 1):
        raise ValueError(
            f"line {line}: {name} {raw[name]!r} is not a finite {'integer' if _TYPES[name] == 'int' else 'number'}"
        )
    return int(value) if _TYPES[name] == "int" else value


def band(runs: Sequence[Sequence[EvalRecord]], metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, median, min, max)`` of ``metric`` over the runs that reached each step."""
    by_step: dict[int, list[float]] = {}
    for run in runs:
        for row in run:
            by_step.setdefault(row.step, []).append(float(getattr(row, metric)))
    steps = np.array(sorted(by_step))
    values = [np.array(by_step[s]) for s in steps]
    return (
        steps,
        np.array([np.median(v) for v in values]),
        np.array([v.min() for v in values]),
        np.array([v.max() for v in values]),
    )


def plot_curves(groups: Mapping[str, Sequence[Sequence[EvalRecord]]], path: str | os.PathLike, title: str) -> Path:
    """Median and min/max band over seeds of return and spin steps, one colour per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharex=True)
    for label, runs in groups.items():
        if not any(runs):
            continue
        seeds = sum(1 for r in runs if r)
        for ax, metric in zip(axes, ("eval_return", "spin_steps")):
            steps, median, low, high = band(runs, metric)
            (line,) = ax.plot(steps, median, label=f"{label} ({seeds} seed{'s' if seeds > 1 else ''})")
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    axes[0].set_ylabel("evaluation return (250 steps)")
    axes[1].set_ylabel("consecutive spinning steps")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.spines[["top", "right"]].set_visible(False)
    axes[0].legend(fontsize=8, frameon=False)
    fig.suptitle(f"{title}: median over seeds, band min to max", fontsize=10)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())
