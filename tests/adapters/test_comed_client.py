"""The ComEd client's shared tick deadline and abort, against real HTTP on 127.0.0.1."""

from __future__ import annotations

import threading
import time

import pytest

from controller.adapters.comed.client import ComedClient
from controller.errors import PriceFeedUnavailable
from simulator.world.comed_api import ComedApiServer, Fault


@pytest.fixture
def hung() -> ComedApiServer:
    server = ComedApiServer([], fault=lambda params: Fault(delay_s=20.0)).start()
    yield server  # type: ignore[misc]
    server.stop()


def test_a_tick_deadline_caps_every_attempt_and_the_next_request(hung: ComedApiServer) -> None:
    client = ComedClient(base_url=hung.base_url, read_timeout_s=20, max_attempts=3, backoff_s=2)
    client.begin_tick(1.0)
    started = time.monotonic()
    with pytest.raises(PriceFeedUnavailable):
        client.five_minute_latest()
    with pytest.raises(PriceFeedUnavailable, match="deadline"):
        client.day_ahead(__import__("datetime").date(2024, 6, 1), False)
    assert time.monotonic() - started < 5  # not 3 attempts × 20 s + backoff
    assert len(hung.requests) == 1


def test_abort_ends_a_request_stuck_in_its_read_timeout(hung: ComedApiServer) -> None:
    client = ComedClient(base_url=hung.base_url, read_timeout_s=20, max_attempts=3)
    threading.Timer(0.5, client.abort).start()
    started = time.monotonic()
    with pytest.raises(PriceFeedUnavailable, match="shutting down"):
        client.five_minute_latest()
    assert time.monotonic() - started < 3


def test_only_a_loopback_stand_in_skips_the_environments_proxy_settings() -> None:
    from controller.adapters.comed.client import ComedClient

    local = ComedClient(
        base_url="http://127.0.0.1:8080/api", day_ahead_url="http://127.0.0.1:8080/rrtp"
    )
    assert local.session.trust_env is False
    assert ComedClient().session.trust_env is True  # ComEd itself: HTTPS_PROXY etc. apply
    half = ComedClient(base_url="http://127.0.0.1:8080/api")  # day-ahead from ComEd
    assert half.session.trust_env is True
