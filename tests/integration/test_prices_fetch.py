"""`prices fetch` against a real HTTP server on 127.0.0.1 serving the recorded ComEd feed."""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from controller.adapters.comed.archive import FetchOptions, fetch_to_csv
from controller.adapters.comed.client import ComedClient
from controller.core.prints import PricePoint
from controller.errors import (
    PriceFeedEmpty,
    PriceFeedError,
    PriceFeedMalformed,
    PriceFeedUnavailable,
)
from controller.price_files import load_price_file, load_print_file
from simulator.world.comed_api import ComedApiServer, Fault, load_text_recording

NOW = datetime(2026, 1, 1).timestamp()


@pytest.fixture
def recorded_points(comed_raw_2024: Path) -> list[PricePoint]:
    return load_text_recording(comed_raw_2024)


def _options(
    server: ComedApiServer,
    out: Path,
    start: str = "2024-06-01",
    end: str = "2024-06-30",
    **kw: object,
) -> FetchOptions:
    client = ComedClient(
        base_url=server.base_url,
        read_timeout_s=kw.pop("read_timeout_s", 5.0),  # type: ignore[arg-type]
        sleep=lambda s: None,
    )
    return FetchOptions(start, end, out, progress=False, now_utc=NOW, client=client, **kw)  # type: ignore[arg-type]


def test_fetch_matches_the_shared_hourly_file_and_reruns_download_nothing(
    recorded_points, comed_rt_2024_csv, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    with ComedApiServer(recorded_points) as server:
        path = fetch_to_csv(_options(server, tmp_path))
        first_requests = len(server.requests)
        assert first_requests == 5  # 30 days in 7-day chunks
        assert all(
            r["type"] == "5minutefeed" and len(r["datestart"]) == 12 for r in server.requests
        )
        again = fetch_to_csv(_options(server, tmp_path))
        assert len(server.requests) == first_requests
    assert again == path and (tmp_path / "cache" / "comed_5min_2024-06.json").is_file()
    fetched = load_price_file(path)
    expected = load_price_file(comed_rt_2024_csv)
    expected = expected.slice_utc(fetched.start_utc, fetched.end_utc)
    assert len(fetched) == 30 * 24
    assert np.allclose(fetched.prices_cents_per_kwh, expected.prices_cents_per_kwh, atol=5e-5)
    prints = load_print_file(tmp_path / path.name.replace("hourly", "5min"))
    assert prints.first_end_utc == fetched.start_utc + 300 and len(prints) == 12 * len(fetched)
    assert np.allclose(
        prints.hourly().prices_cents_per_kwh, fetched.prices_cents_per_kwh, atol=5e-7
    )


def test_interval_start_convention_shifts_prints_by_one(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    with ComedApiServer(recorded_points) as server:
        end = load_price_file(fetch_to_csv(_options(server, tmp_path / "e")))
        start = load_price_file(
            fetch_to_csv(_options(server, tmp_path / "s", interval_stamp="start"))
        )
    assert end.start_utc == start.start_utc and len(end) == len(start)
    assert not np.allclose(end.prices_cents_per_kwh, start.prices_cents_per_kwh)


def _fault_on_second_request(fault: Fault):  # type: ignore[no-untyped-def]
    count = {"n": 0}

    def hook(params: dict[str, str]) -> Fault | None:
        count["n"] += 1
        return fault if count["n"] >= 2 else None

    return hook


BAD = {
    "html": (Fault(200, "<html><body>Maintenance</body></html>"), PriceFeedMalformed),
    "empty_body": (Fault(200, ""), PriceFeedMalformed),
    "plain_text": (Fault(200, "Servlet Feed 2.95-SGalertsSync"), PriceFeedMalformed),
    "n/a_price": (Fault(200, '[{"millisUTC":"1717200300000","price":"n/a"}]'), PriceFeedMalformed),
    "missing_key": (Fault(200, '[{"millisUTC":"1717200300000"}]'), PriceFeedMalformed),
    "duplicates": (
        Fault(200, json.dumps([{"millisUTC": "1717200300000", "price": "1"}] * 2)),
        PriceFeedMalformed,
    ),
    "truncated_json": (Fault(200, '[{"millisUTC":"1717200300000","pri'), PriceFeedMalformed),
    "empty_array": (Fault(200, "[]"), PriceFeedEmpty),
    "http_503": (Fault(503, "busy"), PriceFeedUnavailable),
    "http_404": (Fault(404, "not found"), PriceFeedUnavailable),
    "timeout": (Fault(200, "[]", delay_s=0.6), PriceFeedUnavailable),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_response_is_a_typed_error_naming_the_range_and_writes_no_partial_month(
    name: str, recorded_points, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    fault, error_type = BAD[name]
    with (
        ComedApiServer(recorded_points, fault=_fault_on_second_request(fault)) as server,
        pytest.raises(error_type) as raised,
    ):
        fetch_to_csv(_options(server, tmp_path, read_timeout_s=0.2))
    assert isinstance(raised.value, PriceFeedError)
    assert "America/Chicago" in str(raised.value) and raised.value.requested_range
    assert not list(tmp_path.rglob("*.json")), "a partial month was cached"
    assert not list(tmp_path.rglob("*.csv")), "a CSV was written from a partial download"


def test_transient_failures_are_retried_then_succeed(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    failures = {"left": 2}

    def hook(params: dict[str, str]) -> Fault | None:
        if failures["left"]:
            failures["left"] -= 1
            return Fault(502, "bad gateway")
        return None

    with ComedApiServer(recorded_points, fault=hook) as server:
        path = fetch_to_csv(_options(server, tmp_path, end="2024-06-03"))
        assert len(server.requests) == 2 + 5  # two 502s, then the whole month in 5 chunks
    assert len(load_price_file(path)) == 72


def test_a_failed_month_keeps_the_completed_months_cache(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    def hook(params: dict[str, str]) -> Fault | None:
        return Fault(500, "down") if params["datestart"].startswith("202407") else None

    with (
        ComedApiServer(recorded_points, fault=hook) as server,
        pytest.raises(PriceFeedUnavailable, match="202407"),
    ):
        fetch_to_csv(_options(server, tmp_path, end="2024-07-10"))
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["comed_5min_2024-06.json"]


@pytest.mark.parametrize("day,hours", [("2025-03-09", 23), ("2025-11-02", 25)])
def test_dst_days_have_23_and_25_hours(day: str, hours: int, tmp_path) -> None:  # type: ignore[no-untyped-def]
    month_ms = int(datetime.fromisoformat(day[:8] + "01").timestamp()) * 1000 - 86_400_000
    points = [PricePoint(month_ms + 300_000 * k, 2.0 + (k % 12) / 10) for k in range(288 * 33)]
    with ComedApiServer(points) as server:
        path = fetch_to_csv(_options(server, tmp_path, start=day, end=day))
    series = load_price_file(path)
    assert len(series) == hours and not series.gaps()
    assert series.n_intervals is not None and set(series.n_intervals.tolist()) == {12}


def test_hours_without_prints_are_explicit_gaps(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    hole = {
        p.millis_utc
        for p in recorded_points
        if 1_717_232_400_000 < p.millis_utc <= 1_717_239_600_000
    }  # 2 h on 2024-06-01
    kept = [p for p in recorded_points if p.millis_utc not in hole]
    with ComedApiServer(kept) as server:
        series = load_price_file(fetch_to_csv(_options(server, tmp_path, end="2024-06-02")))
    assert series.gaps() == [(1_717_232_400, 2)]
    prints = load_print_file(next(tmp_path.glob("comed_5min_*.csv")))
    assert prints.missing == 24 and len(prints) == 2 * 24 * 12


def test_future_end_is_refused(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    with (
        ComedApiServer(recorded_points) as server,
        pytest.raises(ValueError, match="has not ended"),
    ):
        fetch_to_csv(_options(server, tmp_path, start="2025-12-30", end="2026-01-05"))


def test_the_current_month_is_fetched_up_to_now_and_not_cached(recorded_points, tmp_path) -> None:  # type: ignore[no-untyped-def]
    now = datetime(2024, 6, 10, 12).timestamp()  # mid-June: later chunks would be the future
    with ComedApiServer(recorded_points) as server:
        options = _options(server, tmp_path, end="2024-06-09")
        options.now_utc = now
        series = load_price_file(fetch_to_csv(options))
        assert len(server.requests) == 2  # June 1-7 and June 8-now; nothing after now
    assert len(series) == 9 * 24 and not series.gaps()
    assert not (tmp_path / "cache").exists() or not list((tmp_path / "cache").iterdir())
