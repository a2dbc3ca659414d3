"""`rtp-battery simulator comed-api`: ComEd's API from files, frozen at --now, on 127.0.0.1 —
`prices fetch` against it gets back the served hours."""

from __future__ import annotations

import signal
from datetime import datetime
from pathlib import Path

import pytest

from controller.core.timestamps import CHICAGO, HOUR_S, format_iso_utc
from controller.price_files import load_price_file, save_price_file
from simulator.world.synthetic import synthetic_series
from tests.conftest import free_port, run_cli

START = int(datetime(2024, 6, 1, tzinfo=CHICAGO).timestamp())


def test_prices_fetch_reads_back_what_the_stand_in_serves(tmp_path: Path) -> None:
    series = synthetic_series(START, 30 * 24, seed=3)  # June: `prices fetch` asks month-wise
    prices = tmp_path / "prices.csv"
    save_price_file(prices, series, 6)
    port = free_port()
    now = format_iso_utc(START + 30 * 24 * HOUR_S)
    api = run_cli("simulator", "comed-api", "--prices", str(prices), "--now", now,
                  "--port", str(port))  # fmt: skip
    try:
        assert api.stdout is not None
        assert "serving ComEd's API" in api.stdout.readline()
        fetch = run_cli(
            "prices", "fetch", "--start", "2024-06-02", "--end", "2024-06-03",
            "--out", str(tmp_path / "out"), "--base-url", f"http://127.0.0.1:{port}/api",
            "--no-progress",
        )  # fmt: skip
        _, err = fetch.communicate(timeout=120)
        assert fetch.returncode == 0, err
    finally:
        api.send_signal(signal.SIGTERM)
        api.communicate(timeout=30)
    assert api.returncode == 0
    (hourly,) = (tmp_path / "out").glob("comed_hourly_*.csv")
    fetched = load_price_file(hourly)
    first = series.index_of(fetched.start_utc)
    assert list(fetched.prices_cents_per_kwh) == pytest.approx(
        list(series.prices_cents_per_kwh[first : first + len(fetched)]), abs=1e-6
    )
    assert len(fetched) == 48
