"""A seeded, ComEd-like synthetic hourly price series (for the demo when ComEd is unreachable).

Price in ¢/kWh at hour t (America/Chicago local hour-of-day h, day-of-week d):

    p = base × daily(h) × weekly(d) + ar1(t) + spike(t)

- `base_cents_per_kwh` = 2.6 (ComEd real-time median ≈ 2.3–2.5 ¢ in 2024);
- `daily(h)`: night trough × 0.6 around 03:00, evening peak × 1.6 around 18:00 (smooth);
- `weekly(d)`: weekends × 0.85;
- `ar1`: AR(1) noise, coefficient `ar_coefficient` = 0.85, innovation sd `noise_cents` = 0.45;
- `spike`: with probability `spike_probability` = 0.004 per hour, a lognormal spike (median
  `spike_median_cents` = 12 ¢) decaying by half each hour; night hours dip below zero with
  probability `negative_probability` = 0.01 (down to −3 ¢), as real-time prices do.

Its day-ahead twin (`synthetic_day_ahead`) is the expected part, `base × daily(h) × weekly(d)`:
what a day-ahead market would clear without the noise and spikes only real time reveals.

`synthetic_prints` is the 5-minute version: prints around the day-ahead twin with the
intra-hour spikes fitted on ComEd's real prints (`SyntheticPrintParams` says how).

Same seed → same series. It is for demos and tests, not for judging policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.prints import PRINTS_PER_HOUR
from controller.core.timestamps import CHICAGO, FIVE_MINUTES_S, HOUR_S, floor_hour

__all__ = ["synthetic_day_ahead", "synthetic_prints", "synthetic_series"]


@dataclass(frozen=True)
class SyntheticParams:
    """Generator parameters (see the module docstring)."""

    base_cents_per_kwh: float = 2.6
    ar_coefficient: float = 0.85
    noise_cents: float = 0.45
    spike_probability: float = 0.004
    spike_median_cents: float = 12.0
    negative_probability: float = 0.01


def _daily(hour: int) -> float:
    evening = 0.6 * math.exp(-((hour - 18) ** 2) / 8)
    morning = 0.25 * math.exp(-((hour - 8) ** 2) / 4)
    trough = -0.4 * math.exp(-((hour - 3) ** 2) / 6)
    return 1.0 + evening + morning + trough


def _shape(hour_start_utc: int, params: SyntheticParams) -> float:
    local = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO)
    weekly = 0.85 if local.weekday() >= 5 else 1.0
    return params.base_cents_per_kwh * _daily(local.hour) * weekly


def synthetic_day_ahead(
    start_utc: int, n_hours: int, params: SyntheticParams = SyntheticParams()
) -> HourlyPriceSeries:
    """The day-ahead twin of `synthetic_series` over the same hours (no randomness)."""
    start = floor_hour(start_utc)
    prices = [round(_shape(start + t * HOUR_S, params), 4) for t in range(n_hours)]
    return HourlyPriceSeries(start, prices, name="synthetic_day_ahead")


def synthetic_series(
    start_utc: int, n_hours: int, seed: int = 0, params: SyntheticParams = SyntheticParams()
) -> HourlyPriceSeries:
    """`n_hours` hourly prices from `start_utc` (floored to the hour)."""
    rng = np.random.default_rng(seed)
    start = floor_hour(start_utc)
    prices = np.empty(n_hours)
    noise = spike = 0.0
    for t in range(n_hours):
        local = datetime.fromtimestamp(start + t * HOUR_S, UTC).astimezone(CHICAGO)
        noise = params.ar_coefficient * noise + rng.normal(0, params.noise_cents)
        spike *= 0.5
        if rng.random() < params.spike_probability:
            spike += params.spike_median_cents * math.exp(rng.normal(0, 0.6))
        price = _shape(start + t * HOUR_S, params) + noise + spike
        if local.hour < 6 and rng.random() < params.negative_probability:
            price = -3.0 * rng.random()
        prices[t] = round(price, 4)
    return HourlyPriceSeries(start, prices, name=f"synthetic_seed{seed}")


@dataclass(frozen=True)
class SyntheticPrintParams:
    """5-minute prints around the day-ahead twin, fitted on ComEd's Jun–Jul 2024 prints.

    How they were fitted (print − the hour's PJM COMED day-ahead price, 17,500 prints):
    outside spikes the deviation has sd 1.48 ¢ and lag-1 correlation 0.64, with a slow part
    that keeps ~0.13 correlation an hour on — here a fast AR(1) (0.6, innovation 1.1 ¢) plus a
    slow one (0.99 per print, sd 0.5 ¢); a spike (a print more than 8 ¢ above day-ahead) starts
    at 1.0 % of prints, lasts 1.9 prints on average (continuation 0.47) and peaks at a median
    13 ¢ above day-ahead, 35 ¢ at the 90th percentile (lognormal, sigma 0.77).
    """

    fast_coefficient: float = 0.6
    fast_innovation_cents: float = 1.1
    slow_coefficient: float = 0.99
    slow_sd_cents: float = 0.5
    spike_onset_probability: float = 0.0104
    spike_continuation: float = 0.47
    spike_median_cents: float = 13.0
    spike_sigma: float = 0.77


def synthetic_prints(
    start_utc: int,
    n_hours: int,
    seed: int = 0,
    params: SyntheticPrintParams = SyntheticPrintParams(),
    shape: SyntheticParams = SyntheticParams(),
) -> PrintSeries:
    """Twelve prints per hour from `start_utc` (floored): the day-ahead twin's price of the
    hour plus fast and slow noise and intra-hour spikes (see `SyntheticPrintParams`); their
    hourly means are the real-time series and `synthetic_day_ahead` is its day-ahead twin."""
    rng = np.random.default_rng(seed)
    start = floor_hour(start_utc)
    n = n_hours * PRINTS_PER_HOUR
    day_ahead = np.repeat(synthetic_day_ahead(start, n_hours, shape).prices_cents_per_kwh, 12)
    slow_innovation = params.slow_sd_cents * math.sqrt(1 - params.slow_coefficient**2)
    fast_innovations = rng.normal(0, params.fast_innovation_cents, n)
    slow_innovations = rng.normal(0, slow_innovation, n)
    onsets = rng.random(n) < params.spike_onset_probability
    continues = rng.random(n) < params.spike_continuation
    heights = params.spike_median_cents * np.exp(rng.normal(0, params.spike_sigma, n))
    prints = np.empty(n)
    fast = slow = spike = 0.0
    for i in range(n):
        fast = params.fast_coefficient * fast + fast_innovations[i]
        slow = params.slow_coefficient * slow + slow_innovations[i]
        spike = heights[i] if onsets[i] else (spike if continues[i] else 0.0)
        prints[i] = round(float(day_ahead[i] + fast + slow + spike), 3)
    return PrintSeries(start + FIVE_MINUTES_S, prints, name=f"synthetic_prints_seed{seed}")
