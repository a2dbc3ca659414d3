"""What `rtp-battery demo` replays: ComEd's recent prices, a price file, or a seeded series.

A 5-minute model (the bundled `da5-fit`) needs 5-minute prints: the ComEd download writes them
beside the hourly file, a 5-minute file (by its header) is read as such, and the synthetic
fallback is `synthetic_prints` (intra-hour spikes fitted on ComEd's real prints). An hourly
model replays hourly prices (twelve equal prints per hour) unless it is given a 5-minute file.

A price file is replayed where it and its day-ahead prices both exist (the day-ahead file of a
5-minute file often covers fewer months): from `--start` (a Chicago day) or the first Chicago
midnight both cover, for `--days`; outside that overlap the demo refuses and names it
(`ReplayRangeError`), rather than replay days without day-ahead prices into idles.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from datetime import date, datetime, timedelta
from pathlib import Path

from controller.adapters.comed.archive import FetchOptions, fetch_day_ahead_to_csv, fetch_to_csv
from controller.adapters.comed.settings import COMED_API_URL
from controller.core.day_ahead import chicago_day, local_day_bounds_utc
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.timestamps import CHICAGO, HOUR_S, format_iso_utc
from controller.errors import PriceFeedError, ReplayRangeError
from controller.price_files import is_print_file, load_price_file, load_print_file
from simulator.shared_data import REPO_ROOT
from simulator.world.synthetic import synthetic_day_ahead, synthetic_prints, synthetic_series

__all__ = [
    "DEFAULT_MODEL",
    "HISTORY_HOURS",
    "Coverage",
    "DemoOptions",
    "DemoPrices",
    "replay_start_utc",
    "resolve_prices",
]

DEFAULT_MODEL = REPO_ROOT / "models" / "default"


@dataclass
class DemoOptions:
    """Arguments of `rtp-battery demo`."""

    prices: str = "comed:last-30d"
    days: int = 30
    broker: str | None = None
    summary: Path = Path("rtp-battery-demo/summary.json")
    plot: Path = Path("rtp-battery-demo/replay.png")
    model_dir: Path = DEFAULT_MODEL
    comed_base_url: str = COMED_API_URL
    seed: int = 0
    progress: bool = True
    day_ahead: str | None = None
    start: date | None = None
    """First Chicago day to decide (a FILE's or the synthetic series'); None: the first both
    the prices and the day-ahead prices cover."""


HISTORY_HOURS = 48


@dataclass(frozen=True)
class DemoPrices:
    """The series to replay, its day-ahead prices, and where they came from."""

    series: HourlyPriceSeries
    day_ahead: HourlyPriceSeries
    source: str
    prints: PrintSeries | None = None
    """The 5-minute prints to serve; `series` is then their hourly means."""


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rtp-battery" / "comed"


def _from_prints(prints: PrintSeries, day_ahead: HourlyPriceSeries, source: str) -> DemoPrices:
    series = prints.hourly()
    if series.gaps():
        raise PriceFeedError(f"{len(series.gaps())} hour(s) without a single print")
    return DemoPrices(series, day_ahead, source, prints)


def _comed_days(days: int) -> tuple[date, date]:
    """The Chicago days the demo fetches from ComEd: `days` decided days up to yesterday,
    plus three before them (the 48 hours of history, and a day of slack)."""
    today = datetime.now(CHICAGO).date()
    return today - timedelta(days=days + 3), today - timedelta(days=1)


def _comed(options: DemoOptions, work: Path, slots: bool) -> DemoPrices:
    """The last `days` (+ history) from ComEd, through the real client and month cache."""
    if options.start is not None:
        raise ValueError("--start picks the first day of a price FILE or synthetic series")
    hours = HISTORY_HOURS + options.days * 24
    first, last = _comed_days(options.days)
    fetch = FetchOptions(
        start_day=first.isoformat(),
        end_day=last.isoformat(),
        out_dir=work,
        base_url=options.comed_base_url,
        cache_dir=_cache_dir(),
        read_timeout_s=10,
        progress=options.progress,
    )
    path = fetch_to_csv(fetch)
    source = f"ComEd real-time prices, {last - timedelta(days=options.days - 1)} to {last}"
    day_ahead = load_price_file(fetch_day_ahead_to_csv(fetch))
    if slots:
        prints = load_print_file(path.with_name(path.name.replace("comed_hourly_", "comed_5min_")))
        end = prints.whole_hours().hourly().end_utc
        return _from_prints(prints.hours_between(end - hours * HOUR_S, end), day_ahead, source)
    series = load_price_file(path)
    if series.gaps():
        raise PriceFeedError(f"{len(series.gaps())} gap(s) in the downloaded prices")
    return DemoPrices(series.slice_utc(series.end_utc - hours * HOUR_S, None), day_ahead, source)


def _synthetic(options: DemoOptions, slots: bool) -> DemoPrices:
    hours = HISTORY_HOURS + options.days * 24
    start = local_day_bounds_utc(options.start or date(2025, 6, 1))[0] - HISTORY_HOURS * HOUR_S
    day_ahead = synthetic_day_ahead(start, hours)
    if slots:
        source = f"synthetic ComEd-like 5-minute prints (seed {options.seed})"
        return _from_prints(synthetic_prints(start, hours, seed=options.seed), day_ahead, source)
    source = f"synthetic ComEd-like prices (seed {options.seed})"
    return DemoPrices(synthetic_series(start, hours, seed=options.seed), day_ahead, source)


@dataclass(frozen=True)
class Coverage:
    """The hours a price file covers: its name and UTC [start, end)."""

    name: str
    start_utc: int
    end_utc: int

    def __str__(self) -> str:
        return f"{self.name} ({_span(self.start_utc, self.end_utc)})"


def _span(start_utc: int, end_utc: int) -> str:
    return f"{format_iso_utc(start_utc)} … {format_iso_utc(end_utc)}"


def replay_start_utc(
    prices: Coverage, day_ahead: Coverage, days: int, start_day: date | None = None
) -> int:
    """The first decided hour of a `days`-long replay where both series exist.

    A decided hour needs the 48 hours of prints before it and its day-ahead prices, so the
    decided hours both cover run from max(prices start + 48 h, day-ahead start) to the earlier
    end. The replay starts at the Chicago midnight of `start_day`, or at the first midnight in
    that overlap; a Chicago day keeps `--start` and the plot's days in the owner's calendar.
    """
    lo = max(prices.start_utc + HISTORY_HOURS * HOUR_S, day_ahead.start_utc)
    hi = min(prices.end_utc, day_ahead.end_utc)
    overlap = (lo, hi) if lo < hi else None
    first_day = _first_midnight_day(lo)
    latest_start_utc = hi - days * 24 * HOUR_S
    last_day = chicago_day(latest_start_utc)
    covered = f"the prices {prices} and the day-ahead prices {day_ahead}"
    if overlap is None or local_day_bounds_utc(first_day)[0] > latest_start_utc:
        shared = f"{(hi - lo) / 86_400:.1f} days ({_span(lo, hi)})" if overlap else "no hours"
        raise ReplayRangeError(
            f"{covered} share {shared} to decide after {HISTORY_HOURS} hours of history, fewer "
            f"than --days {days}: give day-ahead prices of the same days, or fewer --days",
            overlap,
        )
    day = start_day or first_day
    if not first_day <= day <= last_day:
        raise ReplayRangeError(
            f"--start {day} is outside the days both {covered} cover: with --days {days} "
            f"the first day (America/Chicago) can be {first_day} … {last_day}",
            overlap,
        )
    return local_day_bounds_utc(day)[0]


def _first_midnight_day(moment_utc: int) -> date:
    """The Chicago day whose midnight is the first at or after `moment_utc`."""
    day = chicago_day(moment_utc)
    return day if local_day_bounds_utc(day)[0] >= moment_utc else day + timedelta(days=1)


def _days_label(name: str, start_utc: int, days: int) -> str:
    """`name, FIRST to LAST` (Chicago days decided), for the summary and the plot's title."""
    first = chicago_day(start_utc)
    return f"{name}, {first} to {first + timedelta(days=days - 1)}"


def _file(options: DemoOptions, slots: bool) -> DemoPrices:
    day_ahead = load_price_file(options.day_ahead) if options.day_ahead else None
    da_name = options.day_ahead or options.prices
    if is_print_file(options.prices):
        prints = load_print_file(options.prices).whole_hours()
        if day_ahead is None:
            raise ValueError(
                f"{options.prices} is a 5-minute file: pass --day-ahead FILE with the "
                "day-ahead prices of its hours"
            )
        ends = (prints.interval_end_utc(0) - 300, prints.interval_end_utc(len(prints) - 1))
        start = _replay_start(options, ends, day_ahead, da_name)
        end = start + options.days * 24 * HOUR_S
        window = prints.hours_between(start - HISTORY_HOURS * HOUR_S, end)
        return _from_prints(window, day_ahead, _days_label(options.prices, start, options.days))
    if slots:
        raise ValueError(
            f"{options.prices} is an hourly file, but the model decides every 5-minute slot "
            "on ComEd's 5-minute prints: give a 5-minute file (`rtp-battery prices fetch` and "
            "`prices import` write one) or an hourly model (--model models/da-hourly)"
        )
    series = load_price_file(options.prices)
    day_ahead = day_ahead or series
    start = _replay_start(options, (series.start_utc, series.end_utc), day_ahead, da_name)
    end = start + options.days * 24 * HOUR_S
    series = series.slice_utc(start - HISTORY_HOURS * HOUR_S, end)
    return DemoPrices(series, day_ahead, _days_label(options.prices, start, options.days))


def _replay_start(
    options: DemoOptions, ends: tuple[int, int], day_ahead: HourlyPriceSeries, da_name: str
) -> int:
    return replay_start_utc(
        Coverage(options.prices, *ends),
        Coverage(da_name, day_ahead.start_utc, day_ahead.end_utc),
        options.days,
        options.start,
    )


def resolve_prices(options: DemoOptions, work: Path, slots: bool) -> DemoPrices:
    """The series to replay (48 hours of history + the days), its day-ahead prices, its
    source; `slots` (a 5-minute model) asks for 5-minute prints."""
    if options.prices.startswith("comed:"):
        try:
            return _comed(options, work, slots)
        except PriceFeedError as error:
            first, last = _comed_days(options.days)
            print(
                f"ComEd is unreachable or incomplete for {first} to {last} (America/Chicago): "
                f"{_without_range(error)}; using the seeded synthetic ComEd-like series "
                "instead (simulator/world/synthetic.py)."
            )
            options = replace(options, prices="synthetic")
    if options.prices == "synthetic":
        return _synthetic(options, slots)
    return _file(options, slots)


def _without_range(error: PriceFeedError) -> str:
    """The error's text without the range of the one request that failed: the archive fetches
    a month in chunks, so that range is a chunk's (often days before the demo's), not what the
    demo asked for, which the fallback message names itself."""
    suffix = f" (range {error.requested_range})"
    text = str(error)
    return text.removesuffix(suffix) if error.requested_range else text
