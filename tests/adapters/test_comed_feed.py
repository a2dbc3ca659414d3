import contextlib
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.adapters.comed.feed import parse_feed, parse_feed_body
from controller.core.prints import PricePoint, hour_of_print, hourly_means, merge_points
from controller.errors import PriceFeedMalformed

H = 1_717_200_000  # 2024-06-01T00:00:00Z


def _json(rows: list[tuple[int, str]]) -> str:
    return json.dumps([{"millisUTC": str(m), "price": p} for m, p in rows])


def test_json_and_text_formats_parse_to_the_same_prints_oldest_first() -> None:
    rows = [((H + 600) * 1000, "-1.5"), ((H + 300) * 1000, "2.3")]  # newest first, negative
    expected = [PricePoint((H + 300) * 1000, 2.3), PricePoint((H + 600) * 1000, -1.5)]
    assert parse_feed_body(_json(rows)) == expected
    assert parse_feed_body(",".join(f"{m}:{p}" for m, p in rows)) == expected
    assert parse_feed_body("[]") == []


BAD_BODIES = {
    "<html><body>Service unavailable</body></html>": "HTML",
    "": "empty response",
    "Servlet Feed 2.95-SGalertsSync": "not a price feed",
    '[{"millisUTC":"1717200300000","price":"2.3"}': "invalid JSON",
    '[{"millisUTC":"1717200300000","price":"n/a"}]': "not a number",
    '[{"millisUTC":"1717200300000"}]': "expected keys",
    '[{"price":"2.3"}]': "expected keys",
    '[{"millisUTC":"abc","price":"2.3"}]': "digits",
    '[{"millisUTC":"1717200301000","price":"2.3"}]': "5-minute",
    json.dumps([{"millisUTC": "1717200300000", "price": "2.3"}] * 2): "duplicate",
    '{"millisUTC":"1717200300000","price":"2.3"}': "JSON array",
    "[1, 2]": "expected keys",
}


@pytest.mark.parametrize("body,message", list(BAD_BODIES.items()), ids=list(BAD_BODIES.values()))
def test_bad_bodies_are_malformed(body: str, message: str) -> None:
    with pytest.raises(PriceFeedMalformed, match=message):
        parse_feed_body(body)


def test_an_implausible_print_is_dropped_alone_and_reported() -> None:
    rows = [("1717200300000", "2.3"), ("1717200600000", "1000.1"), ("1717200900000", "NaN")]
    rows += [("1717201200000", "-inf"), ("1717201500000", "-3.5")]
    feed = parse_feed(_json(rows))
    assert [p.price_cents_per_kwh for p in feed.points] == [2.3, -3.5]
    assert [p.millis_utc for p in feed.implausible] == [1717200600000, 1717200900000, 1717201200000]
    assert parse_feed_body(_json(rows)) == list(feed.points)


@given(st.binary(max_size=200))
def test_random_bytes_never_crash_the_parser(data: bytes) -> None:
    with contextlib.suppress(PriceFeedMalformed):
        parse_feed_body(data.decode("utf-8", errors="replace"))


def test_interval_conventions() -> None:
    assert hour_of_print(H + 300, "end") == H
    assert hour_of_print(H + 3600, "end") == H
    assert hour_of_print(H + 3600 + 300, "end") == H + 3600
    assert hour_of_print(H, "start") == H and hour_of_print(H + 3300, "start") == H
    assert hour_of_print(H, "end") == H - 3600
    points = [PricePoint((H + 300 * k) * 1000, float(k)) for k in range(1, 13)]
    (end,) = hourly_means(points, "end")
    assert end.hour_start_utc == H and end.price_cents_per_kwh == 6.5 and end.n_intervals == 12
    start = hourly_means(points, "start")
    assert [(h.hour_start_utc, h.n_intervals) for h in start] == [(H, 11), (H + 3600, 1)]


def test_merge_rejects_conflicting_duplicates() -> None:
    a = [PricePoint(1000 * H, 1.0)]
    assert merge_points([a, a]) == a
    with pytest.raises(PriceFeedMalformed, match="two prices"):
        merge_points([a, [PricePoint(1000 * H, 2.0)]])


def test_raw_recording_reproduces_the_shared_hourly_file(comed_raw_2024, comed_rt_2024_csv) -> None:  # type: ignore[no-untyped-def]
    from controller.adapters.comed.archive import hourly_series
    from controller.price_files import load_price_file
    from simulator.world.comed_api import load_text_recording

    expected = load_price_file(comed_rt_2024_csv)
    series = hourly_series(
        load_text_recording(comed_raw_2024), expected.start_utc, expected.end_utc, "end"
    )
    assert np.allclose(series.prices_cents_per_kwh, expected.prices_cents_per_kwh, atol=5e-5)
    assert expected.n_intervals is not None and series.n_intervals is not None
    assert np.array_equal(series.n_intervals, expected.n_intervals)


@given(st.floats(-1000, 1000, allow_nan=False), st.integers(1, 12))
def test_equal_prints_average_to_exactly_that_price(price: float, n: int) -> None:
    (hour,) = hourly_means([PricePoint((H + 300 * k) * 1000, price) for k in range(1, n + 1)])
    assert hour.price_cents_per_kwh == price
