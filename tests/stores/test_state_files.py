"""Unusable state on real files: corrupt SQLite stores and state dirs the daemon cannot write.

Caches (prices, day-ahead) are moved aside and rebuilt; the ledger is never recreated behind
the user's back; the state dir check refuses files, kernel filesystems and read-only dirs.
"""

from __future__ import annotations

import logging
import os
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from controller.core.actions import Action
from controller.core.decision import Decision
from controller.core.prices import HourlyPrice
from controller.core.prints import PricePoint
from controller.errors import CorruptDatabaseError, LedgerError, StateDirError, StateFileError
from controller.stores import day_ahead as day_ahead_store
from controller.stores import prices as price_store
from controller.stores.day_ahead import DayAheadStore
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore
from controller.stores.sqlite import open_cache
from controller.stores.state_dir import check_state_dir

REPO = Path(__file__).resolve().parents[2]
HOUR_UTC = 1_717_200_000  # 2024-06-01T00:00:00Z
GARBAGE = b"<html>502 Bad Gateway</html>\n" * 200


@dataclass(frozen=True)
class Cache:
    """A cache store under test: how to fill it and how to read one row back."""

    name: str
    schema: str
    fill: Callable[[Path], None]
    count: Callable[[Path], int]


def _fill_prices(path: Path) -> None:
    store = PriceStore(path)
    points = [PricePoint((HOUR_UTC + 300 * (i + 1)) * 1000, 3.0 + i % 7) for i in range(5000)]
    assert store.add_prints(points, received_at_utc=HOUR_UTC).added == 5000
    store.close()


def _count_prices(path: Path) -> int:
    store = PriceStore(path)
    try:
        return len(store.prints_between(HOUR_UTC, HOUR_UTC + 1000 * 3600))
    finally:
        store.close()


def _fill_day_ahead(path: Path) -> None:
    store = DayAheadStore(path)
    prices = [HourlyPrice(HOUR_UTC + h * 3600, float(h)) for h in range(2000)]
    assert store.add(prices, received_at_utc=HOUR_UTC).added == 2000
    store.close()


def _count_day_ahead(path: Path) -> int:
    store = DayAheadStore(path)
    try:
        window = store.window(HOUR_UTC + 3600, 24)
        return int(np.isfinite(window).sum())  # NaN = not stored
    finally:
        store.close()


CACHES = [
    Cache("prices.sqlite3", price_store.SCHEMA, _fill_prices, _count_prices),
    Cache("day_ahead.sqlite3", day_ahead_store.SCHEMA, _fill_day_ahead, _count_day_ahead),
]


def _warnings_naming(caplog: pytest.LogCaptureFixture, path: Path) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.levelno == logging.WARNING and str(path) in r.getMessage()
    ]


def _aside(path: Path) -> list[Path]:
    """Moved-aside main files (their -wal/-shm companions are left out)."""
    return sorted(
        p
        for p in path.parent.glob(f"{path.name}.corrupt-*")
        if not p.name.endswith(("-wal", "-shm"))
    )


@pytest.mark.parametrize("cache", CACHES, ids=lambda c: c.name)
def test_a_garbage_cache_is_moved_aside_with_its_wal_and_shm_and_rebuilt(
    tmp_path: Path, cache: Cache, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / cache.name
    path.write_bytes(GARBAGE)
    Path(f"{path}-wal").write_bytes(b"wal junk")
    Path(f"{path}-shm").write_bytes(b"shm junk")
    caplog.set_level(logging.WARNING)

    cache.fill(path)  # today: sqlite3.DatabaseError "file is not a database"

    assert len(_warnings_naming(caplog, path)) == 1, caplog.text
    (aside,) = _aside(path)
    assert aside.read_bytes() == GARBAGE
    assert Path(f"{aside}-wal").read_bytes() == b"wal junk"
    assert Path(f"{aside}-shm").read_bytes() == b"shm junk"
    assert cache.count(path) > 0  # the rebuilt store works and keeps what was written
    assert len(_warnings_naming(caplog, path)) == 1  # a sound reopen warns no more


@pytest.mark.parametrize("cache", CACHES, ids=lambda c: c.name)
def test_a_truncated_cache_is_moved_aside_and_a_sound_one_is_kept(
    tmp_path: Path, cache: Cache, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / cache.name
    cache.fill(path)
    caplog.set_level(logging.WARNING)
    full = cache.count(path)
    assert full > 0 and not _aside(path) and not caplog.records  # a sound file is left alone

    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # a copy cut short, a disk that lost the tail
    assert cache.count(path) == 0  # today: "database disk image is malformed"

    assert len(_warnings_naming(caplog, path)) == 1
    (aside,) = _aside(path)
    assert aside.read_bytes() == data[: len(data) // 2]


@pytest.mark.parametrize("cache", CACHES, ids=lambda c: c.name)
def test_a_cache_with_another_schema_is_moved_aside(
    tmp_path: Path, cache: Cache, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / cache.name
    conn = sqlite3.connect(path)
    conn.executescript(  # an older or foreign layout under the same table names
        "CREATE TABLE prints (t INTEGER, p REAL); CREATE TABLE day_ahead (t INTEGER, p REAL);"
        "INSERT INTO prints VALUES (1, 2.0);"
    )
    conn.commit()
    conn.close()
    caplog.set_level(logging.WARNING)

    cache.fill(path)  # today: the open passes and the first insert fails (wrong columns)

    (message,) = _warnings_naming(caplog, path)
    assert "columns" in message
    assert cache.count(path) > 0


def test_a_busy_cache_is_an_error_and_never_moved_aside(tmp_path: Path) -> None:
    """A file locked by another process is not corrupt: moving it aside would lose it."""
    path = tmp_path / "prices.sqlite3"
    _fill_prices(path)
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("PRAGMA journal_mode=DELETE")  # rollback mode: EXCLUSIVE blocks readers
    holder.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(StateFileError) as raised:
            open_cache(path, price_store.SCHEMA, busy_timeout_s=0.2)
        assert not isinstance(raised.value, CorruptDatabaseError)
        assert str(path) in str(raised.value) and "locked" in str(raised.value)
        assert not _aside(path)
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert _count_prices(path) > 0


def _decision(hour_utc: int, action: Action = Action.CHARGE) -> Decision:
    return Decision(
        hour_start_utc=hour_utc,
        decision_id=f"home:{hour_utc}",
        action=action,
        reason="policy",
        model_id="m1",
        charge_kwh=5.0,
        prices_cents_per_kwh=(3.1, 2.9),
        q_values=(0.1, 0.2, 0.3),
        decided_at_utc=hour_utc + 120.0,
    )


def _real_ledger(path: Path, hours: int = 300) -> bytes:
    ledger = Ledger(path)  # first start: the file does not exist yet and is created
    for h in range(hours):
        ledger.record(_decision(HOUR_UTC + h * 3600))
    ledger.close()
    return path.read_bytes()


def _truncated(path: Path) -> None:
    data = _real_ledger(path)
    path.write_bytes(data[: len(data) // 2])


def _emptied(path: Path) -> None:
    _real_ledger(path)
    path.write_bytes(b"")  # `> ledger.sqlite3`, a full disk, a botched restore


def _garbage(path: Path) -> None:
    path.write_bytes(GARBAGE)


def _foreign_sqlite(path: Path) -> None:
    conn = sqlite3.connect(path)
    conn.executescript("CREATE TABLE notes (t TEXT); INSERT INTO notes VALUES ('hello');")
    conn.commit()
    conn.close()


def _directory(path: Path) -> None:
    path.mkdir()


def _only_the_wal_left(path: Path) -> None:
    """The main file was deleted while its committed rows were still in the WAL."""
    ledger = Ledger(path)
    ledger.record(_decision(HOUR_UTC))
    wal = Path(f"{path}-wal").read_bytes()  # not checkpointed while the ledger is open
    ledger.close()
    path.unlink()
    Path(f"{path}-wal").write_bytes(wal)


@pytest.mark.parametrize(
    ("damage", "problem"),
    [
        (_emptied, "empty"),
        (_garbage, "not a usable SQLite database"),
        (_truncated, "SQLite"),
        (_foreign_sqlite, "decisions"),
        (_directory, "not a regular file"),
        (_only_the_wal_left, "write-ahead log"),
    ],
    ids=["zero-bytes", "garbage", "truncated", "no-decisions-table", "directory", "orphan-wal"],
)
def test_an_unusable_ledger_is_refused_and_left_untouched(
    tmp_path: Path, damage: Callable[[Path], None], problem: str
) -> None:
    path = tmp_path / "ledger.sqlite3"
    damage(path)
    before = _contents(tmp_path)

    with pytest.raises(LedgerError) as raised:  # today: recreated silently, or sqlite3 raises
        Ledger(path)

    message = str(raised.value)
    assert str(path) in message and problem in message
    assert "backup" in message and "move it aside" in message
    after = _contents(tmp_path)
    # Nothing recreated, moved or rewritten. Only what any SQLite reader of a WAL database does
    # may show: an empty -wal and a rebuilt -shm (the shared-memory index holds no data).
    for name, content in before.items():
        assert name.endswith("-shm") or after.get(name) == content, name
    for name in after.keys() - before.keys():
        assert name.endswith("-shm") or (name.endswith("-wal") and after[name] == b""), name


def _contents(directory: Path) -> dict[str, bytes | None]:
    return {p.name: (p.read_bytes() if p.is_file() else None) for p in directory.iterdir()}


def test_a_first_start_ledger_is_created_complete_and_memory_ledgers_still_work(
    tmp_path: Path,
) -> None:
    path = tmp_path / "new" / "ledger.sqlite3"
    first = _decision(HOUR_UTC)
    ledger = Ledger(path)
    assert ledger.record(first) == first
    assert ledger.record(_decision(HOUR_UTC, Action.IDLE)) == first  # first decision wins
    ledger.close()
    assert sorted(p.name for p in path.parent.iterdir()) == ["ledger.sqlite3"]  # no temp files
    assert Ledger(path).get(HOUR_UTC) == first

    path.write_bytes(b"")  # …and emptying it later is damage, not another first start
    with pytest.raises(LedgerError):
        Ledger(path)

    memory = Ledger(Path(":memory:"))  # decide-once --dry-run
    assert memory.record(first) == first
    assert not Path(":memory:").exists()


def test_check_state_dir_refuses_a_file_and_a_path_below_a_file(tmp_path: Path) -> None:
    a_file = tmp_path / "state"
    a_file.write_text("not a directory")
    for create in (False, True):
        with pytest.raises(StateDirError, match="not a directory"):
            check_state_dir(a_file, create=create)
        with pytest.raises(StateDirError, match=str(a_file)):
            check_state_dir(a_file / "sub", create=create)
    assert a_file.read_text() == "not a directory"


@pytest.mark.parametrize("path", ["/proc/rtp-battery-state", "/proc/self", "/sys/kernel"])
def test_check_state_dir_refuses_kernel_filesystems(path: str) -> None:
    for create in (False, True):
        with pytest.raises(StateDirError, match="kernel filesystem"):
            check_state_dir(Path(path), create=create)
    assert not Path("/proc/rtp-battery-state").exists()


def test_check_state_dir_creates_only_when_asked(tmp_path: Path) -> None:
    missing = tmp_path / "a" / "b"
    check_state_dir(missing)  # check-config: would be creatable, not created (owner!)
    assert not (tmp_path / "a").exists()
    check_state_dir(missing, create=True)
    assert missing.is_dir()
    assert list(missing.iterdir()) == []  # the write probe is cleaned up


# Imports first, as root (the interpreter may live under root's 0700 home), then the uid drops:
# the check itself runs with nobody's credentials.
CHECK_AS_USER = """
import os, sys, tempfile
from pathlib import Path
from controller.errors import StateDirError
from controller.stores.state_dir import check_state_dir
if sys.argv[3] != "-":
    os.setgroups([])
    os.setgid(int(sys.argv[3]))
    os.setuid(int(sys.argv[3]))
try:
    check_state_dir(Path(sys.argv[1]), create=sys.argv[2] == "create")
except StateDirError as error:
    print(error)
    sys.exit(2)
print("ok")
"""


def _check_as(uid: int | None, path: Path, create: bool) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-c",
            CHECK_AS_USER,
            str(path),
            "create" if create else "check",
            "-" if uid is None else str(uid),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd="/",
        env={**os.environ, "PYTHONPATH": str(REPO)},
        check=False,
    )


def test_check_state_dir_refuses_a_directory_the_daemon_user_cannot_write(
    shared_dir: Path,
) -> None:
    """Run as an unprivileged uid: root passes any mode bits, so it cannot show this itself."""
    uid = 65534 if os.geteuid() == 0 else None  # nobody
    read_only = shared_dir / "state"
    read_only.mkdir(mode=0o555)
    read_only.chmod(0o555)
    for create in (False, True):
        result = _check_as(uid, read_only, create)
        assert result.returncode == 2, result.stdout + result.stderr
        assert str(read_only) in result.stdout and "not writable" in result.stdout
    below = _check_as(uid, read_only / "sub", create=False)
    assert below.returncode == 2 and "not writable" in below.stdout
    read_only.chmod(0o777)
    writable = _check_as(uid, read_only, create=True)
    assert writable.returncode == 0 and writable.stdout.strip() == "ok", writable.stderr
    assert list(read_only.iterdir()) == []
