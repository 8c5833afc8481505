"""Exporting demonstrations as Minari datasets, offline, into a temporary datasets root."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.convert import import_scdm
from dexterity.data.demonstration import Demonstration, load_demonstration
from dexterity.data.minari_export import MinariExportError, export_minari
from dexterity.sim.state import Snapshot, read_state, state_size

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

CREDITS = {"author": "dexterity tests", "author_email": "tests@example.org", "code_permalink": "https://example.org"}
EGG_FILES = ("success_1", "success_2")


@pytest.fixture
def egg_demos(scdm_data, tmp_path):
    folder = scdm_data / "prerun" / "EggHandOver-v0"
    return import_scdm([folder / f"{name}.npz" for name in EGG_FILES], tmp_path / "demos")


@pytest.fixture
def datasets_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _replay(demo: Demonstration, steps: int):
    """``(env, observations)``: the reset-free replay of ``demo`` as ``env.step`` returns it."""
    env = gym.make(demo.env_id)
    env.reset(seed=0)
    env.unwrapped.set_state(Snapshot(demo.initial_state, demo.goal, 0))
    return env, [env.step(action)[0] for action in demo.actions[:steps]]


def test_exported_episodes_match_the_demonstrations(egg_demos, datasets_root):
    export_minari(egg_demos, "dexterity/egg-handover/scdm-v0", **CREDITS)
    dataset = minari.load_dataset("dexterity/egg-handover/scdm-v0")
    demos = [load_demonstration(path) for path in egg_demos]
    assert dataset.total_episodes == 2 and dataset.total_steps == sum(d.steps for d in demos)
    assert dataset.spec.env_spec.id == "EggHandOver-v0" and dataset.spec.action_space.shape == (40,)
    assert dataset.storage.metadata["algorithm_name"] == "scdm"
    for episode, demo in zip(dataset.iterate_episodes(), demos):
        assert len(episode) == demo.steps
        np.testing.assert_array_equal(episode.actions, demo.actions)
        np.testing.assert_array_equal(episode.rewards, demo.rewards)
        assert not episode.terminations.any() and episode.truncations[-1] and episode.truncations.sum() == 1
        assert episode.observations["observation"].shape == (demo.steps + 1, 109)
        np.testing.assert_array_equal(episode.infos["is_success"], [0.0, *demo.success])
    # the published states are MuJoCo 2.0's; our replay stays within ~1e-8 of them for a while
    episode = next(dataset.iterate_episodes())
    _, observations = _replay(demos[0], 5)
    for t, observation in enumerate(observations):
        for key, value in observation.items():
            np.testing.assert_allclose(episode.observations[key][t + 1], value, rtol=0, atol=1e-8, err_msg=key)
    assert dataset.recover_environment().unwrapped.spec.id == "EggHandOver-v0"


def test_observations_are_exactly_what_env_step_returns(egg_demos, datasets_root):
    """A demonstration recorded from env.step (as the planner records them) exports bit for bit."""
    published = load_demonstration(egg_demos[0])
    env, _ = _replay(published, 0)
    base = env.unwrapped
    demo = Demonstration(
        env_id="EggHandOver-v0",
        seed=0,
        initial_state=published.initial_state,
        goal=published.goal,
        layout=np.array([base.model.nq, base.model.nv, base.model.nu, state_size(base.model)]),
        config={"method": "topdm", "name": "quick"},
    )
    returned = []
    for action in published.actions[:8]:
        observation, reward, _, _, info = env.step(action)
        returned.append(observation)
        demo.record(action, read_state(base.model, base.data), reward, info["is_success"], [], 0.0, 0)
    path = demo.save(datasets_root.parent / "recorded.npz")
    dataset = export_minari([path], "recorded-v0", datasets_root, **CREDITS)
    episode = next(dataset.iterate_episodes())
    for t, observation in enumerate(returned):
        for key, value in observation.items():
            np.testing.assert_array_equal(episode.observations[key][t + 1], value, err_msg=key)
    assert dataset.storage.metadata["algorithm_name"] == "TOPDM (preset quick)"


def test_data_path_is_used_for_the_call_only(egg_demos, tmp_path, monkeypatch):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    export_minari(egg_demos[:1], "one-v0", tmp_path / "root", **CREDITS)
    assert "MINARI_DATASETS_PATH" not in os.environ
    assert (tmp_path / "root" / "one-v0" / "data").is_dir()


def test_mixed_envs_existing_ids_and_bad_ids_are_refused(scdm_data, egg_demos, datasets_root, tmp_path):
    pen = import_scdm([scdm_data / "penspin_demos" / "example_2.npz"], tmp_path / "demos")
    with pytest.raises(MinariExportError, match="one environment.*EggHandOver-v0.*PenSpin-v0"):
        export_minari([*egg_demos, *pen], "mixed-v0")
    assert not (datasets_root / "mixed-v0").exists()
    export_minari(egg_demos[:1], "egg-v0", **CREDITS)
    with pytest.raises(MinariExportError, match="egg-v0 already exists.*e.g. egg-v1"):
        export_minari(egg_demos[:1], "egg-v0")
    with pytest.raises(MinariExportError, match="Malformed dataset ID"):
        export_minari(egg_demos[:1], "no version")
    with pytest.raises(MinariExportError, match="no demonstrations"):
        export_minari([], "empty-v0")
