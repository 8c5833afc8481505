"""Tests for the static SCDM pickle decoder (dexterity.data.scdm).

The raw pickles are never unpickled here either: the expected values come from the converted
``.npz`` files, which load with numpy's default ``allow_pickle=False``. Hostile pickles are made
with ``pickle.dumps`` (serialising runs nothing) and must be refused before anything runs.
"""

from __future__ import annotations

import os
import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from dexterity.data.scdm import ScdmFormatError, decode_pickle, read_scdm_trajectory

# raw pickle (relative to scdm_data/raw) -> its converted counterpart (relative to scdm_data)
RAW_TO_NPZ = {
    "EggHandOver-v0/success_1.pkl": "prerun/EggHandOver-v0/success_1.npz",
    "EggHandOver-v0/success_2.pkl": "prerun/EggHandOver-v0/success_2.npz",
    "EggHandOver-v0/failure_1.pkl": "prerun/EggHandOver-v0/failure_1.npz",
    "penspin_demos/example_2.pkl": "penspin_demos/example_2.npz",
}

GLOBAL_REFUSED = re.compile(
    r"refusing to decode: the pickle references the global (os|posix)\.system \(byte \d+\), "
    r"which is not on the allow-list; nothing was executed"
)


class _RunsShell:
    """Pickles as a call of os.system; it must never be called by the decoder."""

    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


class _Evals:
    def __reduce__(self):
        return (eval, ("1 + 1",))


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


# -- the published files -----------------------------------------------------------------------


@pytest.mark.parametrize("raw", sorted(RAW_TO_NPZ))
def test_raw_file_matches_converted_npz(scdm_data: Path, raw: str) -> None:
    got = read_scdm_trajectory(scdm_data / "raw" / raw)
    with np.load(scdm_data / RAW_TO_NPZ[raw]) as npz:
        expected = {k: npz[k] for k in npz.files}
    assert list(got) == list(expected)
    for key, want in expected.items():
        if key == "source":
            assert got[key].shape == () and got[key].dtype.kind == "U"
            continue
        assert got[key].dtype == want.dtype, key
        assert got[key].shape == want.shape, key
        assert np.array_equal(got[key], want), key


def test_source_defaults_to_the_path_as_given_and_can_be_overridden(scdm_data: Path) -> None:
    path = scdm_data / "raw" / "penspin_demos" / "example_2.pkl"
    assert read_scdm_trajectory(path)["source"][()] == str(path)
    label = "SCDM/TD3_plus_demos/demonstrations/example_2.pkl"
    source = read_scdm_trajectory(str(path), source=label)["source"]
    assert source.shape == () and source.dtype.kind == "U" and source[()] == label


def test_decode_pickle_gives_plain_data_with_states_as_dicts(scdm_data: Path) -> None:
    tree = decode_pickle(scdm_data / "raw" / "EggHandOver-v0" / "success_1.pkl")
    assert isinstance(tree, dict)
    assert set(tree) == {"sim_states", "actions", "rewards", "success", "goal", "best_rewards_it", "ag"}
    state = tree["sim_states"][0]
    assert set(state) == {"time", "qpos", "qvel", "act", "udd_state"}
    assert state["qpos"].shape == (62,) and state["qvel"].shape == (60,)
    assert state["act"] is None and state["udd_state"] == {}
    demo = decode_pickle(scdm_data / "raw" / "penspin_demos" / "example_2.pkl")
    assert set(demo) == {"observations", "actions", "rewards", "init_state_dict", "sim_states"}


def test_two_object_pickle_keeps_success_per_object(scdm_data: Path) -> None:
    """The data README: success per object (T, 2), a 14-number goal (two 7-number poses), nq/nv 88/84."""
    path = scdm_data / "two-object-raw" / "TwoEggCatchUnderArm-v0" / "failure_1.pkl"
    tree = decode_pickle(path)
    assert set(tree["goal"]) == {"object_1", "object_2"}
    got = read_scdm_trajectory(path)
    steps = len(got["actions"])
    assert got["qpos"].shape == (steps + 1, 88) and got["qvel"].shape == (steps + 1, 84)
    assert got["success"].shape == (steps, 2) and got["success"].dtype == np.float32
    np.testing.assert_array_equal(got["success"], np.array(tree["success"]))  # as stored, per object
    assert not got["success"][-1].all()  # a failure file: not a success for both eggs at the end
    np.testing.assert_array_equal(got["goal"], np.concatenate([tree["goal"]["object_1"], tree["goal"]["object_2"]]))
    np.testing.assert_allclose(np.linalg.norm(got["goal"].reshape(2, 7)[:, 3:], axis=1), 1.0, rtol=0, atol=1e-12)
    # the prerun convention: the time starts at 0.4 after the reset and goes up by 0.04 per step
    np.testing.assert_allclose(got["time"], 0.4 + 0.04 * np.arange(steps + 1), rtol=0, atol=1e-9)


def _prerun_tree(**changes) -> dict:
    """A tiny prerun trajectory as plain data: 2 states, 1 action, two objects."""
    state = {"time": 0.4, "qpos": np.zeros(3), "qvel": np.zeros(3), "act": None, "udd_state": {}}
    tree = {
        "sim_states": [state, {**state, "time": 0.44}],
        "actions": [np.zeros(2)],
        "rewards": [np.float64(0.5)],
        "success": [np.array([1.0, 0.0], dtype=np.float32)],
        "goal": {"object_1": np.arange(7.0), "object_2": np.arange(7.0, 14.0)},
        "best_rewards_it": [[1.0, 2.0]],
    }
    return {**tree, **changes}


def test_a_goal_per_object_becomes_one_flat_goal_in_object_order(tmp_path: Path) -> None:
    path = _write(tmp_path / "two.pkl", pickle.dumps(_prerun_tree()))
    got = read_scdm_trajectory(path)
    np.testing.assert_array_equal(got["goal"], np.arange(14.0))
    np.testing.assert_array_equal(got["success"], [[1.0, 0.0]])
    np.testing.assert_array_equal(got["best_rewards_it_len"], [2])


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"goal": {"object_1": np.zeros(7), "object_3": np.zeros(7)}},
            r"goal' has the keys \['object_1', 'object_3'\]",
        ),
        ({"success": [np.array([[1.0]])]}, r"success is not a numeric array of rank 1 or 2 \(shape \(1, 1, 1\)\)"),
        ({"success": [np.array([0.5, 1.0])]}, "success holds values other than 0 and 1"),
        ({"rewards": [0.5, 0.5]}, "rewards has 2 entries, expected 1 for 1 actions"),
        ({"best_rewards_it": [[1.0], [2.0]]}, "best_rewards_it_len has 2 entries, expected 1 for 1 actions"),
    ],
)
def test_a_record_that_does_not_fit_the_schema_is_refused(tmp_path: Path, changes: dict, message: str) -> None:
    path = _write(tmp_path / "bad.pkl", pickle.dumps(_prerun_tree(**changes)))
    with pytest.raises(ScdmFormatError, match=rf"^{re.escape(str(path))}: .*{message}"):
        read_scdm_trajectory(path)


# -- hostile and damaged input -----------------------------------------------------------------


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_os_system_pickle_is_refused_without_running(tmp_path: Path, protocol: int) -> None:
    marker = tmp_path / "hacked"
    evil = _write(tmp_path / "evil.pkl", pickle.dumps(_RunsShell(f"echo hacked > {marker}"), protocol=protocol))
    with pytest.raises(ScdmFormatError) as info:
        decode_pickle(evil)
    message = str(info.value)
    assert message.startswith(f"{evil}: ")
    assert GLOBAL_REFUSED.search(message), message
    with pytest.raises(ScdmFormatError, match=GLOBAL_REFUSED):
        read_scdm_trajectory(evil)
    assert not marker.exists()


def test_eval_pickle_is_refused(tmp_path: Path) -> None:
    evil = _write(tmp_path / "eval.pkl", pickle.dumps(_Evals()))
    with pytest.raises(ScdmFormatError, match=r"references the global builtins\.eval \(byte \d+\)"):
        decode_pickle(evil)


def test_a_global_hidden_inside_data_is_refused(tmp_path: Path) -> None:
    """Even naming a global as a value (no call) is refused: only the allow-list may appear."""
    evil = _write(tmp_path / "ref.pkl", pickle.dumps({"states": [1, 2, os.getcwd]}))
    with pytest.raises(ScdmFormatError, match=r"the global posix\.getcwd|the global os\.getcwd"):
        decode_pickle(evil)


def test_allowed_global_used_as_a_callable_is_refused(tmp_path: Path) -> None:
    # REDUCE of numpy.ndarray: the name is allowed (as joblib's wrapper subclass), the call is not.
    evil = _write(tmp_path / "call.pkl", b"\x80\x03cnumpy\nndarray\nK\x03\x85R.")
    with pytest.raises(ScdmFormatError, match=r"refusing REDUCE of numpy\.ndarray with these arguments"):
        decode_pickle(evil)


def test_code_running_opcodes_are_refused(tmp_path: Path) -> None:
    # INST builds an instance of a named class directly; the name is checked first.
    inst = _write(tmp_path / "inst.pkl", b"(S'echo hacked'\nios\nsystem\n.")
    with pytest.raises(ScdmFormatError, match=r"refusing opcode INST at byte \d+: it is not plain data"):
        decode_pickle(inst)


@pytest.mark.parametrize("raw", ["EggHandOver-v0/success_1.pkl", "penspin_demos/example_2.pkl"])
def test_truncated_file_is_refused(scdm_data: Path, tmp_path: Path, raw: str) -> None:
    data = (scdm_data / "raw" / raw).read_bytes()
    half = _write(tmp_path / "half.pkl", data[: len(data) // 2])
    with pytest.raises(ScdmFormatError, match=rf"^{re.escape(str(half))}: truncated or corrupt pickle"):
        read_scdm_trajectory(half)


def test_every_cut_of_a_real_file_fails_cleanly(scdm_data: Path, tmp_path: Path) -> None:
    """Cuts inside opcodes and inside joblib's raw array bytes: only ScdmFormatError comes out."""
    data = (scdm_data / "raw" / "EggHandOver-v0" / "success_1.pkl").read_bytes()
    cut = tmp_path / "cut.pkl"
    for n in [*range(1, 300, 7), *range(300, len(data), 997), len(data) - 1]:
        cut.write_bytes(data[:n])
        with pytest.raises(ScdmFormatError, match="truncated or corrupt pickle"):
            decode_pickle(cut)


def test_trailing_bytes_are_refused(scdm_data: Path, tmp_path: Path) -> None:
    data = (scdm_data / "raw" / "penspin_demos" / "example_2.pkl").read_bytes()
    path = _write(tmp_path / "trailing.pkl", data + b"\x00\x01")
    with pytest.raises(ScdmFormatError, match=r"corrupt pickle: 2 unexpected bytes after STOP"):
        decode_pickle(path)


@pytest.mark.parametrize("seed", range(5))
def test_random_bytes_are_refused(tmp_path: Path, seed: int) -> None:
    path = _write(tmp_path / "random.pkl", np.random.default_rng(seed).bytes(4096))
    with pytest.raises(ScdmFormatError, match=rf"^{re.escape(str(path))}: "):
        read_scdm_trajectory(path)


def test_random_bytes_message(tmp_path: Path) -> None:
    path = _write(tmp_path / "random.pkl", np.random.default_rng(0).bytes(1000))
    # the text after the colon is pickletools' own (here: "at position 0, opcode b'_' unknown")
    with pytest.raises(ScdmFormatError, match=rf"^{re.escape(str(path))}: truncated or corrupt pickle near byte 1: "):
        decode_pickle(path)


def test_empty_and_missing_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ScdmFormatError, match="empty file, not a pickle"):
        decode_pickle(_write(tmp_path / "empty.pkl", b""))
    with pytest.raises(ScdmFormatError, match="cannot read the file"):
        decode_pickle(tmp_path / "missing.pkl")


def test_object_dtype_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "objects.pkl", pickle.dumps(np.array([1, "a"], dtype=object), protocol=3))
    with pytest.raises(ScdmFormatError, match=r"refusing dtype 'O8'"):
        decode_pickle(path)


def test_a_plain_dict_is_not_a_trajectory(tmp_path: Path) -> None:
    path = _write(tmp_path / "plain.pkl", pickle.dumps({"x": 1}))
    with pytest.raises(
        ScdmFormatError, match=r"neither a TOPDM prerun trajectory nor a PenSpin demonstration; keys \['x'\]"
    ):
        read_scdm_trajectory(path)


# -- ordinary pickles of plain data --------------------------------------------------------------


@pytest.mark.parametrize("protocol", [3, 4, 5])
def test_plain_pickle_round_trip(tmp_path: Path, protocol: int) -> None:
    shared = [1, 2]
    tree = {
        "values": [1, -(2**70), 2.5, None, True, False, "text", b"raw", (1, (2, 3))],
        "c": np.arange(6.0).reshape(2, 3),
        "f": np.asfortranarray(np.arange(6, dtype=">i4").reshape(2, 3)),
        "scalar": np.float32(1.5),
        "shared": (shared, shared),
    }
    if protocol >= 4:  # protocol 3 pickles a set as a call of builtins.set, which is refused
        tree["set"] = {1, 2}
    got = decode_pickle(_write(tmp_path / "plain.pkl", pickle.dumps(tree, protocol=protocol)))
    assert got["values"] == tree["values"]
    for key in ("c", "f"):
        assert got[key].dtype == tree[key].dtype and np.array_equal(got[key], tree[key])
        assert got[key].flags.writeable
    assert got["scalar"] == tree["scalar"] and got["scalar"].dtype == np.float32
    assert got.get("set") == tree.get("set")
    assert got["shared"][0] is got["shared"][1] and got["shared"][0] == shared
