"""The owner's mode at the edges: requests on MQTT (messages.ModeRequest) and the file that
keeps the mode across restarts (stores/owner_mode.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller.core.owner_mode import MAX_OVERRIDE_S, OwnerMode
from controller.errors import StateFileError
from controller.stores.owner_mode import OwnerModeFile
from controller.wire.messages import PayloadError, parse_mode_request

NOW = 1_717_218_000.0


def test_home_assistants_bare_option_and_json_requests_parse() -> None:
    assert parse_mode_request(b"charge").mode == "charge"
    request = parse_mode_request(b'{"mode": "discharge", "for_minutes": 90}')
    assert request.expiry_utc(NOW, MAX_OVERRIDE_S) == NOW + 5400
    until = parse_mode_request(b'{"mode": "idle", "until_utc": "2024-06-01T06:00:00Z"}')
    assert until.expiry_utc(NOW, MAX_OVERRIDE_S) == NOW + 3600  # NOW is 05:00Z
    assert parse_mode_request(b"auto").expiry_utc(NOW, MAX_OVERRIDE_S) is None


@pytest.mark.parametrize(
    ("payload", "says"),
    [
        (b"turbo", "mode"),
        (b"", "mode request rejected"),
        (b'{"mode": "charge", "extra": 1}', "extra"),
        (b'{"mode": "charge", "for_minutes": -5}', "for_minutes"),
        (b'{"mode": "charge", "until_utc": "2024-06-01T06:00:00"}', "UTC offset"),
        (b'{"mode": "charge", "for_minutes": NaN}', "for_minutes"),
        (b"\xff\xfe", "mode"),
        # each of these raised OverflowError / ValueError out of the parser (issue 20, item 1)
        (b'{"mode": "charge", "for_minutes": 1e300}', "for_minutes"),
        (b'{"mode": "idle", "for_minutes": 1e12}', "for_minutes"),
        (b'{"mode": "charge", "for_minutes": 20000}', "for_minutes"),
        (b'{"mode": "charge", "until_utc": "9999-12-31T23:59:59-14:00"}', "out of range"),
        (b'{"mode": "charge", "until_utc": "0001-01-01T00:00:00+14:00"}', "out of range"),
    ],
)
def test_bad_requests_are_refused_saying_why(payload: bytes, says: str) -> None:
    with pytest.raises(PayloadError, match=says):
        parse_mode_request(payload)


@pytest.mark.parametrize(
    ("payload", "says"),
    [
        (b'{"mode": "charge", "for_minutes": 5, "until_utc": "2024-06-01T06:00:00Z"}', "not both"),
        (b'{"mode": "charge", "until_utc": "2024-06-01T04:00:00Z"}', "future"),
        (b'{"mode": "charge", "until_utc": "2024-06-09T06:00:00Z"}', "days ahead"),
        (b'{"mode": "auto", "for_minutes": 5}', "auto takes no expiry"),
    ],
)
def test_expiries_out_of_range_are_refused(payload: bytes, says: str) -> None:
    with pytest.raises(PayloadError, match=says):
        parse_mode_request(payload).expiry_utc(NOW, MAX_OVERRIDE_S)


def test_the_mode_file_round_trips_and_starts_as_auto(tmp_path: Path) -> None:
    file = OwnerModeFile(tmp_path)
    assert file.load() == OwnerMode()
    mode = OwnerMode().changed_to("idle", NOW + 60, NOW)
    file.save(mode)
    assert OwnerModeFile(tmp_path).load() == mode
    assert [p.name for p in tmp_path.iterdir()] == ["owner_mode.json"]  # no temp file left


@pytest.mark.parametrize(
    "text",
    [
        "",
        "{",
        json.dumps(
            {"schema": 1, "mode": "turbo", "until_utc": None, "set_at_utc": 0, "revision": 1}
        ),
    ],
)
def test_a_bad_mode_file_is_refused_not_taken_for_auto(tmp_path: Path, text: str) -> None:
    (tmp_path / "owner_mode.json").write_text(text)
    with pytest.raises(StateFileError, match="delete it to start in mode auto"):
        OwnerModeFile(tmp_path).load()
    assert (tmp_path / "owner_mode.json").read_text() == text  # left for the owner to see
