from __future__ import annotations

import subprocess
import sys
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from controller.core.home_energy import HomeEnergy, format_home_csv, parse_home_csv
from controller.core.timestamps import CHICAGO, HOUR_S, parse_iso_utc
from simulator.world.household import (
    DEFAULT_HOUSEHOLD,
    EIA_ANNUAL_KWH_RANGE,
    NOAA_ANNUAL_CDD_DEGF,
    PVWATTS_KWH_PER_KW_RANGE,
    SOLAR_HOUSEHOLD,
    HouseholdSpec,
    outdoor_temperature_degc,
    synthesize_household,
)

YEAR_START = parse_iso_utc("2016-01-01T06:00:00Z")  # Chicago midnight
YEAR_END = parse_iso_utc("2017-01-01T06:00:00Z")  # 2016 is a leap year: 366 days
WEEK_S = 7 * 24 * HOUR_S
REPO = Path(__file__).resolve().parents[2]
# no weather, no noise: only the base load and the activity shape by local hour
SHAPE_ONLY = HouseholdSpec(
    cooling_kw_per_degc=0.0, heating_kw_per_degc=0.0, noise_sd=0.0, day_to_day_sd=0.0
)


def _local(energy: HomeEnergy) -> list[datetime]:
    starts = energy.start_utc + energy.interval_s * np.arange(len(energy))
    return [datetime.fromtimestamp(int(start), CHICAGO) for start in starts]


def _by(values: NDArray[np.float64], keys: list[int], key: int) -> NDArray[np.float64]:
    return np.asarray(values[np.array(keys) == key])


@pytest.fixture(scope="module")
def default_year() -> HomeEnergy:
    return synthesize_household(YEAR_START, YEAR_END, DEFAULT_HOUSEHOLD, seed=0, interval_s=3600)


@pytest.fixture(scope="module")
def solar_year() -> HomeEnergy:
    pytest.importorskip("pvlib")
    return synthesize_household(YEAR_START, YEAR_END, SOLAR_HOUSEHOLD, seed=0, interval_s=3600)


def test_same_seed_same_series_other_seed_another() -> None:
    a = synthesize_household(YEAR_START, YEAR_START + WEEK_S, DEFAULT_HOUSEHOLD, seed=7)
    b = synthesize_household(YEAR_START, YEAR_START + WEEK_S, DEFAULT_HOUSEHOLD, seed=7)
    c = synthesize_household(YEAR_START, YEAR_START + WEEK_S, DEFAULT_HOUSEHOLD, seed=8)
    assert np.array_equal(a.load_kwh, b.load_kwh) and np.array_equal(a.pv_kwh, b.pv_kwh)
    assert not np.allclose(a.load_kwh, c.load_kwh)
    assert "seed 7" in a.source and a.name == DEFAULT_HOUSEHOLD.name


def test_contiguous_non_negative_and_round_trips_through_the_load_csv(tmp_path: Path) -> None:
    end = YEAR_START + 3 * 24 * HOUR_S
    energy = synthesize_household(YEAR_START, end, DEFAULT_HOUSEHOLD, seed=1)
    assert energy.interval_s == 300 and energy.start_utc == YEAR_START
    assert len(energy) == 3 * 288 and energy.end_utc == end
    assert (energy.load_kwh > 0).all() and not energy.has_pv
    path = tmp_path / "household.csv"
    path.write_text(format_home_csv(energy))
    parsed = parse_home_csv(path.read_text(), str(path))
    assert parsed.start_utc == YEAR_START and parsed.interval_s == 300
    assert np.allclose(parsed.load_kwh, energy.load_kwh, atol=1e-6)


def test_hourly_series_is_the_five_minute_one_summed_by_hour() -> None:
    end = YEAR_START + WEEK_S
    fine = synthesize_household(YEAR_START, end, DEFAULT_HOUSEHOLD, seed=3)
    hourly = synthesize_household(YEAR_START, end, DEFAULT_HOUSEHOLD, seed=3, interval_s=3600)
    assert len(hourly) == len(fine) // 12
    np.testing.assert_allclose(fine.load_kwh.reshape(-1, 12).sum(axis=1), hourly.load_kwh, 1e-12)


def test_a_longer_series_begins_with_the_shorter_one() -> None:
    short = synthesize_household(YEAR_START, YEAR_START + WEEK_S, DEFAULT_HOUSEHOLD, seed=5)
    long = synthesize_household(YEAR_START, YEAR_START + 3 * WEEK_S, DEFAULT_HOUSEHOLD, seed=5)
    np.testing.assert_allclose(long.load_kwh[: len(short)], short.load_kwh, rtol=1e-12)


def test_the_year_lands_in_the_range_the_docstring_states(default_year: HomeEnergy) -> None:
    low, high = EIA_ANNUAL_KWH_RANGE
    assert f"{low:,.0f}–{high:,.0f} kWh a year" in (HouseholdSpec.__doc__ or "")
    assert len(default_year) == 366 * 24
    load_kwh, pv_kwh = default_year.total_kwh()
    assert low <= load_kwh <= high and pv_kwh == 0.0


def test_july_days_use_more_than_april_days_because_of_the_air_conditioner(
    default_year: HomeEnergy,
) -> None:
    months = [moment.month for moment in _local(default_year)]
    july = _by(default_year.load_kwh, months, 7).sum() / 31
    april = _by(default_year.load_kwh, months, 4).sum() / 30
    assert july > 1.3 * april
    no_ac = synthesize_household(
        YEAR_START,
        YEAR_END,
        HouseholdSpec(cooling_kw_per_degc=0.0),
        seed=0,
        interval_s=3600,
    )
    assert _by(no_ac.load_kwh, months, 7).sum() / 31 < 1.1 * april  # it is the AC


def test_synthetic_weather_has_about_noaa_normal_cooling_degree_days() -> None:
    temperature_degc = outdoor_temperature_degc(YEAR_START, YEAR_END, DEFAULT_HOUSEHOLD, seed=0)
    daily_degf = temperature_degc.reshape(-1, 288).mean(axis=1) * 9 / 5 + 32
    cooling_degree_days = np.maximum(0.0, daily_degf - 65.0).sum()
    assert 0.7 * NOAA_ANNUAL_CDD_DEGF < cooling_degree_days < 1.3 * NOAA_ANNUAL_CDD_DEGF
    january = temperature_degc[: 31 * 288].mean()
    assert -9.0 < january < 0.0  # NOAA's January normal: about -4.5 °C


def test_evening_peak_keeps_its_local_hour_across_dst() -> None:
    """Evening peak at local 19:00–20:00 in January (CST) and July (CDT): the shape follows
    the wall clock, not UTC."""
    year = synthesize_household(YEAR_START, YEAR_END, SHAPE_ONLY, seed=0, interval_s=3600)
    moments = _local(year)
    for month in (1, 7):
        weekdays = [m.hour if m.month == month and m.weekday() < 5 else -1 for m in moments]
        by_hour = [_by(year.load_kwh, weekdays, hour).mean() for hour in range(24)]
        assert int(np.argmax(by_hour)) == 19
        assert by_hour[3] == pytest.approx(SHAPE_ONLY.base_kw, abs=0.02)  # night: baseload


def test_weekends_have_more_midday_use() -> None:
    year = synthesize_household(YEAR_START, YEAR_START + WEEK_S * 4, SHAPE_ONLY, seed=0)
    moments = _local(year)
    weekend = [1 if m.weekday() >= 5 and 11 <= m.hour < 15 else -1 for m in moments]
    weekday = [1 if m.weekday() < 5 and 11 <= m.hour < 15 else -1 for m in moments]
    assert _by(year.load_kwh, weekend, 1).mean() > 1.3 * _by(year.load_kwh, weekday, 1).mean()
    weekend_days = [1 if m.weekday() >= 5 else 0 for m in moments]
    assert _by(year.load_kwh, weekend_days, 1).mean() > _by(year.load_kwh, weekend_days, 0).mean()


@pytest.mark.parametrize(
    ("start", "end", "interval_s"),
    [
        (YEAR_START + 60, YEAR_START + HOUR_S, 300),  # off the 5-minute grid
        (YEAR_START, YEAR_START + 1800, 3600),  # half an hour
        (YEAR_START, YEAR_START, 300),  # empty
        (YEAR_START, YEAR_START + HOUR_S, 450),  # not whole samples
    ],
)
def test_ranges_off_the_grid_are_refused(start: int, end: int, interval_s: int) -> None:
    with pytest.raises(ValueError, match=r"grid|after|whole"):
        synthesize_household(start, end, DEFAULT_HOUSEHOLD, seed=0, interval_s=interval_s)


def test_the_module_imports_and_runs_without_pvlib(monkeypatch: pytest.MonkeyPatch) -> None:
    code = "import sys, simulator.world.household; assert 'pvlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)
    monkeypatch.setitem(sys.modules, "pvlib", None)
    end = YEAR_START + 24 * HOUR_S
    assert len(synthesize_household(YEAR_START, end, DEFAULT_HOUSEHOLD, seed=0)) == 288
    with pytest.raises(ModuleNotFoundError):
        synthesize_household(YEAR_START, end, SOLAR_HOUSEHOLD, seed=0)


def test_pv_is_zero_at_night_and_peaks_near_solar_noon(solar_year: HomeEnergy) -> None:
    hours = [moment.hour for moment in _local(solar_year)]
    for hour in range(5):
        assert (_by(solar_year.pv_kwh, hours, hour) == 0).all()
    by_hour = [_by(solar_year.pv_kwh, hours, hour).mean() for hour in range(24)]
    assert int(np.argmax(by_hour)) in (12, 13)  # the interval 12:00–13:00 or 13:00–14:00
    assert (solar_year.pv_kwh >= 0).all() and solar_year.pv_kwh.max() < SOLAR_HOUSEHOLD.pv_kw_dc


def test_pv_yields_about_what_pvwatts_gives_for_chicago(solar_year: HomeEnergy) -> None:
    low, high = PVWATTS_KWH_PER_KW_RANGE
    assert low <= solar_year.pv_kwh.sum() / SOLAR_HOUSEHOLD.pv_kw_dc <= high


def test_pv_does_not_change_the_load_and_is_seeded(solar_year: HomeEnergy) -> None:
    pytest.importorskip("pvlib")
    plain = synthesize_household(YEAR_START, YEAR_END, DEFAULT_HOUSEHOLD, seed=0, interval_s=3600)
    assert np.array_equal(plain.load_kwh, solar_year.load_kwh) and solar_year.has_pv
    end = YEAR_START + 10 * 24 * HOUR_S
    a = synthesize_household(YEAR_START, end, SOLAR_HOUSEHOLD, seed=2)
    b = synthesize_household(YEAR_START, end, SOLAR_HOUSEHOLD, seed=2)
    c = synthesize_household(YEAR_START, end, SOLAR_HOUSEHOLD, seed=3)
    assert np.array_equal(a.pv_kwh, b.pv_kwh) and not np.allclose(a.pv_kwh, c.pv_kwh)
    hourly = synthesize_household(YEAR_START, end, SOLAR_HOUSEHOLD, seed=2, interval_s=3600)
    np.testing.assert_allclose(a.pv_kwh.reshape(-1, 12).sum(axis=1), hourly.pv_kwh, 1e-12)
