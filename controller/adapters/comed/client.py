"""ComEd Hourly Pricing API client (requests). Owns all HTTP; returns validated prints.

- connect/read timeouts on every request; bounded retries with exponential backoff for what
  is worth retrying (timeouts, connection errors, HTTP 5xx) and for nothing else;
- one tick's requests share a deadline (`begin_tick`): each request's timeouts and each backoff
  are cut to what is left of it, and the wait for a request ends at the deadline whatever the
  server sends — `requests`' timeouts are per read, so a server that answers its headers and
  then dribbles a byte every few seconds would otherwise hold the tick for as long as it likes;
- `abort()` (SIGTERM) ends the wait at once with `TickAborted` (no decision comes of it):
  each request runs in a daemon thread that the caller waits for in short slices, because a
  read stuck in its socket timeout cannot be interrupted from another thread; an aborted
  request is abandoned (it dies with its timeout or with the process), and no further attempt
  or backoff starts. The threads are reused
  (`_RequestThread`): starting one per request was a third of a 5-minute tick's fetch;
- the body is parsed whatever the content type says (ComEd labels JSON as text/html);
- failures are typed (`PriceFeedUnavailable`, `PriceFeedMalformed`, `PriceFeedEmpty`) and name
  the requested range.
"""

from __future__ import annotations

import ipaddress
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import date, datetime, timedelta
from urllib.parse import urlsplit

import requests

import controller
from controller.adapters.comed.feed import parse_day_ahead_body, parse_feed
from controller.adapters.comed.settings import COMED_API_URL, DAY_AHEAD_FEED_URL
from controller.core.prices import HourlyPrice
from controller.core.prints import PricePoint
from controller.core.timestamps import CHICAGO, HOUR_S
from controller.errors import (
    PriceFeedEmpty,
    PriceFeedMalformed,
    PriceFeedUnavailable,
    TickAborted,
)

__all__ = ["MAX_HANGING_REQUESTS", "ComedClient"]

DEFAULT_BASE_URL = COMED_API_URL
USER_AGENT = (
    f"rtp-battery/{controller.__version__} (home battery controller; "
    "+https://github.com/rtp-battery)"
)


def local_stamp(moment: datetime) -> str:
    """ComEd's `YYYYMMDDhhmm` in the moment's own (America/Chicago) wall-clock time."""
    return moment.strftime("%Y%m%d%H%M")


def _unambiguous_wall(utc: int, outwards_s: int) -> datetime:
    """The instant's Chicago wall-clock time, or — in the fall-back hour, whose walls occur
    twice — the wall `outwards_s` away, which every reading of the first bounds."""
    local = datetime.fromtimestamp(utc, tz=CHICAGO)
    if local.replace(fold=1 - local.fold).utcoffset() != local.utcoffset():
        return datetime.fromtimestamp(utc + outwards_s, tz=CHICAGO)
    return local


def _is_loopback(url: str) -> bool:
    host = urlsplit(url).hostname or ""
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _RequestThread:
    """A daemon thread that runs one request at a time and then offers itself for the next.

    An abandoned request (abort, deadline) keeps its thread until the request ends; the next
    request meanwhile gets another thread, so a hung socket never delays a later tick.
    """

    def __init__(self, idle: queue.SimpleQueue[_RequestThread]) -> None:
        self._jobs: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._idle = idle
        threading.Thread(target=self._run, name="comed-request", daemon=True).start()

    def submit(self, job: Callable[[], None]) -> None:
        """Run `job` next (the thread is idle: it came from the idle queue or is new)."""
        self._jobs.put(job)

    def _run(self) -> None:
        while True:
            self._jobs.get()()
            self._idle.put(self)


MAX_HANGING_REQUESTS = 4
"""Abandoned requests still receiving (a server dribbling its body keeps each one, with its
thread and connection, for as long as it likes): at this many, no new request starts, so a
hostile server costs a bounded number of threads and sockets, not one per tick."""


class _Hanging:
    """How many abandoned requests are still running (shared by a client's requests)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.count = 0


class _Request:
    """One request's end, and whether the waiting side gave up on it first."""

    def __init__(self, hanging: _Hanging) -> None:
        self.done = threading.Event()
        self._hanging = hanging
        self._abandoned = False

    def abandon(self) -> None:
        """The waiter stops waiting: a request still running now counts as hanging."""
        with self._hanging.lock:
            if not self.done.is_set():
                self._abandoned = True
                self._hanging.count += 1

    def finish(self) -> None:
        """Called by the request's thread when the request ends, however it ends."""
        with self._hanging.lock:
            self.done.set()
            if self._abandoned:
                self._hanging.count -= 1


@dataclass
class ComedClient:
    """Blocking client; one instance per base URL."""

    base_url: str = DEFAULT_BASE_URL
    day_ahead_url: str = DAY_AHEAD_FEED_URL
    connect_timeout_s: float = 5.0
    read_timeout_s: float = 30.0
    max_attempts: int = 3
    backoff_s: float = 2.0
    sleep: Callable[[float], None] | None = None
    """Backoff wait (tests); default: a wait that `abort()` ends early."""
    session: requests.Session = field(default_factory=requests.Session)
    on_implausible: Callable[[list[PricePoint]], None] = lambda points: None
    """Told about prints dropped as implausible (the caller counts and logs them once)."""
    _stop: threading.Event = field(default_factory=threading.Event, init=False, repr=False)
    _deadline: float | None = field(default=None, init=False, repr=False)
    _idle: queue.SimpleQueue[_RequestThread] = field(
        default_factory=queue.SimpleQueue, init=False, repr=False
    )
    _hanging: _Hanging = field(default_factory=_Hanging, init=False, repr=False)

    def __post_init__(self) -> None:
        if _is_loopback(self.base_url) and _is_loopback(self.day_ahead_url):
            # a stand-in on 127.0.0.1 needs no proxy, netrc or CA bundle from the environment;
            # looking them up was a quarter of each request (the lockstep replay's, per slot)
            self.session.trust_env = False

    def begin_tick(self, budget_s: float | None) -> None:
        """Start a tick's shared request budget (None: no deadline, e.g. `prices fetch`)."""
        self._deadline = None if budget_s is None else time.monotonic() + budget_s

    def abort(self) -> None:
        """Stop: the request in flight is abandoned and no new attempt or backoff starts."""
        self._stop.set()

    def _left_s(self, label: str) -> float:
        if self._stop.is_set():
            raise TickAborted(f"shutting down: request not made ({label})")
        if self._deadline is None:
            return float("inf")
        left = self._deadline - time.monotonic()
        if left <= 0:
            raise PriceFeedUnavailable("the tick's request deadline has passed", label)
        return left

    def _deadline_left_s(self) -> float:
        """Seconds left of the tick's budget (inf: no deadline)."""
        return math.inf if self._deadline is None else self._deadline - time.monotonic()

    def _wait(self, seconds: float, label: str) -> None:
        if self.sleep is not None:
            self.sleep(seconds)
        elif self._stop.wait(min(seconds, self._left_s(label))):
            raise TickAborted(f"shutting down during backoff ({label})")

    def _send(self, url: str, params: dict[str, str], label: str) -> requests.Response:
        """One GET in a (reused) daemon thread, waited for in slices so `abort()` can end the
        wait."""
        left = self._left_s(label)
        timeout = (min(self.connect_timeout_s, left), min(self.read_timeout_s, left))
        if self._hanging.count >= MAX_HANGING_REQUESTS:
            raise PriceFeedUnavailable(
                f"{self._hanging.count} abandoned requests to the price source are still "
                "receiving; no new one until they end",
                label,
            )
        outcome: list[requests.Response | BaseException] = []
        request = _Request(self._hanging)

        def call() -> None:
            try:
                outcome.append(
                    self.session.get(
                        url, params=params, headers={"User-Agent": USER_AGENT}, timeout=timeout
                    )
                )
            except BaseException as error:  # handed to the waiting thread
                outcome.append(error)
            request.finish()

        try:
            worker = self._idle.get_nowait()
        except queue.Empty:
            worker = _RequestThread(self._idle)
        worker.submit(call)
        while not request.done.wait(min(0.1, max(0.0, self._deadline_left_s()))):
            if self._stop.is_set():
                request.abandon()
                raise TickAborted(f"shutting down: request abandoned ({label})")
            if self._deadline_left_s() <= 0:  # a slow body: abandoned, like a stop
                request.abandon()
                raise PriceFeedUnavailable(
                    "the tick's request deadline passed while the response was still arriving",
                    label,
                )
        result = outcome[0]
        if isinstance(result, BaseException):
            raise result
        return result

    def _get(self, params: dict[str, str], label: str, url: str | None = None) -> str:
        problem = ""
        for attempt in range(self.max_attempts):
            if attempt:
                self._wait(self.backoff_s * 2 ** (attempt - 1), label)
            try:
                response = self._send(url or self.base_url, params, label)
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
            feed = parse_feed(body)
        except PriceFeedMalformed as error:
            raise PriceFeedMalformed(str(error), label) from None
        if feed.implausible:
            self.on_implausible(list(feed.implausible))
        return list(feed.points)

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

    # -- the ports (controller/app/ports.py): the domain's names for ComEd's requests -----------
    def latest_prints(self) -> list[PricePoint]:
        """`PriceSource`: the live feed."""
        return self.five_minute_latest()

    def prints_between(self, start_utc: int, end_utc: int) -> list[PricePoint]:
        """`PriceSource`: the prints stamped in [start_utc, end_utc] (a backfill, or the
        incremental poll). ComEd wants America/Chicago wall-clock bounds, which the fall-back
        hour makes ambiguous (01:35 is CDT, then CST an hour later) and ComEd does not say which
        it reads: a bound in that hour moves an hour outwards, so the range covers the instants
        under either reading, and the answer is cut to them by UTC instant."""
        start = _unambiguous_wall(start_utc, -HOUR_S)
        points = self.five_minute_range(start, _unambiguous_wall(end_utc, HOUR_S))
        return [p for p in points if start_utc * 1000 <= p.millis_utc <= end_utc * 1000]

    def day_ahead_prices(self, today_local: date, tomorrow: bool) -> list[HourlyPrice]:
        """`DayAheadSource`: today's or tomorrow's published day-ahead prices."""
        return self.day_ahead(today_local, tomorrow)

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
