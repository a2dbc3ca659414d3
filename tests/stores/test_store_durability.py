"""How hard each SQLite store commits: the ledger fsyncs decisions, the caches do not."""

from __future__ import annotations

from pathlib import Path

from controller.stores.day_ahead import DayAheadStore
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore
from controller.stores.sqlite import Database

FULL, NORMAL = 2, 1


def _synchronous(db: Database) -> int:
    return int(db.query("PRAGMA synchronous")[0][0])


def test_the_ledger_is_full_and_the_caches_are_normal(tmp_path: Path) -> None:
    ledger = Ledger(tmp_path / "ledger.sqlite3")
    prices = PriceStore(tmp_path / "prices.sqlite3")
    day_ahead = DayAheadStore(tmp_path / "day_ahead.sqlite3")
    assert _synchronous(ledger._db) == FULL
    assert _synchronous(prices._db) == NORMAL
    assert _synchronous(day_ahead._db) == NORMAL
    for db in (ledger._db, prices._db, day_ahead._db):
        assert db.query("PRAGMA journal_mode")[0][0] == "wal"


def test_a_relaxed_transaction_commits_and_restores_full(tmp_path: Path) -> None:
    db = Database(tmp_path / "x.sqlite3", "CREATE TABLE IF NOT EXISTS t (v INTEGER);")
    with db.transaction(durable=False) as conn:
        assert int(conn.execute("PRAGMA synchronous").fetchone()[0]) == NORMAL
        conn.execute("INSERT INTO t VALUES (1)")
    assert _synchronous(db) == FULL
    try:
        with db.transaction(durable=False) as conn:
            conn.execute("INSERT INTO t VALUES (2)")
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert _synchronous(db) == FULL
    assert [r[0] for r in db.query("SELECT v FROM t")] == [1]
    db.close()
    reopened = Database(tmp_path / "x.sqlite3", "CREATE TABLE IF NOT EXISTS t (v INTEGER);")
    assert [r[0] for r in reopened.query("SELECT v FROM t")] == [1]


def test_the_daemon_fsyncs_its_ledger_on_the_system_clock_only(tmp_path: Path) -> None:
    """A house's daemon (`clock = "system"`) keeps decisions across a power cut; a replay's
    (`clock = "mqtt"`) keeps them across a kill (WAL) without an fsync per decision."""
    from controller.daemon import build
    from controller.settings import load_settings
    from simulator.shared_data import REPO_ROOT

    for clock, expected in (("system", FULL), ("mqtt", NORMAL)):
        settings = load_settings(
            None,
            state_dir=tmp_path / clock,
            clock=clock,
            policy={"model_dir": str(REPO_ROOT / "models" / "default")},
            metrics={"enabled": False},
        )
        parts = build(settings, with_bus=False)
        try:
            assert _synchronous(parts.ledger._db) == expected
        finally:
            parts.close()
