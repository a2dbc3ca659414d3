"""A ComEd-compatible HTTP API on 127.0.0.1, serving 5-minute prints the way ComEd does.

`GET /api?type=5minutefeed[&datestart=YYYYMMDDhhmm&dateend=YYYYMMDDhhmm][&format=json|text]`
and `?type=currenthouraverage`: string fields, newest first, `Content-Type: text/html`. Only
prints stamped at or before `now_utc()` are revealed, so the replay can play a historic year
without leaking the future. With a day-ahead series, `GET /rrtp/ServletFeed?type=daynexttoday
&date=YYYYMMDD` (that Chicago day) and `type=daynexttomorrow&date=YYYYMMDD` (the day after)
answer ComEd's JavaScript-like text, and only from 16:30 Chicago time the day before the
priced day on; earlier they answer `[]`, as ComEd does. A fault hook lets tests make it
misbehave on demand (5xx, HTML, truncated JSON, delays); an unknown `type` answers 200 with
ComEd's plain-text banner.

`shift_to_now` moves a historic series forward by whole weeks so that it plays around today:
served on the system clock, each print appears once real time has passed its publication, and
each day-ahead day from 16:30 Chicago the day before (`rtp-battery simulator comed-api
--shift-to-now`, docs/RUN_BY_HAND.md).
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta
from datetime import time as dt_time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

from controller.adapters.comed.feed import parse_feed_body
from controller.core.day_ahead import chicago_day, local_day_bounds_utc
from controller.core.prices import HourlyPriceSeries
from controller.core.prints import IntervalStamp, PricePoint, merge_points
from controller.core.slot_observation import HISTORY_HOURS
from controller.core.timestamps import CHICAGO, HOUR_S, format_iso_utc
from controller.errors import PortBindError, PriceSeriesTooShortError

__all__ = [
    "MAX_PORT",
    "UNKNOWN_TYPE_BANNER",
    "WEEK_S",
    "ComedApiServer",
    "Fault",
    "FaultHook",
    "ShiftedSeries",
    "load_text_recording",
    "port_number",
    "shift_to_now",
    "shift_weeks",
]

UNKNOWN_TYPE_BANNER = "Servlet Feed 2.95-SGalertsSync"
DAY_MS = 24 * 3600 * 1000
PUBLISHED_AT_LOCAL = dt_time(16, 30)
"""ComEd publishes tomorrow's day-ahead prices at about 16:30 Chicago (docs/ARCHITECTURE.md)."""
WEEK_S = 7 * 24 * 3600


@dataclass(frozen=True)
class Fault:
    """A canned misbehaviour: status + body, after an optional delay; or (`real_body`) the
    true answer, sent a byte every `dribble_s` seconds after valid headers — the slow drip
    that per-read timeouts never end."""

    status: int = 200
    body: str = ""
    delay_s: float = 0.0
    dribble_s: float = 0.0
    real_body: bool = False


FaultHook = Callable[[dict[str, str]], Fault | None]
MAX_PORT = 65535


def port_number(text: str) -> int:
    """argparse `type=` for a TCP port option: an integer in 0..65535 (0: a free port / off).

    Checked while parsing, so `--http-port 99999` is a usage error (exit 2), not an
    OverflowError from `socket.bind` minutes later.
    """
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (0..65535)") from None
    if not 0 <= port <= MAX_PORT:
        raise argparse.ArgumentTypeError(f"port {port} is outside 0..{MAX_PORT}")
    return port


def format_day_ahead_body(day_ahead: HourlyPriceSeries, day: date) -> str:
    """ComEd's day-ahead text for one Chicago day: one entry per wall-clock hour, month 0-based.

    The 25-hour day has 24 entries (the repeated 01:00 hour once, its first occurrence); the
    23-hour day has 23. Hours missing from the series are left out.
    """
    start, end = local_day_bounds_utc(day)
    entries: dict[int, float] = {}
    for hour_utc in range(start, end, 3600):
        local = datetime.fromtimestamp(hour_utc, UTC).astimezone(CHICAGO)
        offset = (hour_utc - day_ahead.start_utc) // 3600
        if local.hour in entries or not 0 <= offset < len(day_ahead):
            continue
        price = float(day_ahead.prices_cents_per_kwh[offset])
        if math.isfinite(price):
            entries[local.hour] = price
    rows = [
        f"[Date.UTC({day.year},{day.month - 1},{day.day},{hour},0,0), {price}]"
        for hour, price in entries.items()
    ]
    return "[" + ", ".join(rows) + "]"


@dataclass(frozen=True)
class ShiftedSeries:
    """A historic series moved forward by `shift_s` (whole weeks) to play around today."""

    points: list[PricePoint]
    day_ahead: HourlyPriceSeries | None
    shift_s: int

    @property
    def weeks(self) -> int:
        """The shift in weeks."""
        return self.shift_s // WEEK_S

    @property
    def prints_from_utc(self) -> int:
        """The stamp of the first print served."""
        return self.points[0].epoch_s

    @property
    def prints_until_utc(self) -> int:
        """The stamp of the last print served: after it the feed has nothing new."""
        return self.points[-1].epoch_s

    @property
    def day_ahead_until_utc(self) -> int | None:
        """Exclusive end of the last day-ahead hour with a price (None: no day-ahead)."""
        return None if self.day_ahead is None else priced_until_utc(self.day_ahead)

    def describe(self) -> str:
        """One line for the operator: the shift and what is served until when."""
        days = self.shift_s // (24 * 3600)
        text = (
            f"shifted by {self.weeks} weeks ({days} days: weekdays kept), prints "
            f"{format_iso_utc(self.prints_from_utc)} … {format_iso_utc(self.prints_until_utc)}"
        )
        until = self.day_ahead_until_utc
        if until is not None:
            text += f", day-ahead until {format_iso_utc(until)}"
        return text


def priced_until_utc(series: HourlyPriceSeries) -> int:
    """Exclusive end of the series' last hour that has a price (its trailing gaps cut)."""
    priced = [i for i, p in enumerate(series.prices_cents_per_kwh) if math.isfinite(p)]
    if not priced:
        raise ValueError(f"{series.source or 'day-ahead series'}: no day-ahead prices")
    return series.hour_start_utc(priced[-1]) + HOUR_S


def shift_weeks(series_end_utc: int, now_utc: float) -> int:
    """Whole weeks that move a series ending at `series_end_utc` to end at or after the end of
    tomorrow (Chicago) as of `now_utc`, and less than a week later.

    Weeks, not days: prices have a weekly shape (weekends are cheaper), so a Saturday's prints
    stay on a Saturday. A UTC shift keeps the day-ahead prices beside the prints they priced;
    only the hour of the Chicago clock moves by one when the series' daylight-saving time
    differs from today's. Tomorrow, not today: from 16:30 today the day-ahead feed serves
    tomorrow's prices, and a day-ahead profile deciding after 17:00 needs them.
    """
    target_utc = local_day_bounds_utc(chicago_day(int(now_utc)) + timedelta(days=1))[1]
    return -(-(target_utc - series_end_utc) // WEEK_S)


def shift_to_now(
    points: Sequence[PricePoint],
    day_ahead: HourlyPriceSeries | None,
    now_utc: float,
    source: str = "the prices",
) -> ShiftedSeries:
    """The prints (and day-ahead prices) moved by `shift_weeks` of the earlier of their ends,
    so that both cover tomorrow; what is revealed when is the server's clock's business.

    A PriceSeriesTooShortError when the shifted prints do not reach `HISTORY_HOURS` before
    `now_utc`: the controller's first decision would idle for lack of history.
    """
    ordered = sorted(points)
    if not ordered:
        raise ValueError(f"{source}: no prints to serve")
    end_utc = ordered[-1].epoch_s
    if day_ahead is not None:
        end_utc = min(end_utc, priced_until_utc(day_ahead))
    shift_s = shift_weeks(end_utc, now_utc) * WEEK_S
    shifted = ShiftedSeries(
        [PricePoint(p.millis_utc + shift_s * 1000, p.price_cents_per_kwh) for p in ordered],
        None if day_ahead is None else _shifted_hours(day_ahead, shift_s),
        shift_s,
    )
    history_s = int(now_utc) - shifted.prints_from_utc
    if history_s < HISTORY_HOURS * HOUR_S:
        raise PriceSeriesTooShortError(
            source,
            max(0, history_s // HOUR_S),
            HISTORY_HOURS,
            f"{source}: shifted by {shifted.weeks} weeks to end tomorrow, its prints start "
            f"{format_iso_utc(shifted.prints_from_utc)}, only {max(0, history_s) // HOUR_S} h "
            f"before now; the controller observes {HISTORY_HOURS} h, so give at least "
            "10 days of prints (e.g. `rtp-battery prices import --comed-raw`)",
        )
    return shifted


def _shifted_hours(series: HourlyPriceSeries, shift_s: int) -> HourlyPriceSeries:
    return HourlyPriceSeries(
        series.start_utc + shift_s,
        series.prices_cents_per_kwh,
        series.n_intervals,
        name=series.name,
        source=series.source,
    )


def load_text_recording(path: Path) -> list[PricePoint]:
    """Read a `format=text` recording (several exports may be joined by `,,`)."""
    text = path.read_text(encoding="utf-8")
    exports = [part for part in text.strip().split(",,") if part.strip()]
    return merge_points(parse_feed_body(part) for part in exports)


def _local_to_millis(stamp: str, *, latest: bool) -> int:
    naive = datetime.strptime(stamp, "%Y%m%d%H%M")
    # an ambiguous wall time (DST fall-back) is read as widely as possible
    return int(naive.replace(tzinfo=CHICAGO, fold=1 if latest else 0).timestamp()) * 1000


class ComedApiServer:
    """Threaded HTTP server; use as a context manager or call start()/stop()."""

    def __init__(
        self,
        points: Sequence[PricePoint],
        now_utc: Callable[[], float] = time.time,
        fault: FaultHook | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        day_ahead: HourlyPriceSeries | None = None,
        publication_delay_s: float = 0.0,
        interval_stamp: IntervalStamp = "end",
    ) -> None:
        self.day_ahead = day_ahead
        self.publication_delay_s = publication_delay_s
        """A print is served only this long after its interval ends (core/slots.py's timing
        model; 0 = as soon as the interval is over, the hourly replay's rule)."""
        self._stamp_to_end_ms = 300_000 if interval_stamp == "start" else 0
        self._millis = [p.millis_utc for p in sorted(points)]
        self._prices = [p.price_cents_per_kwh for p in sorted(points)]
        self.now_utc = now_utc
        self.fault = fault
        self.requests: list[dict[str, str]] = []
        what = "ComEd-compatible API"
        if not 0 <= port <= MAX_PORT:
            raise PortBindError(what, host, port, f"the port must be 0..{MAX_PORT} (0: free port)")
        try:
            self._httpd = ThreadingHTTPServer((host, port), self._handler())
        except (OSError, OverflowError) as error:
            raise PortBindError.from_os_error(what, host, port, error) from None
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        """URL to give a ComedClient."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/api"

    @property
    def day_ahead_url(self) -> str:
        """URL of the day-ahead feed (ComEd's `rrtp/ServletFeed`)."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/rrtp/ServletFeed"

    def _day_ahead_body(self, params: dict[str, str], now_utc: float) -> str:
        try:
            day = datetime.strptime(params.get("date", ""), "%Y%m%d").date()
        except ValueError:
            return "[]"
        if params["type"] == "daynexttomorrow":
            day += timedelta(days=1)
        published = datetime.combine(day - timedelta(days=1), PUBLISHED_AT_LOCAL, CHICAGO)
        if self.day_ahead is None or now_utc < published.timestamp():
            return "[]"
        return format_day_ahead_body(self.day_ahead, day)

    def _window(self, lo_ms: int, hi_ms: int) -> list[tuple[int, float]]:
        lo = bisect.bisect_left(self._millis, lo_ms)
        hi = bisect.bisect_right(self._millis, hi_ms)
        return list(zip(self._millis[lo:hi], self._prices[lo:hi], strict=True))[::-1]

    def answer(self, params: dict[str, str], now_utc: float | None = None) -> tuple[int, str]:
        """Status and body for a query at `now_utc` (default: the server's clock)."""
        clock_ms = int((self.now_utc() if now_utc is None else now_utc) * 1000)
        kind = params.get("type", "")
        if kind in ("daynexttoday", "daynexttomorrow"):
            return 200, self._day_ahead_body(params, clock_ms / 1000)
        # the newest stamp served: its interval has ended a publication delay ago
        now_ms = clock_ms - int(self.publication_delay_s * 1000) - self._stamp_to_end_ms
        if kind == "5minutefeed":
            if "datestart" in params and "dateend" in params:
                try:
                    rows = self._window(
                        _local_to_millis(params["datestart"], latest=False),
                        min(_local_to_millis(params["dateend"], latest=True), now_ms),
                    )
                except ValueError:
                    return 200, "[]"
            else:
                rows = self._window(now_ms - DAY_MS + 1, now_ms)
        elif kind == "currenthouraverage":
            hour_start = clock_ms - clock_ms % 3_600_000
            current = self._window(hour_start + 1, now_ms) or self._window(0, now_ms)[:1]
            mean = sum(p for _, p in current) / len(current) if current else 0.0
            rows = [(current[0][0], round(mean, 1))] if current else []
        else:
            return 200, UNKNOWN_TYPE_BANNER
        if params.get("format") == "text":
            return 200, ",".join(f"{m}:{p}" for m, p in rows)
        return 200, json.dumps([{"millisUTC": str(m), "price": str(p)} for m, p in rows])

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"  # keep-alive: one connection for a whole replay
            disable_nagle_algorithm = True  # headers and body leave at once

            def do_GET(self) -> None:
                query = parse_qs(urlparse(self.path).query)
                params = {k: v[-1] for k, v in query.items()}
                server.requests.append(params)
                fault = server.fault(params) if server.fault else None
                if fault is not None and not fault.real_body:
                    time.sleep(fault.delay_s)
                    status, body = fault.status, fault.body
                else:
                    status, body = server.answer(params)
                data = body.encode("utf-8")
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "text/html;charset=UTF-8")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    if fault is not None and fault.dribble_s > 0:
                        self._dribble(data, fault.dribble_s)
                    else:
                        self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a timeout test): nothing to tell it

            def _dribble(self, data: bytes, every_s: float) -> None:
                """One byte at a time, `every_s` apart, until the client hangs up."""
                for index in range(len(data)):
                    self.wfile.write(data[index : index + 1])
                    self.wfile.flush()
                    time.sleep(every_s)

            def log_message(self, format: str, *args: object) -> None:
                return  # quiet: the replay prints its own progress

        return Handler

    def start(self) -> ComedApiServer:
        """Serve in a daemon thread."""
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, daemon=True, name="comed-api"
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self._httpd.shutdown()
        self._httpd.server_close()

    def __enter__(self) -> ComedApiServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
