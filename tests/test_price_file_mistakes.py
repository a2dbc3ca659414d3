"""A new user's price-file mistakes (issue 20, item 16): a raw ComEd export given where a CSV
goes, 5-minute prints given as day-ahead prices, a very long bad line. Each is one line of
error naming what to do, never the file's text at length. Every file is a real file on disk."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.core.prices import ECHO_LIMIT_CHARS, clipped
from controller.errors import PriceFileError
from controller.price_files import load_day_ahead_file, load_price_file, load_print_file

RAW = ",".join(f"{1717218000000 - 300_000 * k}:{k / 10}" for k in range(20_000))
PRINTS = "interval_end_utc,price_cents_per_kwh\n2024-06-01T05:05:00Z,0.6\n"
HOURLY = "hour_start_utc,price_cents_per_kwh\n2024-06-01T05:00:00Z,0.6\n"


@pytest.mark.parametrize("loader", [load_price_file, load_print_file, load_day_ahead_file])
@pytest.mark.parametrize("body", [RAW, '[{"millisUTC":"1717218000000","price":"1.0"}]'])
def test_a_raw_export_names_prices_import(tmp_path: Path, loader: object, body: str) -> None:
    path = tmp_path / "export.txt"
    path.write_text(body)
    with pytest.raises(PriceFileError) as caught:
        loader(path)  # type: ignore[operator]
    message = str(caught.value)
    assert f"`rtp-battery prices import --comed-raw {path} --out DIR`" in message
    assert "\n" not in message and len(message) < 160 + 2 * len(str(path))  # the path twice


def test_five_minute_prints_as_day_ahead_prices_are_refused_as_a_swap(tmp_path: Path) -> None:
    prints, hourly = tmp_path / "prints.csv", tmp_path / "day_ahead.csv"
    prints.write_text(PRINTS)
    hourly.write_text(HOURLY)
    with pytest.raises(PriceFileError, match="were --prices and --day-ahead swapped"):
        load_day_ahead_file(prints)
    assert len(load_day_ahead_file(hourly)) == 1
    assert len(load_price_file(prints)) == 1  # as prices, a print file is its hourly means


@pytest.mark.parametrize(
    "body",
    [
        "x" * 100_000 + ",price_cents_per_kwh\n",  # a header
        f"{HOURLY.splitlines()[0]}\n2024-06-01T05:00:00Z,{'9' * 5000}x\n",  # a price
        f"{HOURLY.splitlines()[0]}\n{'2' * 5000},1\n",  # a stamp
        f"{HOURLY.splitlines()[0]}\n2024-06-01T05:00:00Z,1,{',' * 5000}\n",  # a row
    ],
)
def test_an_echoed_line_is_cut_to_a_readable_length(tmp_path: Path, body: str) -> None:
    path = tmp_path / "prices.csv"
    path.write_text(body)
    with pytest.raises(PriceFileError) as caught:
        load_price_file(path)
    assert len(str(caught.value)) < 2 * ECHO_LIMIT_CHARS + 80 + len(str(path))


def test_clipped_keeps_a_short_text_and_says_how_long_a_long_one_was() -> None:
    assert clipped("hour") == "'hour'"
    long = clipped("y" * 1000)
    assert long.startswith("'yyy") and long.endswith("… (1,000 characters)")
    assert len(long) <= ECHO_LIMIT_CHARS + len(" (1,000 characters)")
