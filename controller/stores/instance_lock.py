"""One controller per state directory: an exclusive `flock` on `state_dir/controller.pid`.

Two daemons on one state dir both decide and publish the same hours (and, with one MQTT client
id, kick each other off the broker every second), so a second one must refuse to start.

Why this shape:

* `flock` is held by the open file, and the kernel drops it when the process dies, however it
  dies: a SIGKILLed or OOM-killed daemon never blocks its restart, and the pid left in the file
  is only information, never part of the decision. (`lockf`/`fcntl` record locks would be
  dropped when *any* descriptor of the file is closed by the process, a classic trap.)
* The file is opened without `O_TRUNC`, and only the winner truncates it and writes its pid,
  so a loser can read the holder's pid to name it. (`filelock` truncates on every attempt, so
  the pid is gone by the time the loser looks.)
* The file is never deleted: unlinking a lock file lets a process locking the old inode and
  one locking a new file both win.
* `O_CLOEXEC` (Python's default, spelled out because it matters): programs the daemon starts
  never inherit, and so never prolong, the lock.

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

log = logging.getLogger(__name__)

PID_FILE_NAME = "controller.pid"
_PID_FILE_MODE = 0o644
_PID_READ_BYTES = 64


class InstanceLock:
    """The held lock; `release()` or leaving the `with` block gives it up (idempotent)."""

    def __init__(self, state_dir: Path, pid_file: Path, fd: int) -> None:
        self.state_dir = state_dir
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
                os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def __enter__(self) -> InstanceLock:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.release()


def acquire_instance_lock(state_dir: Path) -> InstanceLock:
    """Take the state dir's lock at once or raise `InstanceLockedError` naming the holder's pid.

    Never waits: a second daemon must fail fast (and visibly) rather than queue up behind the
    first. Creates the state dir if needed; raises `StateDirError` if it is unusable.
    """
    check_state_dir(state_dir, create=True)
    pid_file = state_dir / PID_FILE_NAME
    try:
        fd = os.open(pid_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, _PID_FILE_MODE)
    except OSError as error:
        raise StateDirError(str(state_dir), f"cannot open {pid_file} ({error})") from error
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _read_pid(fd)
        os.close(fd)
        raise InstanceLockedError(str(state_dir), holder, str(pid_file)) from None
    except BaseException:
        os.close(fd)
        raise
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        os.fsync(fd)
    except OSError as error:
        os.close(fd)  # closing drops the lock too
        raise StateDirError(str(state_dir), f"cannot write {pid_file} ({error})") from error
    log.debug("holding %s as pid %d", pid_file, os.getpid())
    return InstanceLock(state_dir, pid_file, fd)


def _read_pid(fd: int) -> int | None:
    """The holder's pid, or None while it has locked but not yet written (or wrote garbage)."""
    try:
        text = os.pread(fd, _PID_READ_BYTES, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None
