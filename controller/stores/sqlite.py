"""Opening the controller's SQLite files the same way everywhere.

WAL journal: a committed row survives a SIGKILL of the daemon, and readers (check-config,
tests) never block the writer. The ledger also commits with `synchronous=FULL` (an fsync per
commit), so a decision survives a power cut too; the caches (prices, day-ahead prices) commit
with `synchronous=NORMAL` — still safe against a kill and never corrupted, but a power cut may
lose their last commits, which the next backfill refetches. That halves the fsyncs of an hour,
the largest cost of a lockstep replay step (benchmarks/replay_speed.py). One connection per
store, guarded by a lock, because the scheduler thread and the CLI may both use it.

A file is checked before anything is written to it, because a store that is silently recreated
or only half usable does more harm than one that refuses at start:

* a new file is built under a temporary name and linked into place complete, so a crash during
  the very first start never leaves a 0-byte or table-less file behind; such a file found later
  therefore means damage, not a first start;
* an existing file must be a non-empty regular file, pass `PRAGMA quick_check`, and hold every
  table of the schema with exactly the schema's columns, else `CorruptDatabaseError`;
* any other failure (locked by another process, unreadable, disk I/O) is a `StateFileError` and
  never counts as corruption, so a merely busy file is never moved aside.

What happens to a corrupt file is the store's choice: `open_cache` moves a cache aside and starts
it empty (backfill refills it); the ledger refuses to start (see ledger.py).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from controller.errors import CorruptDatabaseError, StateFileError, StorageWriteError
from controller.stores.state_dir import fsync_path

__all__ = ["Database", "Migration", "open_cache"]

log = logging.getLogger(__name__)

MEMORY = ":memory:"
SQLITE_HEADER = b"SQLite format 3\x00"  # the first 16 bytes of every SQLite 3 database
DEFAULT_BUSY_TIMEOUT_S = 5.0
# Primary result codes meaning "these bytes are not a sound database" (extended codes share them
# in the low byte). Everything else (BUSY, CANTOPEN, IOERR, READONLY, FULL…) is not corruption.
_CORRUPTION_CODES = frozenset({sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB})
_COMPANION_SUFFIXES = ("-wal", "-shm")
_MAX_REPORTED_PROBLEMS = 3

# (name, declared type, NOT NULL, primary-key position) of one column, from PRAGMA table_info.
Column = tuple[str, str, int, int]


@dataclass(frozen=True)
class Migration:
    """How a file of an older schema becomes the current one, in place.

    Applied only to a file that passes every check against `from_schema` (sound, exactly those
    tables and columns), in one transaction, before the file is checked against the current
    schema; anything else is judged as before (corrupt or not). A store is never recreated.
    """

    from_schema: str
    sql: str


class Database:
    """A locked SQLite connection with a schema applied on open.

    Raises `CorruptDatabaseError` for an existing file that is not a usable database of this
    schema, and `StateFileError` when the file cannot be opened or created at all.
    """

    def __init__(
        self,
        path: Path,
        schema: str,
        *,
        busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S,
        durable: bool = True,
        migrations: Sequence[Migration] = (),
    ) -> None:
        self.path = path
        self.durable = durable
        self._lock = threading.Lock()
        self._conn = _open(path, schema, busy_timeout_s, _synchronous(durable), migrations)

    @contextmanager
    def transaction(self, durable: bool | None = None) -> Iterator[sqlite3.Connection]:
        """BEGIN IMMEDIATE … COMMIT under the lock (ROLLBACK on error).

        `durable=False` on a durable store commits this transaction without an fsync (for
        derived data that is recomputed after a power cut); the next durable commit syncs it.
        """
        with self._lock, self._write_errors():
            relaxed = durable is not None and durable != self.durable
            if relaxed:
                self._conn.execute(f"PRAGMA synchronous={_synchronous(bool(durable))}")
            try:
                self._conn.execute("BEGIN IMMEDIATE")
                try:
                    yield self._conn
                    self._conn.execute("COMMIT")
                except BaseException:
                    if self._conn.in_transaction:
                        with contextlib.suppress(sqlite3.Error):  # the first error tells
                            self._conn.execute("ROLLBACK")
                    raise
            finally:
                if relaxed and not self._conn.in_transaction:
                    self._conn.execute(f"PRAGMA synchronous={_synchronous(self.durable)}")

    @contextmanager
    def _write_errors(self) -> Iterator[None]:
        """A write SQLite cannot make (SQLITE_FULL, SQLITE_IOERR, a read-only file, a lock
        held too long) is a `StorageWriteError` naming the file: the caller decides whether
        the write was expendable. Constraint errors stay what they are (a bug, not a disk)."""
        try:
            yield
        except (sqlite3.OperationalError, OSError) as error:
            raise StorageWriteError(str(self.path), str(error)) from error

    def query(self, sql: str, params: tuple[object, ...] = ()) -> list[sqlite3.Row]:
        """Run a read query under the lock."""
        with self._lock:
            cursor = self._conn.execute(sql, params)
            cursor.row_factory = sqlite3.Row
            return list(cursor.fetchall())

    def close(self) -> None:
        """Close the connection."""
        with self._lock:
            self._conn.close()


def _synchronous(durable: bool) -> str:
    return "FULL" if durable else "NORMAL"


def open_cache(
    path: Path, schema: str, *, busy_timeout_s: float = DEFAULT_BUSY_TIMEOUT_S
) -> Database:
    """Open a cache store; a corrupt one is moved aside with one warning and started empty.

    Only for stores whose content is refetched (prices, day-ahead prices): losing them costs a
    backfill, while refusing to start would turn one bad file into a crash loop under systemd.
    """
    try:
        return Database(path, schema, busy_timeout_s=busy_timeout_s, durable=False)
    except CorruptDatabaseError as error:
        aside = move_aside(path)
        log.warning(
            "%s: %s; moved it aside to %s and starting an empty cache (backfill refills it)",
            path,
            error.problem,
            aside,
        )
        return Database(path, schema, busy_timeout_s=busy_timeout_s, durable=False)


def move_aside(path: Path) -> Path:
    """Rename `path` and its -wal/-shm to `<name>.corrupt-<UTC stamp>…`; return the new path.

    The companions keep their suffixes, so the moved pair can still be opened (and inspected or
    salvaged) together with the sqlite3 shell.
    """
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    target = path.with_name(f"{path.name}.corrupt-{stamp}")
    attempt = 1
    while any(_companion(target, s).exists() for s in ("", *_COMPANION_SUFFIXES)):
        attempt += 1
        target = path.with_name(f"{path.name}.corrupt-{stamp}-{attempt}")
    try:
        for suffix in ("", *_COMPANION_SUFFIXES):
            source = _companion(path, suffix)
            if source.exists() or source.is_symlink():
                source.rename(_companion(target, suffix))
    except OSError as error:
        problem = f"is corrupt and cannot be moved aside ({error})"
        raise StateFileError(str(path), problem) from error
    return target


def _companion(path: Path, suffix: str) -> Path:
    return path.with_name(path.name + suffix)


def _open(
    path: Path,
    schema: str,
    busy_timeout_s: float,
    synchronous: str,
    migrations: Sequence[Migration] = (),
) -> sqlite3.Connection:
    if str(path) == MEMORY:
        conn = _connect(path, busy_timeout_s)
        conn.executescript(schema)
        return conn
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        exists = _check_on_disk(path)
    except OSError as error:
        raise StateFileError(str(path), f"cannot be checked ({error})") from error
    if exists:
        with _sqlite_errors(path):
            _migrate(path, migrations, busy_timeout_s)
            _verify(path, schema, busy_timeout_s)
    else:
        _create(path, schema)
    with _sqlite_errors(path):
        conn = _connect(path, busy_timeout_s)
    try:
        with _sqlite_errors(path):
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute(f"PRAGMA synchronous={synchronous}")
            conn.executescript(schema)
    except BaseException:
        conn.close()
        raise
    return conn


def _migrate(path: Path, migrations: Sequence[Migration], busy_timeout_s: float) -> None:
    """Apply the first migration whose old schema the file has exactly (see `Migration`)."""
    for migration in migrations:
        try:
            _verify(path, migration.from_schema, busy_timeout_s, exact=True)
        except CorruptDatabaseError:
            continue
        conn = _connect(path, busy_timeout_s)
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:
                try:  # again under the write lock: another opener may have migrated it
                    _verify_open(conn, path, migration.from_schema, exact=True)
                except CorruptDatabaseError:
                    conn.execute("ROLLBACK")
                    return
                for statement in migration.sql.split(";"):
                    if statement.strip():
                        conn.execute(statement)
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")
        finally:
            conn.close()
        log.warning("migrated %s to the current schema in place", path)
        return


def _connect(path: Path, busy_timeout_s: float) -> sqlite3.Connection:
    return sqlite3.connect(
        path, check_same_thread=False, isolation_level=None, timeout=busy_timeout_s
    )


@contextmanager
def _sqlite_errors(path: Path) -> Iterator[None]:
    """Turn sqlite3 errors into typed errors naming the file; only real damage is corruption."""
    try:
        yield
    except sqlite3.Error as error:
        code = getattr(error, "sqlite_errorcode", None)
        if isinstance(code, int) and code & 0xFF in _CORRUPTION_CODES:
            raise CorruptDatabaseError(
                str(path), f"is not a usable SQLite database ({error})"
            ) from error
        raise StateFileError(str(path), f"cannot be opened ({error})") from error


def _check_on_disk(path: Path) -> bool:
    """Whether the database file exists; raise for states SQLite would silently paper over.

    SQLite opens a 0-byte file as a fresh, empty database, and a directory fails only later;
    a file without the SQLite header is rejected before SQLite touches it or its -wal.
    """
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise CorruptDatabaseError(str(path), "is not a regular file")
        if path.stat().st_size == 0:
            raise CorruptDatabaseError(str(path), "is empty (0 bytes)")
        with path.open("rb") as file:
            head = file.read(len(SQLITE_HEADER))
        if head != SQLITE_HEADER:
            raise CorruptDatabaseError(
                str(path), f"is not a usable SQLite database (it starts with {head[:12]!r})"
            )
        return True
    wal = _companion(path, "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        raise CorruptDatabaseError(
            str(path), f"is missing, but its write-ahead log {wal.name} is there"
        )
    return False


def _create(path: Path, schema: str) -> None:
    """Build a new database with the whole schema under a temporary name, then link it in.

    `os.link` never replaces a file, so a concurrent opener (`decide-once --dry-run` next to the
    daemon) that created it first wins and both use the same file.
    """
    tmp = path.with_name(f".{path.name}.new-{os.getpid()}")
    try:
        tmp.unlink(missing_ok=True)
        conn = sqlite3.connect(tmp, isolation_level=None)
        try:
            conn.executescript(schema)
        finally:
            conn.close()
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        except OSError:  # a filesystem without hard links
            if not path.exists():
                tmp.replace(path)
        fsync_path(path.parent)
    except (OSError, sqlite3.Error) as error:
        raise StateFileError(str(path), f"cannot be created ({error})") from error
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def _verify(path: Path, schema: str, busy_timeout_s: float, *, exact: bool = False) -> None:
    """Raise `CorruptDatabaseError` unless the file is sound and has the schema's tables.

    On a read-only connection: closing a writable one lets SQLite checkpoint the WAL into the
    damaged file and delete it, destroying what a moved-aside copy could still be salvaged from.
    """
    conn = sqlite3.connect(f"{path.absolute().as_uri()}?mode=ro", uri=True, timeout=busy_timeout_s)
    try:
        _verify_open(conn, path, schema, exact=exact)
    finally:
        conn.close()


def _verify_open(conn: sqlite3.Connection, path: Path, schema: str, *, exact: bool = False) -> None:
    """Sound, with the schema's tables and columns; `exact` (a migration's old schema): and
    no other table, so a file already migrated is never taken for its older self."""
    problems = [str(row[0]) for row in conn.execute("PRAGMA quick_check") if row[0] != "ok"]
    if problems:
        shown = "; ".join(problems[:_MAX_REPORTED_PROBLEMS])
        raise CorruptDatabaseError(str(path), f"is damaged (PRAGMA quick_check: {shown})")
    tables = {
        str(row[0]) for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
    }
    wanted = _schema_columns(schema)
    if exact and tables != set(wanted):
        raise CorruptDatabaseError(
            str(path), f"has tables {sorted(tables)}, the old schema {sorted(wanted)}"
        )
    for table, expected in wanted.items():
        if table not in tables:
            raise CorruptDatabaseError(
                str(path), f"has no table {table!r} (another program's database, or damaged)"
            )
        found = _columns(conn, table)
        if found != expected:
            raise CorruptDatabaseError(
                str(path),
                f"table {table!r} has columns ({_describe(found)}), "
                f"expected ({_describe(expected)})",
            )


@functools.cache
def _schema_columns(schema: str) -> dict[str, tuple[Column, ...]]:
    """Tables and columns the schema creates, read back from SQLite instead of parsed by hand."""
    conn = sqlite3.connect(MEMORY)
    try:
        conn.executescript(schema)
        names = [
            str(row[0])
            for row in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
        ]
        return {name: _columns(conn, name) for name in names}
    finally:
        conn.close()


def _columns(conn: sqlite3.Connection, table: str) -> tuple[Column, ...]:
    rows = conn.execute(
        'SELECT name, type, "notnull", pk FROM pragma_table_info(?) ORDER BY cid', (table,)
    )
    return tuple((str(n), str(t).upper(), int(nn), int(pk)) for n, t, nn, pk in rows)


def _describe(columns: tuple[Column, ...]) -> str:
    return ", ".join(f"{name} {kind}".strip() for name, kind, _, _ in columns)
