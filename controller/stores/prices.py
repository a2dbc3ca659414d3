"""Price history in SQLite: 5-minute prints (deduplicated by instant) and hourly means.

Hourly prices are always derived from the stored prints by the core's `hourly_means`, so the
daemon, `prices fetch` and the replay average the same way; hours with all 12 prints are kept
in the `hourly` table so each tick only averages the newest hour. An hour counts only with at
least `min_prints` prints; incomplete hours are reported as None, never filled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from controller.core.prices import HourlyPrice
from controller.core.prints import PRINTS_PER_HOUR, IntervalStamp, PricePoint, hourly_means
from controller.core.timestamps import FIVE_MINUTES_S, HOUR_S
from controller.stores.sqlite import open_cache

__all__ = ["SCHEMA", "PriceStore", "StoreResult"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS prints (
    millis_utc INTEGER PRIMARY KEY,
    price_cents_per_kwh REAL NOT NULL,
    received_at_utc REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS hourly (
    hour_start_utc INTEGER NOT NULL,
    interval_stamp TEXT NOT NULL,
    price_cents_per_kwh REAL NOT NULL,
    n_intervals INTEGER NOT NULL,
    PRIMARY KEY (hour_start_utc, interval_stamp)
);
"""


@dataclass(frozen=True)
class StoreResult:
    """What adding a batch did."""

    added: int
    conflicts: int


class PriceStore:
    """`prices.sqlite3` under the state directory.

    A cache of the ComEd feed: a corrupt file is moved aside and started empty (see
    `open_cache`), since the daemon's backfill refetches what was lost.
    """

    def __init__(
        self, path: Path, interval_stamp: IntervalStamp = "end", min_prints: int = 10
    ) -> None:
        self._db = open_cache(path, SCHEMA)
        self.interval_stamp: IntervalStamp = interval_stamp
        self.min_prints = min_prints

    def add_prints(self, points: Sequence[PricePoint], received_at_utc: float) -> StoreResult:
        """Insert new prints; a known instant keeps its first price (a conflict is counted)."""
        if not points:
            return StoreResult(0, 0)
        stamps = [p.millis_utc for p in points]
        with self._db.transaction() as conn:
            known = dict(
                conn.execute(
                    "SELECT millis_utc, price_cents_per_kwh FROM prints WHERE millis_utc BETWEEN ? "
                    "AND ?",
                    (min(stamps), max(stamps)),
                ).fetchall()
            )
            new = [
                (p.millis_utc, p.price_cents_per_kwh, received_at_utc)
                for p in points
                if p.millis_utc not in known
            ]
            conn.executemany("INSERT INTO prints VALUES (?, ?, ?)", new)
        conflicts = sum(
            1
            for p in points
            if p.millis_utc in known and known[p.millis_utc] != p.price_cents_per_kwh
        )
        added = len(new)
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

    def hourly_window(
        self, end_utc: int, n_hours: int, settled_before_utc: int | None = None
    ) -> list[HourlyPrice | None]:
        """The `n_hours` hours before `end_utc`, oldest first; None where incomplete.

        An hour is complete with at least `min_prints` prints — or, once it has settled (it
        ended at or before `settled_before_utc`: the caller has polled the feed since and no
        late print is coming), with any print at all, at the mean of those it has, as PJM
        bills it. Without that, one feed outage (an hour of 6 prints) made every decision of
        the next 48 hours idle with `stale_prices`. Hours with all 12 prints are final: they
        are kept in the `hourly` table (per interval convention) and not recomputed; the
        others are averaged from the prints each time.
        """
        start_utc = end_utc - n_hours * HOUR_S
        final = {
            r["hour_start_utc"]: HourlyPrice(
                r["hour_start_utc"], r["price_cents_per_kwh"], r["n_intervals"]
            )
            for r in self._db.query(
                "SELECT * FROM hourly WHERE interval_stamp = ? AND hour_start_utc >= ? AND "
                "hour_start_utc < ?",
                (self.interval_stamp, start_utc, end_utc),
            )
        }
        hours = [start_utc + i * HOUR_S for i in range(n_hours)]
        missing = [h for h in hours if h not in final]
        fresh: dict[int, HourlyPrice] = {}
        for hour in missing:  # hour by hour: one gap 40 hours back must not re-read 40 hours
            prints = self.prints_between(hour, hour + HOUR_S)
            fresh.update((h.hour_start_utc, h) for h in hourly_means(prints, self.interval_stamp))
        newly_final = [h for h in fresh.values() if h.n_intervals == PRINTS_PER_HOUR]
        if newly_final:
            with self._db.transaction() as conn:
                conn.executemany(
                    "INSERT OR REPLACE INTO hourly VALUES (?, ?, ?, ?)",
                    [
                        (
                            h.hour_start_utc,
                            self.interval_stamp,
                            h.price_cents_per_kwh,
                            h.n_intervals,
                        )
                        for h in newly_final
                    ],
                )

        def complete(hour: int) -> HourlyPrice | None:
            price = final.get(hour) or fresh.get(hour)
            if price is None:
                return None
            settled = settled_before_utc is not None and hour + HOUR_S <= settled_before_utc
            needed = 1 if settled else self.min_prints
            return price if (price.n_intervals or 0) >= needed else None

        return [complete(h) for h in hours]

    def close(self) -> None:
        """Close the database."""
        self._db.close()
