"""Simulated months of 5-minute prints: the training days' day-ahead prices, resampled by whole
day, with prints drawn from the fitted deviation model (core/deviation_model.py).

Why: twenty real days hold a few hundred spike prints — too few for a model-free learner, and
ten validation days cannot tell a learned spike rule from luck. The model's chain knows how
spikes start and how long they last; drawing as many days from it as the trainer can use gives
the network the spikes the real days lack, on day-ahead prices that really occurred.

Days are 24-hour blocks of the real market starting at the same UTC hour, so each simulated
hour keeps its Chicago hour of day (the model's buckets and the observation's time features);
the weekday is that of the simulated calendar. The first two days are history only (the
observation's 48-hour window). Seeded: the same seed draws the same market.
"""

from __future__ import annotations

import numpy as np

from controller.core.deviation_model import DeviationModel
from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import HOUR_S

__all__ = ["HISTORY_DAYS", "simulated_market"]

HISTORY_DAYS = 2
"""Simulated days before the first trained hour: the observation's 48 hours of history."""
DAY_HOURS = 24


def _day_starts(market: IntraHourMarket, first_hour: int, last_hour: int) -> list[int]:
    """Hour indices of the whole 24-hour blocks in [first_hour, last_hour) whose day-ahead
    prices are all known (the blocks a simulated day may copy)."""
    assert market.day_ahead is not None
    window = market.day_ahead.prices_cents_per_kwh
    starts = []
    for start in range(first_hour, last_hour - DAY_HOURS + 1, DAY_HOURS):
        offset = _day_ahead_offset(market, start)
        block = window[max(offset, 0) : offset + DAY_HOURS]
        if offset >= 0 and block.size == DAY_HOURS and np.isfinite(block).all():
            starts.append(start)
    return starts


def _day_ahead_offset(market: IntraHourMarket, hour: int) -> int:
    """Index of the market's hour `hour` in its day-ahead series."""
    assert market.day_ahead is not None
    return (market.hour_start_utc(hour) - market.day_ahead.start_utc) // HOUR_S


def simulated_market(
    market: IntraHourMarket,
    model: DeviationModel,
    train_hours: tuple[int, int],
    days: int,
    seed: int,
) -> IntraHourMarket:
    """`HISTORY_DAYS + days` simulated days (see the module docstring): train on hours
    [48, market.hours) of the result."""
    if market.day_ahead is None:
        raise ValueError("simulating prints needs the market's day-ahead prices")
    starts = _day_starts(market, *train_hours)
    if not starts:
        raise ValueError("the training hours hold no whole day with day-ahead prices")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(starts, size=HISTORY_DAYS + days, replace=True)
    offsets = [
        (market.hour_start_utc(int(s)) - market.day_ahead.start_utc) // HOUR_S for s in chosen
    ]
    prices = market.day_ahead.prices_cents_per_kwh
    day_ahead = np.concatenate([prices[o : o + DAY_HOURS] for o in offsets])
    start_utc = market.hour_start_utc(starts[0])
    prints = model.sample_prints(day_ahead, start_utc, rng)
    series = HourlyPriceSeries(start_utc, day_ahead, name=f"day-ahead resampled, seed {seed}")
    return IntraHourMarket(
        start_utc,
        prints,
        prints.mean(axis=1),
        series,
        name=f"{market.name or 'prints'} simulated by the deviation model, seed {seed}",
    )
