"""The replay's one MQTT client: battery state and simulated clock out, commands and tick
acknowledgements in (docs/ARCHITECTURE.md, the replay).

State and clock go out retained, QoS 1, from this one client, so the controller always sees a
step's battery state before its time. `commands` hands over the command payloads that arrive
after a clock message, and ends early when the controller acknowledges that clock message on
`…/sim/ack` without one (its tick is over: pending), so the replay need not sit out its wait.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import paho.mqtt.client as mqtt

from controller.settings import MqttSettings
from controller.wire.messages import PayloadError, iso_utc, parse_sim_clock
from controller.wire.topics import Topics, make_client

__all__ = ["CLOCK_SCHEMA", "ReplayLink", "clock_payload"]

log = logging.getLogger(__name__)
CLOCK_SCHEMA = 1


def clock_payload(now_utc: float, day_ahead_until_utc: int | None = None) -> bytes:
    """`…/sim/clock` payload; with the end of the replayed day-ahead series, when there is one."""
    data = {"schema": CLOCK_SCHEMA, "now_utc": iso_utc(datetime.fromtimestamp(now_utc, UTC))}
    if day_ahead_until_utc is not None:
        data["day_ahead_until_utc"] = iso_utc(datetime.fromtimestamp(day_ahead_until_utc, UTC))
    return json.dumps(data).encode()


class ReplayLink:
    """The battery's side of the broker, as the replay plays it."""

    def __init__(self, settings: MqttSettings, client_id: str, topics: Topics) -> None:
        self.settings = settings
        self.topics = topics
        self._inbox: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self._connected = threading.Event()
        self.controller_online = threading.Event()
        """Set while the controller's retained availability says `online`."""
        self.client = make_client(settings, client_id, topics.battery_availability)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = lambda *args: self._connected.clear()
        self.client.on_message = self._on_message

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error("replay: broker refused the connection: %s", reason_code)
            return
        client.publish(self.topics.battery_availability, "online", qos=1, retain=True)
        client.subscribe(self.topics.command, qos=1)
        client.subscribe(self.topics.sim_ack, qos=1)
        client.subscribe(self.topics.controller_availability, qos=1)
        self._connected.set()

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        if message.topic == self.topics.controller_availability:
            if message.payload == b"online":
                self.controller_online.set()
            else:
                self.controller_online.clear()
            return
        self._inbox.put((message.topic, bytes(message.payload)))

    def connect(self, timeout_s: float) -> None:
        """Connect (in the background, reconnecting); ConnectionError after `timeout_s`."""
        self.client.connect_async(self.settings.host, self.settings.port)
        self.client.loop_start()
        if not self._connected.wait(timeout_s):
            raise ConnectionError(
                f"replay: no MQTT broker at {self.settings.host}:"
                f"{self.settings.port} after {timeout_s} s"
            )

    def close(self) -> None:
        """Mark the battery offline, clear the retained simulated clock, and disconnect.

        The clock is retained so that a restarted controller learns the simulated now; left
        on the broker after the replay, it would drive the next `clock = "mqtt"` controller
        at once to a time nobody replays."""
        cleared = self.client.publish(self.topics.sim_clock, b"", qos=1, retain=True)
        info = self.client.publish(self.topics.battery_availability, "offline", qos=1, retain=True)
        with contextlib.suppress(RuntimeError, ValueError):
            cleared.wait_for_publish(3)
            info.wait_for_publish(3)
        self.client.disconnect()
        self.client.loop_stop()

    def publish_state(self, state_json: str | bytes) -> None:
        """The battery's `…/battery/state` (retained)."""
        self.client.publish(self.topics.state, state_json, qos=1, retain=True)

    def publish_clock(self, now_utc: float, day_ahead_until_utc: int | None) -> None:
        """The simulated now on `…/sim/clock` (retained, for a controller that restarts)."""
        payload = clock_payload(now_utc, day_ahead_until_utc)
        self.client.publish(self.topics.sim_clock, payload, qos=1, retain=True)

    def commands(self, wait_s: float, clock_utc: float) -> Iterator[bytes]:
        """The command payloads that arrive within `wait_s`; none after the controller
        acknowledges the clock message of `clock_utc` (its tick ended without a command)."""
        deadline = time.monotonic() + wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                topic, payload = self._inbox.get(timeout=remaining)
            except queue.Empty:
                return
            if topic != self.topics.sim_ack:
                yield payload
            elif _acknowledges(payload, clock_utc):
                return


def _acknowledges(payload: bytes, clock_utc: float) -> bool:
    """Whether an `…/sim/ack` is for the clock message of `clock_utc` (older ones are late
    copies of attempts that had their command)."""
    try:
        acked = parse_sim_clock(payload).now_utc.timestamp()
    except PayloadError as error:
        log.warning("replay: bad tick acknowledgement: %s", error)
        return False
    return acked == clock_utc
