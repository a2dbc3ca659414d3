"""A seeded synthetic Chicago household: the home's load (and optional rooftop PV) as our load
series, so the demo, tests and benchmarks have a home behind the meter without anyone's meter data.

Everything is sampled every 5 minutes (at each sample's midpoint) and an interval's energy is the
sum of its samples: an hourly series is *exactly* the 5-minute series of the same seed summed by
hour. Load power at a sample (local Chicago time, DST-correct via zoneinfo):

    load = (base + activity × day_factor + furnace blower + air conditioner) × noise

- base: always-on appliances (fridge, freezer, standby electronics);
- activity: a typical residential shape by local hour — weekday morning (~07:00) and larger
  evening (~19:30) peaks, weekends later and flatter with more midday use, and higher overall;
- furnace blower and air conditioner: from a synthetic outdoor temperature (below);
- noise: seeded, multiplicative and log-normal (never negative), mean 1; `day_factor` is one
  log-normal draw per local day (a busy or quiet day).

Outdoor temperature = the NOAA monthly normal (mean of normal daily high and low, interpolated
between mid-months) + a daily cycle (half the normal high–low range, a cosine peaking mid-
afternoon) + a day-to-day weather anomaly (AR(1) across local days, interpolated between
midday points so it has no steps at midnight).

PV (optional, `pv_kw_dc > 0`, needs pvlib: `rtp-battery[sim]`): pvlib's Ineichen clear-sky
irradiance, transposed to the panel's plane (isotropic sky), times a PVWatts-style flat derate,
times one clearness factor per local day drawn from a Beta distribution. The clearness factor is a
stand-in for weather, calibrated to a typical annual yield; it is not a forecastable signal.

Random streams are independent children of `numpy.random.default_rng(seed)` (weather, days,
noise, clouds): a household with PV has the same load as one without, and a longer series with
the same seed and start begins with the shorter one. It is for demos, tests and benchmarks, not a
forecast of any real home.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from datetime import UTC, date, datetime

import numpy as np
from numpy.typing import NDArray

from controller.core.home_energy import HomeEnergy
from controller.core.timestamps import CHICAGO, FIVE_MINUTES_S, HOUR_S, floor_hour

__all__ = [
    "DEFAULT_HOUSEHOLD",
    "EIA_ANNUAL_KWH_RANGE",
    "NOAA_ANNUAL_CDD_DEGF",
    "PVWATTS_KWH_PER_KW_RANGE",
    "SOLAR_HOUSEHOLD",
    "HouseholdSpec",
    "outdoor_temperature_degc",
    "synthesize_household",
]

SAMPLE_S = FIVE_MINUTES_S
DAY_S = 24 * HOUR_S
EIA_ANNUAL_KWH_RANGE = (7_500.0, 9_500.0)
"""What DEFAULT_HOUSEHOLD's year must land in: about ±10 % around EIA's Illinois average
(Form EIA-861, "Average Monthly Bill – Residential": about 720 kWh/month in 2020, about 740 in
2018, i.e. about 8,600–8,900 kWh a year). Checked by tests/simulator/test_household.py."""
PVWATTS_KWH_PER_KW_RANGE = (1_000.0, 1_500.0)
"""Annual AC yield per kW DC a Chicago roof array must land in: NREL's PVWatts gives about
1,200 kWh/kW for a fixed south-facing array in Chicago."""
NOAA_ANNUAL_CDD_DEGF = 842.0
"""Normal annual cooling degree days (base 65 °F) at O'Hare, NOAA 1981–2010 normals."""

# NOAA 1981–2010 climate normals, Chicago O'Hare (station 094846), as published by the Illinois
# State Climatologist: normal daily high and low by month, °F, January first.
_NORMAL_HIGH_DEGF = (31.0, 35.3, 46.6, 59.0, 70.0, 79.7, 84.1, 81.9, 74.8, 62.3, 48.2, 34.8)
_NORMAL_LOW_DEGF = (16.5, 20.1, 29.2, 38.8, 48.3, 58.1, 63.9, 62.9, 54.3, 42.8, 32.4, 20.7)
_EPOCH_ORDINAL = date(1970, 1, 1).toordinal()
_EPOCH_WEEKDAY = 3  # 1970-01-01 was a Thursday (Monday = 0)


@dataclass(frozen=True)
class HouseholdSpec:
    """A synthetic household's parameters, with where each comes from.

    Sources are named; where a value is a modelling choice rather than a published figure,
    it says so. The defaults are a single-family Chicago-area home with central air
    conditioning and a gas furnace, tuned so that a year lands near EIA's Illinois average of
    about 720–740 kWh a month: 7,500–9,500 kWh a year (EIA_ANNUAL_KWH_RANGE; about 8,600 kWh
    on average over seeds).

    - `base_kw` 0.3: always-on load (refrigerator, freezer, standby electronics); a common
      rule of thumb for a US home's baseload, about 0.2–0.4 kW.
    - `activity_kw` 0.44: mean weekday power of lighting, cooking, laundry, electronics above
      the baseload (spread by the typical residential shape); tuned to the EIA annual total.
    - `weekend_factor` 1.1: weekend days use this much more activity (people at home);
      a modelling choice.
    - `cooling_kw_per_degc` 0.25, `cooling_setpoint_degc` 22, `cooling_max_kw` 3.0: a central
      air conditioner's electric power grows with the outdoor temperature above about 22 °C
      (cooling degree hours above the house's balance point, not the thermostat's setpoint).
      A 3-ton unit (36,000 BTU/h at an EER of about 12) draws about 3 kW running flat out,
      which this slope reaches about 12 °C above the balance point.
    - `heating_kw_per_degc` 0.01, `heating_balance_degc` 15.5, `blower_max_kw` 0.5: most
      Illinois homes heat with natural gas (EIA's Residential Energy Consumption Survey); the
      electric part is the furnace's blower, about 0.5 kW while it runs, for more of the hour
      the colder it is. A modelling choice, small against the rest.
    - `daily_peak_hour` 15.5: the hour (local) of the daily temperature maximum, mid-afternoon.
    - `anomaly_sd_degc` 3.5, `anomaly_persistence` 0.7: the day-to-day weather anomaly, an
      AR(1) across days (standard deviation and day-to-day correlation); a choice, not fitted
      to observations. The synthetic year's cooling degree days average about 85 % of NOAA's
      normal (NOAA_ANNUAL_CDD_DEGF, over 30 seeds; interpolating monthly means flattens July).
    - `day_to_day_sd` 0.15: log standard deviation of each day's activity factor; a choice.
    - `noise_sd` 0.25, `noise_persistence` 0.9: log standard deviation and sample-to-sample
      (5-minute) correlation of the multiplicative noise (appliances switching); a choice.
    - `pv_kw_dc` 0 (no PV); `pv_tilt_deg` 25 (a common roof pitch, about 5.5/12);
      `pv_azimuth_deg` 180 (south); `pv_derate` 0.86 (PVWatts' default 14 % system losses;
      inverter efficiency and cell temperature are not modelled apart from it).
    - `clearness_alpha` 2.5, `clearness_beta` 1.5: the Beta distribution of each day's
      clearness factor (mean 0.625), calibrated so that the annual yield comes near PVWatts'
      about 1,200 kWh per kW DC for Chicago (PVWATTS_KWH_PER_KW_RANGE); a stand-in for weather.
    - `latitude` 41.88, `longitude` −87.63 (downtown Chicago), `altitude_m` 180 (about the
      level of Lake Michigan, 176 m).
    """

    name: str = "synthetic-household"
    base_kw: float = 0.3
    activity_kw: float = 0.44
    weekend_factor: float = 1.1
    cooling_kw_per_degc: float = 0.25
    cooling_setpoint_degc: float = 22.0
    cooling_max_kw: float = 3.0
    heating_kw_per_degc: float = 0.01
    heating_balance_degc: float = 15.5
    blower_max_kw: float = 0.5
    daily_peak_hour: float = 15.5
    anomaly_sd_degc: float = 3.5
    anomaly_persistence: float = 0.7
    day_to_day_sd: float = 0.15
    noise_sd: float = 0.25
    noise_persistence: float = 0.9
    pv_kw_dc: float = 0.0
    pv_tilt_deg: float = 25.0
    pv_azimuth_deg: float = 180.0
    pv_derate: float = 0.86
    clearness_alpha: float = 2.5
    clearness_beta: float = 1.5
    latitude: float = 41.88
    longitude: float = -87.63
    altitude_m: float = 180.0


DEFAULT_HOUSEHOLD = HouseholdSpec()
"""The default home: central AC, gas heat, no PV."""
SOLAR_HOUSEHOLD = HouseholdSpec(name="synthetic-solar-household", pv_kw_dc=7.0)
"""The same home with a 7 kW DC south-facing rooftop array."""


@dataclass(frozen=True)
class _Clock:
    """Local Chicago time of each 5-minute sample's midpoint."""

    mid_utc: NDArray[np.int64]
    hour: NDArray[np.float64]  # local hour of day, 0 ≤ hour < 24
    day: NDArray[np.int64]  # local day, counted from the first sample's
    weekend: NDArray[np.bool_]
    month_position: NDArray[np.float64]  # 0 at Jan 1 00:00, 12 at Dec 31 24:00 (local)

    @property
    def n_days(self) -> int:
        """Local days the samples touch."""
        return int(self.day[-1]) + 1


def _clock(start_utc: int, end_utc: int) -> _Clock:
    mid_utc = np.arange(start_utc + SAMPLE_S // 2, end_utc, SAMPLE_S, dtype=np.int64)
    first_hour = floor_hour(start_utc)
    hours_utc = range(first_hour, end_utc + HOUR_S, HOUR_S)
    offsets_s = np.array(  # Chicago's offset is constant within a UTC hour
        [_offset_s(hour_utc) for hour_utc in hours_utc], dtype=np.int64
    )
    local_s = mid_utc + offsets_s[(mid_utc - first_hour) // HOUR_S]
    local_day = local_s // DAY_S
    hour = (local_s % DAY_S) / HOUR_S
    days = np.arange(int(local_day[0]), int(local_day[-1]) + 1)
    calendar = [date.fromordinal(_EPOCH_ORDINAL + int(day)) for day in days]
    month_len = np.array([_month_days(day) for day in calendar], dtype=np.float64)
    month_start = np.array([day.month - 1 + (day.day - 1) / _month_days(day) for day in calendar])
    index = local_day - local_day[0]
    return _Clock(
        mid_utc=mid_utc,
        hour=hour,
        day=index,
        weekend=(local_day + _EPOCH_WEEKDAY) % 7 >= 5,
        month_position=month_start[index] + hour / 24 / month_len[index],
    )


def _offset_s(epoch_s: int) -> int:
    offset = datetime.fromtimestamp(epoch_s, UTC).astimezone(CHICAGO).utcoffset()
    assert offset is not None
    return int(offset.total_seconds())


def _month_days(day: date) -> int:
    following = date(day.year + day.month // 12, day.month % 12 + 1, 1)
    return (following - date(day.year, day.month, 1)).days


def _ar1(rng: np.random.Generator, n: int, persistence: float, sd: float) -> NDArray[np.float64]:
    """A stationary AR(1) series of n values with standard deviation sd."""
    shocks = rng.standard_normal(n)
    values = np.empty(n)
    scale = math.sqrt(1.0 - persistence**2)
    previous = 0.0
    for index, shock in enumerate(shocks.tolist()):
        previous = shock if index == 0 else persistence * previous + scale * shock
        values[index] = previous
    return values * sd


def _temperature_degc(
    clock: _Clock, spec: HouseholdSpec, weather: np.random.Generator
) -> NDArray[np.float64]:
    centres = np.arange(12) + 0.5
    high = np.interp(clock.month_position, centres, _NORMAL_HIGH_DEGF, period=12)
    low = np.interp(clock.month_position, centres, _NORMAL_LOW_DEGF, period=12)
    mean_degc = ((high + low) / 2 - 32) * 5 / 9
    swing_degc = (high - low) / 2 * 5 / 9
    cycle = np.cos(2 * math.pi * (clock.hour - spec.daily_peak_hour) / 24)
    # one more day than touched, so a longer series interpolates its shorter one's last day alike
    anomaly = _ar1(weather, clock.n_days + 1, spec.anomaly_persistence, spec.anomaly_sd_degc)
    day_time = clock.day + clock.hour / 24
    anomaly_degc = np.interp(day_time, np.arange(clock.n_days + 1) + 0.5, anomaly)
    return np.asarray(mean_degc + swing_degc * cycle + anomaly_degc)


def _bump(hour: NDArray[np.float64], centre: float, width: float) -> NDArray[np.float64]:
    distance = np.abs(hour - centre)
    distance = np.minimum(distance, 24 - distance)  # around the clock: no step at midnight
    return np.asarray(np.exp(-0.5 * (distance / width) ** 2))


def _weekday_shape(hour: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.8 * _bump(hour, 7.0, 1.2) + 0.35 * _bump(hour, 13.0, 3.0) + _bump(hour, 19.5, 2.2)


def _weekend_shape(hour: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * _bump(hour, 9.5, 1.8) + 0.6 * _bump(hour, 13.5, 3.0) + _bump(hour, 19.0, 2.4)


def _activity_shape(clock: _Clock, spec: HouseholdSpec) -> NDArray[np.float64]:
    """Unit daily mean on weekdays, `weekend_factor` on weekends, by local hour."""
    grid = (np.arange(24 * 12) + 0.5) / 12
    weekday = _weekday_shape(clock.hour) / _weekday_shape(grid).mean()
    weekend = _weekend_shape(clock.hour) / _weekend_shape(grid).mean() * spec.weekend_factor
    return np.asarray(np.where(clock.weekend, weekend, weekday), dtype=np.float64)


def _load_kw(
    clock: _Clock,
    spec: HouseholdSpec,
    temperature_degc: NDArray[np.float64],
    days: np.random.Generator,
    noise: np.random.Generator,
) -> NDArray[np.float64]:
    day_log = days.standard_normal(clock.n_days) * spec.day_to_day_sd
    day_factor = np.exp(day_log - spec.day_to_day_sd**2 / 2)
    activity_kw = spec.activity_kw * _activity_shape(clock, spec) * day_factor[clock.day]
    cooling_kw = np.minimum(
        spec.cooling_max_kw,
        spec.cooling_kw_per_degc * np.maximum(0.0, temperature_degc - spec.cooling_setpoint_degc),
    )
    blower_kw = np.minimum(
        spec.blower_max_kw,
        spec.heating_kw_per_degc * np.maximum(0.0, spec.heating_balance_degc - temperature_degc),
    )
    log_noise = _ar1(noise, len(clock.mid_utc), spec.noise_persistence, spec.noise_sd)
    factor = np.exp(log_noise - spec.noise_sd**2 / 2)  # mean 1, always > 0
    return np.asarray((spec.base_kw + activity_kw + cooling_kw + blower_kw) * factor)


def _pv_kw(clock: _Clock, spec: HouseholdSpec, clouds: np.random.Generator) -> NDArray[np.float64]:
    """Mean PV AC power at each sample: clear-sky plane-of-array irradiance × derate × the day's
    clearness. Imports pvlib here only (ModuleNotFoundError without `rtp-battery[sim]`)."""
    import pandas as pd  # type: ignore[import-untyped, import-not-found, unused-ignore]
    from pvlib import irradiance  # type: ignore[import-untyped, import-not-found, unused-ignore]
    from pvlib.location import (  # type: ignore[import-untyped, import-not-found, unused-ignore]
        Location,
    )

    times = pd.to_datetime(clock.mid_utc, unit="s", utc=True)
    site = Location(spec.latitude, spec.longitude, tz=CHICAGO.key, altitude=spec.altitude_m)
    with warnings.catch_warnings():  # pvlib 0.16.1 on pandas 3 uses a deprecated name
        warnings.filterwarnings("ignore", message=r"DatetimeIndex\.dayofyear is deprecated")
        sun = site.get_solarposition(times)
        sky = site.get_clearsky(times, model="ineichen", solar_position=sun)
    plane = irradiance.get_total_irradiance(
        surface_tilt=spec.pv_tilt_deg,
        surface_azimuth=spec.pv_azimuth_deg,
        solar_zenith=sun["apparent_zenith"],
        solar_azimuth=sun["azimuth"],
        dni=sky["dni"],
        ghi=sky["ghi"],
        dhi=sky["dhi"],
    )
    poa_w_per_m2 = np.nan_to_num(np.asarray(plane["poa_global"], dtype=np.float64)).clip(min=0)
    clearness = clouds.beta(spec.clearness_alpha, spec.clearness_beta, size=clock.n_days)
    return spec.pv_kw_dc * poa_w_per_m2 / 1000.0 * spec.pv_derate * clearness[clock.day]


def _check_range(start_utc: int, end_utc: int, interval_s: int) -> None:
    if interval_s <= 0 or interval_s % SAMPLE_S:
        raise ValueError(f"interval_s {interval_s} is not a whole number of 5-minute samples")
    if end_utc <= start_utc:
        raise ValueError("end_utc must be after start_utc: give at least one interval")
    if start_utc % interval_s or (end_utc - start_utc) % interval_s:
        raise ValueError(
            f"start_utc and end_utc must lie on the {interval_s} s grid (whole intervals)"
        )


def outdoor_temperature_degc(
    start_utc: int, end_utc: int, spec: HouseholdSpec, seed: int
) -> NDArray[np.float64]:
    """The synthetic outdoor temperature at each 5-minute sample's midpoint, °C (the one
    `synthesize_household` drives the air conditioner and furnace blower with)."""
    _check_range(start_utc, end_utc, SAMPLE_S)
    weather = np.random.default_rng(seed).spawn(4)[0]
    return _temperature_degc(_clock(start_utc, end_utc), spec, weather)


def synthesize_household(
    start_utc: int, end_utc: int, spec: HouseholdSpec, seed: int, interval_s: int = 300
) -> HomeEnergy:
    """The household's load and PV over [start_utc, end_utc) in contiguous `interval_s`
    intervals (5 minutes by default, or any HomeEnergy interval up to an hour).

    Deterministic for a seed. Every interval sums 5-minute samples, so the hourly series equals
    the 5-minute one summed by hour. Raises ValueError for a range off the interval grid, and
    ModuleNotFoundError (pvlib) for PV without `rtp-battery[sim]`.
    """
    _check_range(start_utc, end_utc, interval_s)
    weather, days, noise, clouds = np.random.default_rng(seed).spawn(4)
    clock = _clock(start_utc, end_utc)
    temperature_degc = _temperature_degc(clock, spec, weather)
    load_kw = _load_kw(clock, spec, temperature_degc, days, noise)
    pv_kw = _pv_kw(clock, spec, clouds) if spec.pv_kw_dc > 0 else np.zeros_like(load_kw)
    per_interval = interval_s // SAMPLE_S
    hours_per_sample = SAMPLE_S / HOUR_S
    return HomeEnergy(
        start_utc=start_utc,
        interval_s=interval_s,
        load_kwh=(load_kw * hours_per_sample).reshape(-1, per_interval).sum(axis=1),
        pv_kwh=(pv_kw * hours_per_sample).reshape(-1, per_interval).sum(axis=1),
        name=spec.name,
        source=f"synthetic household {spec.name!r}, seed {seed}",
    )
