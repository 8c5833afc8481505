"""Shared fixtures: the authors' published data (beside the checkout, never copied in)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

# the GL backend is fixed when mujoco is first imported, which a test module may do before
# importing dexterity; choose it here, as dexterity itself would
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

SCDM_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "scdm"


@pytest.fixture(scope="session")
def scdm_data() -> Path:
    if not SCDM_DATA.is_dir():
        pytest.skip(f"the authors' published trajectories are not at {SCDM_DATA}")
    return SCDM_DATA
