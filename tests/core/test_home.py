"""The battery behind the meter: physics against a plain restatement of the owner's rules, the
optimum against enumerating every command sequence, and against the arbitrage optimum."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY, BatterySpec
from controller.core.cadence import FIFTEEN_MINUTES, FIVE_MINUTES, HOURLY, Cadence
from controller.core.home import (
    ARBITRAGE_RULE,
    EXPORT_RULES,
    HomeBattery,
    HomeRule,
    idle_meter_kwh,
)
from controller.core.home_optimum import HomePlanner
from controller.core.home_rollout import HomeMarket, home_rollout
from controller.core.optimum import Planner
from controller.core.profiles import LOSSY_BATTERY
from controller.core.slots import SlotBattery
from tests.conftest import random_series

SMALL = BatterySpec(
    capacity_kwh=1.0,
    max_energy_per_hour_kwh=0.5,
    round_trip_efficiency=0.81,
    cycle_cost_cents_per_kwh=0.5,
    reserve_kwh=0.25,
    initial_charge_kwh=0.5,
)
RULES = [HomeRule(e, g) for e in EXPORT_RULES for g in (True, False)]


def reference_step(
    spec: BatterySpec, rule: HomeRule, cadence: Cadence, charge: float, action: Action, net: float
) -> tuple[float, float]:
    """(charge after, meter with − meter without), straight from the rules in the docs."""
    units, step_kwh, eta = 120, spec.max_energy_per_hour_kwh / cadence.steps_per_hour, 0.0
    eta = math.sqrt(spec.round_trip_efficiency)
    level = round(charge * units)
    stored = 0
    if action is Action.CHARGE:
        most = math.floor(step_kwh * eta * units + 1e-6)
        if not rule.grid_charging:
            most = min(most, math.floor(max(0.0, -net) * eta * units + 1e-6))
        stored = max(0, min(round(spec.capacity_kwh * units) - level, most))
        ac = stored / units / eta
    elif action is Action.DISCHARGE:
        most = math.floor(step_kwh / eta * units + 1e-6)
        if rule.export != "full":
            most = min(most, math.floor(max(0.0, net) / eta * units + 1e-6))
        stored = -max(0, min(level - round(spec.reserve_kwh * units), most))
        ac = stored / units * eta
    else:
        ac = 0.0
    if rule.export == "none":
        return (level + stored) / units, max(0.0, net + ac) - max(0.0, net)
    return (level + stored) / units, ac


@pytest.mark.parametrize("rule", RULES, ids=str)
@pytest.mark.parametrize("cadence", [HOURLY, FIVE_MINUTES], ids=str)
def test_step_follows_the_rules(rule: HomeRule, cadence: Cadence) -> None:
    rng = np.random.default_rng(3)
    battery = HomeBattery(LOSSY_BATTERY, rule, cadence)
    for _ in range(400):
        charge = int(rng.integers(0, 1621)) / 120
        net = float(rng.normal(0.3, 2.0)) / cadence.steps_per_hour
        action = Action(int(rng.integers(0, 3)))
        got = battery.step(charge, action, net)
        want_charge, want_meter = reference_step(LOSSY_BATTERY, rule, cadence, charge, action, net)
        assert got.charge_kwh == pytest.approx(want_charge, abs=1e-12)
        assert got.grid_kwh == pytest.approx(want_meter, abs=1e-12)
        meter = float(idle_meter_kwh(rule, net)) + got.grid_kwh
        step_kwh = LOSSY_BATTERY.max_energy_per_hour_kwh / cadence.steps_per_hour
        assert abs(got.grid_kwh) <= step_kwh + 1e-12  # never past the inverter's rating
        if rule.export == "none":
            assert meter >= -1e-12  # nothing leaves the house
        if rule.export == "solar_only" and action is Action.DISCHARGE:
            assert meter >= min(net, 0.0) - 1e-12  # the battery never exports
        if not rule.grid_charging and action is Action.CHARGE:
            assert meter <= max(net, 0.0) + 1e-12  # charging never imports


def brute_force(
    battery: HomeBattery, previous: float, prices: list[float], nets: list[float]
) -> float:
    """The best marked-to-market profit over every command sequence (3^n of them)."""
    spec = battery.spec
    best = -math.inf
    for plan in itertools.product(Action, repeat=len(prices)):
        charge, total, before = spec.initial_charge_kwh, 0.0, previous
        for action, price, net in zip(plan, prices, nets, strict=True):
            result = battery.step(charge, action, net)
            total += step_reward_cents(spec, charge, result, price, before)
            charge, before = result.charge_kwh, price
        best = max(best, total)
    return best


@pytest.mark.parametrize("rule", RULES, ids=str)
def test_optimum_equals_enumerating_every_plan(rule: HomeRule) -> None:
    rng = np.random.default_rng(11)
    battery = HomeBattery(SMALL, rule, HOURLY)
    for _ in range(3):
        prices = [float(p) for p in rng.normal(3.0, 4.0, 6)]
        nets = [float(n) for n in rng.normal(0.1, 0.5, 6)]
        result = HomePlanner(battery).solve(2.0, np.array(prices), np.array(nets))
        assert result.value_cents == pytest.approx(brute_force(battery, 2.0, prices, nets))
        # and its actions, rolled through the battery, earn that value
        market = HomeMarket(0, HOURLY, np.array(prices), np.array(nets), 2.0)
        plan = result.actions
        rollout = home_rollout(battery, market, lambda t, c, plan=plan: plan[t])
        assert rollout.profit_cents == pytest.approx(result.value_cents)


@pytest.mark.parametrize("cadence", [HOURLY, FIFTEEN_MINUTES, FIVE_MINUTES], ids=str)
def test_full_export_without_load_is_the_arbitrage_optimum(cadence: Cadence) -> None:
    hourly = random_series(24 * 5, seed=5).prices_cents_per_kwh
    prices = np.repeat(hourly[1:], cadence.steps_per_hour)
    arbitrage = SlotBattery(PAPER_BATTERY, cadence).planner().solve(float(hourly[0]), prices)
    home = HomePlanner(HomeBattery(PAPER_BATTERY, ARBITRAGE_RULE, cadence))
    result = home.solve(float(hourly[0]), prices, np.zeros(len(prices)))
    assert result.value_cents == pytest.approx(arbitrage.value_cents, rel=1e-12)
    # (the plans may differ where two are worth the same: only the value is unique)


def test_rules_only_take_value_away() -> None:
    """Each limit removes plans, so the optimum can only fall: full ≥ solar_only ≥ none."""
    rng = np.random.default_rng(2)
    prices = rng.normal(3.0, 3.0, 72)
    nets = rng.normal(0.4, 1.0, 72)
    values = {
        rule: HomePlanner(HomeBattery(PAPER_BATTERY, rule)).solve(2.0, prices, nets).value_cents
        for rule in RULES
    }
    full, solar, none = (values[HomeRule(e)] for e in ("full", "solar_only", "none"))
    assert full >= solar - 1e-9
    assert solar >= values[HomeRule("solar_only", grid_charging=False)] - 1e-9
    assert full > none  # a discharge is worth at most the net load: this case loses some


def test_lossy_arbitrage_rounds_down_by_less_than_a_unit() -> None:
    battery = HomeBattery(LOSSY_BATTERY, ARBITRAGE_RULE, FIVE_MINUTES)
    exact = SlotBattery(LOSSY_BATTERY, FIVE_MINUTES).step(6.0, Action.CHARGE)
    home = battery.step(6.0, Action.CHARGE, 0.0)
    assert 0 <= exact.charge_kwh - home.charge_kwh < 1 / 120
    assert home.grid_kwh <= exact.grid_kwh


def test_off_grid_battery_is_refused() -> None:
    with pytest.raises(ValueError, match="1/120 kWh"):
        HomeBattery(replace(PAPER_BATTERY, capacity_kwh=13.501), ARBITRAGE_RULE)
    with pytest.raises(ValueError, match=r"battery\.export"):
        HomeRule("battery_ok")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not a level"):
        HomeBattery(PAPER_BATTERY, ARBITRAGE_RULE).step(1.0001, Action.IDLE, 0.0)


def test_arbitrage_planner_and_home_planner_agree_on_first_actions() -> None:
    """The MPC path (q_values → first action) of both planners on the same forecast."""
    prices = random_series(30, seed=9).prices_cents_per_kwh
    arbitrage = Planner(PAPER_BATTERY)
    home = HomePlanner(HomeBattery(PAPER_BATTERY, ARBITRAGE_RULE))
    for level in arbitrage.levels_kwh:
        assert home.first_action(1.0, prices, np.zeros(30), float(level)) == (
            arbitrage.first_action(1.0, prices, float(level))
        )


def test_the_days_hindsight_behind_the_meter() -> None:
    """The dashboard's "perfect foresight" gauge: with export full and no load it is the
    arbitrage hindsight; with export none and a small load it is less."""
    from controller.core.hindsight import hindsight_cents, home_hindsight_cents

    prices = random_series(25, seed=4).prices_cents_per_kwh
    steps = 24 * 12
    arbitrage = hindsight_cents(PAPER_BATTERY, prices[0], prices[1:], 5.0, FIVE_MINUTES)
    home = home_hindsight_cents(
        PAPER_BATTERY, ARBITRAGE_RULE, prices[0], prices[1:], np.zeros(steps), 5.0, FIVE_MINUTES
    )
    assert home == pytest.approx(arbitrage, rel=1e-12)
    limited = home_hindsight_cents(
        PAPER_BATTERY, HomeRule("none"), prices[0], prices[1:], np.full(steps, 0.05), 5.0,
        FIVE_MINUTES,
    )  # fmt: skip
    assert limited < home
