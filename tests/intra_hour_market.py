"""A small synthetic market of 5-minute prints with day-ahead prices and a few spikes, for tests
of the intra-hour code that need no shared data."""

from __future__ import annotations

import numpy as np

from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries

START_UTC = 1_717_218_000  # 2024-06-01T05:00:00Z (Chicago midnight)


def spiky_market(hours: int = 96, seed: int = 3, spikes: bool = True) -> IntraHourMarket:
    """Prints = a daily day-ahead sine + noise, with six spikes that start inside an hour."""
    rng = np.random.default_rng(seed)
    day_ahead = 3 + 2 * np.sin(np.arange(hours + 48) * 2 * np.pi / 24)
    prints = np.repeat(day_ahead[:hours], 12) + rng.normal(0, 0.5, hours * 12)
    if spikes:
        for hour in rng.choice(np.arange(50, hours), 6, replace=False):
            prints[hour * 12 + 3 : hour * 12 + 12] += rng.uniform(10, 60)
    series = PrintSeries(START_UTC + 300, prints)
    return IntraHourMarket.from_prints(series, HourlyPriceSeries(START_UTC, day_ahead))
