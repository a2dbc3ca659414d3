"""The observation the policy sees, built once for trainer, evaluation and daemon.

Spec `paper-v1` (DESIGN.md §1): the 48 most recent known hourly prices in ¢/kWh, raw, oldest
first, then the battery's charge in kWh — 49 float32 values. Spec `tod-v1` (experimental) adds
the America/Chicago hour of day of the decided hour as sin/cos and a weekend flag — 52 values.
A model bundle records the spec it was trained with and the daemon refuses any other, so a
change here needs a new version.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from zoneinfo import ZoneInfo

import numpy as np
from numpy.typing import NDArray

from controller.core.battery import BatterySpec
from controller.core.prices import PRICE_LIMIT_CENTS_PER_KWH


@dataclass(frozen=True)
class ObservationSpec:
    """Versioned description of the observation vector."""

    version: str = "paper-v1"
    n_prices: int = 48
    time_features: bool = False

    @property
    def length(self) -> int:
        """Number of float32 values."""
        return self.n_prices + 1 + (len(TIME_FEATURES) if self.time_features else 0)

    def features(self) -> list[str]:
        """Feature names in order, as written to the manifest."""
        lags = [f"price_cents_per_kwh_lag_{lag}" for lag in range(self.n_prices, 0, -1)]
        return [*lags, "charge_kwh", *(TIME_FEATURES if self.time_features else ())]

    def bounds(self, battery: BatterySpec) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Finite (low, high) bounds for a Gymnasium Box."""
        low = np.full(self.length, -PRICE_LIMIT_CENTS_PER_KWH, dtype=np.float32)
        high = np.full(self.length, PRICE_LIMIT_CENTS_PER_KWH, dtype=np.float32)
        charge = self.n_prices
        low[charge], high[charge] = 0.0, battery.capacity_kwh
        low[charge + 1 :], high[charge + 1 :] = -1.0, 1.0
        return low, high

    def as_dict(self) -> dict[str, object]:
        """Manifest form."""
        return {"version": self.version, "length": self.length, "features": self.features()}


TIME_FEATURES = ("hour_of_day_sin", "hour_of_day_cos", "is_weekend")
CHICAGO = ZoneInfo("America/Chicago")
PAPER_OBSERVATION = ObservationSpec()
TOD_OBSERVATION = ObservationSpec(version="tod-v1", time_features=True)


def time_features(hour_start_utc: int) -> tuple[float, float, float]:
    """Local (America/Chicago) hour of day as a point on the circle, and a weekend flag."""
    local = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO)
    angle = 2 * math.pi * local.hour / 24
    return math.sin(angle), math.cos(angle), 1.0 if local.weekday() >= 5 else 0.0


class ObservationError(ValueError):
    """The prices needed for an observation are missing or not finite."""


def build_observation(
    spec: ObservationSpec,
    known_prices_cents_per_kwh: NDArray[np.float64],
    charge_kwh: float,
    hour_start_utc: int | None = None,
) -> NDArray[np.float32]:
    """Observation for the decision at the start of hour h.

    `known_prices_cents_per_kwh` ends with the price of hour h-1 (the latest known one); only
    its last `spec.n_prices` values are used. Fewer, or any NaN among them, is an error: the
    caller must fall back to a safe action rather than act on an incomplete window.
    `hour_start_utc` (the decided hour) is required by specs with time features.
    """
    window = np.asarray(known_prices_cents_per_kwh, dtype=np.float64)[-spec.n_prices :]
    if window.shape[0] != spec.n_prices:
        raise ObservationError(f"need {spec.n_prices} known hourly prices, have {window.shape[0]}")
    if not np.isfinite(window).all():
        raise ObservationError("the price window has missing hours")
    observation = np.empty(spec.length, dtype=np.float32)
    observation[: spec.n_prices] = window
    observation[spec.n_prices] = charge_kwh
    if spec.time_features:
        if hour_start_utc is None:
            raise ObservationError(f"observation {spec.version} needs the decided hour")
        observation[spec.n_prices + 1 :] = time_features(hour_start_utc)
    return observation
