"""What every benchmark records beside its numbers: the machine, the versions, the method."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"

# one representative id per scene family
FAMILIES = {
    "hand_over": "EggHandOver-v0",
    "catch_underarm": "BlockCatchUnderarm-v0",
    "catch_underarm_hard": "PenCatchUnderarmHard-v0",
    "catch_overarm": "EggCatchOverarm-v0",
    "two_object_catch": "TwoEggCatchUnderArm-v0",
    "manipulate": "HandManipulateBlockFullPaper-v0",
    "pen_spin": "PenSpin-v0",
}


def machine() -> dict:
    cpu = platform.processor()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = {}
    for package in ("dexterity", "mujoco", "gymnasium", "numpy", "torch"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": versions,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def median_seconds(work: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """Median wall time of ``repeats`` runs (shared machines are noisy: never quote one run)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def write_results(name: str, results: dict) -> Path:
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"machine": machine(), **results}, indent=2) + "\n")
    tmp.replace(path)
    return path
