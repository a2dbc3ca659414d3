"""The home's metered intervals on the battery state: optional, validated, every mistake a
`PayloadError` of kind `home_intervals` (a fixed label, never the payload's own words)."""

from __future__ import annotations

import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.wire.messages import PayloadError, parse_state

STATE: dict[str, Any] = {
    "schema": 1,
    "charge_kwh": 5.0,
    "capacity_kwh": 13.5,
    "max_energy_per_hour_kwh": 5.0,
    "mode": "idle",
    "as_of_utc": "2024-07-01T17:00:30Z",
}


def _interval(end: str, load: object = 0.1, pv: object = 0.0) -> dict[str, object]:
    return {"interval_end_utc": end, "load_kwh": load, "pv_kwh": pv}


def test_a_state_without_intervals_still_parses() -> None:
    assert parse_state(json.dumps(STATE).encode()).home_intervals == []


def test_intervals_parse_in_kwh() -> None:
    body = STATE | {
        "home_intervals": [
            _interval("2024-07-01T16:55:00Z", 0.125, 0.0),
            _interval("2024-07-01T17:00:00Z", 0.05, 0.2),
        ]
    }
    state = parse_state(json.dumps(body).encode())
    assert [(i.load_kwh, i.pv_kwh) for i in state.home_intervals] == [(0.125, 0.0), (0.05, 0.2)]


@pytest.mark.parametrize(
    "intervals",
    [
        [_interval("2024-07-01T16:57:00Z")],  # off the 5-minute grid
        [_interval("2024-07-01T17:05:00Z")],  # ends after the state's own time
        [_interval("2024-07-01T17:00:00Z"), _interval("2024-07-01T16:55:00Z")],  # descending
        [_interval("2024-07-01T17:00:00Z"), _interval("2024-07-01T17:00:00Z")],  # repeated
        [_interval("2024-07-01T17:00:00Z", load=-0.1)],
        [_interval("2024-07-01T17:00:00Z", load=17.0)],  # 204 kW: a unit error
        [_interval("2024-07-01T17:00:00Z", load="NaN")],
        [_interval("2024-07-01T14:50:00Z")],  # older than the two hours a state carries
        [_interval("2024-07-01T17:00:00Z", load=True)],  # not a number: no 1.0 kWh from it
        [_interval("2024-07-01T17:00:00Z", load="0.1")],
        [_interval("2024-07-01T17:00:00Z", pv=False)],
        [_interval("2024-07-01T17:00:00", load=0.1)],  # no offset
        [{"interval_end_utc": "2024-07-01T17:00:00Z"}],  # no load
        [_interval("2024-07-01T17:00:00Z") | {"extra": 1}],
        [
            _interval(f"2024-07-01T{h:02d}:{m:02d}:00Z")
            for h in range(14, 17)
            for m in range(0, 60, 5)
        ],
    ],
)
def test_bad_intervals_are_one_kind_of_payload_error(intervals: list[dict[str, object]]) -> None:
    with pytest.raises(PayloadError) as caught:
        parse_state(json.dumps(STATE | {"home_intervals": intervals}).encode())
    assert caught.value.kind == "home_intervals"


@pytest.mark.parametrize("field", ["charge_kwh", "capacity_kwh", "max_energy_per_hour_kwh"])
@pytest.mark.parametrize("value", [True, "5.0"])
def test_a_state_number_that_is_not_a_json_number_is_refused(field: str, value: object) -> None:
    with pytest.raises(PayloadError):
        parse_state(json.dumps(STATE | {field: value}).encode())
    assert parse_state(json.dumps(STATE | {field: 5}).encode()).charge_kwh == 5.0  # ints are


@settings(max_examples=200, deadline=None)
@given(
    intervals=st.lists(
        st.fixed_dictionaries(
            {
                "interval_end_utc": st.sampled_from(
                    ["2024-07-01T16:55:00Z", "2024-07-01T17:00:00Z", "x", "2024-07-01T16:56:00Z"]
                ),
                "load_kwh": st.floats(allow_nan=True) | st.text(max_size=3),
                "pv_kwh": st.floats(allow_nan=True),
            }
        ),
        max_size=30,
    )
)
def test_random_intervals_raise_only_payload_error(intervals: list[dict[str, object]]) -> None:
    try:
        state = parse_state(json.dumps(STATE | {"home_intervals": intervals}).encode())
    except PayloadError as error:
        assert error.kind == "home_intervals"
        return
    ends = [i.interval_end_utc for i in state.home_intervals]
    assert ends == sorted(set(ends))
    assert all(0 <= i.load_kwh <= 17 and 0 <= i.pv_kwh <= 17 for i in state.home_intervals)
