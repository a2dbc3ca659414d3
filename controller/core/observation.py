"""The observation the policy sees, built once for trainer, evaluation and daemon.

Specs (a model bundle records its spec and the daemon refuses any other, so a change here
needs a new version):

- `paper-v1` (docs/ARCHITECTURE.md): the 48 most recent known hourly prices in ¢/kWh, raw, oldest
  first, then the battery's charge in kWh — 49 float32 values.
- `tod-v1` (experiment): paper-v1 plus the Chicago hour of day as sin/cos and a weekend flag.
- `hist-v1`: history only, scaled: the 48 prices relative to their median in units of their
  mean absolute deviation (clipped), the charge as a fraction of capacity, time features, and
  a *plan hint*: the exact-DP value of each action, planned on a 7-day median forecast.
- `da-v1`: hist-v1's history and time features plus the next 32 hours of day-ahead prices as
  known at decision time (scaled the same way, 0 with a mask bit where not yet published), and
  the plan hint planned on the published day-ahead prices.

The plan hint lets an agent start from what an exact planner would do with the forecast and
learn when to deviate from it (benchmarks/agents.py: out of sample, no deviation learned so
far beat the planner it started from).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.forecasts import known_day_ahead_run, median7_forecast
from controller.core.optimum import Planner
from controller.core.prices import PRICE_LIMIT_CENTS_PER_KWH
from controller.core.timestamps import CHICAGO

__all__ = [
    "DAY_AHEAD_NO_HINT_OBSERVATION",
    "DAY_AHEAD_OBSERVATION",
    "HIST_OBSERVATION",
    "MIN_SCALE_CENTS_PER_KWH",
    "PAPER_OBSERVATION",
    "SCALED_LIMIT",
    "TIME_FEATURES",
    "TOD_OBSERVATION",
    "ObservationBuilder",
    "ObservationError",
    "ObservationSpec",
    "build_observation",
    "plan_hint_rows",
    "time_features",
]

SCALED_LIMIT = 20.0
"""Scaled features are clipped to ±this, so one 370 ¢ print cannot dominate the input."""
MIN_SCALE_CENTS_PER_KWH = 0.25
"""Floor of the scale (a flat window would divide by ~0)."""
HINT_FORECAST_HOURS = 24
"""Horizon of the median-7-day forecast behind the history-only plan hint."""


@dataclass(frozen=True)
class ObservationSpec:
    """Versioned description of the observation vector."""

    version: str = "paper-v1"
    n_prices: int = 48
    time_features: bool = False
    scaled: bool = False
    """Prices relative to the window median / mean absolute deviation; charge as a fraction."""
    day_ahead_hours: int = 0
    """Day-ahead hours h … h+n-1 in the observation (each with a mask bit); 0 = none."""
    hint: str = "none"
    """Plan hint: "none", "median7" (history-only forecast) or "day_ahead"."""

    @property
    def length(self) -> int:
        """Number of float32 values."""
        return len(self.features())

    @property
    def needs_day_ahead(self) -> bool:
        """True when the observation cannot be built without day-ahead prices."""
        return self.day_ahead_hours > 0 or self.hint == "day_ahead"

    def features(self) -> list[str]:
        """Feature names in order, as written to the manifest."""
        unit = "scaled" if self.scaled else "cents_per_kwh"
        lags = [f"price_{unit}_lag_{lag}" for lag in range(self.n_prices, 0, -1)]
        names = [*lags, "charge_fraction" if self.scaled else "charge_kwh"]
        if self.time_features:
            names += TIME_FEATURES
        ahead = range(self.day_ahead_hours)
        names += [f"day_ahead_{unit}_hour_{k}" for k in ahead]
        names += [f"day_ahead_known_hour_{k}" for k in ahead]
        if self.hint != "none":
            names += [f"plan_hint_{self.hint}_{action.name.lower()}" for action in Action]
        return names

    def bounds(self, battery: BatterySpec) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Finite (low, high) bounds for a Gymnasium Box."""
        limit = SCALED_LIMIT if self.scaled else PRICE_LIMIT_CENTS_PER_KWH
        low = np.full(self.length, -limit, dtype=np.float32)
        high = np.full(self.length, limit, dtype=np.float32)
        charge = self.n_prices
        low[charge], high[charge] = 0.0, 1.0 if self.scaled else battery.capacity_kwh
        column = charge + 1
        if self.time_features:
            low[column : column + 3], high[column : column + 3] = -1.0, 1.0
            column += 3
        known = column + self.day_ahead_hours
        low[known : known + self.day_ahead_hours] = 0.0
        high[known : known + self.day_ahead_hours] = 1.0
        if self.hint != "none":
            high[-len(Action) :] = 0.0
        return low, high

    def as_dict(self) -> dict[str, object]:
        """Manifest form."""
        return {"version": self.version, "length": self.length, "features": self.features()}


TIME_FEATURES = ("hour_of_day_sin", "hour_of_day_cos", "is_weekend")
PAPER_OBSERVATION = ObservationSpec()
TOD_OBSERVATION = ObservationSpec(version="tod-v1", time_features=True)
HIST_OBSERVATION = ObservationSpec(
    version="hist-v1", time_features=True, scaled=True, hint="median7"
)
DAY_AHEAD_OBSERVATION = ObservationSpec(
    version="da-v1", time_features=True, scaled=True, day_ahead_hours=32, hint="day_ahead"
)
DAY_AHEAD_NO_HINT_OBSERVATION = ObservationSpec(
    version="da-nohint-v1", time_features=True, scaled=True, day_ahead_hours=32
)


def time_features(hour_start_utc: int) -> tuple[float, float, float]:
    """Local (America/Chicago) hour of day as a point on the circle, and a weekend flag."""
    local = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO)
    angle = 2 * math.pi * local.hour / 24
    return math.sin(angle), math.cos(angle), 1.0 if local.weekday() >= 5 else 0.0


class ObservationError(ValueError):
    """The prices needed for an observation are missing or not finite."""


class ObservationBuilder:
    """Builds observations of one spec for one battery (the plan hint needs its physics).

    `build_levels` returns the rows for several charge levels at once — the trainer's table and
    the batched evaluation use it, the daemon uses `build` (one level) — through the same
    arithmetic, so a table row equals the live observation bit for bit.
    """

    def __init__(self, spec: ObservationSpec, battery: BatterySpec) -> None:
        self.spec = spec
        self.battery = battery
        self.planner = Planner(battery) if spec.hint != "none" else None

    def build(
        self,
        known_prices_cents_per_kwh: NDArray[np.float64],
        charge_kwh: float,
        hour_start_utc: int | None = None,
        day_ahead_cents_per_kwh: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """Observation for the decision at the start of hour h (see `build_levels`)."""
        rows = self.build_levels(
            known_prices_cents_per_kwh,
            np.array([charge_kwh]),
            hour_start_utc,
            day_ahead_cents_per_kwh,
        )
        return np.asarray(rows[0], dtype=np.float32)

    def build_levels(
        self,
        known_prices_cents_per_kwh: NDArray[np.float64],
        charges_kwh: NDArray[np.float64],
        hour_start_utc: int | None = None,
        day_ahead_cents_per_kwh: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """One observation row per charge level for the decision at the start of hour h.

        `known_prices_cents_per_kwh` ends with the price of hour h-1 (the latest known one).
        Fewer than `n_prices` values, or a NaN among the last `n_prices`, is an error: the
        caller must fall back to a safe action rather than act on an incomplete window. Specs
        with time features need `hour_start_utc`; specs with day-ahead features need
        `day_ahead_cents_per_kwh` (hours h, h+1, …; NaN = not published) with hour h known.
        """
        spec = self.spec
        known = np.asarray(known_prices_cents_per_kwh, dtype=np.float64)
        window = known[-spec.n_prices :]
        if window.shape[0] != spec.n_prices:
            raise ObservationError(
                f"need {spec.n_prices} known hourly prices, have {window.shape[0]}"
            )
        if not np.isfinite(window).all():
            raise ObservationError("the price window has missing hours")
        center, scale = self._center_scale(window)
        rows = np.empty((len(charges_kwh), spec.length), dtype=np.float32)
        rows[:, : spec.n_prices] = self._scaled(window, center, scale)
        charge_column = np.asarray(charges_kwh, dtype=np.float64)
        if spec.scaled:
            charge_column = charge_column / self.battery.capacity_kwh
        rows[:, spec.n_prices] = charge_column
        column = spec.n_prices + 1
        if spec.time_features:
            if hour_start_utc is None:
                raise ObservationError(f"observation {spec.version} needs the decided hour")
            rows[:, column : column + 3] = time_features(hour_start_utc)
            column += 3
        day_ahead = self._day_ahead(day_ahead_cents_per_kwh)
        if spec.day_ahead_hours:
            n = spec.day_ahead_hours
            known_mask = np.isfinite(day_ahead[:n])
            values = np.where(known_mask, day_ahead[:n], center)
            rows[:, column : column + n] = self._scaled(values, center, scale)
            rows[:, column + n : column + 2 * n] = known_mask
            column += 2 * n
        if self.planner is not None:
            rows[:, column:] = self._hint(known, day_ahead, charges_kwh, scale)
        return rows

    def lacks_decided_hour(self, day_ahead: NDArray[np.float64] | None) -> bool:
        """True when the spec observes day-ahead prices and the decided hour's is not known."""
        return self.spec.needs_day_ahead and (
            day_ahead is None or len(day_ahead) == 0 or not math.isfinite(day_ahead[0])
        )

    def _day_ahead(self, day_ahead: NDArray[np.float64] | None) -> NDArray[np.float64]:
        if not self.spec.needs_day_ahead:
            return np.empty(0)
        if day_ahead is None or self.lacks_decided_hour(day_ahead):
            raise ObservationError(
                f"observation {self.spec.version} needs the day-ahead price of the decided hour"
            )
        if len(day_ahead) < self.spec.day_ahead_hours:
            raise ObservationError(f"need {self.spec.day_ahead_hours} day-ahead hours")
        return np.asarray(day_ahead, dtype=np.float64)

    def _center_scale(self, window: NDArray[np.float64]) -> tuple[float, float]:
        if not self.spec.scaled:
            return 0.0, 1.0
        center = float(np.median(window))
        scale = max(float(np.mean(np.abs(window - center))), MIN_SCALE_CENTS_PER_KWH)
        return center, scale

    def _scaled(self, values: NDArray[np.float64], center: float, scale: float) -> NDArray[Any]:
        if not self.spec.scaled:
            return values
        return np.clip((values - center) / scale, -SCALED_LIMIT, SCALED_LIMIT)

    def _hint(
        self,
        known: NDArray[np.float64],
        day_ahead: NDArray[np.float64],
        charges_kwh: NDArray[np.float64],
        scale: float,
    ) -> NDArray[np.float64]:
        """Exact-DP value of each first action on the forecast, relative to the best one.

        In units of `scale` × one hour at full power, clipped; a charge that is not one of the
        planner's levels (a real battery) uses the nearest level.
        """
        assert self.planner is not None
        if self.spec.hint == "day_ahead":
            forecast = known_day_ahead_run(day_ahead)
        else:
            forecast = median7_forecast(known, HINT_FORECAST_HOURS)
        q = self.planner.q_table(float(known[-1]), forecast)
        unit = scale * self.battery.max_energy_per_hour_kwh
        return plan_hint_rows(q, self.planner.levels_kwh, np.asarray(charges_kwh), unit)


def plan_hint_rows(
    q: NDArray[np.float64],
    levels_kwh: NDArray[np.float64],
    charges_kwh: NDArray[np.float64],
    unit: float,
) -> NDArray[np.float64]:
    """A planner's Q-table as plan-hint features: each action's value relative to the best,
    at the level nearest each charge, in `unit`s, clipped to [-SCALED_LIMIT, 0] (the hourly
    and the 5-minute observations)."""
    states = np.abs(levels_kwh[None, :] - charges_kwh[:, None]).argmin(axis=1)
    relative = q[states] - q[states].max(axis=1, keepdims=True)
    return np.asarray(np.clip(relative / unit, -SCALED_LIMIT, 0.0), dtype=np.float64)


def build_observation(
    spec: ObservationSpec,
    known_prices_cents_per_kwh: NDArray[np.float64],
    charge_kwh: float,
    hour_start_utc: int | None = None,
) -> NDArray[np.float32]:
    """Observation of a spec without plan hint or day-ahead prices (paper-v1, tod-v1)."""
    if spec.hint != "none" or spec.needs_day_ahead:
        raise ObservationError(f"observation {spec.version} needs an ObservationBuilder")
    return ObservationBuilder(spec, BatterySpec()).build(
        known_prices_cents_per_kwh, charge_kwh, hour_start_utc
    )
