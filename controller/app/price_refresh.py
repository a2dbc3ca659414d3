"""Prices for one step: fetch what is missing, store it, and return the window a decision
needs (docs/ARCHITECTURE.md, "One hour's data path", steps 2-3).

The refresher owns every price fetch of a tick: the live feed or the incremental range, the
backfill after an outage, the day-ahead days the publication rule says are known. A failed
fetch is counted and logged once per kind until that feed works again; prints stamped in the
future are refused; a store write that fails (a full disk) is expendable (storage_guard.py).
The control loop and the slot loop both ask it, so hourly and 5-minute steps see prices alike.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from datetime import date
from functools import partial
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from controller.app.ports import DayAheadSource, Metrics, PriceSource
from controller.app.storage_guard import StorageGuard
from controller.core.day_ahead import (
    WINDOW_HOURS,
    chicago_day,
    local_day_bounds_utc,
    published_until_utc,
)
from controller.core.forecasts import known_day_ahead_run
from controller.core.prices import HourlyPrice
from controller.core.prints import PricePoint, split_future
from controller.core.timestamps import HOUR_S, floor_hour, format_iso_utc
from controller.errors import PriceFeedEmpty, PriceFeedError
from controller.stores.day_ahead import DayAheadStore
from controller.stores.prices import PriceStore

__all__ = ["DayAheadFeed", "PriceRefresher"]

log = logging.getLogger(__name__)
LIVE_FEED_COVERS_S = 23 * HOUR_S
INCREMENTAL_WITHIN_S = 2 * HOUR_S
T = TypeVar("T")


@dataclass(frozen=True)
class DayAheadFeed:
    """Where day-ahead prices come from and where they are kept."""

    source: DayAheadSource
    store: DayAheadStore


def _published(source: DayAheadSource, today: date, tomorrow: bool) -> list[HourlyPrice]:
    prices = source.day_ahead_prices(today, tomorrow)
    if not prices:
        day = "tomorrow" if tomorrow else "today"
        raise PriceFeedEmpty(f"no day-ahead prices for {day} yet", today.isoformat())
    return prices


class PriceRefresher:
    """The price side of a tick (see the module docstring)."""

    def __init__(
        self,
        prices: PriceSource,
        store: PriceStore,
        day_ahead: DayAheadFeed | None,
        metrics: Metrics,
        storage: StorageGuard,
        n_prices: int,
    ) -> None:
        self.prices = prices
        self.store = store
        self.day_ahead = day_ahead
        self.metrics = metrics
        self.storage = storage
        self.n_prices = n_prices
        """Hours in the window a decision observes (the profile's)."""
        self._logged_failures: set[tuple[str, str]] = set()
        """(feed, kind) of the fetch failures logged since that feed last worked."""
        self._future_logged: set[str] = set()
        """Fetch kinds whose prints stamped in the future were refused and logged."""
        self.day_ahead_until_utc: float | None = None
        """End of the replayed day-ahead series (the replay says so); None live."""

    def _attempt(self, hour_start: int, what: str, call: Callable[[], T]) -> T | None:
        """Run a fetch; a PriceFeedError is counted, logged once per kind until that feed
        works again, and None.

        Once per hour was hundreds of identical lines over a day-ahead outage (or a replay of
        days without day-ahead prices); the metric still counts every failure.
        """
        feed = "live feed" if what in ("recent", "latest") else what  # one feed, two requests
        try:
            result = call()
        except PriceFeedError as error:
            self.metrics.price_fetch_failed(error.kind)
            if (feed, error.kind) not in self._logged_failures:
                self._logged_failures.add((feed, error.kind))
                log.warning(
                    "price fetch (%s) failed: %s; counted in rtp_battery_price_fetch_failures_"
                    "total, not logged again until it works",
                    what,
                    error,
                )
            return None
        if any(key[0] == feed for key in self._logged_failures):
            self._logged_failures = {key for key in self._logged_failures if key[0] != feed}
            log.info("price fetch (%s) works again", what)
        return result

    def _fetch(
        self, hour_start: int, now_utc: float, what: str, call: Callable[[], list[PricePoint]]
    ) -> None:
        fetched = self._attempt(hour_start, what, call)
        if fetched is None:
            return
        points = self._refuse_future(fetched, now_utc, what)
        result = self.storage.attempt(
            "prices",
            lambda: self.store.add_prints(points, received_at_utc=now_utc),
            "decided without these prints; the next fetch brings them again",
        )
        if result is not None and result.conflicts:
            log.warning(
                "%d re-published prints differ from stored ones; kept the first", result.conflicts
            )

    def _refuse_future(
        self, points: list[PricePoint], now_utc: float, what: str
    ) -> list[PricePoint]:
        """The prints not stamped in the future (core/prints.split_future); the others are
        counted (`price_fetch_failures_total{kind="future_prints"}`) and logged once until a
        fetch of the same kind (`what`: latest, recent, backfill) has none again."""
        kept, future = split_future(points, now_utc)
        if not future:
            self._future_logged.discard(what)
            return kept
        self.metrics.price_fetch_failed("future_prints")
        if what not in self._future_logged:
            self._future_logged.add(what)
            log.warning(
                "refused %d print(s) stamped up to %s, in the future of %s: check the clock of "
                "this host or of the price source (repeats are only counted)",
                len(future),
                format_iso_utc(max(p.millis_utc for p in future) // 1000),
                format_iso_utc(int(now_utc)),
            )
        return kept

    def refresh_day_ahead(self, hour_start: int, now_utc: float) -> NDArray[np.float64] | None:
        """Fetch the day-ahead days the decision may know and return its published window.

        Today's prices are always needed; tomorrow's from 17:00 Chicago on (see
        core/day_ahead.py). A day already stored in full is not fetched again.
        """
        feed = self.day_ahead
        if feed is None:
            return None
        today = chicago_day(hour_start)
        days = [(False, hour_start)]
        _, today_end = local_day_bounds_utc(today)
        if published_until_utc(hour_start) > today_end:
            days.append((True, today_end))
        for tomorrow, moment in days:
            if feed.store.has_day(moment) or self._beyond_series(moment):
                continue
            what = "day-ahead tomorrow" if tomorrow else "day-ahead today"
            fetch = partial(_published, feed.source, today, tomorrow)
            prices = self._attempt(hour_start, what, fetch)
            if prices:
                result = self.storage.attempt(
                    "day_ahead",
                    partial(feed.store.add, prices, received_at_utc=now_utc),
                    "decided without these day-ahead prices; the next tick fetches them again",
                )
                if result is not None and result.conflicts:
                    log.warning(
                        "%d re-published day-ahead prices differ; kept the first",
                        result.conflicts,
                    )
        window = feed.store.window(hour_start, WINDOW_HOURS)
        self.metrics.day_ahead_known(len(known_day_ahead_run(window)))
        return window

    def refresh_prices(self, hour_start: int, now_utc: float) -> list[float | None]:
        """Fetch what is missing and return the 48-hour window (None = incomplete hour).

        When the store is up to date within `INCREMENTAL_WITHIN_S`, ask only for the prints
        since the newest stored one's hour, or the hour just ended if that is earlier (a
        `datestart/dateend` range), instead of the whole
        24-hour live feed: parsing and storing 288 prints was half of a 5-minute tick, and a
        fifth of an hourly one. After an outage the live feed (and the backfill) catch up.
        """
        n = self.n_prices
        newest = self.store.newest_print_utc()
        if newest is not None and now_utc - newest <= INCREMENTAL_WITHIN_S:
            # the hour just ended is asked for again: a late print of it must still arrive
            since = min(floor_hour(int(newest)), hour_start - HOUR_S)
            recent = partial(self.prices.prints_between, since, int(now_utc))
            self._fetch(hour_start, now_utc, "recent", recent)
        else:
            self._fetch(hour_start, now_utc, "latest", self.prices.latest_prints)
        settled = hour_start - HOUR_S  # only the hour just ended may still gain prints
        window = self.store.hourly_window(hour_start, n, settled)
        missing = [hour_start - (n - i) * HOUR_S for i, h in enumerate(window) if h is None]
        if missing and missing[0] < now_utc - LIVE_FEED_COVERS_S:
            start, end = missing[0] - HOUR_S, int(min(now_utc, hour_start + HOUR_S))
            self._fetch(
                hour_start, now_utc, "backfill", lambda: self.prices.prints_between(start, end)
            )
            window = self.store.hourly_window(hour_start, n, settled)
        latest = next((h for h in reversed(window) if h is not None), None)
        newest = self.store.newest_print_utc()
        if latest is not None:
            self.metrics.prices_updated(latest.hour_start_utc, latest.price_cents_per_kwh, newest)
        else:
            self.metrics.newest_print(newest)
        return [None if h is None else h.price_cents_per_kwh for h in window]

    def _beyond_series(self, moment_utc: int) -> bool:
        """A replay's day-ahead series has ended before this hour: it will never be published."""
        return self.day_ahead_until_utc is not None and moment_utc >= self.day_ahead_until_utc

    def day_ahead_complete(self, hour_start: int, day_ahead: NDArray[np.float64]) -> bool:
        """Every hour the publication rule says is known is there (none missing mid-way)."""
        until = published_until_utc(hour_start)
        if self.day_ahead_until_utc is not None:
            until = min(until, int(self.day_ahead_until_utc))
        known = max(0, (until - hour_start) // HOUR_S)
        return bool(np.isfinite(day_ahead[:known]).all())
