"""The demonstration file format: round trip and clear errors for bad files."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import DemonstrationError, expand_paths, load_demonstration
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


def test_success_per_object_is_optional_and_validated(saved, tmp_path):
    _, path = saved
    assert load_demonstration(path).success_per_object == []  # files without it load as before
    with np.load(path, allow_pickle=False) as archive:
        assert "success_per_object" not in archive.files
    arrays = dict(np.load(path, allow_pickle=False))
    steps = len(arrays["actions"])
    # two objects: success (all objects) is 1 only at the step where both succeed
    per_object = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    arrays["success"] = np.array([0.0, 1.0, 0.0])
    good = tmp_path / "good.npz"
    np.savez(good, **arrays, success_per_object=per_object)
    loaded = load_demonstration(good)
    np.testing.assert_array_equal(loaded.success_per_object, per_object)
    again = loaded.save(tmp_path / "again.npz")  # and it survives a round trip
    np.testing.assert_array_equal(load_demonstration(again).success_per_object, per_object)
    any_object = np.array([0.0, 1.0, 1.0])  # success where only one of the two objects succeeds
    cases = {
        "shape": (np.zeros(steps), rf"success_per_object has shape \({steps},\), expected \({steps}, objects\)"),
        "length": (per_object[:2], r"success_per_object has shape \(2, 2\), expected \(3, objects\)"),
        "values": (per_object * 0.5, "success_per_object holds values other than 0 and 1"),
        "any": (per_object, "success is not 1 exactly where every object succeeds in success_per_object"),
    }
    for name, (value, message) in cases.items():
        bad = tmp_path / f"{name}.npz"
        success = any_object if name == "any" else arrays["success"]
        np.savez(bad, **{**arrays, "success": success}, success_per_object=value)
        with pytest.raises(DemonstrationError, match=rf"^{re.escape(str(bad))}: {message}"):
            load_demonstration(bad)


def test_expand_paths_looks_at_any_depth_for_the_suffixes_asked(tmp_path):
    root = tmp_path / "data"
    for name in ("b/deep/er/x.npz", "a/y.npz", "a/z.pkl", "a/notes.txt", "top.npz"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(b"")
    assert expand_paths([root]) == [root / "a/y.npz", root / "b/deep/er/x.npz", root / "top.npz"]
    assert expand_paths([root / "a", root / "b"], suffixes=(".pkl", ".npz")) == [
        root / "a/y.npz",
        root / "a/z.pkl",
        root / "b/deep/er/x.npz",
    ]
    assert expand_paths([root / "a" / "notes.txt"]) == [root / "a" / "notes.txt"]  # a file is taken as given
    with pytest.raises(
        DemonstrationError, match=rf"^{re.escape(str(root / 'nope'))}: demonstration path does not exist"
    ):
        expand_paths([root / "a", root / "nope"])
    with pytest.raises(
        DemonstrationError, match=rf"^{re.escape(str(root / 'a'))}: the folder holds no SCDM files \(\*\.mat\)"
    ):
        expand_paths([root / "a"], suffixes=(".mat",), what="SCDM")
