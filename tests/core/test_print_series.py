"""The 5-minute price file: format, validation, detection, and its hourly view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.errors import PriceFileError
from controller.core.print_series import PrintSeries, format_print_csv, parse_print_csv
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
