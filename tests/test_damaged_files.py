"""A damaged file is refused with one message naming the file and the field, and what it means for the run.

Demonstrations (every key of the format table: dtype, shape, finiteness, range, JSON), the planner
checkpoint they carry, the TD3 run folder (checkpoint, its normaliser, policy, curve, summary) and
a HER result. A run's damaged checkpoint says the run must start again (a run keeps one checkpoint);
a damaged file the run can rebuild says so.
"""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import DemonstrationError, load_demonstration
from dexterity.files import DamagedFileError
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode

# every option that adds planner state: kept elites (arrays) and the iteration bank (a number)
LEAN = preset("spline", horizon=3, knots=3, population=40, iterations=2, patience=1, budget_bank=True)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.npz"
    plan_episode("EggHandOver-v0", LEAN, 0, 3, path, nthread=1, progress=False)
    return path


def arrays_of(path):
    with np.load(path, allow_pickle=False) as archive:
        return {key: archive[key] for key in archive.files}


def with_value(array, index, value):
    out = np.array(array, dtype=np.float64)
    out.flat[index] = value
    return out


def planner_meta(arrays, **changes):
    meta = json.loads(str(arrays["checkpoint_planner"]))
    meta.update(changes)
    return np.array(json.dumps(meta))


# key -> (how to damage it, given the good arrays; the message, after "PATH: ")
CASES = {
    "format": (lambda a: np.array(3), r"not a dexterity demonstration \(format int64 of shape \(\)\)"),
    "version": (lambda a: np.array(1.0), r"version must be an integer \(a 0-d integer array\), not float64"),
    "env_id": (lambda a: np.array(["EggHandOver-v0"]), r"env_id must be a text \(a 0-d unicode array\)"),
    "seed": (lambda a: np.array(0.5), "seed must hold integers, not float64"),
    "layout": (lambda a: with_value(a["layout"], 0, 0).astype(int), r"layout holds values below 1"),
    "layout nq": (lambda a: np.array([1, 60, 40, 619]), r"layout \(nq, nv, nu, nstate\) \(1, 60, 40, 619\) is no Mu"),
    "initial_state": (lambda a: with_value(a["initial_state"], 5, np.nan), "initial_state holds NaN or inf"),
    "goal": (lambda a: a["goal"][:-1], r"goal has shape \(6,\), expected \(7,\)"),
    "goal nan": (lambda a: with_value(a["goal"], 0, np.inf), "goal holds NaN or inf"),
    "actions": (lambda a: with_value(a["actions"], 3, 1.5), r"actions holds values outside \[-1, 1\]"),
    "actions text": (lambda a: np.full(a["actions"].shape, "x"), "actions must hold numbers, not <U1"),
    "states": (lambda a: a["states"][:, :-1], r"states has shape \(3, 618\), expected \(3, 619\)"),
    "rewards": (lambda a: with_value(a["rewards"], 1, np.nan), "rewards holds NaN or inf"),
    "success": (lambda a: with_value(a["success"], 0, 0.5), "success holds values other than 0 and 1"),
    "success nan": (lambda a: with_value(a["success"], 0, np.nan), "success holds NaN or inf"),
    "success bool": (lambda a: a["success"].astype(bool), "success must hold numbers, not bool"),
    "plan_iterations": (lambda a: a["plan_iterations"] - 10, "plan_iterations holds values below 0"),
    "plan_iterations float": (lambda a: a["plan_iterations"] * 1.0, "plan_iterations must hold integers, not float64"),
    "plan_best_scores": (lambda a: with_value(a["plan_best_scores"], 0, -np.inf), "plan_best_scores holds NaN or inf"),
    "plan_seconds": (lambda a: with_value(a["plan_seconds"], 0, -1.0), "plan_seconds holds values below 0"),
    "plan_seconds inf": (lambda a: with_value(a["plan_seconds"], 0, np.inf), "plan_seconds holds inf"),
    "plan_sim_steps": (lambda a: -a["plan_sim_steps"], "plan_sim_steps holds values below 0"),
    "config": (lambda a: np.array("[1, 2]"), "config must hold a JSON object, not a JSON list"),
    "versions": (lambda a: np.array('{"numpy": '), "versions is not valid JSON"),
    "config deep": (lambda a: np.array("[" * 100_000 + "]" * 100_000), "config is not valid JSON"),
    "checkpoint_planner": (lambda a: np.array(["{}"]), "checkpoint_planner must be a text"),
    "checkpoint_planner rng": (
        lambda a: planner_meta(a, rng={"bit_generator": "MT19937"}),
        "checkpoint_planner's rng is not a NumPy PCG64 state",
    ),
    "checkpoint_planner bank": (lambda a: planner_meta(a, bank=-2), "checkpoint_planner's bank must be a whole number"),
    "checkpoint_planner action": (
        lambda a: planner_meta(a, previous_action=[float("nan")] * 40),
        r"checkpoint_planner's previous_action must be 40 finite numbers in \[-1, 1\]",
    ),
    "checkpoint_previous_best": (
        lambda a: with_value(a["checkpoint_previous_best"], 0, 1.5),
        r"checkpoint_previous_best holds values outside \[-1, 1\]",
    ),
    "checkpoint_previous_elites": (
        lambda a: a["checkpoint_previous_elites"][:, :-1],
        r"checkpoint_previous_elites has shape \(\d+, 2, 40\), not \(k, 3, 40\)",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_field_of_a_demonstration_is_validated(run_file, tmp_path, case):
    arrays = arrays_of(run_file)
    assert load_demonstration(run_file).steps == 3  # the good file loads
    damage, message = CASES[case]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**arrays, case.split()[0]: damage(arrays)})
    with pytest.raises(DemonstrationError, match=rf"^{re.escape(str(bad))}: {message}"):
        load_demonstration(bad)


def test_a_bound_missed_by_one_rounding_step_is_not_damage(run_file, tmp_path):
    # MPPI's weighted mean of samples clipped to [-1, 1] can land at 1 + 2.2e-16 (a finished
    # Figure 3 episode did); the file is sound and must resume
    arrays = arrays_of(run_file)
    ulp_over = np.nextafter(1.0, 2.0)
    rounded = tmp_path / "rounded.npz"
    best = with_value(arrays["checkpoint_previous_best"], 0, -ulp_over)
    np.savez(
        rounded, **{**arrays, "actions": with_value(arrays["actions"], 3, ulp_over), "checkpoint_previous_best": best}
    )
    assert load_demonstration(rounded).actions[0].flat[3] == ulp_over


def test_files_numpy_cannot_read_name_the_file(run_file, tmp_path):
    arrays = arrays_of(run_file)
    objects = tmp_path / "objects.npz"
    np.savez(objects, **{**arrays, "rewards": np.array([{"a": 1}, None], dtype=object)})
    single = tmp_path / "single.npz"
    np.save(single.with_suffix(".npy"), np.zeros(3))
    single.with_suffix(".npy").rename(single)
    data = bytearray(run_file.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a corrupt compressed stream: zlib's error, or the zip's CRC
    flipped = tmp_path / "flipped.npz"
    flipped.write_bytes(bytes(data))
    for path, message in (
        (objects, "Object arrays cannot be loaded when allow_pickle=False"),
        (single, r"a single \.npy array \(float64 of shape \(3,\)\), not an \.npz demonstration"),
        (flipped, r"not a readable \.npz demonstration \(truncated or corrupt\?\)"),
    ):
        with pytest.raises(DemonstrationError, match=rf"^{re.escape(str(path))}: .*{message}"):
            load_demonstration(path)


def test_a_damaged_run_file_says_the_run_must_start_again(run_file, tmp_path):
    run = tmp_path / "run.npz"
    arrays = arrays_of(run_file)
    np.savez(run, **{**arrays, "goal": with_value(arrays["goal"], 2, np.nan)})
    with pytest.raises(DemonstrationError, match=r"goal holds NaN or inf; the run cannot resume from it .* delete it"):
        plan_episode("EggHandOver-v0", LEAN, 0, 3, run, nthread=1, progress=False)
    # a checkpoint whose plans have another number of knots than the planner's (knots 3): refused, not used
    np.savez(run, **{**arrays, "checkpoint_previous_best": arrays["checkpoint_previous_best"][:-1],
                     "checkpoint_previous_elites": arrays["checkpoint_previous_elites"][:, :-1]})  # fmt: skip
    with pytest.raises(DemonstrationError, match="holds plans of 2 knots, this planner's have 3; the run cannot"):
        plan_episode("EggHandOver-v0", LEAN, 0, 3, run, nthread=1, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_a_damaged_json_file_is_refused_naming_it(tmp_path):
    from dexterity.files import read_json_object

    path = tmp_path / "summary.json"
    for text, message in (
        ('{"a": ', "not a readable JSON file"),
        ("[1]", "holds a JSON list, not an object"),
        ('{"a": 1}', "lacks b"),
        (b"\xff\xfe", "not a readable JSON file"),
    ):
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        with pytest.raises(DamagedFileError, match=rf"^{re.escape(str(path))}: {message}.*; what to do$"):
            read_json_object(path, ("a", "b"), "what to do")


# ---------------------------------------------------------------------------------- the TD3 run folder
@pytest.fixture(scope="module")
def td3_run(tiny_td3, tiny_td3_run):
    return tiny_td3_run, tiny_td3


def resave(path, change):
    import torch

    payload = torch.load(path, weights_only=True)
    change(payload)
    torch.save(payload, path)


def nan_weight(payload):
    payload["policy"]["actor.mu.0.weight"][0, 0] = float("nan")


def negative_m2(payload):
    payload["policy"]["normaliser.m2"][3] = -1.0


def short_bias(payload):
    payload["policy"]["actor.mu.0.bias"] = payload["policy"]["actor.mu.0.bias"][:-1]


def bad_curve(payload):
    payload["meta"]["curve"][0]["step"] = "zero"


def bad_position(payload):
    payload["run"]["replay"]["pos"] = 10_000


TD3_DAMAGE = {
    "truncated": (None, r"not a readable checkpoint \(truncated or corrupt\?\)"),
    "nan weight": (nan_weight, r"policy/actor\.mu\.0\.weight holds NaN or inf"),
    "normaliser": (negative_m2, r"policy's \S*normaliser holds a negative count or sum of squares"),
    "shape": (short_bias, r"does not fit this run's model: policy's actor\.mu\.0\.bias has shape \(7,\)"),
    "curve": (bad_curve, "meta's curve holds step 'zero', not an integer"),
    "replay": (bad_position, "replay buffer's position 10000 lies outside its 100 transitions"),
}


@pytest.mark.parametrize("case", sorted(TD3_DAMAGE))
def test_a_damaged_td3_checkpoint_says_the_run_must_start_again(td3_run, tmp_path, case):
    from dexterity.rl import train
    from dexterity.rl.checkpoint import CheckpointError

    source, config = td3_run
    out = tmp_path / "run"
    shutil.copytree(source, out)
    change, message = TD3_DAMAGE[case]
    checkpoint = out / "checkpoint.pt"
    if change is None:
        checkpoint.write_bytes(checkpoint.read_bytes()[:5000])
    else:
        resave(checkpoint, change)
    restart = rf"; the run cannot resume \(checkpoint\.pt is the only checkpoint a run keeps\): .* delete {out}"
    with pytest.raises(CheckpointError, match=rf"^{re.escape(str(checkpoint))}: .*{message}.*{restart}"):
        train("PenSpin-v0", config, [], seed=0, out_dir=out, total_steps=40)
    assert not (out / "checkpoint.pt.lock").exists()


def test_a_damaged_policy_points_to_the_checkpoint_and_curves_and_summaries_say_they_are_rebuilt(td3_run, tmp_path):
    from dexterity.rl import read_curves, rollout_policy, train
    from dexterity.rl.checkpoint import CheckpointError
    from dexterity.rl.trainer import read_summary

    source, config = td3_run
    out = tmp_path / "run"
    shutil.copytree(source, out)
    (out / "policy.pt").write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(CheckpointError, match=rf"policy\.pt: not a readable .* the run's {out}/checkpoint\.pt holds"):
        rollout_policy(out, steps=2)
    assert len(rollout_policy(out / "checkpoint.pt", steps=2).rewards) == 2
    curve = out / "curve.csv"
    good = curve.read_text()
    for text, message in (
        (good.replace(",0,", ",zero,", 1), "could not convert string to float: 'zero'"),
        (good + "td3-only,40,0\n", "line 4 has fewer cells than the header"),
        (good + "td3-only,40,0,1,1,1,1,1,0,0,1,nan\n", "line 4 has more cells than the header"),
        (good + "td3-only,40,0,inf,1,1,1,1,0,0,1\n", "line 4: eval_return 'inf' is not a finite number"),
        (good + "td3-only,40.5,0,1,1,1,1,1,0,0,1\n", "line 4: step '40.5' is not a finite integer"),
        ("method,step\n", "not a learning curve file, missing columns"),
    ):
        curve.write_text(text)
        with pytest.raises(DamagedFileError, match=rf"^{re.escape(str(curve))}: .*{message}.*rewritten from its"):
            read_curves(curve)
    summary = out / "summary.json"
    summary.write_text(summary.read_text()[:100])
    with pytest.raises(DamagedFileError, match=r"not a readable JSON file .* \(it continues from checkpoint\.pt\)"):
        read_summary(summary)
    summary.write_text(json.dumps({**json.loads((source / "summary.json").read_text()), "step": -3}))
    with pytest.raises(DamagedFileError, match="step -3 is not a whole number"):
        read_summary(summary)
    assert read_summary(source / "summary.json")["step"] == 20
    result = train("PenSpin-v0", config, [], seed=0, out_dir=out, total_steps=40)  # resumes despite all that
    assert result.steps == 40 and [r.step for r in read_curves(curve)["td3-only"][0]] == [0, 20, 40]
    assert read_summary(summary)["step"] == 40


def test_a_damaged_her_result_is_refused(tmp_path):
    pytest.importorskip("stable_baselines3")
    from dexterity.rl.her import HerResult

    path = tmp_path / "result.json"
    good = {"env_id": "EggHandOver-v0", "method": "HER", "seed": 0, "train_steps": 10, "episode_steps": 5}
    good |= {"success": [0.0, 1.0], "returns": [1.5, 2.0], "seconds": 3.0}
    path.write_text(json.dumps(good))
    assert HerResult.load(path).returns == [1.5, 2.0]
    for bad in ({**good, "returns": [float("nan")]}, {**good, "seed": "0"}, {**good, "extra": 1}):
        path.write_text(json.dumps(bad))
        with pytest.raises(DamagedFileError, match="not a HER result .* delete it to train this agent again"):
            HerResult.load(path)
