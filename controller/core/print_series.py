"""5-minute price series: ComEd's prints, one per 5-minute interval, and their CSV form.

CSV format (docs/ARCHITECTURE.md): header `interval_end_utc,price_cents_per_kwh`, ISO 8601 UTC
with `Z`, one row per 5-minute interval, ascending, each stamp the *end* of its interval (a print
stamped 05:05Z covers 05:00–05:05 and is billed in the hour starting 05:00). A missing print is
a row with an empty price, so gaps are explicit; a missing row, a literal NaN or a price beyond
±`PRINT_LIMIT_CENTS_PER_KWH` is an error naming the line, as in the hourly format.

The hourly view (`hourly()`) comes from the core's `hourly_means`, the same averaging the live
daemon applies to the prints it polls; `hour_grid` lays the prints out as (hour, slot) rows for
the intra-hour code (core/intra_hour.py). Pure: callers own the files (controller/price_files.py).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from controller.core.errors import PriceFileError
from controller.core.prices import (
    BYTE_ORDER_MARK,
    HourlyPriceSeries,
    clipped,
    format_price_cents,
    parse_price_field,
    parse_stamp_field,
)
from controller.core.prints import (
    PRINT_LIMIT_CENTS_PER_KWH,
    PRINTS_PER_HOUR,
    IntervalStamp,
    PricePoint,
    hourly_means,
)
from controller.core.timestamps import FIVE_MINUTES_S, HOUR_S, format_iso_utc

__all__ = ["PrintSeries", "fill_empty_hours", "format_print_csv", "is_print_csv", "parse_print_csv"]

PRINT_CSV_HEADER = ("interval_end_utc", "price_cents_per_kwh")


class PrintSeries:
    """Contiguous 5-minute intervals (ascending by interval end) with NaN for missing prints."""

    def __init__(
        self,
        first_end_utc: int,
        price_cents_per_kwh: Sequence[float] | NDArray[np.float64],
        name: str = "",
        source: str = "",
    ) -> None:
        if first_end_utc % FIVE_MINUTES_S:
            raise ValueError(f"{format_iso_utc(first_end_utc)} is not on a 5-minute boundary")
        prices = np.asarray(price_cents_per_kwh, dtype=np.float64).copy()
        if prices.ndim != 1 or prices.size == 0:
            raise ValueError("prints must be a non-empty one-dimensional sequence")
        if np.isinf(prices).any():
            raise ValueError("prints contain infinity")
        prices.flags.writeable = False
        self.first_end_utc = int(first_end_utc)
        self.prices_cents_per_kwh: NDArray[np.float64] = prices
        self.name = name
        self.source = source or name

    def __len__(self) -> int:
        return int(self.prices_cents_per_kwh.shape[0])

    def interval_end_utc(self, index: int) -> int:
        """End of the interval at `index`."""
        return self.first_end_utc + index * FIVE_MINUTES_S

    @property
    def missing(self) -> int:
        """Number of intervals without a print."""
        return int(np.isnan(self.prices_cents_per_kwh).sum())

    def points(self) -> list[PricePoint]:
        """The prints that exist, stamped by interval end (ComEd's `millisUTC`)."""
        return [
            PricePoint(self.interval_end_utc(i) * 1000, float(price))
            for i, price in enumerate(self.prices_cents_per_kwh)
            if not math.isnan(price)
        ]

    def hourly(self) -> HourlyPriceSeries:
        """Hourly means with print counts (`n_intervals`); an hour without prints is a gap."""
        means = hourly_means(self.points(), "end")
        if not means:
            raise ValueError(f"{self.source or 'prints'}: no prints")
        series = HourlyPriceSeries.from_points(means, name=self.name)
        series.source = self.source
        return series

    def hour_grid(self, first_hour_utc: int, n_hours: int) -> NDArray[np.float64]:
        """Prints of hours [first_hour_utc, +n_hours) as rows of 12 slots; NaN where missing.

        Slot k of the hour starting at H is the interval H+5k … H+5(k+1) min, stamped at its end.
        """
        if first_hour_utc % HOUR_S:
            raise ValueError(f"{format_iso_utc(first_hour_utc)} is not on a UTC hour")
        grid = np.full(n_hours * PRINTS_PER_HOUR, np.nan)
        offset = (first_hour_utc + FIVE_MINUTES_S - self.first_end_utc) // FIVE_MINUTES_S
        lo, hi = max(0, offset), min(len(self), offset + grid.size)
        if lo < hi:
            grid[lo - offset : hi - offset] = self.prices_cents_per_kwh[lo:hi]
        return grid.reshape(n_hours, PRINTS_PER_HOUR)

    def hours_between(self, start_hour_utc: int, end_hour_utc: int) -> PrintSeries:
        """The intervals of hours [start, end), padded with missing prints where uncovered."""
        n_hours = (end_hour_utc - start_hour_utc) // HOUR_S
        if n_hours <= 0:
            raise ValueError("need at least one hour")
        grid = self.hour_grid(start_hour_utc, n_hours)
        return PrintSeries(
            start_hour_utc + FIVE_MINUTES_S, grid.ravel(), name=self.name, source=self.source
        )

    def whole_hours(self) -> PrintSeries:
        """Cut to the hours whose 12 intervals all lie in the series' range.

        An export cut at a print stamped exactly on the hour starts with the last print of the
        hour before; that hour is an artefact of the cut, not a gap in ComEd's data.
        """
        start = -(-(self.first_end_utc - FIVE_MINUTES_S) // HOUR_S) * HOUR_S
        end = self.interval_end_utc(len(self) - 1) // HOUR_S * HOUR_S
        if end <= start:
            raise ValueError(f"{self.source or 'prints'}: not one whole hour of intervals")
        return self.hours_between(start, end)

    @classmethod
    def from_points(
        cls, points: Iterable[PricePoint], interval_stamp: IntervalStamp = "end", name: str = ""
    ) -> PrintSeries:
        """From prints in any order (duplicates must agree); `"start"` stamps are moved to ends."""
        shift = FIVE_MINUTES_S if interval_stamp == "start" else 0
        by_end: dict[int, float] = {}
        for point in points:
            if point.epoch_s % FIVE_MINUTES_S or point.millis_utc % 1000:
                raise ValueError(f"print stamp {point.millis_utc} is not on a 5-minute boundary")
            end = point.epoch_s + shift
            known = by_end.setdefault(end, point.price_cents_per_kwh)
            if known != point.price_cents_per_kwh:
                raise ValueError(f"two prices for {format_iso_utc(end)}: {known}, {point}")
        if not by_end:
            raise ValueError("no prints")
        first, last = min(by_end), max(by_end)
        prices = np.full((last - first) // FIVE_MINUTES_S + 1, np.nan)
        for end, price in by_end.items():
            prices[(end - first) // FIVE_MINUTES_S] = price
        return cls(first, prices, name=name)


def fill_empty_hours(prints: PrintSeries, max_hours: int) -> tuple[PrintSeries, list[int]]:
    """The prints with each run of at most `max_hours` hours that hold no print at all filled
    by linear interpolation in time between the prints on either side, and the filled hours'
    UTC starts.

    Why: training and evaluation need a gap-free hourly series, and ComEd's feed sometimes
    drops its prints for more than an hour (80 minutes once in May–Jul 2024); one empty hour
    would stop an unattended retrain for as long as it stays in the window. Only whole empty
    hours are filled — a partly printed hour keeps its gaps, as the live daemon sees it — and
    a longer run, or one at either end of the series, stays a gap for the caller to refuse.
    `prints` must cover whole hours (`hours_between` cuts it so).
    """
    first_hour_utc = prints.first_end_utc - FIVE_MINUTES_S
    if first_hour_utc % HOUR_S or len(prints) % PRINTS_PER_HOUR:
        raise ValueError("fill_empty_hours needs whole hours of prints: cut with hours_between")
    values = prints.prices_cents_per_kwh.copy()
    empty = np.asarray(np.isnan(values.reshape(-1, PRINTS_PER_HOUR)).all(axis=1))
    known = np.flatnonzero(~np.isnan(values))
    filled: list[int] = []
    hour = 0
    while hour < empty.size:
        end = hour
        while end < empty.size and empty[end]:
            end += 1
        if hour < end <= hour + max_hours and hour > 0 and end < empty.size:
            slots = np.arange(hour * PRINTS_PER_HOUR, end * PRINTS_PER_HOUR)
            values[slots] = np.interp(slots, known, values[known])
            filled += [first_hour_utc + h * HOUR_S for h in range(hour, end)]
        hour = max(end, hour + 1)
    series = PrintSeries(prints.first_end_utc, values, name=prints.name, source=prints.source)
    return series, filled


def is_print_csv(text: str) -> bool:
    """True when the text's header is the 5-minute format's (how price files are told apart)."""
    first_line = text.removeprefix(BYTE_ORDER_MARK).split("\n", 1)[0]
    return tuple(field.strip() for field in first_line.split(",")) == PRINT_CSV_HEADER


def _parse_print_row(row: list[str], path: str, line: int) -> tuple[int, float]:
    if len(row) != 2:
        raise PriceFileError(
            path, line, f"expected 2 fields, found {len(row)}: {clipped(','.join(row))}"
        )
    end = parse_stamp_field(
        row[0], "interval_end_utc", FIVE_MINUTES_S, "on a 5-minute mark", path, line
    )
    return end, parse_price_field(row[1], PRINT_LIMIT_CENTS_PER_KWH, "print", path, line)


def parse_print_csv(text: str, path: str = "<prints>") -> PrintSeries:
    """Parse the 5-minute CSV; every problem is a PriceFileError naming file and line."""
    text = text.removeprefix(BYTE_ORDER_MARK)
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as error:
        raise PriceFileError(path, None, f"not a readable CSV: {error}") from None
    header = tuple(field.strip() for field in rows[0]) if rows else ()
    if header != PRINT_CSV_HEADER:
        raise PriceFileError(
            path, 1, f"header {clipped(','.join(header))} is not interval_end_utc,…"
        )
    ends: list[int] = []
    prices: list[float] = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        end, price = _parse_print_row(row, path, line)
        if ends and end <= ends[-1]:
            raise PriceFileError(
                path, line, f"{row[0]} is not after the previous row; sort by interval_end_utc"
            )
        if ends and end != ends[-1] + FIVE_MINUTES_S:
            raise PriceFileError(
                path,
                line,
                f"intervals missing before {row[0]}; write a missing print as a row with an "
                "empty price",
            )
        ends.append(end)
        prices.append(price)
    if not ends:
        raise PriceFileError(path, None, "no print rows after the header")
    name = path.rsplit("/", 1)[-1].removesuffix(".csv")
    return PrintSeries(ends[0], prices, name=name, source=path)


def format_print_csv(series: PrintSeries, decimals: int | None = None) -> str:
    """Render in the 5-minute CSV format; a missing print is an empty price field."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(PRINT_CSV_HEADER)
    for index, price in enumerate(series.prices_cents_per_kwh):
        writer.writerow(
            [
                format_iso_utc(series.interval_end_utc(index)),
                format_price_cents(float(price), decimals),
            ]
        )
    return out.getvalue()
