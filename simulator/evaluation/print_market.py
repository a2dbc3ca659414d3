"""ComEd's real 5-minute prints of Jun–Jul 2024 with PJM's COMED-zone day-ahead prices, and
their time-ordered splits: the one market the intra-hour benchmarks (benchmarks/intra_hour.py,
benchmarks/cadence.py) score on, read from the shared data by the product's own parser.

- train: Jun 1–20 (what agents learn on and what fitted rules are fitted on);
- validation: Jun 21–30 (checkpoints and the choice among ideas; never the test);
- test: Jul 1–15 and Jul 16–31, each scored once per idea.

Decisions see 48 hours of history before each period (the market starts 48 h before Jun 1).
"""

from __future__ import annotations

from datetime import UTC, datetime

from controller.adapters.comed.feed import parse_raw_export
from controller.core.intra_hour import IntraHourMarket
from controller.core.print_series import PrintSeries
from controller.core.timestamps import HOUR_S
from controller.price_files import load_price_file
from simulator.shared_data import shared_data_dir

__all__ = ["load_market", "periods"]


def _utc(day: str) -> int:
    """Chicago midnight of a day in June/July 2024 (CDT, UTC-5)."""
    return int(datetime.fromisoformat(f"{day}T05:00:00").replace(tzinfo=UTC).timestamp())


def load_market() -> IntraHourMarket:
    """Jun–Jul 2024 prints with day-ahead prices, from 48 hours before Jun 1 (Chicago)."""
    comed = shared_data_dir() / "comed"
    parsed = parse_raw_export((comed / "raw" / "comed_5minute_2024_may_jul.txt").read_text())
    prints = PrintSeries.from_points(parsed.points, name="comed_5min_2024")
    day_ahead = load_price_file(comed / "pjm_comed_dayahead_hourly_2024_jun_jul.csv")
    start = _utc("2024-06-01") - 48 * HOUR_S
    return IntraHourMarket.from_prints(
        prints.hours_between(start, _utc("2024-08-01")), day_ahead, "comed_5min_2024"
    )


def periods(market: IntraHourMarket) -> dict[str, tuple[int, int]]:
    """Hour ranges of the splits."""

    def hour(day: str) -> int:
        return (_utc(day) - market.start_utc) // HOUR_S

    return {
        "train Jun 1–20": (hour("2024-06-01"), hour("2024-06-21")),
        "validation Jun 21–30": (hour("2024-06-21"), hour("2024-07-01")),
        "test Jul 1–15": (hour("2024-07-01"), hour("2024-07-16")),
        "test Jul 16–31": (hour("2024-07-16"), hour("2024-08-01")),
    }
