"""Price files at the edges (issue items 9 and 13): a byte-order mark, rows out of order, a
duplicate far from its twin, a file too short for its use, and the fixed precision a
`prices fetch` file is written with. Every file is a real file on disk."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from controller.core.prices import (
    FETCH_PRICE_DECIMALS,
    HourlyPriceSeries,
    format_price_cents,
    format_price_csv,
    parse_price_csv,
)
from controller.errors import PriceFileError, PriceSeriesTooShortError
from controller.price_files import load_price_file, save_price_file

HEADER = "hour_start_utc,price_cents_per_kwh,n_intervals\n"
START_UTC = 1_714_539_600  # 2024-05-01T05:00:00Z


def _row(hour: int, price: str = "2.5") -> str:
    return f"2024-05-01T{5 + hour:02d}:00:00Z,{price},12\n"


def test_a_utf8_byte_order_mark_is_ignored(tmp_path: Path) -> None:
    plain = tmp_path / "plain.csv"
    plain.write_text(HEADER + _row(0, "1.5") + _row(1, "-0.3"), encoding="utf-8")
    with_bom = tmp_path / "excel.csv"
    with_bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    series = load_price_file(with_bom)
    assert list(series.prices_cents_per_kwh) == list(load_price_file(plain).prices_cents_per_kwh)
    assert series.start_utc == START_UTC and series.n_intervals is not None


def test_swapped_rows_are_not_ascending_at_the_row_that_goes_back(tmp_path: Path) -> None:
    """Hours 0, 1, 3, 2, 4: line 4 first looks like a gap, line 5 shows the real problem."""
    path = tmp_path / "swapped.csv"
    path.write_text(HEADER + _row(0) + _row(1) + _row(3) + _row(2) + _row(4), encoding="utf-8")
    with pytest.raises(PriceFileError) as error:
        load_price_file(path)
    assert error.value.line == 5
    assert "not ascending at line 5" in str(error.value)
    assert "hours missing" not in str(error.value)
    assert str(error.value).startswith(str(path))
    path.write_text(HEADER + _row(0) + _row(1) + _row(3) + _row(4), encoding="utf-8")
    with pytest.raises(PriceFileError, match="hours missing") as error:
        load_price_file(path)  # a real gap is still one, at its own line
    assert error.value.line == 4


def test_a_duplicate_is_named_with_the_line_of_its_twin() -> None:
    with pytest.raises(PriceFileError, match=r"duplicate hour .* \(also at line 2\)") as error:
        parse_price_csv(HEADER + _row(0) + _row(1) + _row(0), "dup.csv")
    assert error.value.line == 4


def test_require_hours_names_the_file_the_rows_found_and_the_rows_needed(
    tmp_path: Path,
) -> None:
    path = tmp_path / "short.csv"
    path.write_text(HEADER + "".join(_row(h) for h in range(10)), encoding="utf-8")
    series = load_price_file(path)
    series.require_hours(10, "this test")  # enough: no error
    with pytest.raises(PriceSeriesTooShortError) as error:
        series.require_hours(49, "evaluation (48 hours of history + 1)")
    assert isinstance(error.value, PriceFileError)  # reported like any bad price file
    assert (error.value.hours_found, error.value.hours_needed) == (10, 49)
    message = str(error.value)
    assert message.startswith(str(path)) and "10 hours" in message and "49" in message
    sliced = series.slice_utc(START_UTC, START_UTC + 3 * 3600)
    with pytest.raises(PriceSeriesTooShortError, match=re.escape(str(path))):
        sliced.require_hours(4, "a slice")


@pytest.mark.parametrize(
    "value,text",
    [
        (1.5500000000000003, "1.55"),  # the float mean of twelve 0.1 ¢ prints
        (1.4749999999999999, "1.475"),
        (2.1666666666666665, "2.166667"),
        (2.0, "2"),
        (-3.0333333333333337, "-3.033333"),
        (1e-5, "0.00001"),  # repr would write 1e-05
        (-1e-9, "0"),  # not "-0"
    ],
)
def test_fixed_precision_prices_are_plain_short_decimals(value: float, text: str) -> None:
    assert format_price_cents(value, FETCH_PRICE_DECIMALS) == text


def test_fixed_precision_file_reads_back_within_half_a_unit_and_rewrites_identically(
    tmp_path: Path,
) -> None:
    means = [1.5500000000000003, 2.1666666666666665, math.nan, 370.0, -3.0333333333333337]
    series = HourlyPriceSeries(START_UTC, means, [12, 12, 0, 12, 12])
    path = tmp_path / "fetched.csv"
    save_price_file(path, series, FETCH_PRICE_DECIMALS)
    text = path.read_text(encoding="utf-8")
    fields = [line.split(",")[1] for line in text.splitlines()[1:]]
    assert fields == ["1.55", "2.166667", "", "370", "-3.033333"]
    back = load_price_file(path)
    for written, exact in zip(back.prices_cents_per_kwh, means, strict=True):
        assert (math.isnan(written) and math.isnan(exact)) or abs(written - exact) <= 5e-7
    assert format_price_csv(back, FETCH_PRICE_DECIMALS) == text  # a re-write changes nothing
