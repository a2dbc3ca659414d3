"""A private, writable copy of the state dir's caches for `decide-once --dry-run`.

A dry run opened `prices.sqlite3` and `day_ahead.sqlite3` in the state dir for writing (the
fetched prints are stored before the decision reads them), so it failed on a state dir it may
only read: one owned by the daemon's dynamic user, or a read-only mount. It also wrote the
daemon's caches, which a dry run should not. Instead it runs on a temporary state dir holding
a consistent copy of each cache (SQLite's online backup from a read-only connection, so a
running daemon's uncommitted writes are never half copied) and of the owner's mode file; the
ledger is in memory as before. A file that cannot be read is left out with one warning: the
dry run then refetches those prices from ComEd, which is what the daemon does with an empty
cache.
"""

from __future__ import annotations

import logging
import shutil
import sqlite3
from pathlib import Path
from urllib.parse import quote

from controller.stores.owner_mode import FILE_NAME as OWNER_MODE_FILE_NAME

__all__ = ["copy_for_dry_run"]

log = logging.getLogger(__name__)

CACHE_FILE_NAMES = ("prices.sqlite3", "day_ahead.sqlite3")


def copy_for_dry_run(state_dir: Path, into: Path) -> list[str]:
    """Copy the caches and the owner's mode from `state_dir` into the empty dir `into`,
    reading only. Returns the names copied (missing or unreadable ones are left out)."""
    copied = []
    for name in CACHE_FILE_NAMES:
        if (state_dir / name).is_file() and _copy_database(state_dir / name, into / name):
            copied.append(name)
    mode = state_dir / OWNER_MODE_FILE_NAME
    if mode.is_file():
        try:
            shutil.copyfile(mode, into / OWNER_MODE_FILE_NAME)
            copied.append(OWNER_MODE_FILE_NAME)
        except OSError as error:
            log.warning("dry run: cannot read %s (%s); assuming mode auto", mode, error)
    return copied


def _copy_database(source: Path, target: Path) -> bool:
    """Back `source` up into `target` without writing beside `source`; False (and one
    warning) when it cannot be read."""
    problem: Exception | None = None
    for flags in ("mode=ro", "immutable=1"):  # WAL in a read-only dir without -shm: immutable
        try:
            _backup(f"file:{quote(str(source))}?{flags}", target)
            return True
        except sqlite3.Error as error:
            problem = error
            target.unlink(missing_ok=True)
    log.warning(
        "dry run: cannot read %s (%s); fetching those prices from ComEd instead", source, problem
    )
    return False


def _backup(uri: str, target: Path) -> None:
    src = sqlite3.connect(uri, uri=True)
    try:
        dst = sqlite3.connect(target)
        try:
            src.backup(dst)
        finally:
            dst.close()
    finally:
        src.close()
