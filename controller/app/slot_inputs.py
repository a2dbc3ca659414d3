"""What a 5-minute decision knows, read live from the stores: an `IntraHourMarket` around the
hour being decided, so the daemon builds `SlotView`s (and `da5-v1` rows) with the very code
the trainer and the offline evaluation use (controller/core/intra_hour.py).

The grid holds only the prints the daemon has received; `SlotView` then hides, by the timing
model, any that arrived earlier than a print is assumed to be known — so a fast feed cannot
make the live observation differ from the offline one. Hourly means are the price store's
means of the prints each hour has, every hour before the decided one counted as settled: the
observation never reads the previous hour's stored mean (`SlotView.hourly_history` averages
the prints known at the decision), so live and offline means are the same numbers. Day-ahead
prices are the stored rows, to which `day_ahead_window` applies the publication rule exactly as
`DayAheadStore.window` does.
"""

from __future__ import annotations

import numpy as np

from controller.core.day_ahead import WINDOW_HOURS
from controller.core.intra_hour import IntraHourMarket
from controller.core.print_series import PrintSeries
from controller.core.prints import PRINTS_PER_HOUR
from controller.core.slot_observation import HISTORY_HOURS, N_HOURLY
from controller.core.timestamps import HOUR_S
from controller.stores.day_ahead import DayAheadStore
from controller.stores.prices import PriceStore

__all__ = ["HISTORY_HOURS", "PRINT_HOURS", "live_market"]

PRINT_HOURS = 3
"""Hours whose prints a `SlotView` reads: the decided hour and the two before it (the recent
prints reach back 12 positions); older hours are read only as their means. Reading just these
from SQLite, not 51 hours, was a tenth of a 5-minute tick."""


def live_market(
    prices: PriceStore,
    day_ahead: DayAheadStore | None,
    hour_start_utc: int,
    hourly_window: list[float | None] | None = None,
) -> IntraHourMarket:
    """The market of hours [h − HISTORY_HOURS, h] as the stores hold them (h = index
    `HISTORY_HOURS`): the means of every hour, the prints of the last `PRINT_HOURS` (older
    rows NaN: no view reads them); the decided hour's billed mean is unknown (NaN) and never
    read. `hourly_window` is the tick's own 48-hour window when it has one
    (`PriceRefresher.refresh_prices`: the same means, the hour just ended perhaps still None,
    which no view reads), saving the store a second pass."""
    start_utc = hour_start_utc - HISTORY_HOURS * HOUR_S
    prints_from_utc = hour_start_utc - (PRINT_HOURS - 1) * HOUR_S
    points = prices.prints_between(prints_from_utc, hour_start_utc + HOUR_S)
    n_hours = HISTORY_HOURS + 1
    grid = np.full((n_hours, PRINTS_PER_HOUR), np.nan)
    if points:
        series = PrintSeries.from_points(points, prices.interval_stamp)
        grid[-PRINT_HOURS:] = series.hour_grid(prints_from_utc, PRINT_HOURS)
    if hourly_window is None:
        stored = prices.hourly_window(hour_start_utc, N_HOURLY, hour_start_utc)
        hourly_window = [None if h is None else h.price_cents_per_kwh for h in stored]
    means = [None] * (HISTORY_HOURS - N_HOURLY) + hourly_window[-N_HOURLY:]
    billed = np.array([np.nan if p is None else p for p in means] + [np.nan])
    published = None if day_ahead is None else day_ahead.stored(hour_start_utc, WINDOW_HOURS)
    return IntraHourMarket(start_utc, grid, billed, published, name="live")
