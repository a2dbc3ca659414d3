"""A traded price series with its day-ahead prices, and periods of it.

For a real-time series the day-ahead series is its day-ahead twin; for a day-ahead-priced
series it is the series itself (its prices are published the afternoon before). A `Period`
is a range of hour indices of the traded series: training, validation and test splits are
periods, so a split can never leak the hours it does not contain into the decisions it scores
(the decisions still see the 48 hours of history before the period, as they would live).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.day_ahead import day_ahead_window
from controller.core.prices import HourlyPriceSeries

__all__ = ["Market", "Period"]


@dataclass(frozen=True)
class Market:
    """Traded hourly prices plus, optionally, the day-ahead prices known ahead of them."""

    prices: HourlyPriceSeries
    day_ahead: HourlyPriceSeries | None = None
    name: str = ""

    def day_ahead_at(self, index: int, hours: int) -> NDArray[np.float64] | None:
        """Published day-ahead window for deciding hour `index` (None without day-ahead data)."""
        if self.day_ahead is None:
            return None
        return day_ahead_window(self.day_ahead, self.prices.hour_start_utc(index), hours)


@dataclass(frozen=True)
class Period:
    """Hours [first_index, last_index) of a market, scored or trained on as one episode."""

    market: Market
    first_index: int
    last_index: int
    label: str = ""

    def __post_init__(self) -> None:
        if not 1 <= self.first_index < self.last_index <= len(self.market.prices):
            raise ValueError(f"bad period [{self.first_index}, {self.last_index}) of {self.label}")

    @property
    def hours(self) -> int:
        """Number of decisions in the period."""
        return self.last_index - self.first_index
