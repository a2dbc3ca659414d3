"""ComEd's wire formats → validated prints and hourly day-ahead prices (the ComEd adapter).

5-minute feed (see docs/ARCHITECTURE.md): JSON `[{"millisUTC": "1717218000000", "price": "2.3"},
…]` (strings, newest first, served as text/html) or text `millisUTC:price,…`. A structurally
bad row (wrong fields, a stamp or a price that is not a number) rejects the whole body: a mixed
batch never half-applies. A single *implausible* price (not finite, or beyond ±1000 ¢/kWh) is
dropped alone and reported (`FeedParse.implausible`); its hour is then judged by the
≥ 10-of-12 rule like any hour with a missing print. Prices may be negative.

Day-ahead feed (`rrtp/ServletFeed`): JavaScript-like text, parsed whole (`parse_day_ahead_body`).

Raw exports (`parse_raw_export`): several text-format bodies joined by `,,` (how a month-by-month
download of the API is usually saved, e.g. ../shared's `raw/` file); the same stamp in two
exports must carry the same price.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from datetime import UTC, date, datetime

from controller.core.day_ahead import local_day_bounds_utc
from controller.core.errors import PriceFeedMalformed
from controller.core.prices import HourlyPrice
from controller.core.prints import PRINT_LIMIT_CENTS_PER_KWH, PricePoint, merge_points, plausible
from controller.core.timestamps import CHICAGO, FIVE_MINUTES_S, HOUR_S

__all__ = ["FeedParse", "parse_day_ahead_body", "parse_feed", "parse_feed_body", "parse_raw_export"]


def _parse_millis(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise PriceFeedMalformed(f"{where}: millisUTC {value!r} is not a string of digits")
    text = str(value).strip()
    if not text.isdigit():
        raise PriceFeedMalformed(f"{where}: millisUTC {value!r} is not a string of digits")
    millis = int(text)
    if millis % (FIVE_MINUTES_S * 1000):
        raise PriceFeedMalformed(f"{where}: millisUTC {millis} is not on a 5-minute boundary")
    return millis


def _parse_price(value: object, where: str) -> float:
    """A number (maybe implausible: `plausible` decides); anything else is malformed."""
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise PriceFeedMalformed(f"{where}: price {value!r} is not a number")
    try:
        return float(value)
    except ValueError:
        raise PriceFeedMalformed(f"{where}: price {value!r} is not a number") from None


@dataclass(frozen=True)
class FeedParse:
    """A parsed body: the plausible prints (oldest first) and the ones dropped."""

    points: tuple[PricePoint, ...]
    implausible: tuple[PricePoint, ...] = ()


def _from_json(data: object) -> list[PricePoint]:
    if not isinstance(data, list):
        raise PriceFeedMalformed(f"expected a JSON array of prints, got {type(data).__name__}")
    points = []
    for index, row in enumerate(data):
        where = f"row {index}"
        if not isinstance(row, dict) or "millisUTC" not in row or "price" not in row:
            raise PriceFeedMalformed(
                f"{where}: expected keys millisUTC and price, got {row!r}"[:200]
            )
        points.append(
            PricePoint(_parse_millis(row["millisUTC"], where), _parse_price(row["price"], where))
        )
    return points


def _from_text(body: str) -> list[PricePoint]:
    points = []
    for index, item in enumerate(body.strip().split(",")):
        millis, sep, price = item.partition(":")
        if not sep:
            raise PriceFeedMalformed(f"item {index}: {item[:40]!r} is not millisUTC:price")
        points.append(
            PricePoint(_parse_millis(millis, f"item {index}"), _parse_price(price, f"item {index}"))
        )
    return points


def parse_feed_body(body: str) -> list[PricePoint]:
    """The plausible prints of a 5minutefeed body, oldest first (see `parse_feed`)."""
    return list(parse_feed(body).points)


def parse_feed(body: str) -> FeedParse:
    """Parse a 5minutefeed body (JSON or text format); implausible prints are set aside.

    Raises PriceFeedMalformed for HTML, non-JSON text, bad rows or duplicate stamps. An empty
    array parses to no prints; whether that is acceptable is the caller's call.
    """
    text = body.strip().lstrip("\ufeff")
    if not text:
        raise PriceFeedMalformed("empty response body")
    if text.startswith("<"):
        raise PriceFeedMalformed(f"HTML instead of prices: {text[:60]!r}")
    if text[0] in "[{":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise PriceFeedMalformed(f"invalid JSON ({error.msg} at char {error.pos})") from None
        points = _from_json(data)
    elif text[0].isdigit():
        points = _from_text(text)
    else:
        raise PriceFeedMalformed(f"not a price feed: {text[:60]!r}")
    stamps = [p.millis_utc for p in points]
    if len(set(stamps)) != len(stamps):
        raise PriceFeedMalformed("duplicate millisUTC stamps in one response")
    ordered = sorted(points)
    return FeedParse(
        tuple(p for p in ordered if plausible(p)), tuple(p for p in ordered if not plausible(p))
    )


def parse_raw_export(text: str) -> FeedParse:
    """Prints of a saved export: text-format bodies joined by `,,`, merged and sorted."""
    bodies = [body for body in text.strip().lstrip("\ufeff").split(",,") if body.strip()]
    if not bodies:
        raise PriceFeedMalformed("empty export")
    parsed = [parse_feed(body) for body in bodies]
    return FeedParse(
        tuple(merge_points(p.points for p in parsed)),
        tuple(sorted(q for p in parsed for q in p.implausible)),
    )


_DATE_UTC = re.compile(
    r"\[\s*Date\.UTC\(\s*(\d{4})\s*,\s*(\d{1,2})\s*,\s*(\d{1,2})\s*,\s*(\d{1,2})\s*,"
    r"\s*(\d{1,2})\s*,\s*(\d{1,2})\s*\)\s*,\s*(-?\d+(?:\.\d+)?(?:[eE]-?\d+)?)\s*\]"
)


def parse_day_ahead_body(text: str, local_day: date) -> list[HourlyPrice]:
    """Day-ahead feed (`rrtp/ServletFeed?type=daynexttoday|daynexttomorrow`) → hourly prices.

    Wire format (docs/ARCHITECTURE.md): `[[Date.UTC(2025,10,2,0,0,0), 4.3], …]` — JavaScript-like
    text, the month zero-based, and the fields Chicago wall-clock hour starts despite `Date.UTC`.
    `[]` means "not published yet" and gives an empty list. Every entry must parse, belong to
    `local_day`, fall on a whole hour and appear once, or the whole body is rejected. DST: on the
    25-hour day the feed has 24 entries, so the price of the repeated 01:00 wall-clock hour is
    used for both of its UTC hours; on the 23-hour day an entry for the missing 02:00 is dropped.
    """
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise PriceFeedMalformed(f"expected a day-ahead price array, got {body[:60]!r}")
    inner = body[1:-1].strip()
    if not inner:
        return []
    matches = list(_DATE_UTC.finditer(inner))
    leftover = _DATE_UTC.sub("", inner).replace(",", "").strip()
    if not matches or leftover or len(matches) != inner.count("Date.UTC"):
        raise PriceFeedMalformed(f"day-ahead entries do not parse: {inner[:80]!r}")
    prices: dict[int, float] = {}
    for match in matches:
        year, month0, day, hour, minute, second = (int(g) for g in match.groups()[:6])
        where = f"day-ahead {match.group(0)[:40]}"
        price = _parse_price(match.group(7), where)
        if abs(price) > PRINT_LIMIT_CENTS_PER_KWH:  # an hourly feed: no print to drop alone
            raise PriceFeedMalformed(f"{where}: price {price!r} is not a plausible ¢/kWh value")
        if (year, month0 + 1, day) != (local_day.year, local_day.month, local_day.day):
            raise PriceFeedMalformed(
                f"day-ahead entry {match.group(0)[:40]!r} is not on {local_day.isoformat()}"
            )
        if minute or second or not 0 <= hour <= 23:
            raise PriceFeedMalformed(f"day-ahead entry {match.group(0)[:40]!r} is not an hour")
        if hour in prices:
            raise PriceFeedMalformed(f"day-ahead hour {hour}:00 appears twice")
        prices[hour] = price
    return _wall_clock_hours_to_utc(local_day, prices)


def _wall_clock_hours_to_utc(local_day: date, prices: dict[int, float]) -> list[HourlyPrice]:
    start, end = local_day_bounds_utc(local_day)
    points = []
    for hour_start_utc in range(start, end, HOUR_S):
        local_hour = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO).hour
        if local_hour in prices:
            points.append(HourlyPrice(hour_start_utc, prices[local_hour]))
    return points
