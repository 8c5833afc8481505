"""Files a run leaves behind: atomic writes, the lock a run holds on its file, and JSON read back checked.

Every file a long run or an experiment leaves behind is written by :func:`atomic_write`:
demonstrations and checkpoints, training curves and summaries, benchmark results. It writes a
temporary file beside the target (``.NAME.XXXXXXXX.tmp``), fsyncs it, renames it over the target
and fsyncs the folder, so a crash, a kill or a full disk at any point leaves either the previous
file or the new one, never half a file. A write that fails removes its temporary file; one that
is killed leaves it, and the next owner of the run's lock (:class:`RunLock`) removes it.

A run that resumes from its file (``dexterity plan``'s run file, ``dexterity train``'s
``checkpoint.pt``) holds a :class:`RunLock` on it while it runs, so that a second process pointed
at the same file refuses to start, naming the first, instead of both writing it.
"""

from __future__ import annotations

import errno
import json
import os
import re
import secrets
import socket
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows
    fcntl = None

TEMP_SUFFIX = ".tmp"
_TEMP_TOKEN_BYTES = 4


class DamagedFileError(ValueError):
    """A file this project wrote that cannot be used: its path, the problem and what to do about it."""


class RunInUseError(RuntimeError):
    """Another live process holds the lock on a run's file."""


def temp_files(path: str | os.PathLike) -> list[Path]:
    """The temporary files that writes of ``path`` left beside it (only a killed write leaves one)."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    name = re.compile(rf"^\.{re.escape(path.name)}\.[0-9a-f]{{{2 * _TEMP_TOKEN_BYTES}}}{re.escape(TEMP_SUFFIX)}$")
    return sorted(p for p in path.parent.iterdir() if name.match(p.name))


def _open_temp(path: Path) -> tuple[Path, IO[bytes]]:
    """A new temporary file beside ``path``, open for writing; its name is unique, so writers never share one."""
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(_TEMP_TOKEN_BYTES)}{TEMP_SUFFIX}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        return tmp, os.fdopen(fd, "wb")


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable; where folders cannot be opened (Windows), the rename is all there is."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _os_error(error: BaseException) -> OSError | None:
    """The OSError with an errno behind ``error``: itself, or what it was raised while handling.

    A writer may hide the disk's error behind its own: ``torch.save`` on a full disk raises a
    RuntimeError about the zip's position, in handling the OSError of the write.
    """
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno is not None:
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write through ``write(handle)`` to a temporary file beside ``path``, fsync it, then rename it over ``path``.

    If anything fails (``write`` itself, a full disk, the rename), the temporary file is removed and
    ``path`` is left as it was; an OSError that names no file is raised again naming ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp, handle = _open_temp(path)
    try:
        with handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as error:
        tmp.unlink(missing_ok=True)
        cause = _os_error(error)
        if cause is not None and (cause is not error or not error.filename):
            raise OSError(cause.errno, f"{cause.strerror} (the file was left as it was)", str(path)) from error
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda handle: handle.write(data))


def atomic_write_json(path: str | os.PathLike, value: Any) -> Path:
    return atomic_write_bytes(path, (json.dumps(value, indent=2, sort_keys=True) + "\n").encode())


def read_json_object(path: str | os.PathLike, required: Iterable[str] = (), hint: str = "") -> dict[str, Any]:
    """A JSON file that must hold an object with the ``required`` keys; else :class:`DamagedFileError`.

    The message names the file and the problem, then ``hint``: what the damage means for the run.
    """
    path = Path(path)
    tail = f"; {hint}" if hint else ""
    try:
        value = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise DamagedFileError(f"{path}: no such file{tail}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise DamagedFileError(f"{path}: not a readable JSON file (truncated or corrupt?): {error}{tail}") from None
    if not isinstance(value, dict):
        raise DamagedFileError(f"{path}: holds a JSON {type(value).__name__}, not an object{tail}")
    missing = [key for key in required if key not in value]
    if missing:
        raise DamagedFileError(f"{path}: lacks {', '.join(missing)}{tail}")
    return value


# ---------------------------------------------------------------------------------- run locks
def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, as another user's process
        return True
    return True


class RunLock:
    """``NAME.lock`` beside a run's file, held while one process plans or trains into it.

    The lock file holds its owner's pid, host and command, for the message another process gets;
    the lock itself is an exclusive ``flock`` on it, which the system drops when the owner dies,
    however it dies, so a lock left by a killed run is taken over by the next one. Where the file
    system has no ``flock``, a lock whose pid no longer runs on this host is taken over instead.
    Taking the lock also removes the temporary files that a killed owner's writes of ``owned``
    (default: the run's file) left behind. The owner removes the lock file when it finishes.
    """

    def __init__(self, path: str | os.PathLike, owned: Iterable[str | os.PathLike] | None = None) -> None:
        self.path = Path(path)
        self.lock_path = self.path.with_name(f"{self.path.name}.lock")
        self.owned = [Path(p) for p in owned] if owned is not None else [self.path]
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> None:
        if self._fd is not None:
            raise RunInUseError(f"{self.path}: this lock is held already")
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                if self._flock(fd) and not self._same_file(fd):
                    os.close(fd)  # its owner removed it as we opened it: lock the file that is there now
                    continue
            except BaseException:
                os.close(fd)
                raise
            break
        os.ftruncate(fd, 0)
        os.write(fd, self._describe_me().encode())
        os.fsync(fd)
        self._fd = fd
        for owned in self.owned:
            for leftover in temp_files(owned):
                leftover.unlink(missing_ok=True)

    def _flock(self, fd: int) -> bool:
        """True with the flock taken, False with the lock taken by pid (no flock here); raises if another holds it."""
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return True
            except OSError as error:
                if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise self._in_use(self._owner(fd)) from None
                # ENOLCK, EOPNOTSUPP...: this file system has no flock; fall back on the pid
        owner = self._owner(fd)
        if owner and not self._owner_gone(owner):
            raise self._in_use(owner)
        return False

    def _same_file(self, fd: int) -> bool:
        try:
            return os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
        except FileNotFoundError:
            return False

    @staticmethod
    def _owner_gone(owner: dict[str, str]) -> bool:
        try:
            pid = int(owner.get("pid", ""))
        except ValueError:
            return True  # not a lock this project wrote: a damaged one
        return owner.get("host") == socket.gethostname() and not _pid_alive(pid)

    @staticmethod
    def _owner(fd: int) -> dict[str, str]:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 4096).decode("utf-8", "replace")
        owner = {}
        for line in text.splitlines():
            key, _, value = line.partition(" ")
            owner[key] = value
        return owner

    @staticmethod
    def _describe_me() -> str:
        command = " ".join(sys.argv)[:300].replace("\n", " ")
        return f"pid {os.getpid()}\nhost {socket.gethostname()}\ncommand {command}\n"

    def _in_use(self, owner: dict[str, str]) -> RunInUseError:
        who = f"process {owner.get('pid', '?')} on {owner.get('host', '?')}"
        command = f" ({owner['command']})" if owner.get("command") else ""
        return RunInUseError(
            f"{self.path} is in use by {who}{command}, which holds {self.lock_path}; wait for it to finish or stop"
            " it, or give this run another file"
        )

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino:
                self.lock_path.unlink()
        except FileNotFoundError:
            pass
        finally:
            os.close(fd)  # drops the flock
