"""ComEd Hourly Pricing API client (requests). Owns all HTTP; returns validated prints.

- connect/read timeouts on every request; bounded retries with exponential backoff for what
  is worth retrying (timeouts, connection errors, HTTP 5xx) and for nothing else;
- the body is parsed whatever the content type says (ComEd labels JSON as text/html);
- failures are typed (`PriceFeedUnavailable`, `PriceFeedMalformed`, `PriceFeedEmpty`) and name
  the requested range.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import date, datetime, timedelta

import requests

import controller
from controller.core.comed_feed import (
    COMED_API_URL,
    DAY_AHEAD_FEED_URL,
    PricePoint,
    parse_day_ahead_body,
    parse_feed_body,
)
from controller.core.prices import HourlyPrice
from controller.errors import PriceFeedEmpty, PriceFeedMalformed, PriceFeedUnavailable

DEFAULT_BASE_URL = COMED_API_URL
USER_AGENT = (
    f"rtp-battery/{controller.__version__} (home battery controller; "
    "+https://github.com/rtp-battery)"
)


def local_stamp(moment: datetime) -> str:
    """ComEd's `YYYYMMDDhhmm` in the moment's own (America/Chicago) wall-clock time."""
    return moment.strftime("%Y%m%d%H%M")


@dataclass
class ComedClient:
    """Blocking client; one instance per base URL."""

    base_url: str = DEFAULT_BASE_URL
    day_ahead_url: str = DAY_AHEAD_FEED_URL
    connect_timeout_s: float = 5.0
    read_timeout_s: float = 30.0
    max_attempts: int = 3
    backoff_s: float = 2.0
    sleep: Callable[[float], None] = time.sleep
    session: requests.Session = field(default_factory=requests.Session)

    def _get(self, params: dict[str, str], label: str, url: str | None = None) -> str:
        problem = ""
        for attempt in range(self.max_attempts):
            if attempt:
                self.sleep(self.backoff_s * 2 ** (attempt - 1))
            try:
                response = self.session.get(
                    url or self.base_url,
                    params=params,
                    headers={"User-Agent": USER_AGENT},
                    timeout=(self.connect_timeout_s, self.read_timeout_s),
                )
            except requests.Timeout:
                problem = "ComEd API timed out"
                continue
            except requests.RequestException as error:
                problem = f"ComEd API unreachable: {type(error).__name__}"
                continue
            if response.status_code >= 500:
                problem = f"ComEd API answered HTTP {response.status_code}"
                continue
            if response.status_code != 200:
                raise PriceFeedUnavailable(
                    f"ComEd API refused the request: HTTP {response.status_code}", label
                )
            return response.content.decode("utf-8", errors="replace")
        raise PriceFeedUnavailable(f"{problem} after {self.max_attempts} attempt(s)", label)

    def _points(self, params: dict[str, str], label: str) -> list[PricePoint]:
        body = self._get(params, label)
        try:
            return parse_feed_body(body)
        except PriceFeedMalformed as error:
            raise PriceFeedMalformed(str(error), label) from None

    def five_minute_range(self, start_local: datetime, end_local: datetime) -> list[PricePoint]:
        """Prints between two America/Chicago wall-clock times (both inclusive), oldest first.

        On DST days the wall-clock range is ambiguous: ask for a wider range and filter by UTC
        instant. An empty answer is `PriceFeedEmpty`: ComEd has prices for every past hour.
        """
        params = {
            "type": "5minutefeed",
            "datestart": local_stamp(start_local),
            "dateend": local_stamp(end_local),
        }
        label = f"{params['datestart']}..{params['dateend']} America/Chicago"
        points = self._points(params, label)
        if not points:
            raise PriceFeedEmpty("ComEd API returned no prices", label)
        return points

    def five_minute_latest(self) -> list[PricePoint]:
        """The live feed: roughly the last 24 h of prints, oldest first.

        ComEd always has the last day; an empty answer is `PriceFeedEmpty`, not "no news".
        """
        points = self._points({"type": "5minutefeed"}, "latest 24 h")
        if not points:
            raise PriceFeedEmpty("ComEd API returned no prices for the last 24 h", "latest 24 h")
        return points

    def day_ahead(self, today_local: date, tomorrow: bool) -> list[HourlyPrice]:
        """Day-ahead hourly prices of today (or tomorrow), Chicago calendar days.

        `type=daynexttoday&date=<today>` and `type=daynexttomorrow&date=<today>`. An empty list
        means "not published yet" (tomorrow's appear ≈ 16:30 Chicago time); the caller decides
        whether that is a fault. A malformed body is `PriceFeedMalformed`.
        """
        kind = "daynexttomorrow" if tomorrow else "daynexttoday"
        day = today_local + timedelta(days=1) if tomorrow else today_local
        label = f"day-ahead {day.isoformat()} America/Chicago"
        params = {"type": kind, "date": today_local.strftime("%Y%m%d")}
        body = self._get(params, label, self.day_ahead_url)
        try:
            return parse_day_ahead_body(body, day)
        except PriceFeedMalformed as error:
            raise PriceFeedMalformed(str(error), label) from None
