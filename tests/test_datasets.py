"""`dexterity datasets build`: the authors' published files and our own as Minari datasets.

The sources are laid out in a temporary folder as the authors' repository lays them out
(``SCDM/TOPDM/prerun_trajectories/<EnvId>/``, ``SCDM/TD3_plus_demos/demonstrations/``), with
links to the raw published samples; datasets go to a temporary ``MINARI_DATASETS_PATH``.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.cli import main
from dexterity.data.convert import import_scdm
from dexterity.data.datasets import DatasetBuildError, build_datasets, restore_observation
from dexterity.data.demonstration import Demonstration
from dexterity.data.scdm import read_scdm_trajectory
from dexterity.envs.hand_env import HandEnv
from dexterity.sim.state import Snapshot, read_state, state_size

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

PRERUN = "SCDM/TOPDM/prerun_trajectories"
DEMOS = "SCDM/TD3_plus_demos/demonstrations"
EGG = "dexterity/egghandover/authors-v0"
TWO_EGG = "dexterity/twoeggcatchunderarm/authors-v0"
PEN_SPIN = "dexterity/penspin/authors-v0"
GIT = shutil.which("git")


class _Malicious:
    def __reduce__(self):
        return (os.system, ("echo hi",))


def _link(target: Path, link: Path) -> None:
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target)


def _fake_checkout(root: Path, scdm_data: Path) -> Path:
    """The authors' layout with the raw samples, a damaged file, and a pickle outside the data folders."""
    for name in ("success_1", "success_2", "failure_1"):
        _link(scdm_data / "raw" / "EggHandOver-v0" / f"{name}.pkl", root / PRERUN / "EggHandOver-v0" / f"{name}.pkl")
    two = scdm_data / "two-object-raw" / "TwoEggCatchUnderArm-v0" / "failure_1.pkl"
    _link(two, root / PRERUN / "TwoEggCatchUnderArm-v0" / "failure_1.pkl")
    _link(scdm_data / "raw" / "penspin_demos" / "example_2.pkl", root / DEMOS / "example_2.pkl")
    whole = (scdm_data / "raw" / "EggHandOver-v0" / "success_2.pkl").read_bytes()
    (root / PRERUN / "EggHandOver-v0" / "success_3.pkl").write_bytes(whole[: len(whole) // 2])
    # not a trajectory folder: never read (it would be refused, and reported, if it were)
    (root / "SCDM" / "TD3_plus_demos" / "saved_models").mkdir(parents=True)
    (root / "SCDM" / "TD3_plus_demos" / "saved_models" / "actor.pkl").write_bytes(pickle.dumps(_Malicious()))
    (root / "README.md").write_text("a stand-in for the authors' checkout\n")
    return root


def _git_commit(folder: Path) -> str:
    quiet = {"capture_output": True, "check": True, "cwd": folder}
    subprocess.run(["git", "init", "-q"], **quiet)
    subprocess.run(["git", "add", "-A"], **quiet)
    identity = ["-c", "user.name=t", "-c", "user.email=t@example.org", "-c", "commit.gpgsign=false"]
    subprocess.run(["git", *identity, "commit", "-q", "-m", "data"], **quiet)
    return subprocess.run(["git", "rev-parse", "HEAD"], text=True, **quiet).stdout.strip()


@pytest.fixture(scope="module")
def built(scdm_data, tmp_path_factory):
    """One build of the fake checkout: (checkout, datasets root, report, commit or None)."""
    checkout = _fake_checkout(tmp_path_factory.mktemp("checkout"), scdm_data)
    commit = _git_commit(checkout) if GIT else None
    out = tmp_path_factory.mktemp("datasets")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(out))
        report = build_datasets([checkout], out, progress=False)
        yield checkout, out, report, commit


@pytest.fixture
def datasets(built, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(built[1]))
    return built


def _episodes(dataset) -> list[tuple[dict, object]]:
    """Each episode with its record in the dataset's metadata."""
    records = dataset.storage.metadata["dexterity"]["episodes"]
    return list(zip(records, dataset.iterate_episodes()))


def test_one_dataset_per_task_and_the_damaged_file_reported(datasets):
    checkout, out, report, _ = datasets
    assert sorted(d.dataset_id for d in report.datasets) == [EGG, PEN_SPIN, TWO_EGG]
    assert sorted(minari.list_local_datasets()) == [EGG, PEN_SPIN, TWO_EGG]
    damaged = checkout / PRERUN / "EggHandOver-v0" / "success_3.pkl"
    assert [s.path for s in report.skipped] == [damaged]
    assert "truncated or corrupt pickle" in report.skipped[0].reason
    assert report.files == 6  # the 5 samples and the damaged file; saved_models/ is not searched
    assert all(d.status == "built" for d in report.datasets)


def test_success_counts_and_rewards_are_the_published_ones(datasets, scdm_data):
    """File names say the outcome (success_N: the last step succeeds); the published rewards sum as stored."""
    checkout = datasets[0]
    for identifier in (EGG, TWO_EGG):
        dataset = minari.load_dataset(identifier)
        summary = dataset.storage.metadata["dexterity"]["summary"]
        names = [record["file"].rsplit("/", 1)[-1] for record, _ in _episodes(dataset)]
        assert summary["solved"] == sum(name.startswith("success") for name in names), identifier
        sums = []
        for record, episode in _episodes(dataset):
            published = read_scdm_trajectory(checkout / record["file"])
            assert episode.infos["is_success"][-1] == record["file"].split("/")[-1].startswith("success")
            assert len(episode) == len(published["actions"])
            np.testing.assert_array_equal(episode.actions, published["actions"])
            np.testing.assert_array_equal(episode.rewards, published["rewards"])
            success = published["success"]
            np.testing.assert_array_equal(episode.infos["is_success"][1:], np.all(success.reshape(len(success), -1), 1))
            sums.append(published["rewards"].sum())
        assert summary["mean_reward_sum"] == pytest.approx(np.mean(sums), rel=1e-12)
    assert minari.load_dataset(EGG).storage.metadata["dexterity"]["summary"]["solved"] == 2
    spin = minari.load_dataset(PEN_SPIN).storage.metadata["dexterity"]["summary"]
    published = np.load(scdm_data / "penspin_demos" / "example_2.npz")
    assert spin["solved"] is None and spin["episodes"] == 1
    # the last action has no published next state: it is left out with its reward
    assert spin["mean_reward_sum"] == pytest.approx(published["rewards"][:-1].sum(), rel=1e-12)


def _reference_states(scdm_data: Path, checkout: Path, record: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The published qpos, qvel and goal of an episode, from the converted .npz where there is one."""
    file = Path(record["file"])
    counterpart = {
        "EggHandOver-v0": scdm_data / "prerun" / "EggHandOver-v0" / f"{file.stem}.npz",
        "demonstrations": scdm_data / "penspin_demos" / f"{file.stem}.npz",
    }.get(file.parent.name)
    published = np.load(counterpart) if counterpart else read_scdm_trajectory(checkout / file)
    goal = published["goal"] if "goal" in published else np.zeros(0)
    return published["qpos"], published["qvel"], goal


@pytest.mark.parametrize("identifier", [EGG, TWO_EGG, PEN_SPIN])
def test_observations_are_what_our_environment_makes_of_the_published_states(datasets, scdm_data, identifier):
    checkout = datasets[0]
    dataset = minari.load_dataset(identifier)
    env = dataset.recover_environment()
    base = env.unwrapped
    for record, episode in _episodes(dataset):
        qpos, qvel, goal = _reference_states(scdm_data, checkout, record)
        observations = episode.observations
        for t in range(len(episode) + 1):
            mujoco.mj_resetData(base.model, base.data)
            base.data.qpos[:], base.data.qvel[:] = qpos[t], qvel[t]
            mujoco.mj_forward(base.model, base.data)
            base.set_state(Snapshot(read_state(base.model, base.data), goal, t))
            expected = base._observation()
            if isinstance(expected, dict):
                for key, value in expected.items():
                    np.testing.assert_array_equal(observations[key][t], value, err_msg=f"{record['file']} {key} {t}")
            else:
                np.testing.assert_array_equal(observations[t], expected, err_msg=f"{record['file']} {t}")
    if identifier == PEN_SPIN:  # the authors stored their own observations: the dataset's are those
        published = np.load(scdm_data / "penspin_demos" / "example_2.npz")["observations"]
        episode = next(dataset.iterate_episodes())
        np.testing.assert_array_equal(episode.observations, published[: len(episode) + 1])


@pytest.mark.parametrize("identifier", [EGG, TWO_EGG, PEN_SPIN])
def test_recover_environment_is_ours(datasets, identifier):
    dataset = minari.load_dataset(identifier)
    env = dataset.recover_environment()
    env_id = dataset.storage.metadata["dexterity"]["env_id"]
    assert isinstance(env.unwrapped, HandEnv) and env.spec.id == env_id
    assert env.spec.entry_point == "dexterity.envs.hand_env:HandEnv" and env.spec.additional_wrappers == ()
    assert dataset.spec.env_spec == gym.spec(env_id)
    assert dataset.recover_environment(eval_env=True).spec.id == env_id


def test_recover_environment_in_a_fresh_interpreter(datasets):
    """The stored spec names the entry point by string: nothing needs importing by hand first."""
    code = (
        f"import minari; env = minari.load_dataset({TWO_EGG!r}).recover_environment(); "
        "print(type(env.unwrapped).__module__, env.observation_space['observation'].shape)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, "MINARI_DATASETS_PATH": str(datasets[1])},
        check=True,
    )
    assert done.stdout.split() == ["dexterity.envs.hand_env", "(146,)"]


def test_metadata_records_the_source_its_commit_and_the_divergence(datasets):
    checkout, _, _, commit = datasets
    meta = minari.load_dataset(EGG).storage.metadata["dexterity"]
    (source,) = meta["sources"]
    assert source["path"] == str(checkout.resolve())
    if commit is not None:
        assert source["git_commit"] == commit and source["git_dirty"] is False
    assert [record["original_path"] for record in meta["episodes"]] == [
        f"{PRERUN}/EggHandOver-v0/{name}.pkl" for name in ("failure_1", "success_1", "success_2")
    ]
    # EggHandOver re-simulates to ~1e-15 per step (data README: median ~1e-15, p95 3e-8)
    for record in meta["episodes"]:
        assert record["one_step_divergence"]["median"] < 1e-12 and record["one_step_divergence"]["max"] < 1e-5
    spin = minari.load_dataset(PEN_SPIN).storage.metadata["dexterity"]["summary"]["one_step_divergence"]
    assert 1e-6 < spin["median"] < 1e-2  # the contact-rich pen differs from MuJoCo 2.0 (README: ~1e-4)
    assert meta["observation_layout"]["observation"][0]["what"] == "hand 1 joint positions"


def test_restored_first_observation_replays_to_the_published_success(datasets):
    dataset = minari.load_dataset(EGG)
    env = dataset.recover_environment()
    record, episode = next((r, e) for r, e in _episodes(dataset) if r["file"].endswith("success_1.pkl"))
    env.reset(seed=0)
    restore_observation(env, {key: value[0] for key, value in episode.observations.items()})
    for t, action in enumerate(episode.actions):
        observation, _, _, _, info = env.step(action)
        if t < 10:
            np.testing.assert_allclose(
                observation["observation"], episode.observations["observation"][t + 1], atol=1e-6
            )
    assert info["is_success"] == 1


def _egg_only(scdm_data: Path, root: Path) -> Path:
    for name in ("success_1", "failure_1"):
        _link(scdm_data / "raw" / "EggHandOver-v0" / f"{name}.pkl", root / PRERUN / "EggHandOver-v0" / f"{name}.pkl")
    return root


def test_a_build_resumes_rebuilds_what_changed_and_leaves_foreign_folders(scdm_data, tmp_path, monkeypatch):
    source, out = _egg_only(scdm_data, tmp_path / "checkout"), tmp_path / "out"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
    (first,) = build_datasets([source], out, progress=False).datasets
    assert "git_commit" not in minari.load_dataset(EGG).storage.metadata["dexterity"]["sources"][0]  # no git here
    data = sorted((first.path / "data").iterdir())
    stamps = [p.stat().st_mtime_ns for p in data]
    (again,) = build_datasets([source], out, progress=False).datasets
    assert again.status == "up to date" and [p.stat().st_mtime_ns for p in data] == stamps
    # a new file (a converted .npz among the pickles) changes the inputs: the dataset is rebuilt
    shutil.copy(scdm_data / "prerun" / "EggHandOver-v0" / "success_4.npz", source / PRERUN / "EggHandOver-v0")
    (rebuilt,) = build_datasets([source], out, progress=False).datasets
    assert rebuilt.status == "rebuilt" and minari.load_dataset(EGG).total_episodes == 3
    # an interrupted build (the manifest says so) is redone
    manifest = json.loads((out / "dexterity-datasets.json").read_text())
    manifest["datasets"][EGG]["state"] = "building"
    (out / "dexterity-datasets.json").write_text(json.dumps(manifest))
    assert build_datasets([source], out, progress=False).datasets[0].status == "rebuilt"
    # a dataset folder that no build of ours made is never removed
    (out / "dexterity-datasets.json").unlink()
    with pytest.raises(DatasetBuildError, match="exists but this build did not make it"):
        build_datasets([source], out, progress=False)
    assert (first.path / "data").is_dir()


def _recorded(env_id: str, initial: Demonstration, steps: int, planned: int, seed: int) -> tuple[Demonstration, list]:
    """An episode recorded from env.step as the planner records it (config as ``dexterity plan`` writes it),
    and the observations that env.step returned."""
    env = gym.make(env_id)
    env.reset(seed=0)
    base = env.unwrapped
    base.set_state(Snapshot(initial.initial_state, initial.goal, 0))
    demo = Demonstration(
        env_id=env_id,
        seed=seed,
        initial_state=initial.initial_state,
        goal=initial.goal,
        layout=np.array([base.model.nq, base.model.nv, base.model.nu, state_size(base.model)]),
        config={"method": "topdm", "name": "quick", "episode_steps": planned},
    )
    observations = []
    for action in initial.actions[:steps]:
        observation, reward, _, _, info = env.step(action)
        observations.append(observation)
        demo.record(action, read_state(base.model, base.data), reward, info["is_success"], [1.0], 0.1, 10)
    return demo, observations


def test_our_demonstrations_become_a_topdm_dataset(scdm_data, tmp_path, monkeypatch):
    from dexterity.data.demonstration import load_demonstration

    out, ours = tmp_path / "out", tmp_path / "runs"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
    (converted,) = import_scdm([scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"], ours / "authors")
    published = load_demonstration(converted)
    finished, returned = _recorded("EggHandOver-v0", published, 6, 6, seed=3)
    finished.save(ours / "EggHandOver-v0_quick_seed3.npz")
    shutil.copy(ours / "EggHandOver-v0_quick_seed3.npz", ours / "copy_of_seed3.npz")
    _recorded("EggHandOver-v0", published, 4, 50, seed=4)[0].save(ours / "EggHandOver-v0_quick_seed4.npz")
    report = build_datasets([ours], out, progress=False)
    assert sorted(d.dataset_id for d in report.datasets) == [EGG, "dexterity/egghandover/topdm-v0"]
    reasons = {s.path.name: s.reason for s in report.skipped}
    assert reasons.keys() == {"copy_of_seed3.npz", "EggHandOver-v0_quick_seed4.npz"}
    assert "the same trajectory as" in reasons["copy_of_seed3.npz"]
    assert reasons["EggHandOver-v0_quick_seed4.npz"].startswith("unfinished run, 4 of 50 steps")
    dataset = minari.load_dataset("dexterity/egghandover/topdm-v0")
    (episode,) = dataset.iterate_episodes()
    for t, observation in enumerate(returned):  # exactly what env.step returned
        for key, value in observation.items():
            np.testing.assert_array_equal(episode.observations[key][t + 1], value, err_msg=key)
    meta = dataset.storage.metadata["dexterity"]
    assert meta["episodes"][0]["seed"] == 3 and meta["episodes"][0]["preset"] == "quick"
    assert meta["summary"]["one_step_divergence"]["max"] == 0.0  # our own states re-simulate exactly
    assert dataset.storage.metadata["algorithm_name"] == "TOPDM (preset quick)"


def test_build_command_prints_the_table_and_the_skipped(scdm_data, tmp_path, monkeypatch, capsys):
    source = _egg_only(scdm_data, tmp_path / "checkout")
    (source / PRERUN / "EggHandOver-v0" / "success_9.pkl").write_bytes(b"\x80\x04not a pickle")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "out"))
    main(["datasets", "build", str(source), "--out", str(tmp_path / "out"), "--no-progress"])
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith(EGG))
    assert row.split()[1:5] == ["EggHandOver-v0", "2", "100", "1/2"] and row.endswith("built")
    assert "2 of 3 file(s) kept in 1 dataset(s)" in out and "success_9.pkl: " in out
    with pytest.raises(SystemExit) as exit_info:
        main(["datasets", "build", str(tmp_path / "nowhere"), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and "trajectory path does not exist" in capsys.readouterr().err
