"""Every file a run writes survives a crash: a failed or killed checkpoint write leaves the last good one.

Failures are made, not waited for: a file object whose write fails at a chosen byte (a full disk),
an fsync or a rename that fails, a ``RLIMIT_FSIZE`` that the next write exceeds, and a process
that kills itself at a chosen point of a write. After each, the run's last good checkpoint must
load, no temporary file may be left (but by a killed process, whose leftovers the next run
removes), and resuming must give exactly what an uninterrupted run gives.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dexterity  # noqa: F401
from dexterity import files
from dexterity.data.demonstration import load_demonstration
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode

TINY = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")
ENV_ID, SEED = "EggHandOver-v0", 1


class FailingFile:
    """A temporary file that fails as a full disk does: at byte ``budget`` of its writes, or at ``flush``."""

    def __init__(self, handle, budget: int | None = None, at_flush: bool = False) -> None:
        self.handle, self.budget, self.at_flush, self.written = handle, budget, at_flush, 0

    def write(self, data) -> int:
        data = bytes(data)
        if self.budget is not None and self.written + len(data) > self.budget:
            self.handle.write(data[: max(self.budget - self.written, 0)])  # what fitted is on disk
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.written += len(data)
        return self.handle.write(data)

    def flush(self) -> None:
        if self.at_flush:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.handle.flush()

    def __getattr__(self, name):
        return getattr(self.handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.handle.close()


class Disk:
    """Lets ``good`` writes of files named ``name`` through, then fails the next one in ``mode``.

    Modes: ``("bytes", n)`` fails at byte n (negative: n bytes short of ``full_size``, the size of
    the last good write, which the next one exceeds: late in the write), ``"flush"``, ``"fsync"``
    and ``"rename"``.
    """

    def __init__(self, monkeypatch, name: str, good: int, mode, full_size: int = 0) -> None:
        self.monkeypatch, self.name, self.good, self.mode, self.full_size = monkeypatch, name, good, mode, full_size
        self.seen, self.failed = 0, False
        original_open, original_fsync, original_replace = files._open_temp, os.fsync, os.replace

        def open_temp(path):
            tmp, handle = original_open(path)
            if path.name != self.name:
                return tmp, handle
            self.seen += 1
            if self.seen != self.good + 1:
                return tmp, handle
            self.failed = True
            if self.mode == "flush":
                return tmp, FailingFile(handle, at_flush=True)
            if isinstance(self.mode, tuple):
                budget = self.mode[1] if self.mode[1] >= 0 else self.full_size + self.mode[1]
                return tmp, FailingFile(handle, budget=budget)
            return tmp, handle

        def fsync(fd):
            if self._failing("fsync"):
                raise OSError(errno.EIO, os.strerror(errno.EIO))
            return original_fsync(fd)

        def replace(src, dst):
            if self._failing("rename") and Path(dst).name == self.name:
                raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), str(src), None, str(dst))
            return original_replace(src, dst)

        monkeypatch.setattr(files, "_open_temp", open_temp)
        monkeypatch.setattr(files.os, "fsync", fsync)
        monkeypatch.setattr(files.os, "replace", replace)

    def _failing(self, mode: str) -> bool:
        return self.mode == mode and self.seen == self.good + 1

    def undo(self) -> None:
        self.monkeypatch.undo()


def same_demonstration(a, b) -> None:
    for name in ("actions", "states", "rewards", "success", "plan_sim_steps"):
        np.testing.assert_array_equal(np.array(getattr(a, name)), np.array(getattr(b, name)), err_msg=name)
    assert a.steps == b.steps and len(a.plan_best_scores) == len(b.plan_best_scores)
    for mine, theirs in zip(a.plan_best_scores, b.plan_best_scores):  # one run of iterations per step
        np.testing.assert_array_equal(mine, theirs)


def only_the_run_file(folder: Path, name: str) -> None:
    """No temporary file, no lock: the folder holds the run's file and nothing else."""
    assert sorted(p.name for p in folder.iterdir()) == [name]


# ---------------------------------------------------------------------------------- the planner's run file
FAILURES = [("bytes", 0), ("bytes", 1), ("bytes", 700), ("bytes", -1), "flush", "fsync", "rename"]
STEPS = len(FAILURES) + 2


@pytest.fixture(scope="module")
def straight():
    return plan_episode(ENV_ID, TINY, SEED, STEPS, progress=False)


def test_a_checkpoint_write_that_fails_anywhere_leaves_the_last_one_and_the_run_resumes_from_it(
    straight, tmp_path, monkeypatch
):
    """Each call plans one step whose checkpoint is written, then one whose write fails in another way."""
    run = tmp_path / "run.npz"
    for done, mode in enumerate(FAILURES):
        size = run.stat().st_size if run.exists() else 0  # a good write is at least this long
        disk = Disk(monkeypatch, run.name, good=1, mode=mode, full_size=size)
        with pytest.raises(OSError) as error:
            plan_episode(ENV_ID, TINY, SEED, STEPS, run, nthread=1, progress=False)
        disk.undo()
        assert disk.failed and str(run) in str(error.value), (mode, error.value)
        assert load_demonstration(run).steps == done + 1, mode  # the last good checkpoint
        only_the_run_file(tmp_path, run.name)
    resumed = plan_episode(ENV_ID, TINY, SEED, STEPS, run, nthread=1, progress=False)
    same_demonstration(resumed, straight)
    same_demonstration(load_demonstration(run), straight)
    only_the_run_file(tmp_path, run.name)


def interrupted(handle) -> None:
    handle.write(b"{")
    raise KeyboardInterrupt  # Ctrl-C half way through a write


def test_a_failed_write_names_the_file_and_keeps_the_previous_one(tmp_path, monkeypatch):
    target = tmp_path / "summary.json"
    files.atomic_write_json(target, {"a": 1})
    Disk(monkeypatch, target.name, good=0, mode=("bytes", 3))
    with pytest.raises(OSError, match="No space left on device") as error:
        files.atomic_write_json(target, {"a": 2})
    assert error.value.filename == str(target) and error.value.errno == errno.ENOSPC
    assert target.read_text() == '{\n  "a": 1\n}\n' and files.temp_files(target) == []
    monkeypatch.undo()
    with pytest.raises(KeyboardInterrupt):  # not only errors: an interrupted write cleans up too
        files.atomic_write(target, interrupted)
    assert target.read_text() == '{\n  "a": 1\n}\n' and files.temp_files(target) == []


# a `dexterity plan` child that kills itself (SIGKILL: no cleanup at all) at a chosen point of its
# third checkpoint write: in the middle of the bytes, or with the file complete but not yet renamed
KILLED_AT = """
import os, signal, sys
from dexterity import files
point = sys.argv[1]
writes = 0
open_temp, replace = files._open_temp, os.replace

class Dying:
    def __init__(self, handle):
        self.handle, self.written = handle, 0
    def write(self, data):
        self.written += len(data)
        if self.written > 500:
            self.handle.write(bytes(data)[:100])
            self.handle.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        return self.handle.write(data)
    def __getattr__(self, name):
        return getattr(self.handle, name)
    def __enter__(self):
        return self
    def __exit__(self, *exc):
        self.handle.close()

def dying_open(path):
    global writes
    tmp, handle = open_temp(path)
    writes += 1
    return tmp, (Dying(handle) if writes == 3 and point == "bytes" else handle)

def dying_replace(src, dst):
    if writes == 3 and point == "rename":
        os.kill(os.getpid(), signal.SIGKILL)
    return replace(src, dst)

files._open_temp, os.replace = dying_open, dying_replace
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode
tiny = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")
plan_episode("EggHandOver-v0", tiny, 1, int(sys.argv[3]), sys.argv[2], nthread=1, progress=False)
"""


@pytest.mark.parametrize("point", ["bytes", "rename"])
def test_a_run_killed_while_writing_its_checkpoint_resumes_from_the_last_one(straight, tmp_path, point):
    run = tmp_path / "run.npz"
    child = subprocess.run(
        [sys.executable, "-c", KILLED_AT, point, str(run), str(STEPS)], capture_output=True, text=True, timeout=300
    )
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert load_demonstration(run).steps == 2  # the third write never replaced the file
    leftovers = files.temp_files(run)
    assert len(leftovers) == 1 and (tmp_path / "run.npz.lock").exists()  # a killed process cleans nothing
    resumed = plan_episode(ENV_ID, TINY, SEED, STEPS, run, nthread=1, progress=False)
    same_demonstration(resumed, straight)
    only_the_run_file(tmp_path, run.name)  # the next owner of the lock removed the leftover


# `dexterity plan` with a file size limit that its third checkpoint write exceeds: the disk is "full"
FILE_SIZE_LIMIT = """
import resource, sys
from dexterity.planning import runner
save = runner._save_checkpoint
def save_then_fill_the_disk(path, demo, planner):
    save(path, demo, planner)
    if demo.steps == 2:  # the next, larger, write fails half way
        resource.setrlimit(resource.RLIMIT_FSIZE, (path.stat().st_size // 2, resource.RLIM_INFINITY))
runner._save_checkpoint = save_then_fill_the_disk
from dexterity.cli import main
main(sys.argv[1:])
"""
TINY_ARGS = ["--set", "horizon=2", "--set", "iterations=2", "--set", "population=20", "--set", "elite_frac=0.1"]
TINY_RUN = "EggHandOver-v0_quick+elite_frac=0.1+horizon=2+iterations=2+population=20_seed1.npz"


def test_a_full_disk_stops_plan_with_one_line_and_the_run_resumes(tmp_path, capsys):
    from dexterity.cli import main

    args = ["plan", ENV_ID, *TINY_ARGS, "--seed", "1", "--episode-steps", "4", "--no-progress"]
    child = subprocess.run(
        [sys.executable, "-c", FILE_SIZE_LIMIT, *args, "--out", str(tmp_path / "full")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    run = tmp_path / "full" / TINY_RUN
    lines = child.stderr.strip().splitlines()
    assert child.returncode == 2 and len(lines) == 1 and "Traceback" not in child.stderr, child.stderr
    assert lines[0].startswith("dexterity plan: error: File too large") and lines[0].endswith(str(run))
    assert load_demonstration(run).steps == 2
    only_the_run_file(run.parent, run.name)
    main([*args, "--out", str(tmp_path / "full")])  # resumed, with room on the disk
    main([*args, "--out", str(tmp_path / "straight")])
    same_demonstration(load_demonstration(run), load_demonstration(tmp_path / "straight" / TINY_RUN))
    capsys.readouterr()


# ---------------------------------------------------------------------------------- TD3 checkpoints
@pytest.fixture(scope="module")
def td3(tiny_td3):
    return tiny_td3


def step_of(path: Path) -> int:
    from dexterity.rl.checkpoint import read_file

    return read_file(path)["meta"]["step"]


def test_a_td3_checkpoint_write_that_fails_leaves_the_last_one_and_the_run_resumes_exactly(td3, tmp_path, monkeypatch):
    import torch

    from dexterity.rl import read_curves, train
    from dexterity.rl.checkpoint import read_file

    straight = tmp_path / "straight"
    train("PenSpin-v0", td3, [], seed=3, out_dir=straight, total_steps=60)
    out = tmp_path / "failing"
    # the checkpoint at step 40 fails in the middle of its bytes: the one of step 20 stays
    disk = Disk(monkeypatch, "checkpoint.pt", good=1, mode=("bytes", 20_000))
    with pytest.raises(OSError, match="No space left on device"):
        train("PenSpin-v0", td3, [], seed=3, out_dir=out, total_steps=60)
    disk.undo()
    assert disk.failed and step_of(out / "checkpoint.pt") == 20 and step_of(out / "policy.pt") == 20
    # resumed: the checkpoint at step 60 fails at its rename; the one of step 40 stays
    disk = Disk(monkeypatch, "checkpoint.pt", good=1, mode="rename")
    with pytest.raises(OSError):
        train("PenSpin-v0", td3, [], seed=3, out_dir=out, total_steps=60)
    disk.undo()
    assert disk.failed and step_of(out / "checkpoint.pt") == 40
    # resumed: the checkpoint at step 60 is written, the policy after it is not (a crash between the two)
    disk = Disk(monkeypatch, "policy.pt", good=1, mode="fsync")  # good: the one written on resuming
    with pytest.raises(OSError):
        train("PenSpin-v0", td3, [], seed=3, out_dir=out, total_steps=60)
    disk.undo()
    assert disk.failed and step_of(out / "checkpoint.pt") == 60 and step_of(out / "policy.pt") == 40
    for name in ("checkpoint.pt", "policy.pt", "curve.csv", "curve.png", "summary.json"):
        assert files.temp_files(out / name) == [], name
    (out / ".checkpoint.pt.0badf00d.tmp").write_bytes(b"what a killed write leaves")
    finished = train("PenSpin-v0", td3, [], seed=3, out_dir=out, total_steps=60)  # nothing left to train
    assert finished.steps == 60 and step_of(out / "policy.pt") == 60  # the policy is written again
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in straight.iterdir())
    first, second = read_file(straight / "checkpoint.pt"), read_file(out / "checkpoint.pt")
    for key, value in first["policy"].items():
        torch.testing.assert_close(second["policy"][key], value, rtol=0, atol=0, msg=key)
    torch.testing.assert_close(second["run"]["replay"]["actions"], first["run"]["replay"]["actions"], rtol=0, atol=0)
    (curve_a,), (curve_b,) = read_curves(straight / "curve.csv").values(), read_curves(out / "curve.csv").values()
    assert [(r.step, r.eval_return) for r in curve_a[0]] == [(r.step, r.eval_return) for r in curve_b[0]]
