"""A failing price feed is logged once per kind until it works again, not once per hour.

The demo's replay of May (no day-ahead prices) printed one identical warning per hour, hundreds
in all; a real outage did the same in the journal. The metric still counts every failure.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest

from controller.price_files import load_price_file
from simulator.shared_data import REPO_ROOT
from simulator.world.comed_api import Fault, load_text_recording
from tests.conftest import Broker, Subscriber
from tests.loop_stack import JUNE_10, Clock, Stack, make_stack

BUNDLE = REPO_ROOT / "models" / "da-hourly"
LIVE_FEED = ("price fetch (latest) failed", "price fetch (recent) failed")


@pytest.fixture
def feed_down() -> dict[str, bool]:
    return {"down": True}


@pytest.fixture
def stack(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    comed_raw_2024: Path,
    comed_da_2024_csv: Path,
    feed_down: dict[str, bool],
) -> Iterator[Stack]:
    def five_minute_feed(params: dict[str, str]) -> Fault | None:
        day_ahead = params.get("type", "").startswith("daynext")
        return Fault(503, "busy") if feed_down["down"] and not day_ahead else None

    s = make_stack(
        tmp_path,
        mosquitto,
        subscriber,
        BUNDLE,
        load_text_recording(comed_raw_2024),
        Clock(JUNE_10),
        fault=five_minute_feed,
        day_ahead=load_price_file(comed_da_2024_csv),
    )
    yield s
    s.close()


def _tick(stack: Stack, hour: int) -> None:
    stack.clock.now = JUNE_10 + timedelta(hours=hour, minutes=14)  # past decide-by: decides
    stack.publish_state(5.0)
    stack.loop.tick(stack.clock.now)


def test_an_outage_is_logged_once_then_its_end_then_the_next_outage(
    stack: Stack, feed_down: dict[str, bool], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="controller.app.price_refresh")

    def said(*texts: str) -> int:
        return sum(any(t in r.getMessage() for t in texts) for r in caplog.records)

    for hour in (9, 10, 11):
        _tick(stack, hour)
    assert said(*LIVE_FEED) == 1, "an outage of three hours logged more than once"
    failures = stack.metric("rtp_battery_price_fetch_failures_total", kind="unavailable")
    assert failures is not None and failures >= 3, "every failure is still counted"
    feed_down["down"] = False
    _tick(stack, 12)
    assert said("price fetch (latest) works again") == 1
    feed_down["down"] = True
    _tick(stack, 13)
    assert said(*LIVE_FEED) == 2, "a new outage after the recovery is logged again"
