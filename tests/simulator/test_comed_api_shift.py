"""The ComEd stand-in shifted to now (`simulator comed-api --shift-to-now`): a historic series
moved forward by whole weeks, each print revealed once the (injected) clock has passed its
publication, each day-ahead day from 16:30 Chicago the day before — over real HTTP on
127.0.0.1 through the controller's own ComEd client."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

import pytest

from controller.adapters.comed.client import ComedClient
from controller.core.day_ahead import chicago_day, local_day_bounds_utc, published_until_utc
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import CHICAGO, HOUR_S
from controller.errors import PriceSeriesTooShortError
from controller.price_files import load_price_file
from simulator.world.comed_api import (
    WEEK_S,
    ComedApiServer,
    ShiftedSeries,
    load_text_recording,
    shift_to_now,
    shift_weeks,
)
from simulator.world.replay_api import prints_for_hours
from simulator.world.synthetic import synthetic_series

NOW = int(datetime(2026, 12, 18, 15, 0, tzinfo=UTC).timestamp())  # a Friday, 09:00 CST
DELAY_S = 300


@pytest.fixture
def shifted(comed_raw_2024: Path, comed_da_2024_csv: Path) -> ShiftedSeries:
    """The real May–Jul 2024 prints and Jun–Jul 2024 day-ahead prices, shifted to NOW."""
    return shift_to_now(
        load_text_recording(comed_raw_2024), load_price_file(comed_da_2024_csv), NOW
    )


class Clock:
    """The server's injected clock: tests set it, nothing sleeps."""

    def __init__(self, now_utc: float) -> None:
        self.now_utc = now_utc

    def __call__(self) -> float:
        return self.now_utc


@pytest.fixture
def served(shifted: ShiftedSeries) -> Iterator[tuple[ComedApiServer, ComedClient, Clock]]:
    clock = Clock(NOW)
    server = ComedApiServer(
        shifted.points, clock, day_ahead=shifted.day_ahead, publication_delay_s=DELAY_S
    )
    with server:
        yield server, ComedClient(server.base_url, server.day_ahead_url, max_attempts=1), clock


def _tomorrow_end_utc(now_utc: int) -> int:
    return local_day_bounds_utc(chicago_day(now_utc) + timedelta(days=1))[1]


@pytest.mark.parametrize(
    "now_utc",
    [
        NOW,
        int(datetime(2026, 3, 8, 12, tzinfo=UTC).timestamp()),  # spring forward in Chicago
        int(datetime(2026, 11, 1, 4, tzinfo=UTC).timestamp()),  # fall back, late evening
        int(datetime(2027, 7, 3, 23, tzinfo=UTC).timestamp()),
    ],
)
def test_the_shift_is_whole_weeks_ending_tomorrow_or_within_the_week(now_utc: int) -> None:
    series_end_utc = int(datetime(2024, 8, 1, 4, tzinfo=UTC).timestamp())
    weeks = shift_weeks(series_end_utc, now_utc)
    end = series_end_utc + weeks * WEEK_S
    assert _tomorrow_end_utc(now_utc) <= end < _tomorrow_end_utc(now_utc) + WEEK_S


def test_the_real_series_lands_on_the_same_weekdays_and_covers_tomorrow(
    shifted: ShiftedSeries, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    original = load_text_recording(comed_raw_2024)
    assert shifted.shift_s % WEEK_S == 0 and shifted.weeks > 100
    first = datetime.fromtimestamp(original[0].epoch_s, UTC)
    moved = datetime.fromtimestamp(shifted.prints_from_utc, UTC)
    assert moved.weekday() == first.weekday() and moved.time() == first.time()
    assert [p.price_cents_per_kwh for p in shifted.points] == [
        p.price_cents_per_kwh for p in original
    ]
    assert shifted.day_ahead is not None and shifted.day_ahead_until_utc is not None
    day_ahead = load_price_file(comed_da_2024_csv)
    assert shifted.day_ahead.start_utc == day_ahead.start_utc + shifted.shift_s
    assert shifted.day_ahead_until_utc >= _tomorrow_end_utc(NOW)
    assert shifted.prints_until_utc >= _tomorrow_end_utc(NOW)
    assert "weeks" in shifted.describe() and "day-ahead until" in shifted.describe()


def test_each_print_appears_once_the_clock_has_passed_its_publication(
    served: tuple[ComedApiServer, ComedClient, Clock], shifted: ShiftedSeries
) -> None:
    _, client, clock = served
    historic = {p.epoch_s - shifted.shift_s: p.price_cents_per_kwh for p in shifted.points}
    latest = client.latest_prints()
    assert latest[-1].epoch_s == NOW - DELAY_S  # 14:55Z: its interval ended 300 s ago
    assert latest[-1].price_cents_per_kwh == historic[NOW - DELAY_S - shifted.shift_s]
    assert latest[0].epoch_s > NOW - DELAY_S - 24 * HOUR_S  # the live feed: its last day
    clock.now_utc = NOW + 299
    assert client.latest_prints()[-1].epoch_s == NOW - DELAY_S
    assert client.prints_between(NOW - HOUR_S, NOW + HOUR_S)[-1].epoch_s == NOW - DELAY_S
    clock.now_utc = NOW + 300
    newest = client.latest_prints()[-1]
    assert newest.epoch_s == NOW and newest.price_cents_per_kwh == historic[NOW - shifted.shift_s]
    backfill = client.prints_between(NOW - 50 * HOUR_S, NOW)  # the history a decision observes
    assert len(backfill) > 50 * 11


def _chicago(day: date, hour: int, minute: int = 0) -> float:
    return datetime(day.year, day.month, day.day, hour, minute, tzinfo=CHICAGO).timestamp()


def test_tomorrows_day_ahead_is_served_from_16_30_chicago_today(
    served: tuple[ComedApiServer, ComedClient, Clock], shifted: ShiftedSeries
) -> None:
    _, client, clock = served
    today = chicago_day(NOW)
    assert len(client.day_ahead(today, tomorrow=False)) == 24  # today's is always there
    clock.now_utc = _chicago(today, 16, 29)
    assert client.day_ahead(today, tomorrow=True) == []
    clock.now_utc = _chicago(today, 16, 30)
    tomorrow = client.day_ahead(today, tomorrow=True)
    assert shifted.day_ahead is not None
    assert [p.price_cents_per_kwh for p in tomorrow] == [
        shifted.day_ahead.prices_cents_per_kwh[shifted.day_ahead.index_of(p.hour_start_utc)]
        for p in tomorrow
    ]
    assert [p.hour_start_utc for p in tomorrow] == list(
        range(*local_day_bounds_utc(today + timedelta(days=1)), HOUR_S)
    )


def test_every_hour_sees_the_day_ahead_hours_the_publication_rule_says_it_knows(
    served: tuple[ComedApiServer, ComedClient, Clock],
) -> None:
    """The controller's rule (core/day_ahead.published_until_utc) is what the daemon trusts;
    the stand-in must have published at least that much at each of today's hours (HH:02)."""
    _, client, clock = served
    today = chicago_day(NOW)
    start, end = local_day_bounds_utc(today)
    for hour_utc in range(start, end, HOUR_S):
        clock.now_utc = hour_utc + 120
        day = chicago_day(hour_utc)
        served_hours = {p.hour_start_utc for p in client.day_ahead(day, tomorrow=False)}
        served_hours |= {p.hour_start_utc for p in client.day_ahead(day, tomorrow=True)}
        known = set(range(hour_utc, published_until_utc(hour_utc), HOUR_S))
        assert known <= served_hours, datetime.fromtimestamp(hour_utc, CHICAGO)


def test_a_series_too_short_for_the_observed_history_is_refused() -> None:
    start = int(datetime(2024, 7, 29, 5, tzinfo=UTC).timestamp())
    three_days = prints_for_hours(synthetic_series(start, 72, seed=1))
    with pytest.raises(PriceSeriesTooShortError, match="at least 10 days"):
        shift_to_now(three_days, None, NOW, "short.csv")


def test_without_day_ahead_the_prints_alone_set_the_shift() -> None:
    start = int(datetime(2024, 6, 1, 5, tzinfo=UTC).timestamp())
    series: HourlyPriceSeries = synthetic_series(start, 30 * 24, seed=2)
    shifted = shift_to_now(prints_for_hours(series), None, NOW)
    assert shifted.day_ahead is None and shifted.day_ahead_until_utc is None
    assert _tomorrow_end_utc(NOW) <= shifted.prints_until_utc < _tomorrow_end_utc(NOW) + WEEK_S
