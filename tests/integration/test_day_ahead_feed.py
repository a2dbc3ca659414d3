"""Day-ahead feed over real HTTP (the replay's ComEd stand-in) and its SQLite store."""

from __future__ import annotations

from datetime import UTC, date, datetime
from pathlib import Path

import numpy as np
import pytest
import requests

from controller.adapters.comed.client import ComedClient
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.prices import HourlyPrice, HourlyPriceSeries
from controller.errors import PriceFeedMalformed
from controller.stores.day_ahead import DayAheadStore
from simulator.world.comed_api import ComedApiServer, Fault

JUNE_10_UTC = int(datetime(2024, 6, 10, 5, tzinfo=UTC).timestamp())  # Chicago midnight


def _day_ahead() -> HourlyPriceSeries:
    prices = np.round(np.linspace(-1.5, 9.0, 24 * 5), 4)
    return HourlyPriceSeries(JUNE_10_UTC - 86_400, prices, name="da")


def test_tomorrow_is_served_from_16_30_chicago_and_round_trips_exactly() -> None:
    day_ahead = _day_ahead()
    clock = {"now": JUNE_10_UTC + 16 * 3600 + 29 * 60}  # 16:29 CDT
    with ComedApiServer([], now_utc=lambda: clock["now"], day_ahead=day_ahead) as server:
        client = ComedClient(base_url=server.base_url, day_ahead_url=server.day_ahead_url)
        today = client.day_ahead(date(2024, 6, 10), tomorrow=False)
        assert [p.hour_start_utc for p in today] == [JUNE_10_UTC + h * 3600 for h in range(24)]
        assert [p.price_cents_per_kwh for p in today] == list(day_ahead.prices_cents_per_kwh[24:48])
        assert client.day_ahead(date(2024, 6, 10), tomorrow=True) == []
        clock["now"] += 60  # 16:30
        tomorrow = client.day_ahead(date(2024, 6, 10), tomorrow=True)
        assert tomorrow[0].hour_start_utc == JUNE_10_UTC + 86_400 and len(tomorrow) == 24
        raw = requests.get(
            server.day_ahead_url, params={"type": "daynexttoday", "date": "20240610"}, timeout=5
        )
        assert raw.text.startswith("[[Date.UTC(2024,5,10,0,0,0), ")  # zero-based month


def test_a_broken_day_ahead_body_is_a_typed_error_naming_the_day() -> None:
    def banner(params: dict[str, str]) -> Fault:
        return Fault(200, "Servlet Feed 2.95-SGalertsSync")

    with ComedApiServer([], fault=banner) as server:
        client = ComedClient(base_url=server.base_url, day_ahead_url=server.day_ahead_url)
        with pytest.raises(PriceFeedMalformed, match="2024-06-11"):
            client.day_ahead(date(2024, 6, 10), tomorrow=True)


def test_store_keeps_the_first_price_and_masks_what_was_not_yet_published(
    tmp_path: Path,
) -> None:
    store = DayAheadStore(tmp_path / "day_ahead.sqlite3")
    today = [HourlyPrice(JUNE_10_UTC + h * 3600, float(h)) for h in range(24)]
    tomorrow = [HourlyPrice(JUNE_10_UTC + (24 + h) * 3600, 100.0 + h) for h in range(24)]
    assert store.add(today, 0.0).added == 24
    assert not store.has_day(JUNE_10_UTC + 86_400) and store.has_day(JUNE_10_UTC + 3600)
    store.add(tomorrow, 0.0)  # stored early (say, by hand): still masked before 17:00
    again = store.add([HourlyPrice(JUNE_10_UTC, 99.0)], 1.0)
    assert (again.added, again.conflicts) == (0, 1)
    at_16 = store.window(JUNE_10_UTC + 16 * 3600, WINDOW_HOURS)
    assert list(at_16[:8]) == [float(h) for h in range(16, 24)] and np.isnan(at_16[8:]).all()
    at_17 = store.window(JUNE_10_UTC + 17 * 3600, WINDOW_HOURS)
    assert at_17[7] == 100.0 and np.isfinite(at_17[:31]).all() and np.isnan(at_17[31:]).all()
    store.close()
    reopened = DayAheadStore(tmp_path / "day_ahead.sqlite3")  # survives a restart
    assert reopened.window(JUNE_10_UTC, 1)[0] == 0.0
    reopened.close()


def test_store_window_at_the_repeated_fall_back_hour_equals_the_offline_window(
    tmp_path: Path,
) -> None:
    from controller.core.day_ahead import day_ahead_window

    start = int(datetime(2025, 11, 2, 5, tzinfo=UTC).timestamp())  # Chicago midnight, 25 h day
    prices = np.arange(25, dtype=np.float64)
    store = DayAheadStore(tmp_path / "day_ahead.sqlite3")
    store.add([HourlyPrice(start + h * 3600, float(h)) for h in range(25)], 0.0)
    offline = HourlyPriceSeries(start, prices)
    for hour in range(25):  # hour 2 is the second 01:00: the feed's one price is hour 1's
        decided = start + hour * 3600
        live = store.window(decided, 4)
        assert np.array_equal(live, day_ahead_window(offline, decided, 4), equal_nan=True)
    assert store.window(start + 2 * 3600, 1)[0] == 1.0
    store.close()
