"""Grids of labelled clips and strips of stills (the pictures of `dexterity render` and the README)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity.data.demonstration import Demonstration
from dexterity.video import SUCCESS_GREEN, annotate, auto_columns, grid, side_by_side

RESULTS = Path(__file__).resolve().parents[1] / "results"


def clip(value: int, frames: int, shape=(12, 16, 3)) -> list[np.ndarray]:
    return [np.full(shape, value + i, dtype=np.uint8) for i in range(frames)]


def test_grid_lays_clips_out_in_rows_and_holds_short_clips_on_their_last_frame():
    clips = [clip(10, 3), clip(50, 5), clip(90, 2)]
    frames = grid(clips, columns=2)
    assert len(frames) == 5 and frames[0].shape == (24, 32, 3)
    last = frames[-1]
    assert (last[:12, :16] == 12).all() and (last[:12, 16:] == 54).all()  # held, and the last
    assert (last[12:, :16] == 91).all()
    empty = last[12:, 16:]  # the tile left over stays dark
    assert len(np.unique(empty.reshape(-1, 3), axis=0)) == 1 and empty.max() < 40
    assert np.array_equal(np.stack(side_by_side(clips)), np.stack(grid(clips, columns=3)))
    with pytest.raises(ValueError, match="one size"):
        grid([clip(0, 2), clip(0, 2, shape=(8, 8, 3))])


def test_auto_layout_is_one_row_for_a_few_clips_then_square():
    assert [auto_columns(n) for n in (1, 2, 3, 4, 5, 9, 10)] == [1, 2, 3, 2, 3, 3, 4]


def demo(success: list[float]) -> Demonstration:
    steps = len(success)
    return Demonstration(
        env_id="EggHandOver-v0",
        seed=3,
        initial_state=np.zeros(1),
        goal=np.zeros(7),
        layout=np.zeros(4),
        config={"name": "mppi-kappa20"},
        actions=[np.zeros(1)] * steps,
        rewards=[0.25] * steps,
        success=success,
    )


def green(frame: np.ndarray) -> int:
    distance = np.abs(frame.astype(int) - np.array(SUCCESS_GREEN)).sum(axis=-1)
    return int((distance < 60).sum())


def test_the_overlay_names_the_method_and_shows_success_in_green_only_when_the_step_succeeded():
    frames = [np.full((120, 160, 3), 128, dtype=np.uint8) for _ in range(3)]
    labelled = annotate(frames, demo([0.0, 1.0]))
    assert len(labelled) == 3 and labelled[0].shape == frames[0].shape
    middle = slice(50, 70)
    for original, out in zip(frames, labelled):  # the picture itself is left alone between the bands
        np.testing.assert_array_equal(out[middle], original[middle])
        assert (out[:12] != original[:12]).any() and (out[-12:] != original[-12:]).any()
    assert green(labelled[0]) == 0 and green(labelled[1]) == 0  # the initial state, a failed step
    assert green(labelled[2]) > 20  # the step that succeeded
    other = annotate(frames, demo([0.0, 1.0]), label="TOPDM")
    assert (other[0][:12] != labelled[0][:12]).any()  # another label, other pixels in the header
    assert np.array_equal(other[0][-12:], labelled[0][-12:])  # the same status line


@pytest.mark.render
def test_a_strip_of_stills_at_chosen_steps_and_a_labelled_grid_of_demonstrations(tmp_path):
    from dexterity.data.demonstration import load_demonstration
    from dexterity.video import comparison_frames, frame_strip

    paths = sorted((RESULTS / "ablation-egg").glob("*_seed0.npz"))[:2]
    demos = [load_demonstration(p) for p in paths]
    strip = frame_strip(demos[0], steps=(0, 25, 50), width=64, height=48)
    assert strip.shape == (48, 3 * 64, 3)
    thirds = [strip[:, k * 64 : (k + 1) * 64].astype(int) for k in range(3)]
    assert np.abs(thirds[0] - thirds[2]).mean() > 1  # the episode moved between its first and last step
    with pytest.raises(ValueError, match=r"steps \[51\] are not in the demonstration of 50 steps"):
        frame_strip(demos[0], steps=(0, 51))
    # clips of 10 and 2 steps: every frame is software-rendered, a third of a second each
    for demo, steps in zip(demos, (10, 2)):
        for name in ("actions", "states", "rewards", "success"):
            setattr(demo, name, getattr(demo, name)[:steps])
    frames = comparison_frames(demos, width=64, height=48, columns=1)
    assert len(frames) == 11 and frames[0].shape == (96, 64, 3)
    np.testing.assert_array_equal(frames[2][48:], frames[10][48:])  # the short clip holds its last frame
    assert np.abs(frames[2][:48].astype(int) - frames[10][:48]).mean() > 0  # while the long one moves on
