"""The observation the policy sees, built once for trainer, evaluation and daemon.

Spec `paper-v1` (DESIGN.md §1): the 48 most recent known hourly prices in ¢/kWh, raw, oldest
first, then the battery's charge in kWh — 49 float32 values. A model bundle records the spec it
was trained with and the daemon refuses any other, so a change here needs a new version.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.battery import BatterySpec
from controller.core.prices import PRICE_LIMIT_CENTS_PER_KWH


@dataclass(frozen=True)
class ObservationSpec:
    """Versioned description of the observation vector."""

    version: str = "paper-v1"
    n_prices: int = 48

    @property
    def length(self) -> int:
        """Number of float32 values."""
        return self.n_prices + 1

    def features(self) -> list[str]:
        """Feature names in order, as written to the manifest."""
        lags = [f"price_cents_per_kwh_lag_{lag}" for lag in range(self.n_prices, 0, -1)]
        return [*lags, "charge_kwh"]

    def bounds(self, battery: BatterySpec) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Finite (low, high) bounds for a Gymnasium Box."""
        low = np.full(self.length, -PRICE_LIMIT_CENTS_PER_KWH, dtype=np.float32)
        high = np.full(self.length, PRICE_LIMIT_CENTS_PER_KWH, dtype=np.float32)
        low[-1], high[-1] = 0.0, battery.capacity_kwh
        return low, high

    def as_dict(self) -> dict[str, object]:
        """Manifest form."""
        return {"version": self.version, "length": self.length, "features": self.features()}


PAPER_OBSERVATION = ObservationSpec()


class ObservationError(ValueError):
    """The prices needed for an observation are missing or not finite."""


def build_observation(
    spec: ObservationSpec, known_prices_cents_per_kwh: NDArray[np.float64], charge_kwh: float
) -> NDArray[np.float32]:
    """Observation for the decision at the start of hour h.

    `known_prices_cents_per_kwh` ends with the price of hour h-1 (the latest known one); only
    its last `spec.n_prices` values are used. Fewer, or any NaN among them, is an error: the
    caller must fall back to a safe action rather than act on an incomplete window.
    """
    window = np.asarray(known_prices_cents_per_kwh, dtype=np.float64)[-spec.n_prices :]
    if window.shape[0] != spec.n_prices:
        raise ObservationError(f"need {spec.n_prices} known hourly prices, have {window.shape[0]}")
    if not np.isfinite(window).all():
        raise ObservationError("the price window has missing hours")
    observation = np.empty(spec.length, dtype=np.float32)
    observation[:-1] = window
    observation[-1] = charge_kwh
    return observation
