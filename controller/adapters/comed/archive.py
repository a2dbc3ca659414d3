"""`prices fetch` / `prices import`: ComEd history → 5-minute and hourly price CSVs.

`fetch` goes through a monthly cache; `import_raw_export` reads a saved raw export instead.
Both write the 5-minute file (`comed_5min_…csv`, every interval of the range, missing prints
explicit) beside the hourly one, whose means come from the core's `hourly_means`, as live.

Months are America/Chicago calendar months (ComEd's billing months). Each month is fetched in
chunks of local days, each chunk padded by an hour on both sides and filtered by UTC instant
(the only safe way through DST days). A month is cached (raw 5-minute prints, JSON) only once it
is complete and has ended, and only when every chunk succeeded, so the cache never holds a
partial month and a re-run downloads nothing. Raw prints are cached rather than hourly means so
the interval-stamp convention can be changed without downloading again.

Prices are written with `FETCH_PRICE_DECIMALS` = 6 decimals (rounded half-even, trailing zeros
dropped: `1.475`, not the float mean's `1.4749999999999999`), so the same prints always give the
same bytes and the file's sha256 (recorded in model manifests) is reproducible. 1e-6 ¢/kWh is
far below ComEd's 0.1 ¢ print resolution; the in-memory hourly means stay exact.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from datetime import date, datetime, timedelta
from pathlib import Path

from tqdm import tqdm

from controller.adapters.comed.client import ComedClient
from controller.adapters.comed.feed import FeedParse, parse_raw_export
from controller.adapters.comed.settings import COMED_API_URL, day_ahead_url_beside
from controller.core.day_ahead import chicago_day
from controller.core.prices import FETCH_PRICE_DECIMALS, HourlyPrice, HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.prints import (
    IntervalStamp,
    PricePoint,
    hour_of_print,
    hourly_means,
    merge_points,
)
from controller.core.timestamps import CHICAGO, FIVE_MINUTES_S, HOUR_S, format_iso_utc
from controller.errors import PriceFeedEmpty, PriceFeedMalformed, PriceFileError
from controller.price_files import atomic_write_text, save_price_file, save_print_file

__all__ = [
    "ComedArchive",
    "FetchOptions",
    "fetch_day_ahead_to_csv",
    "fetch_to_csv",
    "hourly_series",
    "import_raw_export",
]

CACHE_SCHEMA = 1


@dataclass
class FetchOptions:
    """Arguments of `rtp-battery prices fetch`."""

    start_day: str
    end_day: str
    out_dir: Path
    base_url: str = COMED_API_URL
    cache_dir: Path | None = None
    interval_stamp: IntervalStamp = "end"
    chunk_days: int = 7
    read_timeout_s: float = 30.0
    progress: bool = True
    now_utc: float = field(default_factory=time.time)
    client: ComedClient | None = None
    day_ahead_url: str | None = None
    """Day-ahead feed URL (default: beside `base_url`, as in the controller's settings)."""


def _local_midnight_utc(day: date) -> int:
    return int(datetime.combine(day, datetime.min.time(), tzinfo=CHICAGO).timestamp())


def _months(first: date, last: date) -> list[date]:
    months, month = [], first.replace(day=1)
    while month <= last:
        months.append(month)
        month = (month + timedelta(days=32)).replace(day=1)
    return months


def _next_month(month: date) -> date:
    return (month + timedelta(days=32)).replace(day=1)


def _cache_path(cache_dir: Path, month: date) -> Path:
    return cache_dir / f"comed_5min_{month:%Y-%m}.json"


def _read_cache(path: Path) -> list[PricePoint] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("schema") != CACHE_SCHEMA:
            return None
        return [PricePoint(int(m), float(p)) for m, p in data["prints"]]
    except (OSError, ValueError, KeyError, TypeError):
        return None  # missing or unreadable cache: fetch again


def _chunks(month: date, chunk_days: int, now_utc: float) -> list[tuple[date, date]]:
    """The month's chunks of local days that have begun by `now_utc` (the future is empty)."""
    chunks, day = [], month
    while day < _next_month(month) and _local_midnight_utc(day) < now_utc:
        chunk_end = min(day + timedelta(days=chunk_days), _next_month(month))
        chunks.append((day, chunk_end))
        day = chunk_end
    return chunks


def _fetch_month(
    client: ComedClient, month: date, options: FetchOptions, bar: tqdm
) -> list[PricePoint]:
    start_utc = _local_midnight_utc(month)
    end_utc = _local_midnight_utc(_next_month(month))
    batches = []
    for day, chunk_end in _chunks(month, options.chunk_days, options.now_utc):
        lo = datetime.fromtimestamp(_local_midnight_utc(day) - HOUR_S, tz=CHICAGO)
        hi_utc = min(_local_midnight_utc(chunk_end) + HOUR_S, options.now_utc)
        batches.append(client.five_minute_range(lo, datetime.fromtimestamp(hi_utc, tz=CHICAGO)))
        bar.update(1)
    merged = merge_points(batches)
    return [
        p for p in merged if start_utc <= hour_of_print(p.epoch_s, options.interval_stamp) < end_utc
    ]


@dataclass(frozen=True)
class FetchResult:
    """What `prices fetch` wrote: the hourly file, and the 5-minute one when there were prints."""

    hourly_path: Path
    hours: int
    five_minute_path: Path | None
    prints: int
    missing_prints: int


@dataclass(frozen=True)
class ComedArchive:
    """ComEd's history as files, the registry's `PriceArchive` (controller/app/ports.py) that
    `prices fetch` and `retrain` both use: where to download from is fixed here, which days
    and where to write them is each call's."""

    base_url: str = COMED_API_URL
    interval_stamp: IntervalStamp = "end"
    read_timeout_s: float = 30.0
    day_ahead_url: str | None = None
    """Default: beside `base_url`."""

    def prints_to_csv(
        self,
        start_day: str,
        end_day: str,
        out_dir: Path,
        *,
        cache_dir: Path | None = None,
        progress: bool = True,
        now_utc: float | None = None,
    ) -> FetchResult:
        """Local days start..end (inclusive) as the 5-minute and hourly CSVs (`fetch_files`)."""
        return fetch_files(self._options(start_day, end_day, out_dir, cache_dir, progress, now_utc))

    def day_ahead_to_csv(
        self,
        start_day: str,
        end_day: str,
        out_dir: Path,
        *,
        cache_dir: Path | None = None,
        progress: bool = True,
        now_utc: float | None = None,
    ) -> Path:
        """Those days' day-ahead prices as an hourly CSV (`fetch_day_ahead_to_csv`)."""
        options = self._options(start_day, end_day, out_dir, cache_dir, progress, now_utc)
        return fetch_day_ahead_to_csv(options)

    def _options(
        self,
        start_day: str,
        end_day: str,
        out_dir: Path,
        cache_dir: Path | None,
        progress: bool,
        now_utc: float | None,
    ) -> FetchOptions:
        return FetchOptions(
            start_day=start_day,
            end_day=end_day,
            out_dir=out_dir,
            base_url=self.base_url,
            cache_dir=cache_dir,
            interval_stamp=self.interval_stamp,
            read_timeout_s=self.read_timeout_s,
            progress=progress,
            now_utc=time.time() if now_utc is None else now_utc,
            day_ahead_url=self.day_ahead_url,
        )


def fetch_to_csv(options: FetchOptions) -> Path:
    """Fetch local days start..end (inclusive) and write the CSVs; returns the hourly one's
    path (`fetch_files` says what else it wrote)."""
    return fetch_files(options).hourly_path


def fetch_files(options: FetchOptions) -> FetchResult:
    """Fetch local days start..end (inclusive); write the 5-minute and the hourly CSV."""
    first, last = date.fromisoformat(options.start_day), date.fromisoformat(options.end_day)
    if last < first:
        raise ValueError(f"--end {last} is before --start {first}")
    range_start_utc = _local_midnight_utc(first)
    range_end_utc = _local_midnight_utc(last + timedelta(days=1))
    if range_end_utc > options.now_utc:
        raise ValueError(
            f"--end {last} has not ended yet in America/Chicago; the last full day "
            "you can fetch is yesterday"
        )
    cache_dir = options.cache_dir or options.out_dir / "cache"
    client = options.client or ComedClient(
        base_url=options.base_url, read_timeout_s=options.read_timeout_s
    )
    months = _months(first, last)
    cached = {m: _read_cache(_cache_path(cache_dir, m)) for m in months}
    todo = sum(
        len(_chunks(m, options.chunk_days, options.now_utc)) for m in months if cached[m] is None
    )
    points: list[PricePoint] = []
    with tqdm(total=todo, desc="prices fetch", unit="request", disable=not options.progress) as bar:
        for month in months:
            prints = cached[month]
            if prints is None:
                prints = _fetch_month(client, month, options, bar)
                if _local_midnight_utc(_next_month(month)) + HOUR_S <= options.now_utc:
                    payload = {
                        "schema": CACHE_SCHEMA,
                        "month": f"{month:%Y-%m}",
                        "prints": [[p.millis_utc, p.price_cents_per_kwh] for p in prints],
                    }
                    atomic_write_text(_cache_path(cache_dir, month), json.dumps(payload))
            points.extend(prints)
    series = hourly_series(points, range_start_utc, range_end_utc, options.interval_stamp)
    out = options.out_dir / f"comed_hourly_{first:%Y%m%d}_{last:%Y%m%d}.csv"
    five_minute_path, written = None, None
    if points:
        five_minute = PrintSeries.from_points(points, options.interval_stamp, name=out.stem)
        five_minute_path = options.out_dir / f"comed_5min_{first:%Y%m%d}_{last:%Y%m%d}.csv"
        written = five_minute.hours_between(range_start_utc, range_end_utc)
        save_print_file(five_minute_path, written)
    save_price_file(out, series, FETCH_PRICE_DECIMALS)
    missing = 0 if written is None else written.missing
    n_prints = 0 if written is None else len(written) - missing
    return FetchResult(out, len(series), five_minute_path, n_prints, missing)


@dataclass(frozen=True)
class ImportResult:
    """What `prices import --comed-raw` wrote and found."""

    five_minute_path: Path
    hourly_path: Path
    prints: int
    missing_prints: int
    implausible_prints: int
    hours: int
    hours_below_rule: int
    """Hours with fewer prints than `min_prints`: live, such an hour counts at the mean of its
    prints only once it has settled (the hourly cadence idles the hour after it)."""


def _read_raw_export(path: Path) -> FeedParse:
    """The export's prints; every problem is a PriceFileError naming the file."""
    try:
        parsed = parse_raw_export(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as error:
        raise PriceFileError(str(path), None, f"cannot be read ({error})") from None
    except PriceFeedMalformed as error:
        raise PriceFileError(
            str(path), None, f"not a ComEd raw export (millisUTC:price,…): {error}"
        ) from None
    if not parsed.points:
        raise PriceFileError(str(path), None, "the export holds no plausible prints")
    return parsed


def import_raw_export(
    raw_path: Path, out_dir: Path, interval_stamp: IntervalStamp = "end", min_prints: int = 10
) -> ImportResult:
    """ComEd's raw `millisUTC:price` export → a 5-minute and an hourly CSV in `out_dir`.

    The range is cut to whole hours (see `PrintSeries.whole_hours`); within it, a missing print
    is an explicit gap and an hour's mean is that of the prints it has, with their count (as
    ComEd and PJM average). Implausible prints are dropped, as the live feed drops them.
    """
    parsed = _read_raw_export(Path(raw_path))
    prints = PrintSeries.from_points(parsed.points, interval_stamp).whole_hours()
    end_utc = prints.interval_end_utc(len(prints) - 1)
    first_day = chicago_day(prints.first_end_utc - FIVE_MINUTES_S)
    last_day = chicago_day(end_utc - FIVE_MINUTES_S)
    stem = f"{first_day:%Y%m%d}_{last_day:%Y%m%d}"
    five_minute_path = out_dir / f"comed_5min_{stem}.csv"
    hourly_path = out_dir / f"comed_hourly_{stem}.csv"
    prints.name = five_minute_path.stem
    hourly = prints.hourly()
    save_print_file(five_minute_path, prints)
    save_price_file(hourly_path, hourly, FETCH_PRICE_DECIMALS)
    counts = list(hourly.n_intervals) if hourly.n_intervals is not None else []
    return ImportResult(
        five_minute_path,
        hourly_path,
        len(prints) - prints.missing,
        prints.missing,
        len(parsed.implausible),
        len(hourly),
        sum(1 for n in counts if n < min_prints),
    )


def hourly_series(
    points: list[PricePoint], start_utc: int, end_utc: int, interval_stamp: IntervalStamp
) -> HourlyPriceSeries:
    """Hourly means for hours in [start_utc, end_utc); hours without prints are explicit gaps."""
    by_hour = {h.hour_start_utc: h for h in hourly_means(points, interval_stamp)}
    rows = [
        by_hour.get(hour, HourlyPrice(hour, float("nan"), 0))
        for hour in range(start_utc, end_utc, HOUR_S)
    ]
    return HourlyPriceSeries.from_points(rows, name=f"comed_{format_iso_utc(start_utc)}")


def fetch_day_ahead_to_csv(options: FetchOptions) -> Path:
    """Fetch ComEd's day-ahead prices of local days start..end (inclusive) into a CSV.

    One `type=daynexttoday&date=…` request per Chicago day (see `ComedClient.day_ahead`). A day
    the feed answers with no prices is a `PriceFeedEmpty`: the CSV is written only when every
    day is there, so a day-ahead file never silently misses a day.
    """
    first, last = date.fromisoformat(options.start_day), date.fromisoformat(options.end_day)
    if last < first:
        raise ValueError(f"--end {last} is before --start {first}")
    client = options.client or ComedClient(
        base_url=options.base_url,
        day_ahead_url=options.day_ahead_url or day_ahead_url_beside(options.base_url),
        read_timeout_s=options.read_timeout_s,
    )
    days = [first + timedelta(days=k) for k in range((last - first).days + 1)]
    rows: list[HourlyPrice] = []
    for day in tqdm(days, desc="day-ahead fetch", unit="day", disable=not options.progress):
        prices = client.day_ahead(day, tomorrow=False)
        if not prices:
            raise PriceFeedEmpty("ComEd returned no day-ahead prices", day.isoformat())
        rows.extend(prices)
    series = HourlyPriceSeries.from_points(rows, name=f"comed_day_ahead_{first:%Y%m%d}")
    out = options.out_dir / f"comed_day_ahead_hourly_{first:%Y%m%d}_{last:%Y%m%d}.csv"
    save_price_file(out, series, FETCH_PRICE_DECIMALS)
    return out
