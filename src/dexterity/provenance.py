"""The machine and library versions a result was produced with, for its summary file."""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

PACKAGES = ("dexterity", "torch", "stable-baselines3", "mujoco", "gymnasium", "numpy")


def library_versions() -> dict[str, str]:
    """Versions of Python and of the libraries results depend on (optional ones when installed)."""
    versions = {"python": sys.version.split()[0]}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            pass
    return versions


def machine() -> dict[str, str | int | None]:
    return {
        "platform": platform.platform(),
        "processor": _cpu_model() or platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
    }


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None
