"""One controller per state directory: an exclusive `flock` on the state directory itself.

Two daemons on one state dir both decide and publish the same hours (and, with one MQTT client
id, kick each other off the broker every second), so a second one must refuse to start.

Why this shape:

* The lock is on the directory (opened `O_RDONLY | O_DIRECTORY`), not on a file in it. A lock
  on `controller.pid` was freed by deleting the file: the next daemon created a new inode,
  locked that, and ran beside the first. A directory in use cannot be removed while it holds
  the daemon's files, and a new directory of that name would not hold them either.
* `flock` is held by the open file description, and the kernel drops it when the process dies,
  however it dies: a SIGKILLed or OOM-killed daemon never blocks its restart. (`lockf`/`fcntl`
  record locks would be dropped when *any* descriptor of the file is closed by the process,
  a classic trap, and need a writable descriptor.)
* `controller.pid` is information only, for the loser's message and for humans: the winner
  writes its pid there after taking the lock, and empties it on release. Deleting it, or
  writing anything into it, never decides who runs.
* `O_CLOEXEC` (Python's default, spelled out because it matters): programs the daemon starts
  never inherit, and so never prolong, the lock.

`DirectoryLock` is the shared mechanism; the retrain's lock on the bundles directory
(stores/bundles.py) uses it too.

Only commands that write the state dir as the controller take it: `controller run` and
`decide-once` without `--dry-run`. Readers (`check-config`, `--dry-run`, `retrain`) do not.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
from pathlib import Path
from types import TracebackType

from controller.errors import InstanceLockedError, StateDirError
from controller.stores.state_dir import check_state_dir

__all__ = [
    "PID_FILE_NAME",
    "DirectoryHeldError",
    "DirectoryLock",
    "acquire_instance_lock",
    "try_lock_directory",
]

log = logging.getLogger(__name__)

PID_FILE_NAME = "controller.pid"
_PID_FILE_MODE = 0o644
_PID_READ_BYTES = 64


class DirectoryHeldError(Exception):
    """`try_lock_directory` lost: another open file holds the directory's lock."""

    def __init__(self, holder_pid: int | None) -> None:
        super().__init__(f"held by pid {holder_pid}")
        self.holder_pid = holder_pid


class DirectoryLock:
    """A held `flock` on a directory; `release()` or leaving the `with` block gives it up
    (idempotent), emptying the informational pid file first."""

    def __init__(self, directory: Path, pid_file: Path, fd: int) -> None:
        self.directory = directory
        self.pid_file = pid_file
        self.pid = os.getpid()
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        """Whether this object still holds the lock."""
        return self._fd is not None

    def release(self) -> None:
        """Empty the pid file (no stale pid for humans to chase), then unlock and close."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            with contextlib.suppress(OSError):
                _write_pid_file(self.pid_file, "")
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> DirectoryLock:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.release()


class InstanceLock(DirectoryLock):
    """The state directory's lock (`state_dir` is the directory locked)."""

    @property
    def state_dir(self) -> Path:
        """The state directory this controller owns."""
        return self.directory

    def __enter__(self) -> InstanceLock:
        return self


def try_lock_directory(directory: Path, pid_file: Path) -> DirectoryLock:
    """`flock` `directory` at once and write our pid to `pid_file`, or raise
    `DirectoryHeldError` with the holder's pid as `pid_file` says (None: unknown). Never
    waits. `OSError` when the directory cannot be opened or the pid file not written."""
    return DirectoryLock(directory, pid_file, _lock_fd(directory, pid_file))


def acquire_instance_lock(state_dir: Path) -> InstanceLock:
    """Take the state dir's lock at once or raise `InstanceLockedError` naming the holder's pid.

    Never waits: a second daemon must fail fast (and visibly) rather than queue up behind the
    first. Creates the state dir if needed; raises `StateDirError` if it is unusable.
    """
    check_state_dir(state_dir, create=True)
    pid_file = state_dir / PID_FILE_NAME
    try:
        fd = _lock_fd(state_dir, pid_file)
    except DirectoryHeldError as error:
        raise InstanceLockedError(str(state_dir), error.holder_pid, str(pid_file)) from None
    except OSError as error:
        problem = f"cannot lock it or write {pid_file} ({error})"
        raise StateDirError(str(state_dir), problem) from error
    return InstanceLock(state_dir, pid_file, fd)


def _lock_fd(directory: Path, pid_file: Path) -> int:
    """The locked directory's descriptor, our pid written (see `try_lock_directory`)."""
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise DirectoryHeldError(_read_pid(pid_file)) from None
    except BaseException:
        os.close(fd)
        raise
    try:
        _write_pid_file(pid_file, f"{os.getpid()}\n")
    except BaseException:
        os.close(fd)  # closing drops the lock too
        raise
    log.debug("holding %s as pid %d", directory, os.getpid())
    return fd


def _write_pid_file(pid_file: Path, text: str) -> None:
    """Replace the pid file's content in place (never unlinked, so `cat` always finds it)."""
    fd = os.open(pid_file, os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC, _PID_FILE_MODE)
    try:
        os.ftruncate(fd, 0)
        if text:
            os.pwrite(fd, text.encode(), 0)
            os.fsync(fd)
    finally:
        os.close(fd)


def _read_pid(pid_file: Path) -> int | None:
    """The holder's pid, or None while it has locked but not yet written, wrote garbage, or
    someone deleted the file."""
    try:
        with pid_file.open("rb") as handle:
            text = handle.read(_PID_READ_BYTES).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None
