"""Hourly price series with UTC hour starts and explicit gaps, and their CSV form.

CSV format (docs/ARCHITECTURE.md): header `hour_start_utc,price_cents_per_kwh[,n_intervals]`, ISO
8601 UTC with `Z`, one row per hour, ascending. A gap is a row with an empty price: it is kept as
NaN in memory and reported by `gaps()`, never filled. A literal NaN or a missing row is an error,
because it cannot be told apart from a bug upstream. Rows out of order are reported as "not
ascending" at the first row that goes back in time, even when a missing hour comes first: a swapped
pair first looks like a gap, and "write the missing hours" would be the wrong advice. A leading
UTF-8 byte-order mark (Excel and Windows editors write one) is ignored.

`format_price_csv` writes each price as the shortest text that reads back as the same float
unless given `decimals`; `prices fetch` writes `FETCH_PRICE_DECIMALS` (6) decimals,
rounded half-even, no trailing zeros — see `format_price_cents`.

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

from controller.core.errors import PriceFileError, PriceGapError, PriceSeriesTooShortError
from controller.core.timestamps import HOUR_S, format_iso_utc, parse_iso_utc

__all__ = [
    "BYTE_ORDER_MARK",
    "ECHO_LIMIT_CHARS",
    "FETCH_PRICE_DECIMALS",
    "PRICE_LIMIT_CENTS_PER_KWH",
    "HourlyPrice",
    "HourlyPriceSeries",
    "clipped",
    "format_price_cents",
    "format_price_csv",
    "parse_price_csv",
    "parse_price_field",
    "parse_stamp_field",
]

CSV_HEADER = ("hour_start_utc", "price_cents_per_kwh")
CSV_HEADER_WITH_COUNTS = (*CSV_HEADER, "n_intervals")
PRICE_LIMIT_CENTS_PER_KWH = 10_000.0  # far beyond ComEd's 370 ¢ cap: anything above is corrupt
BYTE_ORDER_MARK = "\ufeff"
ECHO_LIMIT_CHARS = 80
"""At most this much of a file's text is quoted in an error: a wrong file can hold one line of
hundreds of kilobytes (a raw ComEd export), and a message must stay one readable line."""
FETCH_PRICE_DECIMALS = 6
"""Decimals `prices fetch` writes: 1e-6 ¢/kWh, five orders below ComEd's 0.1 ¢ print step.

An hourly mean of n ≤ 12 prints is k / (10 n) ¢/kWh, which has no finite decimal expansion for
n = 3, 6, 7, 9, 11, 12 (and the float sum of prints carries binary noise such as
1.4749999999999999): writing it rounded keeps files short, diffable and byte-for-byte
reproducible, at most 5e-7 ¢/kWh from the exact mean (< 1e-5 ¢ on a 13.5 kWh battery)."""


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
        source: str = "",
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
        self.source = source or name
        """Where the prices came from (the CSV path for a loaded file), for error messages."""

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

    def require_hours(self, hours_needed: int, purpose: str) -> None:
        """Raise PriceSeriesTooShortError unless the series has at least `hours_needed` hours.

        Callers check before indexing, so a short file fails with its name, its length and
        the length needed (`purpose` says what for and why) instead of an IndexError or a
        silent two-hour run.
        """
        if len(self) < hours_needed:
            raise PriceSeriesTooShortError(
                self.source or "<prices>",
                len(self),
                hours_needed,
                f"{len(self)} hours of prices, but {purpose} needs at least {hours_needed}; "
                "fetch a longer range (`rtp-battery prices fetch`) or give a longer file",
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
            source=self.source,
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


def clipped(text: str, limit: int = ECHO_LIMIT_CHARS) -> str:
    """`text` as an error quotes it: repr'd, and cut to `limit` characters with how much more."""
    shown = repr(text)
    if len(shown) <= limit:
        return shown
    return f"{shown[: limit - 1]}… ({len(text):,} characters)"


def _parse_row(row: list[str], path: str, line: int, width: int) -> tuple[int, float, int | None]:
    if len(row) != width:
        raise PriceFileError(
            path, line, f"expected {width} fields, found {len(row)}: {clipped(','.join(row))}"
        )
    hour = parse_stamp_field(row[0], "hour_start_utc", HOUR_S, "on the hour", path, line)
    price = parse_price_field(row[1], PRICE_LIMIT_CENTS_PER_KWH, "hour", path, line)
    count: int | None = None
    if width == 3:
        try:
            count = int(row[2])
        except ValueError:
            raise PriceFileError(
                path, line, f"n_intervals {clipped(row[2])} is not an integer"
            ) from None
        if not 0 <= count <= 12:
            raise PriceFileError(path, line, f"n_intervals {count} outside 0..12")
    return hour, price, count


def parse_stamp_field(
    text: str, column: str, step_s: int, step_name: str, path: str, line: int
) -> int:
    """A row's ISO 8601 UTC stamp on a multiple of `step_s` (the hourly and 5-minute files)."""
    try:
        stamp = parse_iso_utc(text)
    except ValueError as error:
        raise PriceFileError(path, line, f"bad {column} {clipped(text)}: {error}") from None
    if stamp % step_s:
        raise PriceFileError(path, line, f"{column} {clipped(text)} is not {step_name}")
    return stamp


def parse_price_field(text: str, limit: float, row_kind: str, path: str, line: int) -> float:
    """A row's price: empty = an explicit gap (NaN); not a number, not finite or beyond
    ±`limit` ¢/kWh is a `PriceFileError` naming the line (the hourly and 5-minute files)."""
    text = text.strip()
    if text == "":
        return math.nan
    try:
        price = float(text)
    except ValueError:
        raise PriceFileError(path, line, f"price {clipped(text)} is not a number") from None
    if not math.isfinite(price):
        raise PriceFileError(
            path,
            line,
            f"price {clipped(text)} is not finite; leave the field empty to mark a missing "
            f"{row_kind}",
        )
    if abs(price) > limit:
        raise PriceFileError(path, line, f"price {price} ¢/kWh is implausible (cents expected)")
    return price


def parse_price_csv(text: str, path: str = "<prices>") -> HourlyPriceSeries:
    """Parse the price CSV; every problem is a PriceFileError naming file and line."""
    text = text.removeprefix(BYTE_ORDER_MARK)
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
            path,
            1,
            f"header {clipped(','.join(header))} is not {','.join(CSV_HEADER)}[,n_intervals]",
        )
    width = len(header)
    hours: list[int] = []
    prices: list[float] = []
    counts: list[int] = []
    line_of_hour: dict[int, int] = {}
    first_gap: PriceFileError | None = None
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        hour, price, count = _parse_row(row, path, line, width)
        if hour in line_of_hour:
            raise PriceFileError(
                path, line, f"duplicate hour {row[0]} (also at line {line_of_hour[hour]})"
            )
        if hours and hour < hours[-1]:
            raise PriceFileError(
                path,
                line,
                f"rows not ascending at line {line}: hour {row[0]} is before the previous row "
                f"({format_iso_utc(hours[-1])}, line {line_of_hour[hours[-1]]}); sort the rows "
                "by hour_start_utc",
            )
        if hours and hour != hours[-1] + HOUR_S and first_gap is None:
            # reported only once every row is read: a later row going back in time means
            # the rows are out of order, and that is the error to report
            first_gap = PriceFileError(
                path,
                line,
                f"hours missing before {row[0]}; write missing hours as rows with an empty price",
            )
        line_of_hour[hour] = line
        hours.append(hour)
        prices.append(price)
        counts.append(0 if count is None else count)
    if first_gap is not None:
        raise first_gap
    if not hours:
        raise PriceFileError(path, None, "no price rows after the header")
    name = path.rsplit("/", 1)[-1].removesuffix(".csv")
    return HourlyPriceSeries(
        hours[0], prices, counts if width == 3 else None, name=name, source=path
    )


def format_price_cents(price_cents_per_kwh: float, decimals: int | None = None) -> str:
    """One price field: "" for a gap, else the price as text.

    `decimals=None` is Python's repr, the shortest text that reads back as the very same float
    (lossless, for series computed here). With `decimals` it is a plain decimal (never exponent
    notation) rounded half-even on the float's exact binary value — the same text on every
    machine — without trailing zeros: 1.475, 2, -0.5, 0.00001.
    """
    if math.isnan(price_cents_per_kwh):
        return ""
    if decimals is None:
        return repr(price_cents_per_kwh)
    text = f"{price_cents_per_kwh:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text == "-0" else text


def format_price_csv(series: HourlyPriceSeries, decimals: int | None = None) -> str:
    """Render the series in the CSV format; gaps become empty price fields.

    `decimals`: see `format_price_cents` (None = lossless shortest repr).
    """
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    with_counts = series.n_intervals is not None
    writer.writerow(CSV_HEADER_WITH_COUNTS if with_counts else CSV_HEADER)
    for point in series.points():
        price = format_price_cents(point.price_cents_per_kwh, decimals)
        row = [format_iso_utc(point.hour_start_utc), price]
        if with_counts:
            row.append(str(point.n_intervals))
        writer.writerow(row)
    return out.getvalue()
