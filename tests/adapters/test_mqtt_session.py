"""The controller's MQTT session on a real mosquitto: each subscribed topic reaches its
handler behind a boundary (a handler that raises is counted under its topic's role, logged
once, and the next message still arrives), announcements run on every (re)connect, each
behind its own boundary, and the subscriptions survive a broker restart."""

from __future__ import annotations

import logging

import pytest

from controller.adapters.mqtt.session import MqttSession
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from tests.conftest import Broker, Subscriber, wait_until

TOPICS = Topics("rtp-battery/session")


def _session(broker: Broker, dropped: list[tuple[str, str]]) -> MqttSession:
    settings = MqttSettings(host=broker.host, port=broker.port)
    return MqttSession(
        settings,
        TOPICS,
        "session-test",
        on_message_dropped=lambda role, error: dropped.append((role, error)),
    )


def test_a_handler_that_raises_is_counted_and_the_next_message_still_arrives(
    mosquitto: Broker, subscriber: Subscriber, caplog: pytest.LogCaptureFixture
) -> None:
    dropped: list[tuple[str, str]] = []
    received: list[tuple[bytes, bool]] = []
    session = _session(mosquitto, dropped)

    probes: list[tuple[bytes, bool]] = []

    def handle(payload: bytes, retained: bool) -> None:
        if payload.startswith(b"bad"):
            raise ValueError(payload)
        (probes if payload == b"probe" else received).append((payload, retained))

    session.subscribe(TOPICS.mode_set, handle, role="mode_set")
    session.start()
    try:
        assert session.connected.wait(5)
        # `connected` is set once SUBSCRIBE is queued, not acknowledged: probe until it holds
        wait_until(
            lambda: subscriber.publish(TOPICS.mode_set, b"probe", retain=False) or probes,
            5,
            "the subscription",
        )
        for payload in (b"bad 1", b"bad 2", b"good"):
            subscriber.publish(TOPICS.mode_set, payload, retain=False)
        wait_until(lambda: received, 5, "the message after the ones that raised")
        assert received == [(b"good", False)]
        assert dropped == [("mode_set", "ValueError")] * 2  # a fixed role, never the topic
        logged = [r for r in caplog.records if "handler raised" in r.getMessage()]
        assert len(logged) == 1  # once per kind; repeats are only counted
        assert session.loop_alive()
        subscriber.publish(TOPICS.mode_set, b"kept", retain=True)
        wait_until(lambda: len(received) == 2, 5, "the retained message")
        assert received[-1] == (b"kept", False)  # live delivery: not flagged retained
    finally:
        session.stop()


def test_announcements_run_on_every_connect_and_one_that_raises_spoils_no_other(
    mosquitto: Broker, subscriber: Subscriber, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    dropped: list[tuple[str, str]] = []
    heard: list[bytes] = []
    session = _session(mosquitto, dropped)

    def broken() -> None:
        raise RuntimeError("no announcement")

    session.on_connect("broken", broken)
    session.on_connect("status", lambda: session.publish(TOPICS.status, b"announced"))
    session.subscribe(
        TOPICS.sim_clock, lambda payload, retained: heard.append(payload), role="sim_clock"
    )
    session.start()
    try:
        wait_until(lambda: subscriber.count(TOPICS.status) == 1, 5, "the announcement")
        assert subscriber.last(TOPICS.controller_availability) == b"online"
        assert dropped == [("connect_broken", "RuntimeError")]
        mosquitto.stop()  # a broker restart: paho reconnects with backoff
        wait_until(lambda: not session.connected.is_set(), 5, "disconnected")
        assert not session.publish(TOPICS.decision, b"while away")  # queued, not sent
        mosquitto.start()
        wait_until(lambda: subscriber.count(TOPICS.status) >= 2, 15, "announced again")
        assert dropped == [("connect_broken", "RuntimeError")] * 2

        def probe() -> bool:  # the resubscription may land just after the announcement
            if not heard:
                subscriber.publish(TOPICS.sim_clock, b"after the restart", retain=False)
            return bool(heard)

        wait_until(probe, 10, "still subscribed")
        assert set(heard) == {b"after the restart"}
    finally:
        session.stop()
    assert subscriber.last(TOPICS.controller_availability) == b"offline"
