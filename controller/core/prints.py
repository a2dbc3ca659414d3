"""5-minute prints and the hour they are billed in: the domain side of ComEd's feed.

ComEd bills each hour at the mean of its twelve 5-minute prices. Whether a print's `millisUTC`
marks the end or the start of its 5-minute interval is undocumented; `interval_stamp="end"`
(default) puts prints stamped H+5 … H+60 min into the hour starting at H, `"start"` puts
H+0 … H+55 there. The hourly price is the mean of the prints that exist, with their count, as
PJM does; the ≥ N-of-12 completeness rule is the caller's (stores/prices.py). A print beyond
±`PRINT_LIMIT_CENTS_PER_KWH` or not finite is implausible (`plausible`). Wire formats live in
controller/adapters/comed/feed.py; see docs/ARCHITECTURE.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from controller.core.errors import PriceFeedMalformed
from controller.core.prices import HourlyPrice
from controller.core.timestamps import FIVE_MINUTES_S, floor_hour

__all__ = [
    "PRINTS_PER_HOUR",
    "PRINT_LIMIT_CENTS_PER_KWH",
    "IntervalStamp",
    "PricePoint",
    "hour_of_print",
    "hourly_means",
    "merge_points",
    "plausible",
    "split_future",
]

IntervalStamp = Literal["end", "start"]
PRINT_LIMIT_CENTS_PER_KWH = 1000.0  # program cap is 370 ¢; beyond 1000 is corruption
PRINTS_PER_HOUR = 12


@dataclass(frozen=True, order=True)
class PricePoint:
    """One 5-minute print."""

    millis_utc: int
    price_cents_per_kwh: float

    @property
    def epoch_s(self) -> int:
        """Stamp in epoch seconds."""
        return self.millis_utc // 1000


def plausible(point: PricePoint) -> bool:
    """A finite print within ±1000 ¢/kWh (the program caps the hour at 370 ¢)."""
    price = point.price_cents_per_kwh
    return math.isfinite(price) and abs(price) <= PRINT_LIMIT_CENTS_PER_KWH


PRINT_FUTURE_TOLERANCE_S = 300
"""How far past the receiver's now a print's stamp may lie (one interval of clock skew): a
print stamped later is refused, as a battery state from the future is — stored, it would make
the price data look fresher than now (a negative age) and fill hours that have not happened."""


def split_future(
    points: Sequence[PricePoint], now_utc: float
) -> tuple[list[PricePoint], list[PricePoint]]:
    """(prints up to `now_utc` + the tolerance, prints stamped later)."""
    limit_ms = (now_utc + PRINT_FUTURE_TOLERANCE_S) * 1000
    kept = [p for p in points if p.millis_utc <= limit_ms]
    return kept, [p for p in points if p.millis_utc > limit_ms]


def merge_points(batches: Iterable[Sequence[PricePoint]]) -> list[PricePoint]:
    """Union of overlapping batches; the same stamp with two prices is an error."""
    merged: dict[int, float] = {}
    for batch in batches:
        for point in batch:
            known = merged.setdefault(point.millis_utc, point.price_cents_per_kwh)
            if known != point.price_cents_per_kwh:
                raise PriceFeedMalformed(
                    f"stamp {point.millis_utc} has two prices: {known} and "
                    f"{point.price_cents_per_kwh}"
                )
    return [PricePoint(m, p) for m, p in sorted(merged.items())]


def hour_of_print(epoch_s: int, interval_stamp: IntervalStamp = "end") -> int:
    """UTC start of the hour a print belongs to."""
    return floor_hour(epoch_s - FIVE_MINUTES_S if interval_stamp == "end" else epoch_s)


def hourly_means(
    points: Iterable[PricePoint], interval_stamp: IntervalStamp = "end"
) -> list[HourlyPrice]:
    """Mean price per UTC hour with the number of prints averaged, ascending by hour."""
    sums: dict[int, list[float]] = {}
    for point in points:
        sums.setdefault(hour_of_print(point.epoch_s, interval_stamp), []).append(
            point.price_cents_per_kwh
        )
    return [HourlyPrice(hour, _mean(values), len(values)) for hour, values in sorted(sums.items())]


def _mean(values: list[float]) -> float:
    """Mean as first value + mean deviation: exact when all prints are equal (the replay
    serves an hourly price as twelve equal prints and must read back the very same float)."""
    first = values[0]
    return first + math.fsum(v - first for v in values) / len(values)
