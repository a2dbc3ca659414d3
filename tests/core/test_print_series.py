"""The 5-minute price file: format, validation, detection, and its hourly view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.errors import PriceFileError
from controller.core.print_series import (
    PrintSeries,
    fill_empty_hours,
    format_print_csv,
    parse_print_csv,
)
from controller.core.prints import PricePoint, hourly_means
from controller.price_files import load_price_file, load_print_file, save_print_file

HOUR = 1_717_214_400  # 2024-06-01T04:00:00Z


def _csv(rows: list[tuple[str, str]]) -> str:
    return "interval_end_utc,price_cents_per_kwh\n" + "".join(f"{a},{b}\n" for a, b in rows)


def test_round_trip_keeps_missing_prints_explicit() -> None:
    prices = [1.0, np.nan, -2.5, 370.0] + [2.0] * 8
    series = PrintSeries(HOUR + 300, prices, name="x")
    text = format_print_csv(series)
    assert "2024-06-01T04:10:00Z,\n" in text
    back = parse_print_csv(text, "x.csv")
    assert back.first_end_utc == HOUR + 300
    np.testing.assert_array_equal(back.prices_cents_per_kwh, series.prices_cents_per_kwh)
    assert back.missing == 1


@pytest.mark.parametrize(
    ("rows", "problem"),
    [
        ([("2024-06-01T04:05:00Z", "1"), ("2024-06-01T04:15:00Z", "1")], "intervals missing"),
        ([("2024-06-01T04:05:00Z", "1"), ("2024-06-01T04:05:00Z", "1")], "not after"),
        ([("2024-06-01T04:05:00Z", "nan")], "not finite"),
        ([("2024-06-01T04:05:00Z", "1001")], "implausible"),
        ([("2024-06-01T04:06:00Z", "1")], "5-minute mark"),
        ([("2024-06-01T04:05:00", "1")], "no UTC offset"),
        ([("2024-06-01T04:05:00Z", "one")], "not a number"),
    ],
)
def test_bad_rows_name_their_line(rows: list[tuple[str, str]], problem: str) -> None:
    with pytest.raises(PriceFileError, match=problem) as error:
        parse_print_csv(_csv(rows), "p.csv")
    assert error.value.line is not None and error.value.line >= 2


def test_hourly_view_is_the_live_averaging(tmp_path: Path) -> None:
    prices = [float(k) for k in range(12)] + [np.nan] * 3 + [5.0] * 9
    series = PrintSeries(HOUR + 300, prices)
    hourly = series.hourly()
    live = hourly_means(series.points(), "end")
    assert [h.price_cents_per_kwh for h in live] == list(hourly.prices_cents_per_kwh)
    assert list(hourly.n_intervals if hourly.n_intervals is not None else []) == [12, 9]
    path = tmp_path / "p.csv"
    save_print_file(path, series)
    loaded = load_price_file(path)  # a 5-minute file is accepted where an hourly one is
    np.testing.assert_array_equal(loaded.prices_cents_per_kwh, hourly.prices_cents_per_kwh)


def test_an_hourly_file_is_refused_where_prints_are_needed(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    path.write_text("hour_start_utc,price_cents_per_kwh\n2024-06-01T04:00:00Z,1\n")
    with pytest.raises(PriceFileError, match="prices import --comed-raw"):
        load_print_file(path)


def test_grid_and_whole_hours() -> None:
    # starts with the last print of the hour before (stamped on the hour), ends mid-hour
    series = PrintSeries(HOUR, np.arange(1 + 12 + 5, dtype=float))
    whole = series.whole_hours()
    assert whole.first_end_utc == HOUR + 300 and len(whole) == 12
    grid = series.hour_grid(HOUR, 2)
    assert grid.shape == (2, 12)
    assert grid[0, 0] == 1.0 and grid[0, 11] == 12.0 and grid[1, 4] == 17.0
    assert np.isnan(grid[1, 5:]).all()


def test_start_stamped_prints_are_moved_to_their_interval_end() -> None:
    points = [PricePoint((HOUR + 300 * k) * 1000, float(k)) for k in range(12)]
    series = PrintSeries.from_points(points, "start")
    assert series.first_end_utc == HOUR + 300
    assert series.hourly().start_utc == HOUR


def _hours(*rows: list[float]) -> PrintSeries:
    return PrintSeries(HOUR + 300, [p for row in rows for p in row])


def test_short_runs_of_empty_hours_are_interpolated_between_the_prints_around_them() -> None:
    nan = float("nan")
    prints = _hours(
        [1.0] * 12,
        [nan] * 12,  # one empty hour: filled
        [nan] * 6 + [13.0] * 6,  # partly printed: keeps its gaps
        [2.0] * 12,
        [nan] * 12,  # at the end: stays a gap (nothing after it to interpolate to)
    )
    filled, hours = fill_empty_hours(prints, max_hours=1)
    assert hours == [HOUR + 3600]
    values = filled.prices_cents_per_kwh
    # linear in time from the last print before (1.0 at slot 11) to the first after (13.0)
    np.testing.assert_allclose(values[12:24], 1.0 + 12.0 * np.arange(1, 13) / 19)
    assert np.isnan(values[24:30]).all() and np.isnan(values[48:]).all()
    empty_hours = np.isnan(filled.hour_grid(HOUR, 5)).all(axis=1)
    assert empty_hours.tolist() == [False, False, False, False, True]
    np.testing.assert_array_equal(prints.prices_cents_per_kwh[:12], values[:12])


def test_a_run_longer_than_allowed_stays_a_gap_and_nothing_needs_no_fill() -> None:
    nan = float("nan")
    prints = _hours([1.0] * 12, [nan] * 12, [nan] * 12, [2.0] * 12)
    assert fill_empty_hours(prints, max_hours=1)[1] == []
    assert fill_empty_hours(prints, max_hours=2)[1] == [HOUR + 3600, HOUR + 7200]
    whole = _hours([1.0] * 12, [2.0] * 12)
    same, hours = fill_empty_hours(whole, max_hours=3)
    assert hours == [] and np.array_equal(same.prices_cents_per_kwh, whole.prices_cents_per_kwh)
    with pytest.raises(ValueError, match="whole hours"):
        fill_empty_hours(PrintSeries(HOUR + 600, [1.0] * 12), max_hours=1)
