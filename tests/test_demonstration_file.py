"""The demonstration file format: round trip and clear errors for bad files."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import DemonstrationError, load_demonstration
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode

TINY = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "demo.npz"
    demo = plan_episode("EggHandOver-v0", TINY, seed=0, episode_steps=3, progress=False)
    demo.save(path)
    return demo, path


def test_round_trip(saved):
    demo, path = saved
    loaded = load_demonstration(path, model=gym.make("EggHandOver-v0").unwrapped.model)
    np.testing.assert_array_equal(np.array(loaded.states), np.array(demo.states))
    assert loaded.rewards == demo.rewards and loaded.config == demo.config
    assert [len(b) for b in loaded.plan_best_scores] == [2, 2, 2]
    with np.load(path, allow_pickle=False) as archive:  # plain arrays only
        assert str(archive["format"]) == "dexterity-demonstration"


def test_truncated_file(saved, tmp_path):
    _, path = saved
    broken = tmp_path / "broken.npz"
    broken.write_bytes(path.read_bytes()[:200])
    with pytest.raises(DemonstrationError, match="truncated or corrupt"):
        load_demonstration(broken)


def test_foreign_npz(tmp_path, scdm_data):
    with pytest.raises(DemonstrationError, match="not a dexterity demonstration: missing"):
        load_demonstration(scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz")
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("something-else"))
    with pytest.raises(DemonstrationError, match="not a dexterity demonstration \\(format 'something-else'\\)"):
        load_demonstration(other)


def test_wrong_version_unknown_env_bad_shapes_and_layout(saved, tmp_path):
    _, path = saved
    arrays = dict(np.load(path, allow_pickle=False))
    cases = {
        "version": ({"version": np.array(99)}, "format version 99"),
        "env": ({"env_id": np.array("EggJuggle-v0")}, "unknown environment id 'EggJuggle-v0'"),
        "shape": ({"rewards": np.zeros(7)}, r"rewards has shape \(7,\), expected \(3,\)"),
        "nan": ({"states": np.full_like(arrays["states"], np.nan)}, "states holds NaN"),
    }
    for name, (change, message) in cases.items():
        bad = tmp_path / f"{name}.npz"
        np.savez(bad, **{**arrays, **change})
        with pytest.raises(DemonstrationError, match=message):
            load_demonstration(bad)
    with pytest.raises(DemonstrationError, match="layout"):
        load_demonstration(path, model=gym.make("PenSpin-v0").unwrapped.model)


def test_missing_file(tmp_path):
    with pytest.raises(DemonstrationError, match="no such file"):
        load_demonstration(tmp_path / "nothing.npz")
