"""What every benchmark records beside its numbers: the machine, the versions, the method."""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from dexterity import provenance
from dexterity.files import atomic_write_bytes

RESULTS = Path(__file__).resolve().parent / "results"
LOAD_BEFORE = os.getloadavg()  # when the benchmark started: other work then lowers every all-core ratio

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
    """Also the load averages (1, 5, 15 min) before the benchmark started: on a shared machine other
    work lowers every ratio that compares all cores with one."""
    return {
        **provenance.machine(),
        "load_average_before": [round(x, 2) for x in LOAD_BEFORE],
        "versions": provenance.library_versions(),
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
    text = json.dumps({"machine": machine(), **results}, indent=2) + "\n"  # machine first: not sorted
    return atomic_write_bytes(RESULTS / f"{name}.json", text.encode())
