"""Day-ahead prices: when they are known, and the window the policy sees.

ComEd publishes tomorrow's day-ahead prices (Chicago calendar day) at about 16:30 Chicago time
(docs/ARCHITECTURE.md). We take a decision made at the start of a Chicago hour >= 17:00 to know them
and an earlier one not to: the daemon decides at HH:02…HH:14, so 17:02 is the first decision that
can rely on the 16:30 publication. Today's prices are always known. Trainer, replay and daemon all
use `published_until_utc`, so what an agent saw in training is what the daemon can see live.
"""

from __future__ import annotations

from datetime import UTC, date, datetime, time, timedelta

import numpy as np
from numpy.typing import NDArray

from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import CHICAGO, HOUR_S

__all__ = [
    "WINDOW_HOURS",
    "chicago_day",
    "day_ahead_window",
    "local_day_bounds_utc",
    "publication_anchor_utc",
    "published_until_utc",
]

PUBLISHED_FROM_LOCAL_HOUR = 17
"""From this Chicago hour on, tomorrow's day-ahead prices count as published."""
WINDOW_HOURS = 48
"""Day-ahead hours handed to observations and planners (more than can ever be published)."""


def chicago_day(moment_utc: int) -> date:
    """The Chicago calendar day of a UTC instant."""
    return datetime.fromtimestamp(moment_utc, UTC).astimezone(CHICAGO).date()


def local_day_bounds_utc(day: date) -> tuple[int, int]:
    """UTC [start, end) of a Chicago calendar day (23, 24 or 25 hours)."""
    start = datetime.combine(day, time(0), tzinfo=CHICAGO)
    end = datetime.combine(day + timedelta(days=1), time(0), tzinfo=CHICAGO)
    return int(start.timestamp()), int(end.timestamp())


def published_until_utc(decision_hour_utc: int) -> int:
    """Exclusive UTC end of the day-ahead hours known when deciding the hour starting then."""
    local = datetime.fromtimestamp(decision_hour_utc, UTC).astimezone(CHICAGO)
    last_known_day = local.date() + timedelta(days=int(local.hour >= PUBLISHED_FROM_LOCAL_HOUR))
    return local_day_bounds_utc(last_known_day)[1]


def publication_anchor_utc(decision_hour_utc: int) -> int:
    """The start of the hour from which the day-ahead prices known now have all been known:
    17:00 Chicago once tomorrow's are published, else today's midnight (Chicago). A plan made
    from this hour on what was known then is the same whenever it is made (a restarted daemon
    makes the plan it would have made)."""
    local = datetime.fromtimestamp(decision_hour_utc, UTC).astimezone(CHICAGO)
    midnight = local_day_bounds_utc(local.date())[0]
    if local.hour < PUBLISHED_FROM_LOCAL_HOUR:
        return midnight
    five_pm = datetime.combine(local.date(), time(PUBLISHED_FROM_LOCAL_HOUR), tzinfo=CHICAGO)
    return int(five_pm.timestamp())


def day_ahead_window(
    day_ahead: HourlyPriceSeries, decision_hour_utc: int, hours: int
) -> NDArray[np.float64]:
    """Day-ahead prices of hours h … h+hours-1 as known at the decision; NaN = not known yet.

    Hours outside the series, gaps, and hours not yet published are all NaN: the observation
    masks them, and a NaN for hour h itself is a guardrail fallback in the daemon.

    The window is what ComEd's feed can say: its 25-hour day has one entry for the repeated
    01:00 wall-clock hour, so the second 01:00 hour gets the first one's price here too — the
    same in training (from a CSV with 25 distinct prices) as live (from the feed).
    """
    window = np.full(hours, np.nan)
    until = published_until_utc(decision_hour_utc)
    first = (decision_hour_utc - day_ahead.start_utc) // HOUR_S
    prices = day_ahead.prices_cents_per_kwh
    for k in range(hours):
        hour_utc = decision_hour_utc + k * HOUR_S
        index = first + k
        if hour_utc >= until:
            break
        if _repeated_wall_clock_hour(hour_utc):
            index -= 1  # the feed's one entry for this wall-clock hour is the first one's
        if 0 <= index < len(prices):
            window[k] = prices[index]
    return window


def _repeated_wall_clock_hour(hour_start_utc: int) -> bool:
    """True for the second of the two UTC hours that share a wall-clock hour (fall back)."""
    return datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO).fold == 1
