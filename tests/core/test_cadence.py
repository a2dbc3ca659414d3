"""The cadence is data (core/cadence.py): one step battery, rollout and optimum for every step
length, the hourly cadence being exactly the paper's hourly MDP."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core.accounting import rollout
from controller.core.actions import Action
from controller.core.baselines import day_ahead_mpc
from controller.core.battery import PAPER_BATTERY
from controller.core.cadence import (
    FIFTEEN_MINUTES,
    FIVE_MINUTES,
    HOURLY,
    Cadence,
    parse_cadence,
)
from controller.core.intra_hour import slot_perfect_foresight, slot_rollout
from controller.core.nowcast import held_hourly, nowcast_mpc
from controller.core.optimum import perfect_foresight
from controller.core.profiles import LOSSY_BATTERY, PROFILES
from controller.core.slots import SlotBattery
from tests.intra_hour_market import spiky_market

CADENCES = [FIVE_MINUTES, Cadence(600), FIFTEEN_MINUTES, Cadence(1800), HOURLY]


@pytest.mark.parametrize("step_s", [0, 60, 420, 2400, 7200])
def test_a_step_must_be_whole_prints_dividing_the_hour(step_s: int) -> None:
    with pytest.raises(ValueError, match="5-minute prints dividing the hour"):
        Cadence(step_s)


@pytest.mark.parametrize("cadence", CADENCES, ids=str)
def test_names_round_trip_and_positions_cover_the_hour(cadence: Cadence) -> None:
    assert parse_cadence(cadence.name) == cadence
    positions = list(cadence.print_positions())
    assert len(positions) == cadence.steps_per_hour
    assert [p * 300 for p in positions] == [cadence.step_s * k for k in range(len(positions))]
    step = 1_719_810_000 + positions[-1] * 300  # a step start inside an hour
    assert cadence.step_start_utc(step + cadence.step_s - 1) == step
    assert cadence.print_position(step) == positions[-1]


def test_an_unknown_cadence_name_says_what_is_valid() -> None:
    with pytest.raises(ValueError, match="hour, 5min, 15min"):
        parse_cadence("quarterly")


@pytest.mark.parametrize("cadence", CADENCES, ids=str)
def test_an_hour_of_charging_is_5_kwh_at_every_cadence(cadence: Cadence) -> None:
    battery = SlotBattery(PAPER_BATTERY, cadence)
    charge = 0.0
    for _ in range(cadence.steps_per_hour):
        charge = battery.step(charge, Action.CHARGE).charge_kwh
    assert charge == 5.0
    assert battery.exact == cadence.decides_inside_the_hour


def test_the_hourly_step_battery_is_the_papers_battery_step() -> None:
    """At the hourly cadence the step battery is `battery.step` (even off the 1/12 kWh grid)."""
    from controller.core import battery

    hourly = SlotBattery(LOSSY_BATTERY, HOURLY)
    for charge in (0.0, 1.35, 7.31, 13.5):
        for action in Action:
            assert hourly.step(charge, action) == battery.step(LOSSY_BATTERY, charge, action)
    paper = SlotBattery(PAPER_BATTERY, HOURLY).step(7.31, Action.CHARGE)
    assert paper == battery.step(PAPER_BATTERY, 7.31, Action.CHARGE)  # not rounded to 1/12 kWh


def test_hourly_optimum_and_rollout_are_the_hourly_mdps() -> None:
    """The slot optimum and rollout at the hourly cadence are the paper MDP's numbers."""
    market = spiky_market()
    series = market.hourly_series()
    for spec in (PAPER_BATTERY, LOSSY_BATTERY):
        hourly_optimum = perfect_foresight(series, spec, 48).value_usd
        assert slot_perfect_foresight(market, spec, 48, cadence=HOURLY).value_usd == (
            pytest.approx(hourly_optimum, abs=1e-12)
        )
        assert market.day_ahead is not None
        policy = day_ahead_mpc(spec, series, market.day_ahead)
        hourly = rollout(series, spec, policy, 48)
        stepped = slot_rollout(market, spec, held_hourly(policy, market), 48, cadence=HOURLY)
        assert stepped.actions.shape == (market.hours - 48, 1)
        assert list(stepped.actions.ravel()) == list(hourly.actions)
        assert stepped.profit_usd == pytest.approx(hourly.profit_usd, abs=1e-12)


def test_finer_steps_never_lose_to_coarser_ones_with_foresight() -> None:
    """A 15-minute plan is a 5-minute plan that holds each action for three slots, and an
    hourly plan a 15-minute one holding for four: the optimum can only grow as steps shrink."""
    market = spiky_market()
    values = [
        slot_perfect_foresight(market, PAPER_BATTERY, 48, cadence=c).value_usd
        for c in (HOURLY, FIFTEEN_MINUTES, FIVE_MINUTES)
    ]
    assert values == sorted(values)
    assert values[0] < values[-1]  # the spikes inside hours pay the finer steps


@pytest.mark.parametrize("cadence", [FIVE_MINUTES, FIFTEEN_MINUTES], ids=str)
def test_the_nowcast_rule_runs_at_its_cadence(cadence: Cadence) -> None:
    market = spiky_market()
    result = slot_rollout(
        market, PAPER_BATTERY, nowcast_mpc(PAPER_BATTERY, cadence=cadence), 48, cadence=cadence
    )
    assert result.actions.shape == (market.hours - 48, cadence.steps_per_hour)
    bound = slot_perfect_foresight(market, PAPER_BATTERY, 48, cadence=cadence).value_usd
    assert 0 < result.profit_usd <= bound + 1e-9


def test_every_profile_states_its_cadence() -> None:
    for profile in PROFILES.values():  # only the offline hourly home agent has both
        hourly_rows = profile.slot_observation is not None and profile.cadence == HOURLY
        assert profile.decides_on_prints == profile.cadence.decides_inside_the_hour or (
            hourly_rows and profile.home is not None and not profile.live
        )
    assert [name for name, p in PROFILES.items() if not p.live] == ["da-home"]
    assert PROFILES["da15-fit"].cadence == FIFTEEN_MINUTES
    assert PROFILES["da5-fit"].cadence == FIVE_MINUTES
    assert PROFILES["paper"].cadence == HOURLY
    assert np.isclose(SlotBattery(PAPER_BATTERY, FIFTEEN_MINUTES).slot_energy_kwh, 1.25)
