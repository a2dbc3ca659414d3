"""The home's metered 5-minute intervals in SQLite (`home_energy.sqlite3` under the state dir).

The battery reports its last intervals on every state (wire/messages.py `home_intervals`), so
the same interval arrives many times: the first value stored wins, and a different later one
is counted as a conflict (a meter does not rewrite the past; a battery that does is logged by
the caller). A decision reads the net load (load − PV) of the intervals right before its step,
back to the first gap: the forecast of a behind-the-meter policy (core/home_planners.py) then
sees exactly the contiguous history the offline rollout of the same days sees. A cache: a
corrupt file is moved aside and started empty (`open_cache`), and the history fills again.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controller.stores.prices import StoreResult
from controller.stores.sqlite import open_cache

__all__ = ["INTERVAL_S", "SCHEMA", "HomeEnergyStore", "MeteredInterval"]

INTERVAL_S = 300
SCHEMA = """
CREATE TABLE IF NOT EXISTS home_intervals (
    interval_end_utc INTEGER PRIMARY KEY,
    load_kwh REAL NOT NULL,
    pv_kwh REAL NOT NULL,
    received_at_utc REAL NOT NULL
);
"""
MeteredInterval = tuple[int, float, float]
"""(interval_end_utc, load_kwh, pv_kwh) of one 5-minute interval."""


class HomeEnergyStore:
    """Stored intervals and the contiguous net load before a step."""

    def __init__(self, path: Path) -> None:
        self._db = open_cache(path, SCHEMA)

    def add(self, intervals: Sequence[MeteredInterval], received_at_utc: float) -> StoreResult:
        """Insert new intervals; a known one keeps its first reading (a change is a conflict)."""
        if not intervals:
            return StoreResult(0, 0)
        ends = [end for end, _, _ in intervals]
        marks = ",".join("?" * len(ends))
        with self._db.transaction() as conn:
            known = {
                int(row[0]): (float(row[1]), float(row[2]))
                for row in conn.execute(
                    "SELECT interval_end_utc, load_kwh, pv_kwh FROM home_intervals "
                    f"WHERE interval_end_utc IN ({marks})",
                    ends,
                ).fetchall()
            }
            new = [i for i in intervals if i[0] not in known]
            conflicts = sum(
                1 for end, *reading in intervals if end in known and tuple(reading) != known[end]
            )
            conn.executemany(
                "INSERT INTO home_intervals VALUES (?, ?, ?, ?)",
                [(end, load, pv, received_at_utc) for end, load, pv in new],
            )
        return StoreResult(len(new), conflicts)

    def net_before(self, step_start_utc: int, max_steps: int) -> NDArray[np.float64]:
        """Net load of the intervals ending at `step_start_utc` and before, oldest first, back
        to the first missing one (at most `max_steps`)."""
        rows = self._db.query(
            "SELECT interval_end_utc, load_kwh - pv_kwh AS net FROM home_intervals "
            "WHERE interval_end_utc <= ? AND interval_end_utc > ? ORDER BY interval_end_utc DESC",
            (step_start_utc, step_start_utc - max_steps * INTERVAL_S),
        )
        run: list[float] = []
        expected = step_start_utc
        for row in rows:
            if int(row["interval_end_utc"]) != expected:
                break
            run.append(float(row["net"]))
            expected -= INTERVAL_S
        return np.array(run[::-1])

    def net_of(self, interval_end_utc: int) -> float | None:
        """Net load of one interval, or None when it has not been reported."""
        rows = self._db.query(
            "SELECT load_kwh - pv_kwh AS net FROM home_intervals WHERE interval_end_utc = ?",
            (interval_end_utc,),
        )
        return float(rows[0]["net"]) if rows else None

    def close(self) -> None:
        """Close the database."""
        self._db.close()
