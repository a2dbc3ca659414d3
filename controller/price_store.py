"""Price history in SQLite: 5-minute prints (deduplicated by instant) and hourly means.

Hourly prices are always derived from the stored prints by the core's `hourly_means`, so the
daemon, `prices fetch` and the replay average the same way. An hour counts only with at least
`min_prints` prints; incomplete hours are reported as None, never filled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from controller.core.comed_feed import IntervalStamp, PricePoint, hour_of_print, hourly_means
from controller.core.prices import HourlyPrice
from controller.core.timestamps import FIVE_MINUTES_S, HOUR_S
from controller.sqlite_db import Database

SCHEMA = """
CREATE TABLE IF NOT EXISTS prints (
    millis_utc INTEGER PRIMARY KEY,
    price_cents_per_kwh REAL NOT NULL,
    received_at_utc REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS hourly (
    hour_start_utc INTEGER PRIMARY KEY,
    price_cents_per_kwh REAL NOT NULL,
    n_intervals INTEGER NOT NULL
);
"""


@dataclass(frozen=True)
class StoreResult:
    """What adding a batch did."""

    added: int
    conflicts: int


class PriceStore:
    """`prices.sqlite3` under the state directory."""

    def __init__(
        self, path: Path, interval_stamp: IntervalStamp = "end", min_prints: int = 10
    ) -> None:
        self._db = Database(path, SCHEMA)
        self.interval_stamp: IntervalStamp = interval_stamp
        self.min_prints = min_prints

    def add_prints(self, points: Sequence[PricePoint], received_at_utc: float) -> StoreResult:
        """Insert new prints; a known instant keeps its first price (a conflict is counted)."""
        added = conflicts = 0
        with self._db.transaction() as conn:
            for point in points:
                row = conn.execute(
                    "SELECT price_cents_per_kwh FROM prints WHERE millis_utc = ?",
                    (point.millis_utc,),
                ).fetchone()
                if row is None:
                    conn.execute(
                        "INSERT INTO prints VALUES (?, ?, ?)",
                        (point.millis_utc, point.price_cents_per_kwh, received_at_utc),
                    )
                    added += 1
                elif row[0] != point.price_cents_per_kwh:
                    conflicts += 1
        return StoreResult(added, conflicts)

    def newest_print_utc(self) -> float | None:
        """Stamp of the newest stored print, epoch seconds."""
        rows = self._db.query("SELECT MAX(millis_utc) AS m FROM prints")
        return None if rows[0]["m"] is None else rows[0]["m"] / 1000

    def prints_between(self, start_utc: int, end_utc: int) -> list[PricePoint]:
        """Prints belonging to hours in [start_utc, end_utc)."""
        lo_ms = (start_utc if self.interval_stamp == "start" else start_utc + FIVE_MINUTES_S) * 1000
        hi_ms = (end_utc if self.interval_stamp == "end" else end_utc - FIVE_MINUTES_S) * 1000
        rows = self._db.query(
            "SELECT millis_utc, price_cents_per_kwh FROM prints WHERE "
            "millis_utc BETWEEN ? AND ? ORDER BY millis_utc",
            (lo_ms, hi_ms),
        )
        return [PricePoint(r["millis_utc"], r["price_cents_per_kwh"]) for r in rows]

    def hourly_window(self, end_utc: int, n_hours: int) -> list[HourlyPrice | None]:
        """The `n_hours` hours before `end_utc`, oldest first; None where incomplete.

        Complete hours are also written to the `hourly` table for inspection.
        """
        start_utc = end_utc - n_hours * HOUR_S
        means = {
            h.hour_start_utc: h
            for h in hourly_means(self.prints_between(start_utc, end_utc), self.interval_stamp)
            if (h.n_intervals or 0) >= self.min_prints
        }
        window = [means.get(start_utc + i * HOUR_S) for i in range(n_hours)]
        with self._db.transaction() as conn:
            conn.executemany(
                "INSERT OR REPLACE INTO hourly VALUES (?, ?, ?)",
                [
                    (h.hour_start_utc, h.price_cents_per_kwh, h.n_intervals)
                    for h in window
                    if h is not None
                ],
            )
        return window

    def hour_of(self, point: PricePoint) -> int:
        """The hour a print belongs to under this store's convention."""
        return hour_of_print(point.epoch_s, self.interval_stamp)

    def close(self) -> None:
        """Close the database."""
        self._db.close()
