"""Causal baselines: each decides at the start of hour h from prices up to h-1 only.

- `idle`: never trades (always 0 profit; the floor).
- `persistence_mpc`: forecasts the next 24 h as the last 24 h, plans them with the exact DP,
  executes the first action and re-plans next hour.
- `median7_mpc`: same, forecasting each hour as the median of the same hour over the last
  7 days (fewer early in the series).
- `day_ahead_mpc`: plans the day-ahead prices published by decision time (to the end of today,
  or of tomorrow from 17:00 Chicago) with the exact DP. On a day-ahead-priced series this is
  perfect foresight over the published horizon; on a real-time series it is the strongest
  simple baseline, because ComEd's real-time price tracks its day-ahead price.
- `threshold`: charge when the last price is at or below `low`, discharge at or above `high`.

They return `DecideFn`s for `accounting.rollout`, the same driver used for trained policies.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn, RolloutResult, rollout
from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.day_ahead import WINDOW_HOURS, day_ahead_window
from controller.core.forecasts import (
    Forecaster,
    known_day_ahead_run,
    median7_forecast,
    persistence_forecast,
)
from controller.core.optimum import Planner
from controller.core.prices import HourlyPriceSeries

__all__ = ["all_baselines", "baseline_rollouts", "day_ahead_mpc", "mpc"]

HORIZON_HOURS = 24
THRESHOLD_LOW_CENTS_PER_KWH = 2.0
THRESHOLD_HIGH_CENTS_PER_KWH = 3.5


def idle() -> DecideFn:
    """Never trade."""

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        return Action.IDLE

    return decide


def mpc(spec: BatterySpec, forecaster: Forecaster, horizon: int = HORIZON_HOURS) -> DecideFn:
    """Plan `horizon` forecast hours with the exact DP; act on the first step."""
    planner = Planner(spec)

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        return planner.first_action(float(known[-1]), forecaster(known, horizon), charge_kwh)

    return decide


def day_ahead_mpc(
    spec: BatterySpec, series: HourlyPriceSeries, day_ahead: HourlyPriceSeries
) -> DecideFn:
    """Plan the published day-ahead prices of the hours ahead (hour index = len(known))."""
    planner = Planner(spec)

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        hour_utc = series.hour_start_utc(len(known))
        window = day_ahead_window(day_ahead, hour_utc, WINDOW_HOURS)
        forecast = known_day_ahead_run(window)
        if forecast.size == 0:
            return Action.IDLE
        return planner.first_action(float(known[-1]), forecast, charge_kwh)

    return decide


def threshold(
    low_cents_per_kwh: float = THRESHOLD_LOW_CENTS_PER_KWH,
    high_cents_per_kwh: float = THRESHOLD_HIGH_CENTS_PER_KWH,
) -> DecideFn:
    """Fixed thresholds on the last known price."""
    if low_cents_per_kwh >= high_cents_per_kwh:
        raise ValueError("threshold low must be below high")

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        last = known[-1]
        if last <= low_cents_per_kwh:
            return Action.CHARGE
        if last >= high_cents_per_kwh:
            return Action.DISCHARGE
        return Action.IDLE

    return decide


def all_baselines(
    spec: BatterySpec,
    series: HourlyPriceSeries | None = None,
    day_ahead: HourlyPriceSeries | None = None,
) -> dict[str, DecideFn]:
    """Every baseline, by the name used in reports (day_ahead_mpc when day-ahead prices exist)."""
    with_day_ahead = {}
    if series is not None and day_ahead is not None:
        with_day_ahead["day_ahead_mpc"] = day_ahead_mpc(spec, series, day_ahead)
    return with_day_ahead | {
        "idle": idle(),
        "persistence_mpc": mpc(spec, persistence_forecast),
        "median7_mpc": mpc(spec, median7_forecast),
        "threshold": threshold(),
    }


def baseline_rollouts(
    spec: BatterySpec,
    series: HourlyPriceSeries,
    day_ahead: HourlyPriceSeries | None = None,
    first_index: int = 48,
    last_index: int | None = None,
) -> dict[str, RolloutResult]:
    """Every baseline rolled over hours [first_index, last_index) of a gap-free series."""
    return {
        name: rollout(series, spec, decide, first_index, last_index)
        for name, decide in all_baselines(spec, series, day_ahead).items()
    }
