"""What `rtp-battery demo` replays: ComEd's recent prices, a price file, or a seeded series.

A 5-minute model (the bundled `da5-fit`) needs 5-minute prints: the ComEd download writes them
beside the hourly file, a 5-minute file (by its header) is read as such, and the synthetic
fallback is `synthetic_prints` (intra-hour spikes fitted on ComEd's real prints). An hourly
model replays hourly prices (twelve equal prints per hour) unless it is given a 5-minute file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from datetime import date, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.comed.archive import FetchOptions, fetch_day_ahead_to_csv, fetch_to_csv
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.timestamps import CHICAGO, HOUR_S
from controller.errors import PriceFeedError
from controller.price_files import is_print_file, load_price_file, load_print_file
from simulator.world.synthetic import synthetic_day_ahead, synthetic_prints, synthetic_series

if TYPE_CHECKING:
    from controller.cli.demo_run import DemoOptions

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


def _comed(options: DemoOptions, work: Path, slots: bool) -> DemoPrices:
    """The last `days` (+ history) from ComEd, through the real client and month cache."""
    hours = HISTORY_HOURS + options.days * 24
    today = datetime.now(CHICAGO).date()
    first = today - timedelta(days=options.days + 3)
    fetch = FetchOptions(
        start_day=first.isoformat(),
        end_day=(today - timedelta(days=1)).isoformat(),
        out_dir=work,
        base_url=options.comed_base_url,
        cache_dir=_cache_dir(),
        read_timeout_s=10,
        progress=options.progress,
    )
    path = fetch_to_csv(fetch)
    source = f"ComEd real-time prices, {first} to {today - timedelta(days=1)}"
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
    midnight = datetime.combine(date(2025, 6, 1), datetime.min.time(), tzinfo=CHICAGO)
    start = int(midnight.timestamp()) - HISTORY_HOURS * HOUR_S
    day_ahead = synthetic_day_ahead(start, hours)
    if slots:
        source = f"synthetic ComEd-like 5-minute prints (seed {options.seed})"
        return _from_prints(synthetic_prints(start, hours, seed=options.seed), day_ahead, source)
    source = f"synthetic ComEd-like prices (seed {options.seed})"
    return DemoPrices(synthetic_series(start, hours, seed=options.seed), day_ahead, source)


def _file(options: DemoOptions, slots: bool) -> DemoPrices:
    hours = HISTORY_HOURS + options.days * 24
    day_ahead = load_price_file(options.day_ahead) if options.day_ahead else None
    if is_print_file(options.prices):
        prints = load_print_file(options.prices).whole_hours()
        if day_ahead is None:
            raise ValueError(
                f"{options.prices} is a 5-minute file: pass --day-ahead FILE with the "
                "day-ahead prices of its hours"
            )
        start = prints.interval_end_utc(0) - 300
        end = min(start + hours * HOUR_S, prints.interval_end_utc(len(prints) - 1))
        return _from_prints(prints.hours_between(start, end), day_ahead, options.prices)
    if slots:
        raise ValueError(
            f"{options.prices} is an hourly file, but the model decides every 5-minute slot "
            "on ComEd's 5-minute prints: give a 5-minute file (`rtp-battery prices fetch` and "
            "`prices import` write one) or an hourly model (--model models/da-hourly)"
        )
    series = load_price_file(options.prices)
    series = series.slice_utc(None, series.hour_start_utc(min(len(series), hours)))
    return DemoPrices(series, day_ahead or series, options.prices)


def resolve_prices(options: DemoOptions, work: Path, slots: bool) -> DemoPrices:
    """The series to replay (48 hours of history + the days), its day-ahead prices, its
    source; `slots` (a 5-minute model) asks for 5-minute prints."""
    if options.prices.startswith("comed:"):
        try:
            return _comed(options, work, slots)
        except PriceFeedError as error:
            print(
                f"ComEd is unreachable or incomplete ({error}); using the seeded synthetic "
                "ComEd-like series instead (simulator/world/synthetic.py)."
            )
            options = replace(options, prices="synthetic")
    if options.prices == "synthetic":
        return _synthetic(options, slots)
    return _file(options, slots)
