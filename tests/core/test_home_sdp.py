"""`sdp_mpc` behind the meter (core/home_sdp.py): with export "full" and no load it values
every level as the arbitrage `sdp_mpc` does; with export "none" a discharge is worth only
the load it covers; it plans from the run's anchor, so a planner started mid-day plans what
one that ran all day plans; and it solves again only when the run or the anchored load
changes."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.cadence import FIVE_MINUTES
from controller.core.deviation_model import fit_deviation_model
from controller.core.home import HOME_UNITS_PER_KWH, HomeBattery, HomeRule
from controller.core.home_energy import HomeEnergy
from controller.core.home_nowcast import step_inputs
from controller.core.home_rollout import HomeMarket, home_rollout
from controller.core.home_sdp import HomeSdpPlanner, HomeSdpRule
from controller.core.intra_hour import SlotView
from controller.core.sdp import SdpPlanner
from tests.intra_hour_market import START_UTC, spiky_market

SMALL = BatterySpec(capacity_kwh=2.0, max_energy_per_hour_kwh=1.0)
"""A small battery: 241 home levels keep a solve's tables a few tens of MB."""
WEEK = 7 * 288


def _views() -> list[tuple[int, int]]:
    return [(60, 3), (70, 0), (75, 11), (83, 6)]  # mornings, afternoons, after 17:00


def test_full_export_without_load_is_the_arbitrage_sdp() -> None:
    market = spiky_market()
    model = fit_deviation_model(market, 0, 48)
    arbitrage = SdpPlanner(SMALL, model, 1)
    home = HomeSdpPlanner(HomeBattery(SMALL, HomeRule("full"), FIVE_MINUTES), model, 1)
    units = arbitrage.levels_kwh * HOME_UNITS_PER_KWH
    np.testing.assert_allclose(units, np.round(units), atol=1e-9)  # its levels are units
    for hour, slot in _views():
        view = SlotView(market, hour, slot, 1)
        expected = arbitrage.q_table(view)
        got = home.q_rows(view, np.zeros(WEEK + hour * 12), np.round(units).astype(np.int64))
        assert got is not None
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-9)


def test_without_export_or_load_a_discharge_is_worth_idling() -> None:
    market = spiky_market()
    home = HomeSdpPlanner(
        HomeBattery(SMALL, HomeRule("none"), FIVE_MINUTES), fit_deviation_model(market, 0, 48)
    )
    q = home.q_rows(SlotView(market, 70, 4, 1), np.zeros(WEEK + 840))
    assert q is not None
    np.testing.assert_array_equal(q[:, Action.DISCHARGE], q[:, Action.IDLE])
    full = HomeSdpPlanner(
        HomeBattery(SMALL, HomeRule("full"), FIVE_MINUTES), fit_deviation_model(market, 0, 48)
    ).q_rows(SlotView(market, 70, 4, 1), np.zeros(WEEK + 840))
    assert full is not None and np.any(full[:, Action.DISCHARGE] > full[:, Action.IDLE] + 1e-6)


def _home(hours: int = 96) -> tuple[object, HomeMarket, np.ndarray]:
    market = spiky_market(hours=hours)
    rng = np.random.default_rng(5)
    n = hours * 12 + WEEK
    load = HomeEnergy(START_UTC - 7 * 86_400, 300, rng.gamma(2.0, 0.03, n), np.zeros(n))
    home = HomeMarket.over_hours(
        market.billed_cents_per_kwh, market.start_utc, load, FIVE_MINUTES, 48, hours
    )
    history = load.net_kwh(home.start_utc - 7 * 86_400, WEEK, 300)
    return market, home, history


def test_a_planner_started_mid_day_plans_what_one_that_ran_all_day_plans() -> None:
    market, home, history = _home()
    battery = HomeBattery(SMALL, HomeRule("none"), FIVE_MINUTES)
    model = fit_deviation_model(market, 0, 48)  # type: ignore[arg-type]
    inputs = step_inputs(market, home, 48, history)  # type: ignore[arg-type]
    walked = HomeSdpPlanner(battery, model)
    tables = [walked.q_rows(*inputs(step)) for step in range(len(home))]
    for step in (7, 150, 400, 500):
        fresh, kept = HomeSdpPlanner(battery, model).q_rows(*inputs(step)), tables[step]
        assert fresh is not None and kept is not None
        np.testing.assert_allclose(fresh, kept, rtol=1e-12, atol=1e-9)
    assert walked.solves <= 2 * (len(home) // 288 + 2)  # at the anchors, not every step


def test_the_rule_saves_on_the_bill_within_the_rules() -> None:
    market, home, history = _home()
    battery = HomeBattery(SMALL, HomeRule("none"), FIVE_MINUTES)
    model = fit_deviation_model(market, 0, 48)  # type: ignore[arg-type]
    rule = HomeSdpRule(battery, market, home, 48, model, history_net_kwh=history)  # type: ignore[arg-type]
    result = home_rollout(battery, home, rule)
    assert result.total_savings_usd > 0
    assert np.all(result.meter_kwh >= -1e-9)  # export none: nothing ever leaves the house


def test_it_refuses_an_hourly_home_battery() -> None:
    market = spiky_market()
    with pytest.raises(ValueError, match="5-minute"):
        HomeSdpPlanner(HomeBattery(SMALL, HomeRule("none")), fit_deviation_model(market, 0, 48))
