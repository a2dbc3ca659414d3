"""Is the state directory usable? Checked by `check-config` and before the daemon takes its lock.

SQLite reports an unwritable directory only at the first write (or as a raw "unable to open
database file"), and a state dir under /proc or /sys would look fine to a naive check, so the
directory is checked up front with an actual write: `os.access` alone lies for root, who
bypasses mode bits but still cannot write a read-only mount, /proc or /sys.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from controller.errors import StateDirError

__all__ = ["check_state_dir", "fsync_path"]

# Kernel filesystems: files there are not storage, whatever the mode bits say.
VIRTUAL_ROOTS = (Path("/proc"), Path("/sys"))
_PROBE_PREFIX = ".rtp-battery-write-probe-"


def check_state_dir(path: Path, *, create: bool = False) -> None:
    """Raise `StateDirError` unless `path` is (or can become) a writable directory.

    With `create=False` (check-config) a missing directory is not made: it passes when its
    nearest existing ancestor is a writable directory, because check-config is often run as
    another user (root) than the daemon, and a directory it created would then belong to the
    wrong owner. With `create=True` (daemon start) it is made, parents included, and probed.
    """
    where = str(path)
    resolved = path.resolve()
    if any(resolved.is_relative_to(root) for root in VIRTUAL_ROOTS):
        raise StateDirError(
            where, f"is on a kernel filesystem ({resolved}); use e.g. /var/lib/rtp-battery"
        )
    if not resolved.exists() and not create:
        _check_creatable(where, resolved)
        return
    if create:
        try:
            resolved.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            pass  # a file where the directory should be: reported just below
        except OSError as error:
            raise StateDirError(where, f"cannot be created ({error})") from error
    if not resolved.is_dir():
        raise StateDirError(where, "is not a directory; point state_dir at a directory")
    if not os.access(resolved, os.W_OK | os.X_OK):
        raise StateDirError(where, f"is not writable by uid {os.getuid()}; fix its owner or mode")
    _probe_write(where, resolved)


def _check_creatable(where: str, missing: Path) -> None:
    """A missing state dir is fine if the daemon can create it under its nearest ancestor."""
    ancestor = missing.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise StateDirError(where, f"cannot be created: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise StateDirError(
            where, f"does not exist and {ancestor} is not writable by uid {os.getuid()}"
        )


def _probe_write(where: str, directory: Path) -> None:
    """Create and remove a file: the only check that a read-only mount cannot fool."""
    try:
        fd, probe = tempfile.mkstemp(prefix=_PROBE_PREFIX, dir=directory)
    except OSError as error:
        raise StateDirError(where, f"cannot create a file in it ({error})") from error
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError as error:
        raise StateDirError(where, f"cannot remove a file in it ({error})") from error


def fsync_path(path: Path) -> None:
    """fsync a file, or a directory (its entries: a rename or a new file in it is durable only
    then), as SQLite does for its journals. Used by every store that replaces files."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
