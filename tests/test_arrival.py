"""The arrival table and profiles: checked against hand computations and the published states."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import SCRIPTS
from dexterity.data.convert import convert_scdm
from dexterity.experiments.arrival import Group, format_groups, group, profile


def _group(distance, rotation, success) -> Group:
    arrays = (np.array(values, dtype=float) for values in (distance, rotation, success))
    return Group("g", "EggHandOver-v0", *arrays, skipped=0)


def test_summary_reads_arrival_rotation_and_wait_as_counted_by_hand():
    # states 0..4; episode 0 arrives at state 2 (0.04 < 0.05) turned 0.5 and first succeeds after
    # step 3 (state 4): 2 steps later. Episode 1 arrives at state 1 turned 0.2, succeeds at once
    # (success after step 0 is state 1's). Episode 2 never arrives.
    g = _group(
        distance=[[0.3, 0.2, 0.04, 0.01, 0.005], [0.3, 0.01, 0.01, 0.01, 0.01], [0.3, 0.3, 0.3, 0.3, 0.3]],
        rotation=[[2.0, 1.0, 0.5, 0.3, 0.05], [1.0, 0.2, 0.05, 0.05, 0.05], [1.0, 1.0, 1.0, 1.0, 1.0]],
        success=[[0, 0, 0, 1], [1, 1, 1, 1], [0, 0, 0, 0]],
    )
    assert g.arrivals() == [2, 1, None]
    s = g.summary()
    assert s["solved"] == 2 and s["arrived"] == 2 and s["episodes"] == 3
    assert s["arrival_step_median"] == 1.5
    assert s["rotation_at_arrival_quartiles"] == pytest.approx([0.275, 0.35, 0.425])  # of 0.5 and 0.2
    assert s["arrived_within_0.3_rad"] == 1
    assert s["steps_to_success_median"] == 1.0  # waits of 2 and 0
    assert s["rotation_at_end_median"] == 0.05


def test_a_success_before_the_arrival_is_not_a_wait():
    # the only success (after step 0, state 1) comes before the arrival at state 2, when the object
    # had left again: the wait counts successes from the arrival on, so there is none
    g = _group([[0.3, 0.06, 0.01]], [[1.0, 0.05, 0.05]], [[1, 0]])
    assert g.summary()["steps_to_success_median"] is None  # no success at or after state 2


def test_group_refuses_mixed_tasks_and_empty_and_skips_other_lengths(scdm_data):
    egg = sorted((scdm_data / "prerun" / "EggHandOver-v0").glob("*.npz"))
    demos = [convert_scdm(p) for p in egg if p.stem in ("success_1", "success_2", "success_21")]  # 21: 75 steps
    g = group("authors", demos)
    assert g.episodes == 2 and g.skipped == 1 and g.distance.shape == (2, 51)
    with pytest.raises(ValueError, match="no episodes"):
        group("none", [])
    pen = convert_scdm(scdm_data / "prerun" / "HandManipulatePenFull-v0" / "success_1.npz")
    with pytest.raises(ValueError, match="mixes tasks"):
        group("mixed", [demos[0], pen])


def test_profile_of_a_published_egg_matches_its_stored_states(scdm_data):
    """Against the data's own formula on its stored qpos (the egg's free joint is qpos 48:55)."""
    path = scdm_data / "prerun" / "EggHandOver-v0" / "success_3.npz"
    record = np.load(path)
    distance, rotation = profile(convert_scdm(path))
    position, quat = record["qpos"][:, 48:51], record["qpos"][:, 51:55]
    goal = record["goal"]
    goal_quat = goal[3:] / np.linalg.norm(goal[3:])
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    relative_w = quat @ goal_quat  # the w of q * conj(q_goal) is the dot product of the two
    assert distance == pytest.approx(np.linalg.norm(position - goal[:3], axis=1), abs=1e-12)
    assert rotation == pytest.approx(2 * np.arccos(np.clip(relative_w, -1, 1)), abs=1e-9)
    # the stored reward of step t is read from state t + 1: exp(-(20 d + r))
    assert np.exp(-(20 * distance[1:] + rotation[1:])) == pytest.approx(record["rewards"], abs=1e-9)


def test_script_writes_table_and_figure(scdm_data, tmp_path):
    import subprocess
    import sys

    folder = scdm_data / "prerun" / "EggHandOver-v0"
    out = tmp_path / "arrival"
    done = subprocess.run(
        [sys.executable, str(SCRIPTS / "arrival_experiment.py"), "--results", str(out),
         "--group", "authors", f"{folder / 'success_1.npz'},{folder / 'success_2.npz'}"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "authors" in done.stdout and "2/2" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["groups"][0]["solved"] == 2 and (out / "arrival.png").stat().st_size > 10_000
    bad = subprocess.run(
        [sys.executable, str(SCRIPTS / "arrival_experiment.py"), "--results", str(out),
         "--group", "none", str(tmp_path / "missing-*.npz")],
        capture_output=True, text=True,
    )  # fmt: skip
    assert bad.returncode == 2 and "matches no file" in bad.stderr


def test_format_names_every_group():
    g = _group([[0.3, 0.01]], [[1.0, 0.05]], [[1]])
    text = format_groups([g])
    assert "EggHandOver-v0" in text and "1/1" in text
