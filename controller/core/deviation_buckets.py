"""The buckets of the deviation model (core/deviation_model.py): which of three chains a print
is drawn from, by its billing hour.

Why two schemes: how wild the prints are around the day-ahead price depends on the time of day
(afternoons spike), but also on how high the day-ahead price itself is (a high price marks a
tight hour, whatever the clock says). Both are known a day ahead, so both are causal:

- `hour_of_day`: three Chicago hour-of-day groups (22–7, 7–12 with 20–22, 12–20);
- `day_ahead_tercile`: the tercile of the hour's day-ahead price, its two edges the training
  hours' day-ahead terciles (stored with the model).

The model chooses between them by one-step likelihood on its own training days
(`deviation_model.select_deviation_model`).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from controller.core.timestamps import CHICAGO

__all__ = [
    "BUCKET_SCHEMES",
    "N_BUCKETS",
    "BucketScheme",
    "hour_bucket",
    "tercile_bucket",
    "tercile_edges",
]

BucketScheme = Literal["hour_of_day", "day_ahead_tercile"]
BUCKET_SCHEMES: tuple[BucketScheme, ...] = ("hour_of_day", "day_ahead_tercile")
N_BUCKETS = 3
_MIDDLE = 1
"""The bucket of an hour whose day-ahead price is not known (tercile scheme)."""


def hour_bucket(hour_start_utc: int) -> int:
    """The bucket of a billing hour: 0 night (22–7), 1 shoulder (7–12, 20–22), 2 afternoon
    (12–20), by its Chicago wall-clock hour."""
    local = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO).hour
    if local >= 22 or local < 7:
        return 0
    return 2 if 12 <= local < 20 else 1


def tercile_bucket(edges_cents: NDArray[np.float64], day_ahead_cents: float) -> int:
    """The bucket of a billing hour by its day-ahead price: 0 below the first edge, 2 at or
    above the second, else 1 (also when the price is unknown)."""
    if not np.isfinite(day_ahead_cents):
        return _MIDDLE
    return int(np.searchsorted(edges_cents, day_ahead_cents, side="right"))


def tercile_edges(day_ahead_cents: NDArray[np.float64]) -> NDArray[np.float64]:
    """The two tercile edges of the (training hours') day-ahead prices."""
    known = day_ahead_cents[np.isfinite(day_ahead_cents)]
    if known.size < N_BUCKETS:
        raise ValueError(f"{known.size} day-ahead prices are too few for terciles")
    return np.asarray(np.quantile(known, [1 / 3, 2 / 3]), dtype=np.float64)
