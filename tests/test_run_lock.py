"""One process per run file: a second `plan` or `train` on it refuses, naming the first; a dead one's lock is taken."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

import dexterity  # noqa: F401
from dexterity import files
from dexterity.files import RunInUseError, RunLock
from dexterity.planning.config import preset
from dexterity.planning.runner import plan_episode

TINY = preset("paper", horizon=2, iterations=2, population=20, elite_frac=0.1, schedule="constant")


def dead_pid() -> int:
    """The pid of a process that has ended (and was reaped): nothing runs under it now."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_second_acquire_is_refused_naming_the_owner(tmp_path):
    run = tmp_path / "run.npz"
    with RunLock(run) as lock:
        assert lock.held and lock.lock_path == tmp_path / "run.npz.lock"
        assert (tmp_path / "run.npz.lock").read_text().startswith(f"pid {os.getpid()}\nhost {socket.gethostname()}\n")
        with pytest.raises(RunInUseError, match=rf"^{run} is in use by process {os.getpid()} on "):
            RunLock(run).acquire()
    assert not (tmp_path / "run.npz.lock").exists()  # the owner cleans up
    with RunLock(run):  # and the next one gets it
        pass


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path):
    run = tmp_path / "run.npz"
    pid = dead_pid()
    (tmp_path / "run.npz.lock").write_text(f"pid {pid}\nhost {socket.gethostname()}\ncommand dexterity plan\n")
    (tmp_path / ".run.npz.0123abcd.tmp").write_bytes(b"half a checkpoint")  # what its killed write left
    with RunLock(run):
        assert (tmp_path / "run.npz.lock").read_text().startswith(f"pid {os.getpid()}\n")
        assert files.temp_files(run) == []
    assert list(tmp_path.iterdir()) == []


def test_without_flock_the_pid_decides(tmp_path, monkeypatch):
    """On a file system without flock: a live owner's lock is refused, a dead owner's taken over."""
    monkeypatch.setattr(files, "fcntl", None)
    run = tmp_path / "run.npz"
    with RunLock(run):
        with pytest.raises(RunInUseError, match=f"process {os.getpid()} on {socket.gethostname()}"):
            RunLock(run).acquire()
    (tmp_path / "run.npz.lock").write_text(f"pid {dead_pid()}\nhost {socket.gethostname()}\n")
    with RunLock(run):
        pass
    (tmp_path / "run.npz.lock").write_text(f"pid {os.getpid()}\nhost another-host\n")  # maybe alive there
    with pytest.raises(RunInUseError, match="on another-host"):
        RunLock(run).acquire()


def test_plan_refuses_a_run_file_in_use_and_releases_its_own(tmp_path):
    run = tmp_path / "run.npz"
    with RunLock(run), pytest.raises(RunInUseError, match=f"process {os.getpid()}"):
        plan_episode("EggHandOver-v0", TINY, 0, 2, run, nthread=1, progress=False)
    assert not run.exists()  # refused before anything was written
    plan_episode("EggHandOver-v0", TINY, 0, 2, run, nthread=1, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]  # the lock went with the run
    with pytest.raises(ValueError, match="horizon 2 is longer than the episode"):
        plan_episode("EggHandOver-v0", TINY, 0, 1, tmp_path / "short.npz", nthread=1, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_train_refuses_a_run_folder_in_use(tmp_path):
    pytest.importorskip("stable_baselines3")
    from dexterity.rl import td3_preset, train

    config = td3_preset("td3-only")
    with RunLock(tmp_path / "checkpoint.pt"), pytest.raises(RunInUseError, match=f"process {os.getpid()}"):
        train("PenSpin-v0", config, [], seed=0, out_dir=tmp_path, total_steps=10)
    assert list(tmp_path.iterdir()) == []
