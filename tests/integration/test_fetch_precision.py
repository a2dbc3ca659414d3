"""`prices fetch` writes prices with a fixed precision (issue item 13): real HTTP on 127.0.0.1,
real files. The float mean of twelve 0.1 ¢ prints carries binary noise (1.5500000000000003);
the file must say 1.55, the same bytes on every run, within 5e-7 ¢/kWh of the exact mean."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from controller.adapters.comed.archive import (
    FetchOptions,
    fetch_day_ahead_to_csv,
    fetch_to_csv,
    hourly_series,
)
from controller.adapters.comed.client import ComedClient
from controller.core.prices import FETCH_PRICE_DECIMALS, HourlyPriceSeries
from controller.core.prints import PricePoint
from controller.price_files import load_price_file
from simulator.world.comed_api import ComedApiServer, load_text_recording

NOW = datetime(2026, 1, 1, tzinfo=UTC).timestamp()
DAY_START_UTC = 1_717_218_000  # 2024-06-01T05:00:00Z = midnight in Chicago
NOISY_PRINTS = [0.4, 1.6, 1.6, 1.1, 1.6, 2.1, 1.7, 0.5, 2.8, 1.4, 2.5, 1.3]  # mean 1.55
THIRDS_PRINTS = [2.2, 2.5, 2.4, 1.8, 0.1, 0.9, 0.7, 2.3, 3.4, 3.2, 3.2, 3.3]  # mean 2.1666…
FIXED = re.compile(rf"-?\d+(\.\d{{1,{FETCH_PRICE_DECIMALS}}})?")


def _options(server: ComedApiServer, out: Path, start: str, end: str) -> FetchOptions:
    client = ComedClient(
        base_url=server.base_url,
        day_ahead_url=server.day_ahead_url,
        read_timeout_s=5.0,
        sleep=lambda s: None,
    )
    return FetchOptions(start, end, out, progress=False, now_utc=NOW, client=client)


def _price_fields(path: Path) -> list[str]:
    return [line.split(",")[1] for line in path.read_text(encoding="utf-8").splitlines()[1:]]


def _hour_prints(hour_start_utc: int, prices: list[float]) -> list[PricePoint]:
    return [PricePoint((hour_start_utc + 300 * k) * 1000, p) for k, p in enumerate(prices, 1)]


def test_fetched_means_are_written_as_short_fixed_decimals(tmp_path: Path) -> None:
    points = _hour_prints(DAY_START_UTC, NOISY_PRINTS) + _hour_prints(
        DAY_START_UTC + 3600, THIRDS_PRINTS
    )
    rest_of_june = range(DAY_START_UTC + 2 * 3600, DAY_START_UTC + 30 * 24 * 3600, 3600)
    points += [p for hour in rest_of_june for p in _hour_prints(hour, [2.0] * 12)]
    with ComedApiServer(points) as server:  # `prices fetch` always asks for whole months
        path = fetch_to_csv(_options(server, tmp_path, "2024-06-01", "2024-06-01"))
    assert _price_fields(path) == ["1.55", "2.166667", *["2"] * 22]


def test_a_real_month_is_written_fixed_reproducibly_and_within_half_a_unit(
    comed_raw_2024: Path, tmp_path: Path
) -> None:
    points = load_text_recording(comed_raw_2024)
    with ComedApiServer(points) as server:
        first = fetch_to_csv(_options(server, tmp_path / "a", "2024-06-01", "2024-06-30"))
        second = fetch_to_csv(_options(server, tmp_path / "b", "2024-06-01", "2024-06-30"))
    assert first.read_bytes() == second.read_bytes()
    fields = _price_fields(first)
    bad = [f for f in fields if f and not FIXED.fullmatch(f)]
    assert not bad, f"not {FETCH_PRICE_DECIMALS}-decimal prices: {bad[:5]}"
    written = load_price_file(first)
    exact = hourly_series(points, written.start_utc, written.end_utc, "end")
    assert np.max(np.abs(written.prices_cents_per_kwh - exact.prices_cents_per_kwh)) <= 5e-7


def test_day_ahead_prices_are_written_with_the_same_precision(tmp_path: Path) -> None:
    day_ahead = HourlyPriceSeries(DAY_START_UTC, [1.4749999999999999 + h for h in range(24)])
    with ComedApiServer([], day_ahead=day_ahead) as server:
        path = fetch_day_ahead_to_csv(_options(server, tmp_path, "2024-06-01", "2024-06-01"))
    fields = _price_fields(path)
    assert fields[0] == "1.475" and all(FIXED.fullmatch(f) for f in fields)
    back = load_price_file(path)
    assert len(back) == 24 and not back.gaps()
