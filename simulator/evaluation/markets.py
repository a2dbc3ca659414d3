"""The shared real series as markets: traded prices paired with their day-ahead prices.

Real-time series are paired with their day-ahead twins (PJM-RTO 2016; ComEd real-time 2024
with PJM's COMED-zone day-ahead 2024). Day-ahead-priced series are their own day-ahead prices.
Read from `../shared/data/comed` (or RTP_BATTERY_DATA_DIR); never copied into the repo.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from controller.core.market import Market, Period
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import format_iso_utc
from controller.errors import PriceSeriesTooShortError
from controller.price_files import load_day_ahead_file, load_price_file
from simulator.shared_data import shared_data_dir

__all__ = ["available", "day_ahead_for", "load_market", "period"]


@dataclass(frozen=True)
class MarketFiles:
    """File names (under comed/) of a traded series and its day-ahead series."""

    prices: str
    day_ahead: str | None  # None: the traded series is itself day-ahead


MARKETS: dict[str, MarketFiles] = {
    "pjm_rt_2016": MarketFiles("pjm_rto_rt_hourly_2016.csv", "pjm_rto_dayahead_hourly_2016.csv"),
    "comed_rt_2024": MarketFiles(
        "comed_rt_hourly_2024_may_jul.csv", "pjm_comed_dayahead_hourly_2024_jun_jul.csv"
    ),
    "pjm_da_2016": MarketFiles("pjm_rto_dayahead_hourly_2016.csv", None),
    "pjm_da_2017": MarketFiles("pjm_rto_dayahead_hourly_2017.csv", None),
    "comed_da_2019": MarketFiles("comed_dayahead_hourly_2019.csv", None),
    "comed_da_2025": MarketFiles("pjm_comed_dayahead_hourly_2025_jun_sep.csv", None),
}
HISTORY_HOURS = 48
"""Hours of history before a period's first decision (every profile observes 48 prices)."""
SAME_SERIES = "same"
"""`--day-ahead same`: the traded series is itself day-ahead-priced."""


def day_ahead_for(series: HourlyPriceSeries, path: Path | str) -> HourlyPriceSeries:
    """The day-ahead series a `--day-ahead` argument names (`same`: the series itself)."""
    return series if str(path) == SAME_SERIES else load_day_ahead_file(path)


def available() -> bool:
    """True when the shared data directory holds every market's files."""
    folder = shared_data_dir() / "comed"
    names = {f.prices for f in MARKETS.values()} | {
        f.day_ahead for f in MARKETS.values() if f.day_ahead
    }
    return all((folder / name).is_file() for name in names)


def load_market(name: str) -> Market:
    """Load one market by name."""
    files = MARKETS[name]
    folder = shared_data_dir() / "comed"
    prices = load_price_file(folder / files.prices)
    day_ahead = load_price_file(folder / files.day_ahead) if files.day_ahead else prices
    return Market(prices, day_ahead, name)


def index_at(market: Market, iso_utc: str) -> int:
    """Hour index of a UTC date/time such as "2016-09-01T05:00" (clamped to the series)."""
    instant = int(datetime.fromisoformat(iso_utc).replace(tzinfo=UTC).timestamp())
    offset = (instant - market.prices.start_utc) // 3600
    return max(0, min(len(market.prices), offset))


def period(market: Market, start_iso_utc: str | None, end_iso_utc: str | None) -> Period:
    """Period of a market between two UTC instants (None = the series' first usable hour/end).

    The first usable hour has 48 hours of history and, for real-time markets, a day-ahead price.
    No usable hour is a PriceSeriesTooShortError naming the file and both ends, not Period's
    bare "bad period".
    """
    prices = market.prices
    first = HISTORY_HOURS
    if market.day_ahead is not None and market.day_ahead is not prices:
        first = max(first, (market.day_ahead.start_utc - prices.start_utc) // 3600)
    last = len(prices)
    if market.day_ahead is not None:
        last = min(last, (market.day_ahead.end_utc - prices.start_utc) // 3600)
    if start_iso_utc is not None:
        first = max(first, index_at(market, start_iso_utc))
    if end_iso_utc is not None:
        last = min(last, index_at(market, end_iso_utc))
    label = f"{market.name}[{start_iso_utc or ''}:{end_iso_utc or ''}]"
    if last <= first:
        separate = market.day_ahead is not None and market.day_ahead is not prices
        day_ahead = (
            f", day-ahead prices {format_iso_utc(market.day_ahead.start_utc)} … "
            f"{format_iso_utc(market.day_ahead.end_utc)}"
            if separate and market.day_ahead is not None
            else ""
        )
        raise PriceSeriesTooShortError(
            prices.source or "<prices>",
            max(0, last - first),
            1,
            f"no hour to decide in {label}: {len(prices)} hours of prices "
            f"({format_iso_utc(prices.start_utc)} … {format_iso_utc(prices.end_utc)}"
            f"{day_ahead}); a period starts after {HISTORY_HOURS} hours of history"
            f"{' and needs day-ahead prices for its hours' if separate else ''}; fetch a longer "
            "range or widen the period",
        )
    return Period(market, first, last, label)
