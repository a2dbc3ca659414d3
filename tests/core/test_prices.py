import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core.prices import HourlyPriceSeries, format_price_csv, parse_price_csv
from controller.errors import PriceFileError
from controller.price_files import load_price_file, save_price_file

HEADER = "hour_start_utc,price_cents_per_kwh\n"


@settings(max_examples=50, deadline=None)
@given(
    prices=st.lists(
        st.one_of(st.floats(-50, 400, allow_nan=False), st.just(math.nan)), min_size=1, max_size=60
    ),
    with_counts=st.booleans(),
)
def test_csv_round_trip_keeps_prices_gaps_and_counts(
    prices: list[float], with_counts: bool
) -> None:
    counts = [i % 13 for i in range(len(prices))] if with_counts else None
    series = HourlyPriceSeries(1_714_539_600, prices, counts)
    back = parse_price_csv(format_price_csv(series))
    assert back.start_utc == series.start_utc
    assert np.array_equal(back.prices_cents_per_kwh, series.prices_cents_per_kwh, equal_nan=True)
    if with_counts:
        assert back.n_intervals is not None and list(back.n_intervals) == counts
    else:
        assert back.n_intervals is None


def test_gaps_are_explicit_and_reported(tmp_path) -> None:  # type: ignore[no-untyped-def]
    text = (
        HEADER + "2024-05-01T05:00:00Z,1.0\n2024-05-01T06:00:00Z,\n2024-05-01T07:00:00Z,\n"
        "2024-05-01T08:00:00Z,2.0\n"
    )
    series = parse_price_csv(text)
    assert series.gaps() == [(1_714_539_600 + 3600, 2)]
    path = tmp_path / "p.csv"
    save_price_file(path, series)
    assert load_price_file(path).gaps() == series.gaps()


BAD_FILES = {
    "": "file is empty",
    "time,price\n2024-05-01T05:00:00Z,1.0\n": "header",
    HEADER: "no price rows",
    HEADER + "2024-05-01 05:00,1.0\n": "no UTC offset",
    HEADER + "yesterday,1.0\n": "bad hour_start_utc",
    HEADER + "2024-05-01T05:30:00Z,1.0\n": "not on the hour",
    HEADER + "2024-05-01T05:00:00Z,abc\n": "not a number",
    HEADER + "2024-05-01T05:00:00Z,NaN\n": "not finite",
    HEADER + "2024-05-01T05:00:00Z,inf\n": "not finite",
    HEADER + "2024-05-01T05:00:00Z,1e9\n": "implausible",
    HEADER + "2024-05-01T05:00:00Z,1.0,3\n": "expected 2 fields",
    HEADER + "2024-05-01T05:00:00Z,1.0\n2024-05-01T05:00:00Z,1.0\n": "duplicate hour",
    HEADER + "2024-05-01T06:00:00Z,1.0\n2024-05-01T05:00:00Z,1.0\n": "before the previous row",
    HEADER + "2024-05-01T05:00:00Z,1.0\n2024-05-01T08:00:00Z,1.0\n": "hours missing",
    "hour_start_utc,price_cents_per_kwh,n_intervals\n2024-05-01T05:00:00Z,1.0,x\n": "n_intervals",
    "hour_start_utc,price_cents_per_kwh,n_intervals\n2024-05-01T05:00:00Z,1.0,13\n": "0..12",
}


@pytest.mark.parametrize("text,message", list(BAD_FILES.items()), ids=list(BAD_FILES.values()))
def test_bad_files_give_a_clear_error_naming_the_line(text: str, message: str) -> None:
    with pytest.raises(PriceFileError, match=message) as error:
        parse_price_csv(text, "prices.csv")
    assert str(error.value).startswith("prices.csv")


def test_missing_and_binary_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(PriceFileError, match="prices fetch"):
        load_price_file(tmp_path / "nope.csv")
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(PriceFileError):
        load_price_file(binary)


def test_shared_series_load(comed_dir) -> None:  # type: ignore[no-untyped-def]
    for path in sorted(comed_dir.glob("*.csv")):
        series = load_price_file(path)
        assert len(series) > 1000 and not series.gaps()


def test_slice_utc() -> None:
    series = HourlyPriceSeries(0, np.arange(10.0))
    part = series.slice_utc(3 * 3600, 7 * 3600)
    assert part.start_utc == 3 * 3600 and list(part.prices_cents_per_kwh) == [3, 4, 5, 6]
