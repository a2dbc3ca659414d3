"""The load file: its format, its mistakes (each with its line), and the net load per step."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core.battery import PAPER_BATTERY
from controller.core.cadence import FIVE_MINUTES, HOURLY
from controller.core.errors import HomeEnergyCoverageError, HomeEnergyFileError
from controller.core.home import ARBITRAGE_RULE, HomeBattery, HomeRule
from controller.core.home_energy import HomeEnergy, format_home_csv, parse_home_csv
from controller.core.home_nowcast import HomeNowcastRule
from controller.core.home_planners import DayAheadHomePlanner, net_load_forecast
from controller.core.home_rollout import HomeMarket, home_rollout, monthly
from controller.core.intra_hour import SlotView, slot_rollout
from controller.core.market import Market
from controller.core.nowcast import nowcast_mpc
from controller.core.slots import SlotBattery
from tests.conftest import START_2024_UTC, random_series
from tests.intra_hour_market import START_UTC, spiky_market

HALF_HOURLY = """interval_end_utc,load_kwh,pv_kwh
2024-05-01T05:30:00Z,0.5,0
2024-05-01T06:00:00Z,0.7,0.1
2024-05-01T06:30:00Z,0.25,0.75
2024-05-01T07:00:00Z,0.3,0.5
"""


def test_round_trip_and_net_per_step() -> None:
    energy = parse_home_csv(HALF_HOURLY, "home.csv")
    assert (energy.start_utc, energy.interval_s, len(energy)) == (START_2024_UTC, 1800, 4)
    again = parse_home_csv(format_home_csv(energy))
    assert np.array_equal(again.load_kwh, energy.load_kwh)
    assert np.array_equal(again.pv_kwh, energy.pv_kwh)
    np.testing.assert_allclose(energy.net_kwh(START_2024_UTC, 2, HOURLY.step_s), [1.1, -0.7])
    slots = energy.net_kwh(START_2024_UTC, 12, FIVE_MINUTES.step_s)
    np.testing.assert_allclose(slots[:6], 0.5 / 6)
    np.testing.assert_allclose(slots[6:], 0.6 / 6)
    assert slots.sum() == pytest.approx(1.1)


@pytest.mark.parametrize(
    ("text", "line", "says"),
    [
        ("hour,load\n", 1, "is not interval_end_utc,load_kwh"),
        (HALF_HOURLY.replace("2024-05-01T06:30:00Z", "2024-05-01T07:30:00Z"), 5, "ascending"),
        (HALF_HOURLY.replace("2024-05-01T07:00:00Z", "2024-05-01T08:00:00Z"), 5, "missing"),
        (HALF_HOURLY.replace("0.7,0.1", "-0.7,0.1"), 3, "≥ 0"),
        (HALF_HOURLY.replace("0.7,0.1", "700,0.1"), 3, "in Wh"),
        (HALF_HOURLY.replace("0.7,0.1", "nan,0.1"), 3, "finite"),
        (HALF_HOURLY.replace("0.7,0.1", "0.7"), 3, "expected 3 fields"),
        (HALF_HOURLY.replace("2024-05-01T06:00:00Z", "2024-05-01 06:00"), 3, "no UTC offset"),
        (HALF_HOURLY.replace("T06:00:00Z", "T05:37:00Z"), 3, "intervals of 420 s"),
        (HALF_HOURLY.replace("T05:30", "T07:30"), 3, "not ascending"),
        (
            HALF_HOURLY.replace("T05:30", "T05:45")
            .replace("T06:00", "T06:15")
            .replace("T06:30", "T06:45")
            .replace("T07:00", "T07:15"),
            2,
            "marks",
        ),
    ],
)
def test_mistakes_name_the_line(text: str, line: int, says: str) -> None:
    with pytest.raises(HomeEnergyFileError, match=says) as caught:
        parse_home_csv(text, "home.csv")
    assert caught.value.line == line
    assert str(caught.value).startswith(f"home.csv:{line}: ")


def test_a_range_the_file_does_not_cover_is_refused() -> None:
    energy = parse_home_csv(HALF_HOURLY, "home.csv")
    with pytest.raises(HomeEnergyCoverageError, match="covers 2024-05-01T05:00:00Z"):
        energy.net_kwh(START_2024_UTC, 3, HOURLY.step_s)


def test_forecast_is_the_mean_of_the_same_step_on_known_days() -> None:
    known = np.concatenate([np.full(4, 1.0), np.full(4, 3.0)])  # two "days" of 4 steps
    np.testing.assert_allclose(net_load_forecast(known, 6, 4), [2, 2, 2, 2, 2, 2])
    assert net_load_forecast(np.zeros(0), 3, 4).tolist() == [0, 0, 0]


def test_day_ahead_planner_is_causal_and_solves_once_a_day() -> None:
    prices = random_series(24 * 6, seed=4)
    rng = np.random.default_rng(0)
    load = rng.gamma(2.0, 0.4, len(prices))
    home = HomeEnergy(prices.start_utc, 3600, load, np.zeros(len(prices)))
    battery = HomeBattery(PAPER_BATTERY, HomeRule("none"))
    market = Market(prices, prices)
    whole = HomeMarket.from_hourly(market, home, HOURLY, 1, len(prices))
    planner = DayAheadHomePlanner(battery, whole, prices)
    actions = home_rollout(battery, whole, planner).actions
    assert planner.solves <= 7
    # the future (prices and load after hour 70) does not change the first 70 hours' actions
    changed = HomeEnergy(
        prices.start_utc, 3600, np.where(np.arange(len(load)) > 70, 9.0, load), np.zeros(len(load))
    )
    other = HomeMarket.from_hourly(market, changed, HOURLY, 1, len(prices))
    again = home_rollout(battery, other, DayAheadHomePlanner(battery, other, prices)).actions
    assert np.array_equal(actions[:69], again[:69])
    result = home_rollout(battery, whole, planner)
    rows = monthly(result)
    assert [r.month for r in rows] == ["2024-05"]  # 2024-05-01T05Z is midnight in Chicago
    assert rows[0].savings_usd == pytest.approx(result.total_savings_usd)
    assert result.total_savings_usd > 0


def test_home_nowcast_without_load_is_the_arbitrage_nowcast_mpc() -> None:
    """Export everything, grid charging, no load: every step's command is nowcast_mpc's."""
    market = spiky_market(hours=96)
    zero = HomeEnergy(START_UTC, 300, np.zeros(96 * 12), np.zeros(96 * 12))
    battery = HomeBattery(PAPER_BATTERY, ARBITRAGE_RULE, FIVE_MINUTES)
    home = HomeMarket.over_hours(
        market.billed_cents_per_kwh, market.start_utc, zero, FIVE_MINUTES, 48, 96
    )
    planner = HomeNowcastRule(battery, market, home, 48)
    ours = home_rollout(battery, home, planner)
    theirs = slot_rollout(market, PAPER_BATTERY, nowcast_mpc(PAPER_BATTERY), 48, 96)
    assert np.array_equal(ours.actions, theirs.actions.ravel())
    assert ours.profit_cents == pytest.approx(theirs.profit_cents)
    assert planner.planner.solves <= 9  # once per published run (two a day), not per step


def test_home_nowcast_plans_better_than_an_arbitrage_plan_in_the_same_home() -> None:
    """Planning within the rules pays here: `nowcast_mpc`'s own commands, carried out by the
    home battery (export none, a steady 600 W load the week before shows), earn less than the
    home nowcast's plan (59 ¢ against 91 ¢ on this market; not a law — both are heuristics —
    but a plan blind to the load should not win on a load this plain)."""
    market = spiky_market(hours=96)
    week = 7 * 288
    load = np.full(96 * 12 + week, 0.05)  # 600 W: a discharge may cover 50 Wh a slot
    home_energy = HomeEnergy(START_UTC - week * 300, 300, load, np.zeros(len(load)))
    battery = HomeBattery(PAPER_BATTERY, HomeRule("none"), FIVE_MINUTES)
    home = HomeMarket.over_hours(
        market.billed_cents_per_kwh, market.start_utc, home_energy, FIVE_MINUTES, 48, 96
    )
    history = home_energy.net_kwh(home.start_utc - week * 300, week, 300)
    rule = HomeNowcastRule(battery, market, home, 48, history_net_kwh=history)
    planned = home_rollout(battery, home, rule)
    arbitrage = nowcast_mpc(PAPER_BATTERY)
    levels = SlotBattery(PAPER_BATTERY, FIVE_MINUTES).planner().levels_kwh

    def unaware_decide(step: int, charge: float) -> int:
        nearest = float(levels[np.abs(levels - charge).argmin()])  # its grid's nearest level
        return int(arbitrage(SlotView(market, 48 + step // 12, step % 12, 1), nearest))

    unaware = home_rollout(battery, home, unaware_decide)
    assert planned.profit_cents > unaware.profit_cents + 10  # more than a rounding's worth
    full = HomeBattery(PAPER_BATTERY, ARBITRAGE_RULE, FIVE_MINUTES)
    free = home_rollout(
        full, home, HomeNowcastRule(full, market, home, 48, history_net_kwh=history)
    )
    assert free.profit_cents > planned.profit_cents  # the spikes are worth exporting
