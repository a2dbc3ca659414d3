"""The 5-minute core: the slot battery, the timing model, hourly billing, the exact optimum and
the intra-hour baselines."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core import battery
from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.core.intra_hour import (
    IntraHourMarket,
    SlotView,
    slot_perfect_foresight,
    slot_rollout,
)
from controller.core.nowcast import hourly_day_ahead_mpc, nowcast_hour_mean, nowcast_mpc
from controller.core.optimum import Planner
from controller.core.profiles import LOSSY_BATTERY
from controller.core.slots import SlotBattery, SlotTiming
from tests.intra_hour_market import START_UTC, spiky_market


def test_twelve_charging_slots_are_exactly_one_hour() -> None:
    slots = SlotBattery(PAPER_BATTERY)
    assert slots.exact
    charge = 0.0
    for _ in range(12):
        charge = slots.step(charge, Action.CHARGE).charge_kwh
    assert charge == 5.0
    for _ in range(30):
        charge = slots.step(charge, Action.CHARGE).charge_kwh
    assert charge == 13.5  # the last slot clipped at full
    after = slots.step(charge, Action.DISCHARGE)
    assert after.charge_kwh == 13.5 - 5 / 12 and after.grid_kwh == -5 / 12


def test_the_paper_slot_levels_are_the_exact_units_of_1_12_kwh() -> None:
    planner = SlotBattery(PAPER_BATTERY).planner()
    units = planner.levels_kwh * 12
    assert len(units) == 66  # multiples of 5 from empty, 162 − multiples of 5 from full
    np.testing.assert_array_equal(units, np.round(units))
    assert set(np.round(units).astype(int)) == {5 * k for k in range(33)} | {
        162 - 5 * k for k in range(33)
    }


def test_the_lossy_battery_steps_like_battery_step_per_slot() -> None:
    slots = SlotBattery(LOSSY_BATTERY)
    assert not slots.exact
    assert slots.step(5.0, Action.CHARGE) == battery.step(slots.slot_spec, 5.0, Action.CHARGE)
    assert len(slots.planner().levels_kwh) < 2000  # the optimum's enumeration limit holds


@pytest.mark.parametrize(
    ("publication_s", "decision_s", "latency"), [(300, 30, 1), (60, 90, 0), (0, 0, 0), (600, 0, 2)]
)
def test_latency_follows_the_two_delays(publication_s: int, decision_s: int, latency: int) -> None:
    timing = SlotTiming(publication_s, decision_s)
    assert timing.latency_prints == latency
    slot_start = START_UTC + 3600
    known_end = timing.known_through_end_utc(slot_start)
    assert timing.print_known_utc(known_end) <= timing.decision_utc(slot_start)
    later = known_end + 300
    assert timing.print_known_utc(later) > timing.decision_utc(slot_start)


def test_a_view_hides_every_print_not_yet_known() -> None:
    market = spiky_market()
    view = SlotView(market, hour=60, slot=3, latency_prints=1)
    row = view.known_prints(60)
    assert np.isfinite(row[:2]).all() and np.isnan(row[2:]).all()
    start_view = SlotView(market, hour=60, slot=0, latency_prints=1)
    previous = start_view.known_prints(59)
    assert np.isnan(previous[11]) and np.isfinite(previous[10])
    assert start_view.last_known_print() == market.prints_cents_per_kwh[59, 10]
    history = start_view.hourly_history(48)
    assert history[-1] == pytest.approx(np.mean(market.prints_cents_per_kwh[59, :11]))


def test_decisions_never_depend_on_prints_not_yet_known() -> None:
    market = spiky_market()
    spec = PAPER_BATTERY
    base = slot_rollout(market, spec, nowcast_mpc(spec), 48, 80).actions.ravel()
    changed_any = False
    for hour in range(52, 76, 3):
        # a spike in the print of slot (hour, 5): with one print of latency, decisions up to and
        # including slot (hour, 6) cannot see it
        prints = market.prints_cents_per_kwh.copy()
        prints[hour, 5] += 80.0
        changed = IntraHourMarket(
            market.start_utc, prints, market.billed_cents_per_kwh, market.day_ahead
        )
        other = slot_rollout(changed, spec, nowcast_mpc(spec), 48, 80).actions.ravel()
        first_seen = (hour - 48) * 12 + 7
        np.testing.assert_array_equal(base[:first_seen], other[:first_seen])
        changed_any |= bool((base != other).any())
    assert changed_any  # a spike, once seen, changes the plan


def test_billing_is_the_hour_mean_and_profit_is_cash_plus_stored_value() -> None:
    market = spiky_market(spikes=False)
    spec = PAPER_BATTERY

    def charge_first_slot(view: SlotView, charge_kwh: float) -> Action:
        return Action.CHARGE if view.hour == 50 and view.slot == 0 else Action.IDLE

    result = slot_rollout(market, spec, charge_first_slot, 48, 60)
    billed = market.billed_cents_per_kwh
    assert result.cash_cents.sum() == pytest.approx(-5 / 12 * billed[50])
    assert result.profit_cents == pytest.approx(5 / 12 * (billed[59] - billed[50]))


def test_hourly_perfect_foresight_bounds_every_policy_and_is_reached_by_its_plan() -> None:
    market = spiky_market()
    for spec in (PAPER_BATTERY, LOSSY_BATTERY):
        best = slot_perfect_foresight(market, spec)
        plan = best.actions.reshape(-1, 12)

        def replay(view: SlotView, charge_kwh: float, plan: np.ndarray = plan) -> int:
            return int(plan[view.hour - 48, view.slot])

        assert slot_rollout(market, spec, replay).profit_cents == pytest.approx(best.value_cents)
        for decide in (nowcast_mpc(spec), hourly_day_ahead_mpc(spec, market)):
            assert slot_rollout(market, spec, decide).profit_cents <= best.value_cents + 1e-9
        # the hourly optimum (actions held for whole hours) cannot beat the slot optimum
        hourly = Planner(spec).solve(
            float(market.billed_cents_per_kwh[47]), market.billed_cents_per_kwh[48:]
        )
        assert hourly.value_cents <= best.value_cents + 1e-9


def test_the_nowcast_sees_a_spike_the_day_ahead_planner_misses() -> None:
    market = spiky_market()
    spec = PAPER_BATTERY
    nowcast = slot_rollout(market, spec, nowcast_mpc(spec))
    held = slot_rollout(market, spec, hourly_day_ahead_mpc(spec, market))
    assert nowcast.profit_cents > held.profit_cents
    assert (held.actions == held.actions[:, :1]).all()  # decided once per hour, held


def test_nowcast_hour_mean_estimates() -> None:
    market = spiky_market(spikes=False)
    view = SlotView(market, hour=60, slot=4, latency_prints=1)
    seen = market.prints_cents_per_kwh[60, :3]
    last = seen[-1]
    assert nowcast_hour_mean(view, "last", 9.0) == pytest.approx((seen.sum() + 9 * last) / 12)
    assert nowcast_hour_mean(view, "last_day_ahead", 9.0) == pytest.approx(
        (seen.sum() + 9 * (last + 9.0) / 2) / 12
    )


def test_carry_zero_is_the_plain_nowcast() -> None:
    market = spiky_market()
    spec = PAPER_BATTERY
    plain = slot_rollout(market, spec, nowcast_mpc(spec), 48, 80)
    carried = slot_rollout(market, spec, nowcast_mpc(spec, carry=(0.0, 0.0, 0.0)), 48, 80)
    np.testing.assert_array_equal(plain.actions, carried.actions)


def test_an_hour_with_no_known_print_yet_never_shows_its_billed_mean() -> None:
    market = spiky_market(spikes=False)
    prints = market.prints_cents_per_kwh.copy()
    prints[59, :11] = np.nan
    prints[59, 11] = 99.0  # the hour's only print, not yet known at slot 0 (latency 1)
    billed = market.billed_cents_per_kwh.copy()
    billed[59] = 99.0
    leaky = IntraHourMarket(market.start_utc, prints, billed, market.day_ahead)
    view = SlotView(leaky, hour=60, slot=0, latency_prints=1)
    assert view.hourly_history(48)[-1] == view.last_known_print() == billed[58]
    assert SlotView(leaky, hour=60, slot=1, latency_prints=1).hourly_history(48)[-1] == 99.0
    with pytest.raises(ValueError, match="history"):
        view.hourly_history(61)
