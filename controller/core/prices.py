"""Hourly price series with UTC hour starts and explicit gaps, and their CSV form.

CSV format (DESIGN.md §3): header `hour_start_utc,price_cents_per_kwh[,n_intervals]`, ISO 8601
UTC with `Z`, one row per hour, ascending. A gap is a row with an empty price: it is kept as
NaN in memory and reported by `gaps()`, never filled. A literal NaN or a missing row is an
error, because it cannot be told apart from a bug upstream.

Reading and writing take/return text so this module stays pure; callers own the files.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.timestamps import HOUR_S, format_iso_utc, parse_iso_utc
from controller.errors import PriceFileError, PriceGapError

CSV_HEADER = ("hour_start_utc", "price_cents_per_kwh")
CSV_HEADER_WITH_COUNTS = (*CSV_HEADER, "n_intervals")
PRICE_LIMIT_CENTS_PER_KWH = 10_000.0  # far beyond ComEd's 370 ¢ cap: anything above is corrupt


@dataclass(frozen=True)
class HourlyPrice:
    """One hour's price: the mean of its 5-minute prints, known once the hour has ended."""

    hour_start_utc: int
    price_cents_per_kwh: float  # NaN = gap
    n_intervals: int | None = None


class HourlyPriceSeries:
    """Contiguous hours (one per UTC hour, ascending) with NaN marking explicit gaps."""

    def __init__(
        self,
        start_utc: int,
        price_cents_per_kwh: Sequence[float] | NDArray[np.float64],
        n_intervals: Sequence[int] | NDArray[np.int64] | None = None,
        name: str = "",
    ) -> None:
        if start_utc % HOUR_S:
            raise ValueError(f"series start {format_iso_utc(start_utc)} is not on a UTC hour")
        prices = np.asarray(price_cents_per_kwh, dtype=np.float64).copy()
        if prices.ndim != 1:
            raise ValueError("prices must be one-dimensional")
        if np.isinf(prices).any():
            raise ValueError("prices contain infinity")
        self.start_utc = int(start_utc)
        self.prices_cents_per_kwh: NDArray[np.float64] = prices
        self.prices_cents_per_kwh.flags.writeable = False
        self.n_intervals: NDArray[np.int64] | None = None
        if n_intervals is not None:
            counts = np.asarray(n_intervals, dtype=np.int64).copy()
            if counts.shape != prices.shape:
                raise ValueError("n_intervals must have one entry per hour")
            counts.flags.writeable = False
            self.n_intervals = counts
        self.name = name

    def __len__(self) -> int:
        return int(self.prices_cents_per_kwh.shape[0])

    @property
    def end_utc(self) -> int:
        """Exclusive end: the start of the hour after the last one."""
        return self.start_utc + len(self) * HOUR_S

    def hour_start_utc(self, index: int) -> int:
        """UTC start of the hour at `index`."""
        return self.start_utc + index * HOUR_S

    def index_of(self, hour_start_utc: int) -> int:
        """Index of the hour starting at `hour_start_utc` (KeyError if outside)."""
        offset = hour_start_utc - self.start_utc
        if offset % HOUR_S or not 0 <= offset // HOUR_S < len(self):
            raise KeyError(format_iso_utc(hour_start_utc))
        return offset // HOUR_S

    def gaps(self) -> list[tuple[int, int]]:
        """Runs of missing hours as (first_hour_start_utc, n_hours)."""
        missing = np.isnan(self.prices_cents_per_kwh)
        runs: list[tuple[int, int]] = []
        index = 0
        while index < len(self):
            if missing[index]:
                run_end = index
                while run_end < len(self) and missing[run_end]:
                    run_end += 1
                runs.append((self.hour_start_utc(index), run_end - index))
                index = run_end
            else:
                index += 1
        return runs

    def require_no_gaps(self) -> None:
        """Raise PriceGapError describing the first gaps; training and evaluation need this."""
        runs = self.gaps()
        if runs:
            shown = ", ".join(f"{format_iso_utc(start)} ({n} h)" for start, n in runs[:3])
            raise PriceGapError(
                f"price series {self.name or ''} has {len(runs)} gap(s): {shown}; "
                "fetch the missing hours or cut the series with --start/--end"
            )

    def slice_utc(self, start_utc: int | None, end_utc: int | None) -> HourlyPriceSeries:
        """Hours with start in [start_utc, end_utc), clamped to the series."""
        first = 0 if start_utc is None else max(0, -(-(start_utc - self.start_utc) // HOUR_S))
        last = (
            len(self)
            if end_utc is None
            else min(len(self), -(-(end_utc - self.start_utc) // HOUR_S))
        )
        last = max(first, last)
        counts = None if self.n_intervals is None else self.n_intervals[first:last]
        return HourlyPriceSeries(
            self.hour_start_utc(first),
            self.prices_cents_per_kwh[first:last],
            counts,
            name=self.name,
        )

    def points(self) -> Iterable[HourlyPrice]:
        """Iterate as HourlyPrice records."""
        for index in range(len(self)):
            count = None if self.n_intervals is None else int(self.n_intervals[index])
            yield HourlyPrice(
                self.hour_start_utc(index), float(self.prices_cents_per_kwh[index]), count
            )

    @classmethod
    def from_points(cls, points: Sequence[HourlyPrice], name: str = "") -> HourlyPriceSeries:
        """Build from ordered hourly records, inserting NaN rows for missing hours."""
        if not points:
            raise ValueError("no hourly prices")
        start = points[0].hour_start_utc
        n_hours = (points[-1].hour_start_utc - start) // HOUR_S + 1
        prices = np.full(n_hours, np.nan)
        counts = np.zeros(n_hours, dtype=np.int64)
        previous = start - HOUR_S
        for point in points:
            if point.hour_start_utc <= previous:
                raise ValueError("hourly prices must be strictly ascending")
            previous = point.hour_start_utc
            index = (point.hour_start_utc - start) // HOUR_S
            prices[index] = point.price_cents_per_kwh
            counts[index] = point.n_intervals or 0
        with_counts = any(p.n_intervals is not None for p in points)
        return cls(start, prices, counts if with_counts else None, name=name)


def _parse_row(row: list[str], path: str, line: int, width: int) -> tuple[int, float, int | None]:
    if len(row) != width:
        raise PriceFileError(path, line, f"expected {width} fields, found {len(row)}: {row!r}")
    try:
        hour = parse_iso_utc(row[0])
    except ValueError as error:
        raise PriceFileError(path, line, f"bad hour_start_utc {row[0]!r}: {error}") from None
    if hour % HOUR_S:
        raise PriceFileError(path, line, f"hour_start_utc {row[0]!r} is not on the hour")
    text = row[1].strip()
    if text == "":
        price = math.nan  # explicit gap
    else:
        try:
            price = float(text)
        except ValueError:
            raise PriceFileError(path, line, f"price {text!r} is not a number") from None
        if not math.isfinite(price):
            raise PriceFileError(
                path,
                line,
                f"price {text!r} is not finite; leave the field empty to mark a missing hour",
            )
        if abs(price) > PRICE_LIMIT_CENTS_PER_KWH:
            raise PriceFileError(path, line, f"price {price} ¢/kWh is implausible (cents expected)")
    count: int | None = None
    if width == 3:
        try:
            count = int(row[2])
        except ValueError:
            raise PriceFileError(path, line, f"n_intervals {row[2]!r} is not an integer") from None
        if not 0 <= count <= 12:
            raise PriceFileError(path, line, f"n_intervals {count} outside 0..12")
    return hour, price, count


def parse_price_csv(text: str, path: str = "<prices>") -> HourlyPriceSeries:
    """Parse the price CSV; every problem is a PriceFileError naming file and line."""
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as error:
        raise PriceFileError(path, None, f"not a readable CSV: {error}") from None
    if not rows:
        raise PriceFileError(
            path, None, f"file is empty; expected header {','.join(CSV_HEADER)}[,n_intervals]"
        )
    header = tuple(field.strip() for field in rows[0])
    if header not in (CSV_HEADER, CSV_HEADER_WITH_COUNTS):
        raise PriceFileError(
            path, 1, f"header {','.join(header)!r} is not {','.join(CSV_HEADER)}[,n_intervals]"
        )
    width = len(header)
    hours: list[int] = []
    prices: list[float] = []
    counts: list[int] = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        hour, price, count = _parse_row(row, path, line, width)
        if hours:
            if hour == hours[-1]:
                raise PriceFileError(path, line, f"duplicate hour {row[0]}")
            if hour < hours[-1]:
                raise PriceFileError(
                    path, line, f"hour {row[0]} is before the previous row; rows must be ascending"
                )
            if hour != hours[-1] + HOUR_S:
                raise PriceFileError(
                    path,
                    line,
                    f"hours missing before {row[0]}; write missing "
                    "hours as rows with an empty price",
                )
        hours.append(hour)
        prices.append(price)
        counts.append(0 if count is None else count)
    if not hours:
        raise PriceFileError(path, None, "no price rows after the header")
    name = path.rsplit("/", 1)[-1].removesuffix(".csv")
    return HourlyPriceSeries(hours[0], prices, counts if width == 3 else None, name=name)


def format_price_csv(series: HourlyPriceSeries) -> str:
    """Render the series in the CSV format; gaps become empty price fields."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    with_counts = series.n_intervals is not None
    writer.writerow(CSV_HEADER_WITH_COUNTS if with_counts else CSV_HEADER)
    for point in series.points():
        price = "" if math.isnan(point.price_cents_per_kwh) else repr(point.price_cents_per_kwh)
        row = [format_iso_utc(point.hour_start_utc), price]
        if with_counts:
            row.append(str(point.n_intervals))
        writer.writerow(row)
    return out.getvalue()
