"""Random restarts: later attempts at an episode plan the same reset with another random stream."""

import numpy as np
import pytest

from dexterity.data.demonstration import DemonstrationError
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode
from dexterity.planning.runs import Run, run_path

TINY = preset("quick", horizon=2, iterations=1, population=20, elite_frac=0.1)
STEPS = 3


def plan(attempt=None, checkpoint=None, steps=STEPS):
    extra = {} if attempt is None else {"attempt": attempt}
    return plan_episode("EggHandOver-v0", TINY, 0, steps, checkpoint, nthread=1, progress=False, **extra)


def test_attempt_zero_is_the_episode_as_planned_before():
    default, zero = plan(), plan(attempt=0)
    assert np.array_equal(default.actions, zero.actions)
    assert "attempt" not in zero.config  # files of attempt 0 read as they always have


def test_a_later_attempt_starts_from_the_same_reset_with_another_stream():
    first, second = plan(attempt=0), plan(attempt=1)
    assert np.array_equal(first.initial_state, second.initial_state)
    assert np.array_equal(first.goal, second.goal)
    assert not np.allclose(first.actions[0], second.actions[0])
    assert second.config["attempt"] == 1
    assert np.array_equal(plan(attempt=1).actions, second.actions)  # deterministic


def test_a_checkpoint_of_one_attempt_does_not_resume_another(tmp_path):
    path = tmp_path / "run.npz"
    plan(attempt=1, checkpoint=path, steps=2)
    with pytest.raises(DemonstrationError, match="another planner configuration"):
        plan(attempt=0, checkpoint=path, steps=2)
    with pytest.raises(ValueError, match="attempt must be non-negative"):
        plan(attempt=-1)


def test_later_attempts_own_files_beside_the_first():
    assert run_path("out", "EggHandOver-v0", "icem@0.5M", 3).name == "EggHandOver-v0_icem@0.5M_seed3.npz"
    second = Run("EggHandOver-v0", TINY, 3, attempt=2)
    assert second.path("out").name == f"EggHandOver-v0_{TINY.name}_seed3_attempt2.npz"
