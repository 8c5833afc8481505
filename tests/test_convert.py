"""Converting the SCDM authors' published trajectories into demonstration files."""

from __future__ import annotations

import os
import pickle
import re
import shutil
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.convert import ScdmConversionError, convert_scdm, import_scdm, read_any_demonstration
from dexterity.data.demonstration import DemonstrationError, load_arrays, load_demonstration
from dexterity.data.scdm import ScdmFormatError, read_scdm_trajectory
from dexterity.sim.state import Snapshot, state_slices

EGG_HAND_AND_OBJECT = np.s_[:55]  # qpos without the target marker's free joint
TWO_EGG = "TwoEggCatchUnderArm-v0"


class _Malicious:
    def __reduce__(self):
        return (os.system, ("echo hi",))


def _counterpart(scdm_data: Path, pickle_path: Path) -> Path:
    folder = "penspin_demos" if pickle_path.parent.name == "penspin_demos" else f"prerun/{pickle_path.parent.name}"
    return scdm_data / folder / f"{pickle_path.stem}.npz"


def _assert_same_demonstration(a, b) -> None:
    arrays_a, arrays_b = a.arrays(), b.arrays()
    assert arrays_a.keys() == arrays_b.keys()
    for key in arrays_a:
        if key != "config":
            assert np.array_equal(arrays_a[key], arrays_b[key], equal_nan=arrays_a[key].dtype.kind == "f"), key
    # the configs differ only in the local file each was converted from
    assert {**a.config, "source_path": None} == {**b.config, "source_path": None}


def test_pickle_and_its_npz_convert_to_the_same_demonstration(scdm_data):
    pickles = sorted((scdm_data / "raw").glob("*/*.pkl"))
    assert len(pickles) >= 4
    for path in pickles:
        _assert_same_demonstration(convert_scdm(path), convert_scdm(_counterpart(scdm_data, path)))


def test_prerun_conversion_keeps_every_published_step(scdm_data):
    path = scdm_data / "prerun" / "EggHandOver-v0" / "success_2.npz"
    record = np.load(path)
    demo = convert_scdm(path)
    slices = state_slices(gym.make("EggHandOver-v0").unwrapped.model)
    states = np.array([demo.initial_state, *demo.states])
    assert demo.env_id == "EggHandOver-v0" and demo.steps == len(record["actions"]) and demo.seed == -1
    np.testing.assert_array_equal(states[:, slices["qpos"]], record["qpos"])  # target joint kept as stored
    np.testing.assert_array_equal(states[:, slices["qvel"]], record["qvel"])
    np.testing.assert_array_equal(states[:, slices["time"]][:, 0], record["time"])
    np.testing.assert_array_equal(demo.actions, record["actions"])
    np.testing.assert_array_equal(demo.rewards, record["rewards"])
    np.testing.assert_array_equal(demo.success, record["success"])
    np.testing.assert_array_equal(demo.goal, record["goal"])
    np.testing.assert_array_equal(np.concatenate(demo.plan_best_scores), record["best_rewards_it"])
    np.testing.assert_array_equal([len(b) for b in demo.plan_best_scores], record["best_rewards_it_len"])
    assert np.isnan(demo.plan_seconds).all() and not any(demo.plan_sim_steps)
    assert demo.config["source"] == "scdm" and demo.versions["original"] == "MuJoCo 2.0 / mujoco-py"


def test_penspin_conversion_drops_the_action_without_a_next_state(scdm_data):
    path = scdm_data / "penspin_demos" / "example_2.npz"
    record = np.load(path)
    demo = convert_scdm(path)
    qpos = state_slices(gym.make("PenSpin-v0").unwrapped.model)["qpos"]
    assert demo.env_id == "PenSpin-v0" and demo.steps == len(record["actions"]) - 1
    np.testing.assert_array_equal(np.array(demo.states)[:, qpos], record["qpos"][1:])
    np.testing.assert_array_equal(demo.actions, record["actions"][:-1])
    np.testing.assert_array_equal(demo.rewards, record["rewards"][:-1])
    assert demo.goal.shape == (0,) and not any(demo.success)


def test_pen_full_maps_to_the_paper_task(scdm_data):
    demo = convert_scdm(scdm_data / "prerun" / "HandManipulatePenFull-v0" / "failure_1.npz")
    assert demo.env_id == "HandManipulatePenFullPaper-v0"


def test_converted_egg_hand_over_replays_to_success(scdm_data, tmp_path):
    written = import_scdm([scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"], tmp_path)
    assert written == [tmp_path / "EggHandOver-v0" / "success_1.npz"]
    env = gym.make("EggHandOver-v0")
    base = env.unwrapped
    demo = load_demonstration(written[0], model=base.model)
    qpos = state_slices(base.model)["qpos"]
    env.reset(seed=0)
    base.set_state(Snapshot(demo.initial_state, demo.goal, 0))
    for t, (action, state) in enumerate(zip(demo.actions, demo.states)):
        _, _, _, _, info = env.step(action)
        if t < 10:
            divergence = np.max(np.abs(base.data.qpos[EGG_HAND_AND_OBJECT] - state[qpos][EGG_HAND_AND_OBJECT]))
            assert divergence < 1e-6, (t, divergence)
    assert info["is_success"] == 1


def test_import_expands_folders_and_refuses_colliding_outputs(scdm_data, tmp_path):
    written = import_scdm([scdm_data / "raw" / "EggHandOver-v0"], tmp_path / "out")
    assert sorted(p.name for p in written) == ["failure_1.npz", "success_1.npz", "success_2.npz"]
    assert all(str(load_arrays(p)["env_id"]) == "EggHandOver-v0" for p in written)
    with pytest.raises(ScdmConversionError, match="success_1.npz.*would overwrite"):
        import_scdm(
            [scdm_data / "raw" / "EggHandOver-v0", scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"],
            tmp_path / "other",
        )
    assert not (tmp_path / "other").exists()  # nothing is written when any input fails


def test_malicious_pickle_is_refused_and_names_the_file(tmp_path, capfd):
    path = tmp_path / "EggHandOver-v0" / "success_1.pkl"
    path.parent.mkdir()
    path.write_bytes(pickle.dumps(_Malicious()))
    with pytest.raises(ScdmFormatError, match=rf"{re.escape(str(path))}.*system.*nothing was executed"):
        convert_scdm(path)
    with pytest.raises(ScdmFormatError, match=re.escape(str(path))):
        import_scdm([path.parent], tmp_path / "out")
    assert "hi" not in capfd.readouterr().out
    assert not (tmp_path / "out").exists()


def test_env_id_that_cannot_be_inferred_is_a_clear_error(scdm_data, tmp_path):
    record = dict(np.load(scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"))
    record["source"] = np.array("somewhere/else/success_1.pkl")
    path = tmp_path / "downloads" / "success_1.npz"
    path.parent.mkdir()
    np.savez(path, **record)
    with pytest.raises(ScdmConversionError, match=rf"{re.escape(str(path))}: cannot infer the env.*pass env_id"):
        convert_scdm(path)
    assert convert_scdm(path, env_id="EggHandOver-v0").env_id == "EggHandOver-v0"
    # the source string is the fallback when the folder says nothing
    shutil.copy(scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz", path)
    assert convert_scdm(path).env_id == "EggHandOver-v0"


def test_wrong_env_id_is_refused(scdm_data):
    path = scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"
    with pytest.raises(
        ScdmConversionError, match="qpos has width 62, but HandManipulatePenFullPaper-v0's model has 38"
    ):
        convert_scdm(path, env_id="HandManipulatePenFull-v0")
    with pytest.raises(ScdmConversionError, match="unknown environment id"):
        convert_scdm(path, env_id="NoSuchEnv-v0")
    with pytest.raises(ScdmConversionError, match="prerun record cannot be a demonstration of PenSpin-v0"):
        convert_scdm(scdm_data / "prerun" / "HandManipulatePenFull-v0" / "success_1.npz", env_id="PenSpin-v0")


def test_foreign_and_converted_files_are_refused(scdm_data, tmp_path):
    converted = import_scdm([scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"], tmp_path)[0]
    with pytest.raises(ScdmConversionError, match="already a converted demonstration"):
        convert_scdm(converted)
    bad = tmp_path / "EggHandOver-v0" / "bad.npz"
    np.savez(bad, qpos=np.zeros((3, 62)))
    with pytest.raises(DemonstrationError, match=rf"{re.escape(str(bad))}: neither a TOPDM prerun"):
        convert_scdm(bad)
    record = dict(np.load(scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"))
    np.savez(bad, **{**record, "qpos": record["qpos"][:-1]})
    with pytest.raises(DemonstrationError, match="qpos has 50 entries, expected 51 for 50 actions"):
        convert_scdm(bad)


def _two_object_pickle(scdm_data: Path) -> Path:
    return scdm_data / "two-object-raw" / TWO_EGG / "failure_1.pkl"


def _success_by_hand(model, qpos: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Each egg's success from the data README's rule: d_pos < 0.01 and d_rot < 0.1, with
    d_rot = 2 arccos(clip(w(q * conj(q_goal)), -1, 1)), where w(q * conj(g)) is the dot product q . g."""
    columns = []
    for k, joint in enumerate(("object:joint", "object:joint_2")):
        address = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)]
        pose, target = qpos[:, address : address + 7], goal[7 * k : 7 * k + 7]
        d_pos = np.linalg.norm(pose[:, :3] - target[:3], axis=1)
        d_rot = 2 * np.arccos(np.clip(pose[:, 3:] @ target[3:], -1, 1))
        columns.append((d_pos < 0.01) & (d_rot < 0.1))
    return np.stack(columns, axis=1).astype(np.float64)


def test_two_object_trajectory_converts_with_all_objects_success(scdm_data, tmp_path):
    """The authors' TwoEggCatchUnderArm file stores success per egg, (T, 2); the demonstration's
    success is the environment's (both eggs), and the published per-egg flags are kept."""
    source = _two_object_pickle(scdm_data)
    written = import_scdm([source.parent], tmp_path)
    assert written == [tmp_path / TWO_EGG / "failure_1.npz"]
    env = gym.make(TWO_EGG)
    base = env.unwrapped
    demo = load_demonstration(written[0], model=base.model)  # also validates success_per_object
    slices = state_slices(base.model)
    states = np.array([demo.initial_state, *demo.states])
    qpos, qvel = states[:, slices["qpos"]], states[:, slices["qvel"]]
    assert demo.env_id == TWO_EGG and qpos.shape[1] == 88 and qvel.shape[1] == 84  # the data README: nq/nv 88/84
    assert demo.goal.shape == (14,) and len(states) == demo.steps + 1
    assert demo.config["original_path"] == f"SCDM/TOPDM/prerun_trajectories/{TWO_EGG}/failure_1.pkl"

    per_object = np.array(demo.success_per_object)
    by_hand = _success_by_hand(base.model, qpos[1:], demo.goal)
    np.testing.assert_array_equal(per_object, by_hand)  # the published flags, in the goal's object order
    np.testing.assert_array_equal(demo.success, by_hand.all(axis=1))
    assert by_hand[:, 0].any() and not by_hand[:, 1].any()  # one egg reaches its goal at times, the other never
    assert not demo.solved  # "failure": the last step is not a success for both eggs

    # what the environment reports from the stored states: the stored rewards, the all-objects success
    reward, success = base.task.evaluate(qpos[1:], qvel[1:], None, demo.goal)
    np.testing.assert_allclose(reward, demo.rewards, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(success, demo.success)

    # and stepping our environment from the first state follows the published states
    hand_and_objects = np.r_[0:67, 74:81]  # qpos without the two target markers' free joints
    env.reset(seed=0)
    base.set_state(Snapshot(demo.initial_state, demo.goal, 0))
    for t, (action, state) in enumerate(zip(demo.actions[:10], demo.states)):
        _, _, _, _, info = env.step(action)
        divergence = np.max(np.abs(base.data.qpos[hand_and_objects] - state[slices["qpos"]][hand_and_objects]))
        assert divergence < 1e-5, (t, divergence)
        assert info["is_success"] == demo.success[t]


def test_two_object_npz_record_converts_like_its_pickle(scdm_data, tmp_path):
    source = _two_object_pickle(scdm_data)
    original = f"SCDM/TOPDM/prerun_trajectories/{TWO_EGG}/failure_1.pkl"
    record = read_scdm_trajectory(source, source=original)
    assert record["success"].shape == (len(record["actions"]), 2)  # kept per object in the record
    npz = tmp_path / TWO_EGG / "failure_1.npz"
    npz.parent.mkdir()
    np.savez(npz, **record)
    _assert_same_demonstration(convert_scdm(source), convert_scdm(npz))
    np.savez(npz, **{**record, "success": np.concatenate([record["success"], record["success"][:, :1]], axis=1)})
    with pytest.raises(
        ScdmFormatError, match=rf"{re.escape(str(npz))}: success is stored for 3 objects, {TWO_EGG} has 2"
    ):
        convert_scdm(npz)
    np.savez(npz, **{**record, "success": record["success"] * 2})
    with pytest.raises(ScdmFormatError, match=rf"{re.escape(str(npz))}: success holds values other than 0 and 1"):
        convert_scdm(npz)


def test_import_looks_inside_a_folder_of_folders(scdm_data, tmp_path):
    # raw/ holds EggHandOver-v0/{success_1,success_2,failure_1}.pkl and penspin_demos/example_2.pkl (data README)
    written = import_scdm([scdm_data / "raw"], tmp_path / "out")
    assert sorted(p.relative_to(tmp_path / "out").as_posix() for p in written) == [
        "EggHandOver-v0/failure_1.npz",
        "EggHandOver-v0/success_1.npz",
        "EggHandOver-v0/success_2.npz",
        "PenSpin-v0/example_2.npz",
    ]
    # deeper than one level, with files that are not published data beside them
    nested = tmp_path / "downloads" / "SCDM" / "TOPDM" / "prerun_trajectories"
    (nested / TWO_EGG).mkdir(parents=True)
    shutil.copy(_two_object_pickle(scdm_data), nested / TWO_EGG / "failure_1.pkl")
    (nested / "notes.txt").write_text("not a trajectory")
    assert import_scdm([tmp_path / "downloads"], tmp_path / "nested") == [
        tmp_path / "nested" / TWO_EGG / "failure_1.npz"
    ]


def test_import_names_a_missing_path_and_an_empty_folder(tmp_path):
    with pytest.raises(DemonstrationError, match=rf"^{re.escape(str(tmp_path / 'missing'))}: SCDM path does not exist"):
        import_scdm([tmp_path / "missing"], tmp_path / "out")
    (tmp_path / "empty" / "deeper").mkdir(parents=True)
    (tmp_path / "empty" / "deeper" / "README.md").write_text("no data")
    with pytest.raises(
        DemonstrationError,
        match=rf"^{re.escape(str(tmp_path / 'empty'))}: the folder holds no SCDM files \(\*\.pkl or \*\.npz\)",
    ):
        import_scdm([tmp_path / "empty"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_read_any_demonstration_takes_ours_and_theirs_and_names_both_reasons(scdm_data, tmp_path):
    published = scdm_data / "prerun" / "EggHandOver-v0" / "success_1.npz"
    converted = import_scdm([published], tmp_path)[0]
    ours = read_any_demonstration(converted)  # our format, as stored
    theirs = read_any_demonstration(published)  # the authors' format, converted on reading
    _assert_same_demonstration(ours, theirs)
    assert theirs.config["source"] == "scdm" and len(theirs.actions) == len(np.load(published)["actions"])
    neither = tmp_path / "neither.npz"
    neither.write_bytes(b"not a zip archive")
    with pytest.raises(DemonstrationError, match="neither our demonstration .* nor a published trajectory"):
        read_any_demonstration(neither)
