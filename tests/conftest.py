"""Shared fixtures: the authors' published data (beside the checkout, never copied in).

The data is looked for in ``../shared/data`` next to the checkout, or in the folder that the
environment variable ``DEXTERITY_SHARED_DATA`` names (the one holding ``scdm/``). The line
``dexterity shared data: ...`` at the top of pytest's output (at the end with ``-q``) says where
it was looked for and whether it was found; every test that needs it takes the ``scdm_data``
fixture, which skips it with that place as the reason when the data is absent.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# the GL backend is fixed when mujoco is first imported, which a test module may do before
# importing dexterity; choose it here, as dexterity itself would
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

SHARED_DATA_VARIABLE = "DEXTERITY_SHARED_DATA"
DEFAULT_SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def shared_data() -> Path:
    """The folder of the shared data: ``$DEXTERITY_SHARED_DATA``, else ``../shared/data``."""
    configured = os.environ.get(SHARED_DATA_VARIABLE)
    return Path(configured).expanduser().resolve() if configured else DEFAULT_SHARED_DATA


def scdm_folder() -> Path:
    return shared_data() / "scdm"


def _data_line() -> str:
    source = f"${SHARED_DATA_VARIABLE}" if os.environ.get(SHARED_DATA_VARIABLE) else "beside the checkout"
    where = f"dexterity shared data: {scdm_folder()} ({source})"
    if scdm_folder().is_dir():
        return f"{where}: found"
    return f"{where}: NOT FOUND, the tests that need it are skipped (set {SHARED_DATA_VARIABLE} to its folder)"


def pytest_report_header(config: pytest.Config) -> str:
    return _data_line()


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    if config.get_verbosity() < 0:  # -q leaves the header out: say it at the end instead
        terminalreporter.write_line(_data_line())


@pytest.fixture(scope="session")
def scdm_data() -> Path:
    """The authors' published trajectories (``raw/``, ``prerun/``, ``penspin_demos/``, ...)."""
    folder = scdm_folder()
    if not folder.is_dir():
        reason = f"the authors' published data is not at {folder} (set {SHARED_DATA_VARIABLE} to the folder of scdm/)"
        pytest.skip(reason)
    return folder
