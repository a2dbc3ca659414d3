"""Causal price forecasts used by the MPC baselines and by the observation's plan hint."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Forecaster", "known_day_ahead_run", "median7_forecast", "persistence_forecast"]

Forecaster = Callable[[NDArray[np.float64], int], NDArray[np.float64]]
"""forecaster(known prices up to hour h-1, horizon) -> prices of hours h … h+horizon-1."""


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


def known_day_ahead_run(day_ahead: NDArray[np.float64]) -> NDArray[np.float64]:
    """The published day-ahead prices from hour h on, up to the first unknown (NaN) hour."""
    unknown = np.flatnonzero(~np.isfinite(day_ahead))
    return day_ahead[: unknown[0]] if unknown.size else day_ahead
