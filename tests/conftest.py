"""Shared fixtures: the authors' published data (beside the checkout, never copied in).

The data is looked for in ``../shared/data`` next to the checkout, or in the folder that the
environment variable ``DEXTERITY_SHARED_DATA`` names (the one holding ``scdm/``). The line
``dexterity shared data: ...`` at the top of pytest's output (at the end with ``-q``) says where
it was looked for and whether it was found; every test that needs it takes the ``scdm_data``
fixture, which skips it with that place as the reason when the data is absent.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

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


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture
def ctrl_c_at_step(monkeypatch) -> Callable[..., contextlib.AbstractContextManager]:
    """``with ctrl_c_at_step(3): plan(...)``: planning is interrupted as by Ctrl-C when it reaches
    control step 3, and plans normally after it. The block must raise the KeyboardInterrupt, or the
    ``escapes`` exception it makes of it (the CLI's SystemExit), which ``as caught`` holds after it."""
    from dexterity.planning.planner import Planner

    plan = Planner.plan

    @contextlib.contextmanager
    def interrupted_at(
        step: int, escapes: type[BaseException] = KeyboardInterrupt
    ) -> Iterator[pytest.ExceptionInfo[BaseException]]:
        def plan_until_step(self, snapshot, t):
            if t == step:
                raise KeyboardInterrupt  # Ctrl-C in the middle of planning this step
            return plan(self, snapshot, t)

        with monkeypatch.context() as patch, pytest.raises(escapes) as caught:
            patch.setattr(Planner, "plan", plan_until_step)
            yield caught

    return interrupted_at


@pytest.fixture
def load_script(monkeypatch) -> Callable[[str], ModuleType]:
    """``load_script("phase_timing")``: a module of ``scripts/`` (not a package), imported from its
    file and registered in ``sys.modules`` for the test, where a dataclass of it looks its module up."""

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
        script = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, name, script)
        spec.loader.exec_module(script)
        return script

    return load


@pytest.fixture(scope="session")
def scdm_data() -> Path:
    """The authors' published trajectories (``raw/``, ``prerun/``, ``penspin_demos/``, ...)."""
    folder = scdm_folder()
    if not folder.is_dir():
        reason = f"the authors' published data is not at {folder} (set {SHARED_DATA_VARIABLE} to the folder of scdm/)"
        pytest.skip(reason)
    return folder


@pytest.fixture(scope="session")
def tiny_td3():
    """A TD3 configuration that trains in seconds: plain TD3 (no demonstrations), tiny networks and
    buffer, an evaluation of one episode and a checkpoint every 20 steps."""
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from dexterity.rl import td3_preset

    return td3_preset("td3-only").with_overrides(
        hidden_sizes=(8,), batch_size=8, learning_starts=10, buffer_size=100, eval_every=20, eval_episodes=1,
        checkpoint_every=20,
    )  # fmt: skip


@pytest.fixture(scope="session")
def tiny_td3_run(tiny_td3, tmp_path_factory):
    """The folder of a finished 20-step ``tiny_td3`` run on PenSpin-v0 (seed 0): copy it to change it.

    The process-wide generators are left as they were: training seeds and advances them.
    """
    import random

    import numpy as np
    import torch

    from dexterity.rl import train

    out = tmp_path_factory.mktemp("tiny_td3_run")
    states = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        train("PenSpin-v0", tiny_td3, [], seed=0, out_dir=out, total_steps=20)
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.set_rng_state(states[2])
    return out
