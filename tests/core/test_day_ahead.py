"""Day-ahead publication rule, the ComEd day-ahead feed format, and the observations built on it."""

from __future__ import annotations

from datetime import UTC, date, datetime

import numpy as np
import pytest

from controller.adapters.comed.feed import parse_day_ahead_body
from controller.core.accounting import rollout
from controller.core.baselines import day_ahead_mpc
from controller.core.battery import PAPER_BATTERY
from controller.core.day_ahead import (
    WINDOW_HOURS,
    day_ahead_window,
    published_until_utc,
)
from controller.core.market import Market, Period
from controller.core.observation import (
    DAY_AHEAD_OBSERVATION,
    HIST_OBSERVATION,
    ObservationBuilder,
    ObservationError,
)
from controller.core.observation_table import build_table, table_decide_fn
from controller.core.optimum import Planner
from controller.core.prices import HourlyPriceSeries
from controller.errors import PriceFeedMalformed
from tests.conftest import random_series


def utc(*args: int) -> int:
    return int(datetime(*args, tzinfo=UTC).timestamp())


def test_tomorrow_counts_as_published_from_the_17_00_chicago_decision_on() -> None:
    # 2024-06-10 16:00 CDT = 21:00Z: only today (ends 2024-06-11 05:00Z) is known
    assert published_until_utc(utc(2024, 6, 10, 21)) == utc(2024, 6, 11, 5)
    assert published_until_utc(utc(2024, 6, 10, 22)) == utc(2024, 6, 12, 5)
    assert published_until_utc(utc(2024, 6, 11, 4)) == utc(2024, 6, 12, 5)  # 23:00 CDT


def test_dst_days_have_23_and_25_published_hours() -> None:
    # 2025-03-08 17:00 CST (23:00Z): tomorrow is the 23-hour spring-forward day
    until = published_until_utc(utc(2025, 3, 8, 23))
    assert until - utc(2025, 3, 9, 6) == 23 * 3600
    # 2025-11-01 17:00 CDT (22:00Z): tomorrow is the 25-hour fall-back day
    until = published_until_utc(utc(2025, 11, 1, 22))
    assert until - utc(2025, 11, 2, 5) == 25 * 3600


def test_window_masks_unpublished_and_missing_hours() -> None:
    start = utc(2024, 6, 10, 5)
    prices = np.arange(72, dtype=np.float64)
    prices[3] = np.nan  # a gap in the day-ahead data
    series = HourlyPriceSeries(start, prices)
    at_16 = day_ahead_window(series, start + 16 * 3600, WINDOW_HOURS)
    assert np.isfinite(at_16[:8]).all() and np.isnan(at_16[8:]).all()
    at_17 = day_ahead_window(series, start + 17 * 3600, WINDOW_HOURS)
    assert np.isfinite(at_17[:31]).all() and np.isnan(at_17[31:]).all()
    assert np.isnan(day_ahead_window(series, start + 3 * 3600, 4)[0])


def test_window_gives_the_repeated_fall_back_hour_the_feeds_one_price() -> None:
    # 2025-11-02: 01:00 CDT is 06:00Z, 01:00 CST is 07:00Z; the feed has one 01:00 entry
    start = utc(2025, 11, 2, 5)
    series = HourlyPriceSeries(start, np.arange(25, dtype=np.float64))
    window = day_ahead_window(series, start, 25)
    assert list(window[:4]) == [0.0, 1.0, 1.0, 3.0]
    fed = parse_day_ahead_body(_body(2025, 10, 2, range(24)), date(2025, 11, 2))
    from_feed = HourlyPriceSeries.from_points(fed)
    assert np.array_equal(day_ahead_window(from_feed, start, 3), [0.5, 1.5, 1.5])


def _body(year: int, month0: int, day: int, hours: range, price: str = "{h}.5") -> str:
    rows = [f"[Date.UTC({year},{month0},{day},{h},0,0), {price.format(h=h)}]" for h in hours]
    return "[" + ", ".join(rows) + "]"


def test_day_ahead_feed_parses_zero_based_months_and_negative_prices() -> None:
    body = _body(2024, 5, 10, range(24), price="-{h}.25")  # month 5 = June
    prices = parse_day_ahead_body(body, date(2024, 6, 10))
    assert len(prices) == 24 and prices[0].hour_start_utc == utc(2024, 6, 10, 5)
    assert prices[3].price_cents_per_kwh == -3.25
    assert parse_day_ahead_body("[]", date(2024, 6, 10)) == []  # not published yet


def test_day_ahead_feed_dst_days_map_wall_clock_hours_to_utc() -> None:
    fall_back = parse_day_ahead_body(_body(2025, 10, 2, range(24)), date(2025, 11, 2))
    assert len(fall_back) == 25  # the repeated 01:00 hour gets its one price twice
    assert fall_back[1].price_cents_per_kwh == fall_back[2].price_cents_per_kwh == 1.5
    spring = parse_day_ahead_body(_body(2025, 2, 9, range(24)), date(2025, 3, 9))
    assert len(spring) == 23  # 02:00 does not exist that night
    assert 2.5 not in [p.price_cents_per_kwh for p in spring]


@pytest.mark.parametrize(
    "body",
    [
        "Servlet Feed 2.95-SGalertsSync",
        "<html>maintenance</html>",
        _body(2024, 6, 10, range(24)),  # July: the wrong day
        _body(2024, 5, 10, range(3)).replace("]]", "], [Date.UTC(2024,5,10,1,0,0), 2]]"),
        _body(2024, 5, 10, range(2)).replace("0,0)", "30,0)", 1),
        _body(2024, 5, 10, range(2)).replace("0.5", "x"),
        _body(2024, 5, 10, range(2)).replace("]]", "], junk]"),
        _body(2024, 5, 10, range(2)).replace("0.5", "1e9"),
    ],
)
def test_bad_day_ahead_bodies_are_rejected_whole(body: str) -> None:
    with pytest.raises(PriceFeedMalformed):
        parse_day_ahead_body(body, date(2024, 6, 10))


def _market(hours: int = 24 * 12, seed: int = 3) -> Market:
    series = random_series(hours, seed)
    noisy = series.prices_cents_per_kwh + np.random.default_rng(seed).normal(0, 0.5, hours)
    return Market(series, HourlyPriceSeries(series.start_utc, noisy), "test")


def test_day_ahead_observation_masks_and_needs_the_decided_hour() -> None:
    market = _market()
    builder = ObservationBuilder(DAY_AHEAD_OBSERVATION, PAPER_BATTERY)
    hour = 100
    window = market.day_ahead_at(hour, WINDOW_HOURS)
    assert window is not None
    obs = builder.build(market.prices.prices_cents_per_kwh[:hour], 8.5, 0, window)
    assert obs.shape == (DAY_AHEAD_OBSERVATION.length,) == (48 + 1 + 3 + 64 + 3,)
    known = obs[52 + 32 : 52 + 64]
    assert np.array_equal(known, np.isfinite(window[:32]).astype(np.float32))
    assert obs[48] == pytest.approx(8.5 / 13.5) and obs[-3:].max() == 0.0
    low, high = DAY_AHEAD_OBSERVATION.bounds(PAPER_BATTERY)
    assert (low <= obs).all() and (obs <= high).all()
    missing = window.copy()
    missing[0] = np.nan
    with pytest.raises(ObservationError, match="day-ahead price of the decided hour"):
        builder.build(market.prices.prices_cents_per_kwh[:hour], 0.0, 0, missing)


def test_plan_hint_argmax_is_the_day_ahead_mpc_action() -> None:
    market = _market()
    builder = ObservationBuilder(DAY_AHEAD_OBSERVATION, PAPER_BATTERY)
    mpc = day_ahead_mpc(PAPER_BATTERY, market.prices, market.day_ahead)  # type: ignore[arg-type]
    prices = market.prices.prices_cents_per_kwh
    for hour in range(60, 200, 7):
        for charge in Planner(PAPER_BATTERY).levels_kwh:
            window = market.day_ahead_at(hour, WINDOW_HOURS)
            hint = builder.build(prices[:hour], charge, market.prices.hour_start_utc(hour), window)
            assert int(np.argmax(hint[-3:])) == int(mpc(prices[:hour], charge))


@pytest.mark.parametrize("spec", [HIST_OBSERVATION, DAY_AHEAD_OBSERVATION])
def test_table_rows_are_the_live_observations_and_rewards_the_rollouts(spec) -> None:  # type: ignore[no-untyped-def]
    market = _market()
    builder = ObservationBuilder(spec, PAPER_BATTERY)
    period = Period(market, 60, 200)
    table = build_table(period, builder)
    prices = market.prices.prices_cents_per_kwh
    for i in (0, 17, 139):
        hour = 60 + i
        for s, level in enumerate(table.planner.levels_kwh):
            window = market.day_ahead_at(hour, WINDOW_HOURS)
            live = builder.build(prices[:hour], level, market.prices.hour_start_utc(hour), window)
            assert np.array_equal(table.rows[i, s], live)
    actions = np.random.default_rng(0).integers(0, 3, table.rows.shape[:2])
    taken, reward_cents = table.greedy_states(actions)
    result = rollout(market.prices, PAPER_BATTERY, table_decide_fn(table, actions), 60, 200)
    assert np.array_equal(taken, result.actions)
    assert reward_cents == pytest.approx(result.total_reward_cents, abs=1e-9)
