"""Causal baselines: each decides at the start of hour h from prices up to h-1 only.

- `idle`: never trades (always 0 profit; the floor).
- `persistence_mpc`: forecasts the next 24 h as the last 24 h, plans them with the exact DP,
  executes the first action and re-plans next hour.
- `median7_mpc`: same, forecasting each hour as the median of the same hour over the last
  7 days (fewer early in the series).
- `threshold`: charge when the last price is at or below `low`, discharge at or above `high`.

They return `DecideFn`s for `accounting.rollout`, the same driver used for trained policies.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn
from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.optimum import Planner

HORIZON_HOURS = 24
THRESHOLD_LOW_CENTS_PER_KWH = 2.0
THRESHOLD_HIGH_CENTS_PER_KWH = 3.5

Forecaster = Callable[[NDArray[np.float64], int], NDArray[np.float64]]


def persistence_forecast(known: NDArray[np.float64], horizon: int) -> NDArray[np.float64]:
    """Hour h+k is forecast as hour h+k-24 (the last 24 h repeated)."""
    last_day = known[-24:]
    return np.resize(last_day, horizon)


def median7_forecast(known: NDArray[np.float64], horizon: int) -> NDArray[np.float64]:
    """Hour h+k is the median of hours h+k-24d, d = 1..7, that are known."""
    n = len(known)
    forecast = np.empty(horizon)
    for k in range(horizon):
        lags = [n + k - 24 * d for d in range(1, 8) if 0 <= n + k - 24 * d < n]
        forecast[k] = np.median(known[lags])
    return forecast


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


def all_baselines(spec: BatterySpec) -> dict[str, DecideFn]:
    """Every baseline, by the name used in reports."""
    return {
        "idle": idle(),
        "persistence_mpc": mpc(spec, persistence_forecast),
        "median7_mpc": mpc(spec, median7_forecast),
        "threshold": threshold(),
    }
