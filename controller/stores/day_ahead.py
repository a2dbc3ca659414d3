"""Day-ahead prices in SQLite (`day_ahead.sqlite3` under the state directory).

One row per UTC hour; the first price stored for an hour wins (a re-published, different price
is counted as a conflict and logged by the caller, like the 5-minute prints). The window the
policy sees is cut by the publication rule of `controller.core.day_ahead`, so a price stored
early (a test, a manual import) can never reach a decision before it could have been known.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controller.core.day_ahead import chicago_day, day_ahead_window, local_day_bounds_utc
from controller.core.prices import HourlyPrice, HourlyPriceSeries
from controller.core.timestamps import HOUR_S
from controller.stores.prices import StoreResult
from controller.stores.sqlite import open_cache

__all__ = ["SCHEMA", "DayAheadStore"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS day_ahead (
    hour_start_utc INTEGER PRIMARY KEY,
    price_cents_per_kwh REAL NOT NULL,
    received_at_utc REAL NOT NULL
);
"""


class DayAheadStore:
    """Stored day-ahead prices and the published window for a decision.

    A cache like the price store: a corrupt file is moved aside and started empty (see
    `open_cache`); the day-ahead feed fetches the days again.
    """

    def __init__(self, path: Path) -> None:
        self._db = open_cache(path, SCHEMA)

    def add(self, prices: Sequence[HourlyPrice], received_at_utc: float) -> StoreResult:
        """Insert new hours; a known hour keeps its first price (a conflict is counted)."""
        if not prices:
            return StoreResult(0, 0)
        with self._db.transaction() as conn:
            hours = [p.hour_start_utc for p in prices]
            marks = ",".join("?" * len(hours))
            known = dict(
                conn.execute(
                    "SELECT hour_start_utc, price_cents_per_kwh FROM day_ahead "
                    f"WHERE hour_start_utc IN ({marks})",
                    hours,
                ).fetchall()
            )
            new = [p for p in prices if p.hour_start_utc not in known]
            conflicts = sum(
                1
                for p in prices
                if p.hour_start_utc in known and known[p.hour_start_utc] != p.price_cents_per_kwh
            )
            conn.executemany(
                "INSERT INTO day_ahead VALUES (?, ?, ?)",
                [(p.hour_start_utc, p.price_cents_per_kwh, received_at_utc) for p in new],
            )
        return StoreResult(len(new), conflicts)

    def has_day(self, moment_utc: int) -> bool:
        """True when every hour of the Chicago day containing `moment_utc` is stored."""
        start, end = local_day_bounds_utc(chicago_day(moment_utc))
        rows = self._db.query(
            "SELECT COUNT(*) AS n FROM day_ahead WHERE hour_start_utc >= ? AND hour_start_utc < ?",
            (start, end),
        )
        return int(rows[0]["n"]) == (end - start) // HOUR_S

    def window(self, decision_hour_utc: int, hours: int) -> NDArray[np.float64]:
        """Day-ahead prices of hours h … h+hours-1 as published by then; NaN = not known.

        The stored hours are read from h-1 on: `day_ahead_window` gives the repeated fall-back
        hour the previous hour's price, and that hour may be h itself.
        """
        return day_ahead_window(self.stored(decision_hour_utc, hours), decision_hour_utc, hours)

    def stored(self, decision_hour_utc: int, hours: int) -> HourlyPriceSeries:
        """The stored prices of hours h-1 … h+hours-1 as a series (NaN = not stored), before
        the publication rule: `day_ahead_window` on it gives `window`, which is how a
        5-minute decision reads them through an `IntraHourMarket`."""
        first_utc = decision_hour_utc - HOUR_S
        rows = self._db.query(
            "SELECT hour_start_utc, price_cents_per_kwh FROM day_ahead "
            "WHERE hour_start_utc >= ? AND hour_start_utc < ? ORDER BY hour_start_utc",
            (first_utc, decision_hour_utc + hours * HOUR_S),
        )
        prices = np.full(hours + 1, np.nan)
        for row in rows:
            prices[(int(row["hour_start_utc"]) - first_utc) // HOUR_S] = float(
                row["price_cents_per_kwh"]
            )
        return HourlyPriceSeries(first_utc, prices)

    def close(self) -> None:
        """Close the database."""
        self._db.close()
